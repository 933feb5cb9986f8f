"""The full-range search: every disparity the minimum range allows, on a reduced grid.

A dense flow backend refines a match it nearly has already; started from zero it loses
the large disparities of near objects (DIS's coarse-to-fine search does, and so does
RAFT with its few iterations). This stage finds them directly. On the ERP pair shrunk
by ``scale`` it runs OpenCV's semi-global matcher along the epipolar lines over every
disparity up to the largest one that the search's nearest range allows
(:func:`search_min_range`: ``depth.min_range_m``, or ``search.default_min_range_baselines``
where that is 0), in both directions, with a uniqueness test: a pixel whose best cost
does not beat every other candidate (its two neighbours aside) by
``search.uniqueness_ratio`` percent gets no answer. On a periodic texture (tiles,
shelves, blinds, a checkerboard) a match one period off costs as little as the right
one: there the search has no unique answer, and the forward-backward check of the flow
cannot tell, because a wrong match one period off is consistent both ways.

What the pipeline does with the answer (docs/accuracy.md, "Near range"):

- it starts the flow backend there where the backend takes a start
  (``flow.dis.seed: search``), so that its own search begins in the right basin;
- EACS's ambiguity check (``eacs.ambiguity_check``): a pixel with texture along the
  epipolar line where the search found no unique match is invalid (``ambiguous``), and
  so is one whose final disparity differs from the search's by more than
  ``eacs.search_agreement_px`` and 5 % (``disagrees``): the backend ran off to another
  basin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..geometry.triangulation import max_disparity_map
from .flow.base import gradient_energy, to_gray
from .flow.sgbm import SgbmFlow

#: The scales the search may run at: the grid shrunk 1, 2 or 4 times on each side.
SCALES = (1, 2, 4)


@dataclass(frozen=True)
class SearchResult:
    """The search's answer on the full ERP grid.

    Attributes:
        disparity: ``(H, W)`` float32 disparity of each cam0 pixel, full-grid pixels,
            NaN where the search has no unique answer or the pixel has no texture.
        backward: ``(H, W)`` float32 disparity of each cam1 pixel (its match in cam0 lies
            that many pixels further along the axis), NaN likewise.
        textured: ``(H, W)`` bool: cam0's image has texture along the epipolar line
            there (``search.texture``); where it has none the search says nothing (cam1's
            own texture rule shapes ``backward`` alike).
        scale: the reduction the search ran at: its answers are whole steps of this many
            full-grid pixels (sub-step from the matcher's interpolation).
    """

    disparity: np.ndarray
    backward: np.ndarray
    textured: np.ndarray
    scale: int = 1

    def flow(self, *, axis: int, backward: bool = False) -> np.ndarray:
        """The answer as a new ``(H, W, 2)`` float32 flow to start a backend from (cam0 ->
        cam1, or back with ``backward``): ``-d`` (``+d`` back) along ``axis``, 0 across
        it and where there is no answer. The caller owns it (DIS writes into it)."""
        along = self.backward if backward else self.disparity
        flow = np.zeros(along.shape + (2,), np.float32)
        if backward:
            flow[..., axis] = along
        else:
            np.negative(along, out=flow[..., axis])
        return cv2.patchNaNs(flow, 0.0)  # in place: no answer, no motion


def search_min_range(baseline: float, min_range_m: float,
                     default_min_range_baselines: float) -> float:
    """The nearest range the search must reach, metres: ``min_range_m`` where it is set
    (not 0), else ``default_min_range_baselines`` baselines."""
    return float(min_range_m) if min_range_m > 0 else default_min_range_baselines * baseline


class EpipolarSearch:
    """Semi-global matching over every whole disparity up to a bound, on a reduced grid.

    Args:
        axis: disparity axis of the ERP grid (0: along u, 1: along v).
        shape: ``(H, W)`` of the full ERP grid.
        max_disparity_px: the largest disparity to reach, full-grid pixels: a number or
            an array that broadcasts over the grid (a row for axis 0, a column for axis 1,
            :func:`~sphstereo_ros.geometry.triangulation.max_disparity_map`). An answer
            above it at its pixel is none.
        scale: the largest reduction tried (1, 2 or 4); the search runs at the largest
            one of :data:`SCALES` up to it whose reduced lines are long enough for the
            matcher (:attr:`scale` says which).
        uniqueness_ratio: percent by which the best cost must beat the others.
        texture: least mean squared grey-level gradient along the axis (3 x 3 Sobel,
            averaged over 9 x 9 pixels of the reduced grid) for the search to speak.

    Raises:
        ValueError: a bad argument, or a grid too short along the axis for the search
            even at scale 1.
    """

    def __init__(self, *, axis: int, shape: tuple, max_disparity_px, scale: int = 4,
                 uniqueness_ratio: int = 20, texture: float = 50.0):
        if axis not in (0, 1):
            raise ValueError(f'axis: expected 0 or 1, got {axis!r}')
        if scale not in SCALES:
            raise ValueError(f'scale: expected one of {SCALES}, got {scale!r}')
        height, width = int(shape[0]), int(shape[1])
        length = (width, height)[axis]
        bound = np.broadcast_to(np.asarray(max_disparity_px, np.float32), (height, width))
        bound = np.minimum(np.where(np.isfinite(bound), bound, np.float32(length)),
                           np.float32(length))
        self.axis, self.shape, self.texture = axis, (height, width), float(texture)
        self.max_disparity_px = float(bound.max())
        for candidate in sorted((s for s in SCALES if s <= scale), reverse=True):
            steps = _num_disparities(self.max_disparity_px / candidate)
            matcher = SgbmFlow(axis=axis, num_disparities=steps, block_size=5,
                               uniqueness_ratio=uniqueness_ratio, disp12_max_diff=1,
                               speckle_window_size=0, mode='sgbm_3way')
            if math.ceil(length / candidate) >= matcher.min_length:
                break
        else:
            raise ValueError(f'the full-range search of {self.max_disparity_px:.0f} px needs '
                             f'more than {length} px along the disparity axis')
        #: The reduction in use and the matcher's search range on the reduced grid.
        self.scale, self.steps = candidate, steps
        self._matcher = matcher
        # the bound on the reduced grid (the largest of each cell), in reduced steps, one
        # step of slack: an answer above it is none
        self._small_bound = self._shrink_max(bound) / candidate + 1.0

    def __call__(self, erp0: np.ndarray, erp1: np.ndarray) -> SearchResult:
        """Search the uint8 ERP pair (grey or RGB, the full grid)."""
        small = [self._reduce(image) for image in (erp0, erp1)]
        forward = -self._matcher(*small)[..., self.axis]
        backward = self._matcher.backward(*small)[..., self.axis]
        textured = [gradient_energy(image, dx=int(self.axis == 0), dy=int(self.axis == 1))
                    > self.texture for image in small]
        with np.errstate(invalid='ignore'):  # on the reduced grid, then grown
            fwd, bwd = (self._grow(np.where(t & (d <= self._small_bound),
                                            d * np.float32(self.scale),
                                            np.float32(np.nan)).astype(np.float32))
                        for d, t in ((forward, textured[0]), (backward, textured[1])))
        return SearchResult(disparity=fwd, backward=bwd,
                            textured=self._grow(textured[0].view(np.uint8)) > 0,
                            scale=self.scale)

    def _reduce(self, image: np.ndarray) -> np.ndarray:
        grey = to_gray(image)
        if self.scale == 1:
            return grey
        size = tuple(math.ceil(n / self.scale) for n in grey.shape[::-1])
        return cv2.resize(grey, size, interpolation=cv2.INTER_AREA)

    def _shrink_max(self, array: np.ndarray) -> np.ndarray:
        """The largest value of each reduced cell of a full-grid float array."""
        if self.scale == 1:
            return np.ascontiguousarray(array, np.float32)
        height, width = self.shape
        cells = (math.ceil(height / self.scale), math.ceil(width / self.scale))
        padded = np.full((cells[0] * self.scale, cells[1] * self.scale), -np.inf, np.float32)
        padded[:height, :width] = array
        return padded.reshape(cells[0], self.scale, cells[1], self.scale).max(axis=(1, 3))

    def _grow(self, array: np.ndarray) -> np.ndarray:
        """A reduced-grid array on the full grid (nearest neighbour)."""
        if self.scale == 1:
            return array
        height, width = self.shape
        return cv2.resize(array, (width, height), interpolation=cv2.INTER_NEAREST)


def _num_disparities(reduced_px: float) -> int:
    """SGBM's search range covering ``reduced_px`` and one step more: a multiple of 16."""
    return 16 * max(1, math.ceil((math.ceil(reduced_px) + 1) / 16))


def search_bound(grid, baseline: float, min_range_m: float,
                 default_min_range_baselines: float):
    """The per-pixel disparity the search must reach on ``grid``
    (:func:`max_disparity_map` at :func:`search_min_range`)."""
    return max_disparity_map(grid, baseline,
                             search_min_range(baseline, min_range_m,
                                              default_min_range_baselines))
