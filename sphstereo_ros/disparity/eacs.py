"""Epipolar-aligned channel selection (EACS): optical flow -> disparity.

docs/conventions.md, "Disparity and range": on the rectified ERP pair, flow from
cam0 to cam1 moves only along the disparity axis, by ``-d``. EACS keeps that
channel with its sign flipped; the other channel should be zero, and its
magnitude over valid pixels is the per-frame health figure of the calibration.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class EacsResult:
    """Disparity and the orthogonal-channel figures of one frame.

    Attributes:
        disparity: ``(H, W)`` float32 pixels along the disparity axis, NaN where invalid.
        valid: ``(H, W)`` bool, True where ``disparity`` is a measurement.
        orthogonal_median, orthogonal_p95: median and 95th percentile of
            ``|flow across the axis|`` over valid pixels, pixels (NaN if none valid).
        occluded: ``(H, W)`` bool, pixels rejected by the consistency check.
        speckles: ``(H, W)`` bool, pixels removed by the speckle filter (all False when
            it is off).
        orthogonal: ``(H, W)`` float32 flow across the disparity axis, pixels, NaN where
            invalid: the signal of the rig's rotation error (sphstereo_ros.calibration).
        ambiguous: ``(H, W)`` bool, pixels rejected because the full-range search found
            no unique match there although the image has texture (all False without the
            ambiguity check).
        disagrees: ``(H, W)`` bool, pixels rejected because their disparity is not the
            search's (all False without the ambiguity check).
        round_trip: ``(H, W)`` float32 forward-backward miss, pixels (None without the
            consistency check): evidence for the confidence.
    """

    disparity: np.ndarray
    valid: np.ndarray
    orthogonal_median: float
    orthogonal_p95: float
    occluded: np.ndarray
    speckles: np.ndarray
    orthogonal: np.ndarray = None
    ambiguous: np.ndarray = None
    disagrees: np.ndarray = None
    round_trip: np.ndarray = None

    def rejected(self) -> dict:
        """Pixels rejected by each rule, in the order the rules run: ``occluded``
        (forward-backward check), ``ambiguous``, ``disagrees``, ``speckles``."""
        masks = {'occluded': self.occluded, 'ambiguous': self.ambiguous,
                 'disagrees': self.disagrees, 'speckles': self.speckles}
        return {name: int(np.count_nonzero(mask)) for name, mask in masks.items()
                if mask is not None}


def select_disparity(flow: np.ndarray, *, axis: int, in_view: np.ndarray,
                     negative_tolerance_px: float = 0.5, backward_flow: np.ndarray = None,
                     consistency_px: float = 1.0, max_disparity_px: float = np.inf,
                     speckle_size: int = 0, speckle_range_px: float = 0.5,
                     search=None, agreement_px: float = 4.0) -> EacsResult:
    """Disparity ``d = -flow[..., axis]`` with its validity.

    Args:
        flow: ``(H, W, 2)`` float flow from the cam0 ERP image to the cam1 ERP
            image, pixels (``u1 - u0, v1 - v0``); NaN where the backend found no match.
        axis: disparity axis, 0 (u, ``left_right``) or 1 (v, ``top_bottom``).
        in_view: ``(H, W)`` bool, True where both cameras see the ERP pixel. A pixel
            whose match lies outside the image (:func:`inside_image`) is invalid too.
        negative_tolerance_px: disparities in ``[-tol, 0)`` are noise around a
            point at infinity and become 0; below ``-tol`` they are invalid.
        backward_flow: optional ``(H, W, 2)`` flow from cam1 back to cam0: a
            pixel whose round trip misses by more than ``consistency_px`` is
            marked occluded (invalid).
        max_disparity_px: disparities above this are invalid (closer than the
            configured minimum range).
        speckle_size, speckle_range_px: after the other rules, valid regions of at most
            ``speckle_size`` pixels that are connected by steps of at most
            ``speckle_range_px`` are marked invalid (:func:`remove_speckles`); 0 = off.
        search: optional :class:`~sphstereo_ros.disparity.search.SearchResult` of the
            pair, for the ambiguity check (after the consistency check): a pixel where cam0
            has texture along the axis and the search has no unique answer is
            ``ambiguous``; one whose disparity differs from the search's by more than
            ``agreement_px`` and 5 % of the search's ``disagrees``. Both are invalid.

    Returns:
        An :class:`EacsResult`.
    """
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f'flow: expected shape (H, W, 2), got {flow.shape}')
    if axis not in (0, 1):
        raise ValueError(f'axis: expected 0 or 1, got {axis!r}')
    if in_view.shape != flow.shape[:2]:
        raise ValueError(f'in_view: expected shape {flow.shape[:2]}, got {in_view.shape}')
    disparity = np.negative(flow[..., axis], dtype=np.float32)
    valid = in_view & inside_image(flow)  # False for non-finite flow too
    with np.errstate(invalid='ignore'):
        valid &= (disparity >= -negative_tolerance_px) & (disparity <= max_disparity_px)
    np.maximum(disparity, np.float32(0.0), out=disparity)  # NaN stays NaN
    occluded = np.zeros_like(valid)
    miss = None
    if backward_flow is not None:
        miss = round_trip_px(flow, backward_flow)
        occluded = valid & ~(miss <= consistency_px)
        valid &= ~occluded
    ambiguous = disagrees = None
    if search is not None:
        with np.errstate(invalid='ignore'):
            answered = np.isfinite(search.disparity)
            ambiguous = valid & search.textured & ~answered
            valid &= ~ambiguous
            gap = np.abs(disparity - search.disparity)
            disagrees = valid & answered & (gap > agreement_px) & \
                (gap > np.float32(0.05) * search.disparity)
            valid &= ~disagrees
    speckles = np.zeros_like(valid)
    if speckle_size > 0:
        speckles = valid & ~remove_speckles(disparity, valid, max_size=speckle_size,
                                            max_diff_px=speckle_range_px)
        valid &= ~speckles
    orthogonal = np.abs(flow[..., 1 - axis][valid])
    median, p95 = percentiles(orthogonal, (50.0, 95.0)) if orthogonal.size else (np.nan, np.nan)
    nan = np.float32(np.nan)  # float32 results with no float64 pass in between
    across = np.where(valid, flow[..., 1 - axis].astype(np.float32, copy=False), nan)
    return EacsResult(disparity=np.where(valid, disparity, nan),
                      valid=valid, orthogonal_median=float(median), orthogonal_p95=float(p95),
                      occluded=occluded, speckles=speckles, orthogonal=across,
                      ambiguous=ambiguous, disagrees=disagrees, round_trip=miss)


def inside_image(flow: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: the flow's target ``(u + flow_u, v + flow_v)`` lies inside the
    image (pixel centres 0 .. W-1 and 0 .. H-1, with half a pixel either side). False
    where the flow is not finite. A match outside the ERP grid is a point cam1 cannot
    show there: never a measurement. It also bounds every disparity by the grid's length
    along the axis."""
    h, w = flow.shape[:2]
    columns = np.arange(w, dtype=np.float32)[None, :]
    rows = np.arange(h, dtype=np.float32)[:, None]
    u, v = columns + flow[..., 0], rows + flow[..., 1]
    with np.errstate(invalid='ignore'):
        return (u >= -0.5) & (u <= w - 0.5) & (v >= -0.5) & (v <= h - 0.5)


def percentiles(values: np.ndarray, q) -> np.ndarray:
    """``np.percentile(values, q)`` (linear interpolation), for a frame's worth of values
    in about a third of the time.

    For each percentile the two order statistics it interpolates between are bracketed
    with a strided sample of the values, and only the values inside the bracket are
    partitioned; a bracket that misses (it cannot be known in advance) falls back to
    partitioning all values, so the two order statistics are always the exact ones. The
    interpolation between them is numpy's formula computed in float64; for float32 input
    it can differ from ``np.percentile``'s in the last bits (about 1e-7 relative). Small
    inputs and inputs with NaN or infinities go to ``np.percentile`` directly.

    Args:
        values: float array of any shape (flattened).
        q: percentiles in [0, 100].

    Returns:
        ``(len(q),)`` float64.

    Raises:
        ValueError: a percentile outside [0, 100] or NaN.
    """
    values = np.asarray(values).ravel()
    q = np.asarray(q, dtype=np.float64).ravel()
    if not np.all((q >= 0) & (q <= 100)):
        raise ValueError(f'q: percentiles must be in [0, 100], got {q.tolist()}')
    n = values.size
    if n < _PERCENTILE_SAMPLED_FROM or not np.isfinite(values).all():
        return np.percentile(values, q)
    positions = (n - 1) * (q / 100.0)  # numpy's order of operations
    lo = np.floor(positions).astype(np.int64)
    hi = np.minimum(lo + 1, n - 1)
    sample = values[::_PERCENTILE_STRIDE]
    m = sample.size
    margin = int(4 * math.sqrt(m)) + 8  # sample ranks either side of the expected one
    sample_lo = np.maximum(0, lo * m // n - margin)
    sample_hi = np.minimum(m - 1, hi * m // n + 1 + margin)
    sample = np.partition(sample, np.unique(np.concatenate([sample_lo, sample_hi])))
    a, b = np.empty(q.size), np.empty(q.size)
    for i in range(q.size):
        low = sample[sample_lo[i]] if sample_lo[i] > 0 else -np.inf
        high = sample[sample_hi[i]] if sample_hi[i] < m - 1 else np.inf
        inside = values >= low
        below = n - np.count_nonzero(inside)  # values ranked before the bracket
        inside &= values <= high
        bracket = values[inside]
        r0, r1 = lo[i] - below, hi[i] - below
        if r0 < 0 or r1 >= bracket.size:  # the bracket missed: partition everything
            bracket, r0, r1 = values, lo[i], hi[i]
        chosen = np.partition(bracket, [r0, r1])
        a[i], b[i] = chosen[r0], chosen[r1]
    t = positions - lo
    diff = b - a
    return np.where(t >= 0.5, b - diff * (1.0 - t), a + diff * t)  # numpy's lerp


_PERCENTILE_SAMPLED_FROM = 65536
_PERCENTILE_STRIDE = 16


def remove_speckles(disparity: np.ndarray, valid: np.ndarray, *, max_size: int,
                    max_diff_px: float) -> np.ndarray:
    """``valid`` without its small isolated regions (``cv2.filterSpeckles``).

    Valid pixels are grouped into regions by 4-neighbour steps of at most
    ``max_diff_px``; regions of at most ``max_size`` pixels are dropped. The disparity
    is rounded to 1/16 px for OpenCV (16-bit fixed point, as its stereo matchers
    write), so ``max_diff_px`` counts in steps of 1/16 px.

    Args:
        disparity: ``(H, W)`` float disparity, pixels (read only where ``valid``).
        valid: ``(H, W)`` bool.
        max_size: largest region removed, pixels (0: nothing is removed).
        max_diff_px: largest disparity step inside a region, pixels (>= 0).

    Returns:
        ``(H, W)`` bool, the new validity.
    """
    if disparity.shape != valid.shape:
        raise ValueError(f'valid: expected shape {disparity.shape}, got {valid.shape}')
    if max_size <= 0:
        return valid.copy()
    invalid = -16  # below every valid value (disparities are >= 0 here or clipped)
    fixed = np.clip(np.round(np.nan_to_num(disparity, nan=0.0) * 16.0), -15, 32767)
    fixed = np.where(valid, fixed, invalid).astype(np.int16)
    cv2.filterSpeckles(fixed, invalid, int(max_size), int(round(max_diff_px * 16.0)))
    return valid & (fixed != invalid)


def round_trip_px(forward: np.ndarray, backward: np.ndarray) -> np.ndarray:
    """``(H, W)`` float32 ``|f(p) + b(p + f(p))|`` in pixels; about 1e6 or more where the
    round trip leaves the image or meets NaN (never below any sensible threshold).

    Args:
        forward: ``(H, W, 2)`` flow from image 0 to image 1, pixels.
        backward: ``(H, W, 2)`` flow from image 1 to image 0, pixels.
    """
    if backward.shape != forward.shape:
        raise ValueError(f'backward_flow: expected shape {forward.shape}, got {backward.shape}')
    forward = np.asarray(forward, dtype=np.float32)
    target = _pixel_grid(*forward.shape[:2]) + _finite(forward, -1e6)
    back = cv2.remap(_finite(backward, 1e6), target, None, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=(1e6, 1e6))
    np.add(forward, back, out=back)  # in place: no third (H, W, 2) array
    miss = cv2.magnitude(*cv2.split(back))  # NaN where forward is
    np.copyto(miss, np.float32(np.inf), where=~np.isfinite(miss))
    return miss


def _finite(flow: np.ndarray, fill: float) -> np.ndarray:
    """``flow`` as float32, NaN replaced by ``fill`` and infinities by the largest floats
    (``np.nan_to_num``); no copy when all is finite, the usual case."""
    flow = np.asarray(flow, dtype=np.float32)
    return flow if np.isfinite(flow).all() else np.nan_to_num(flow, nan=fill)


@functools.lru_cache(maxsize=4)
def _pixel_grid(height: int, width: int) -> np.ndarray:
    """``(H, W, 2)`` float32 (u, v) of every pixel; built once per image size (read-only)."""
    grid = np.stack(np.meshgrid(np.arange(width, dtype=np.float32),
                                np.arange(height, dtype=np.float32)), axis=-1)
    grid.setflags(write=False)
    return grid


def consistent(forward: np.ndarray, backward: np.ndarray, *, threshold_px: float) -> np.ndarray:
    """Forward-backward check: ``|f(p) + b(p + f(p))| <= threshold_px``
    (:func:`round_trip_px`).

    Returns:
        ``(H, W)`` bool, False where the round trip misses, leaves the image or is NaN.
    """
    return round_trip_px(forward, backward) <= threshold_px
