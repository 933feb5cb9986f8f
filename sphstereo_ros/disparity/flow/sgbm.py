"""OpenCV semi-global block matching (Hirschmueller 2008) on a baseline-aligned ERP pair.

In the ERP images of docs/conventions.md the epipolar lines are rows (axis 0, left_right rig) or
columns (axis 1, top_bottom rig), so a classic 1-D stereo matcher applies. image0 plays
OpenCV's "left" image: a point at u0 in image0 sits at u1 = u0 - d in image1 with d >= 0
(d = min_disparity .. min_disparity + num_disparities - 1). For axis 1 both images are
transposed, matched and the result transposed back. The result is returned in flow form:
the channel along the axis is -d, the other channel 0; both channels NaN where OpenCV
found no match.
Matching runs on the grey images (RGB is converted inside).
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from ...schema import defaults, spec
from .base import FlowBackend, check_option, to_gray

#: The defaults of every option: the schema's ``flow.sgbm.*`` (sphstereo_ros.schema).
_D = defaults('flow.sgbm')
#: The schema's ``flow.sgbm.mode`` choices -> OpenCV's modes.
MODES = {name: getattr(cv2, f'STEREO_SGBM_MODE_{name.upper()}')
         for name in spec('flow.sgbm.mode').choices}

#: The search range of ``num_disparities`` 0 (auto) outside a pipeline.
AUTO_ALONE = 64
# OpenCV returns fixed-point disparities with 4 fractional bits.
_DISPARITY_SCALE = 16.0


class SgbmFlow(FlowBackend):
    """cv2.StereoSGBM along the disparity axis, returned as flow.

    Keyword options:
        axis: 0 = match along u (rows), 1 = along v (columns). Default 0.
        num_disparities: size of the search range in pixels, a positive multiple of 16, or
            0 (auto, the default): 64 on its own, and in a pipeline the smallest multiple
            of 16 that covers every disparity of a range down to the pipeline's nearest
            (:meth:`cover_search`).
        min_disparity: smallest disparity searched, pixels (default 0: nothing beyond infinity).
        block_size: odd matched block side, 1 .. 255 pixels (default 5).
        p1, p2: smoothness penalties for disparity changes of 1 and of more than 1 pixel
            between neighbours; None = 8 * block_size**2 and 32 * block_size**2, the values
            OpenCV's documentation suggests for one channel. p2 must exceed p1.
        uniqueness_ratio: percent by which the best cost must beat the second best (>= 0).
        speckle_window_size: largest region of similar disparity treated as noise and
            invalidated, pixels; 0 = speckle filter off.
        speckle_range: largest disparity variation inside such a region, pixels (>= 0).
        disp12_max_diff: largest left-right disagreement kept, pixels; -1 = check off.
        pre_filter_cap: clip of the prefiltered image derivative, 1 .. 63.
        mode: 'sgbm' (5 directions) | 'hh' (8 directions, full memory) | 'sgbm_3way' | 'hh4'.
    """

    name = 'sgbm'
    uses_axis = True

    def __init__(self, *, axis: int = 0, num_disparities: int = _D['num_disparities'],
                 min_disparity: int = _D['min_disparity'], block_size: int = _D['block_size'],
                 p1: int | None = _D['p1'], p2: int | None = _D['p2'],
                 uniqueness_ratio: int = _D['uniqueness_ratio'],
                 speckle_window_size: int = _D['speckle_window_size'],
                 speckle_range: int = _D['speckle_range'],
                 disp12_max_diff: int = _D['disp12_max_diff'],
                 pre_filter_cap: int = _D['pre_filter_cap'], mode: str = _D['mode']):
        if axis not in (0, 1):
            raise ValueError(f'axis must be 0 or 1, got {axis!r}')
        num_disparities = check_option('num_disparities', num_disparities, int, 0)
        #: True for num_disparities 0: the pipeline sets the search range.
        self.auto = num_disparities == 0
        num_disparities = num_disparities or AUTO_ALONE
        if num_disparities % 16:
            raise ValueError(f'num_disparities must be a multiple of 16, got {num_disparities}')
        block_size = check_option('block_size', block_size, int, 1)
        if block_size % 2 == 0 or block_size > 255:
            raise ValueError(f'block_size must be odd and <= 255, got {block_size}')
        p1 = 8 * block_size ** 2 if p1 is None else check_option('p1', p1, int, 0)
        p2 = 32 * block_size ** 2 if p2 is None else check_option('p2', p2, int, 0)
        if p2 <= p1:
            raise ValueError(f'p2 must be greater than p1 = {p1}, got {p2}')
        if mode not in MODES:
            raise ValueError(f'mode must be one of {tuple(MODES)}, got {mode!r}')
        pre_filter_cap = check_option('pre_filter_cap', pre_filter_cap, int, 1)
        if pre_filter_cap > 63:
            raise ValueError(f'pre_filter_cap must be <= 63, got {pre_filter_cap}')
        self.axis = axis
        self.num_disparities = num_disparities
        self.min_disparity = check_option('min_disparity', min_disparity, int, -(2 ** 20))
        # OpenCV needs the whole search range plus half a block inside each epipolar line.
        self.min_length = self.min_disparity + num_disparities + block_size // 2 + 1
        self._matcher = cv2.StereoSGBM_create(
            minDisparity=self.min_disparity, numDisparities=num_disparities,
            blockSize=block_size, P1=p1, P2=p2,
            disp12MaxDiff=check_option('disp12_max_diff', disp12_max_diff, int, -1),
            preFilterCap=pre_filter_cap,
            uniquenessRatio=check_option('uniqueness_ratio', uniqueness_ratio, int, 0),
            speckleWindowSize=check_option('speckle_window_size', speckle_window_size, int, 0),
            speckleRange=check_option('speckle_range', speckle_range, int, 0),
            mode=MODES[mode])

    def cover_search(self, max_disparity_px: float) -> str | None:
        """Make the search reach ``max_disparity_px`` (the pipeline's largest disparity).

        With ``num_disparities`` 0 (auto) the range becomes the smallest multiple of 16
        that covers it. An explicit range wins; it returns a warning when that range
        stops short, else None.
        """
        needed = 16 * max(1, math.ceil((math.floor(max_disparity_px) + 1 -
                                        self.min_disparity) / 16))
        if self.auto:
            self._matcher.setNumDisparities(needed)
            self.min_length += needed - self.num_disparities
            self.num_disparities = needed
            return None
        reach = self.min_disparity + self.num_disparities - 1
        if reach < max_disparity_px:
            return (f'flow.sgbm.num_disparities {self.num_disparities} searches up to {reach} '
                    f'px, short of the {max_disparity_px:.0f} px of the nearest range the '
                    f'pipeline covers: nearer points will be wrong or invalid; set it to '
                    f'{needed}, or 0 (auto)')
        return None

    def _flow(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        left, right = self._along_rows(image0), self._along_rows(image1)
        return self._as_flow(-self._disparity(left, right))

    def _backward(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        # Seen from image1, image0's content lies at +d: mirror both images along the
        # epipolar lines so the search runs in OpenCV's direction again, then mirror back.
        left = self._along_rows(image1)[:, ::-1]
        right = self._along_rows(image0)[:, ::-1]
        return self._as_flow(self._disparity(left, right)[:, ::-1])

    def check_size(self, height: int, width: int) -> None:
        """ValueError unless the images are long enough along the epipolar lines for
        the search range."""
        if (height, width)[1 - self.axis] < self.min_length:
            raise ValueError(f'sgbm along axis {self.axis} needs images of at least '
                             f'{self.min_length} pixels along it (min_disparity + '
                             'num_disparities + block_size // 2 + 1), got shape '
                             f'{(height, width)}')

    def _along_rows(self, image: np.ndarray) -> np.ndarray:
        """Grey uint8 image with the epipolar lines as rows, (H, W) or (W, H) for axis 1."""
        self.check_size(*image.shape[:2])
        gray = to_gray(image)
        return gray.T if self.axis == 1 else gray

    def _disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """float32 disparity of left against right, pixels, NaN where invalid."""
        # OpenCV leaves the first min_disparity + num_disparities columns unmatched (their
        # whole search range is not inside the image). Both images are widened on that side
        # with their edge columns, so those columns get a match (disparities that point past
        # the edge are still refused below) and the output keeps the full width.
        pad = max(0, self.min_disparity + self.num_disparities)
        widen = lambda image: cv2.copyMakeBorder(image, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        raw = self._matcher.compute(widen(np.ascontiguousarray(left)),
                                    widen(np.ascontiguousarray(right)))[:, pad:]
        disparity = raw.astype(np.float32) / _DISPARITY_SCALE
        # OpenCV marks unmatched pixels with (min_disparity - 1) * 16.
        columns = np.arange(raw.shape[1], dtype=np.float32)
        outside = columns[None, :] - disparity < -0.5
        return np.where((raw < self.min_disparity * _DISPARITY_SCALE) | outside,
                        np.float32(np.nan), disparity)

    def _as_flow(self, along_rows: np.ndarray) -> np.ndarray:
        """float32 (H, W, 2) flow: along_rows (transposed back) on the axis, 0 on the other."""
        along = along_rows.T if self.axis == 1 else along_rows
        # A pixel without a match has no flow at all: both channels NaN there.
        flow = np.where(np.isnan(along), np.float32(np.nan), np.float32(0.0))
        flow = np.repeat(flow[..., None], 2, axis=2)
        flow[..., self.axis] = along
        return flow
