"""How sure each valid pixel is: a confidence in 0 .. 1 from the evidence the pipeline
already has (docs/accuracy.md, "Confidence").

Four factors, each 1 for the best evidence and falling towards 0 as it weakens, are
multiplied:

- the forward-backward round trip: ``1 / (1 + (miss / ROUND_TRIP_PX)^2)``; without the
  consistency check there is no such evidence and the factor is :data:`NO_EVIDENCE`;
- agreement with the full-range search: ``1 / (1 + (|d - d_search| / s)^2)`` with ``s``
  the larger of :data:`AGREEMENT_PX` and the search's step (``search.scale``: its
  answers are that coarse) where the search answered, :data:`NO_EVIDENCE` where it did not speak (no texture, or
  no search);
- texture along the epipolar line in cam0's image: ``e / (e + TEXTURE_ENERGY)`` with
  ``e`` the mean squared grey-level gradient along the axis
  (:func:`~sphstereo_ros.disparity.flow.base.gradient_energy`);
- the flow across the baseline axis where it departs from its own local trend (the mean
  over :data:`TREND_WINDOW` x :data:`TREND_WINDOW` valid pixels):
  ``1 / (1 + (|o - trend| / ORTHOGONAL_PX)^2)``; 1 for a backend that does not measure
  it (SGBM). A wrong match moves across the axis on its own; a rotation error of the rig
  moves every pixel of a neighbourhood alike, and is left to the calibration: a
  confidence that fell with the flow across the axis itself would make a turned rig's
  pixels unconfident, the threshold would remove them, and the online calibration would
  lose the pixels that show the error (measured: a 0.6 degree turn was then corrected by
  0.49 degrees only).

The scales are the tolerances of the checks they come from, halved or so: the
measurements that chose them, and how well the product ranks pixels by error (the
sparsification curves and their AUSE), are in docs/accuracy.md.
"""
from __future__ import annotations

import cv2
import numpy as np

from .flow.base import TEXTURE_ENERGY, gradient_energy, to_gray

#: The scales of the factors, pixels.
ROUND_TRIP_PX = 1.0
AGREEMENT_PX = 2.0
ORTHOGONAL_PX = 0.5
#: Side of the window of the orthogonal flow's local trend, pixels (odd).
TREND_WINDOW = 63
#: The factor of a kind of evidence that is missing.
NO_EVIDENCE = 0.5


def _penalise(denominator: np.ndarray, value: np.ndarray, scale: float) -> None:
    """``denominator *= 1 + (value / scale)^2`` in place (``value`` is overwritten): one
    factor ``1 / (1 + (value / scale)^2)`` of the confidence, as a divisor. NaN in
    ``value`` becomes the divisor of missing evidence."""
    np.multiply(value, np.float32(1.0 / scale), out=value)
    np.multiply(value, value, out=value)
    value += np.float32(1.0)
    cv2.patchNaNs(value, 1.0 / NO_EVIDENCE)  # in place, as nan_to_num but faster
    denominator *= value


def _departure(orthogonal: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``|o - trend|``: the flow across the axis less its mean over the valid pixels of
    a :data:`TREND_WINDOW` window around each pixel (only meaningful where valid)."""
    weight = valid.astype(np.float32)
    values = np.array(orthogonal, np.float32, order='C')
    cv2.patchNaNs(values, 0.0)
    size = (TREND_WINDOW, TREND_WINDOW)
    total = cv2.boxFilter(values, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
    count = cv2.boxFilter(weight, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
    np.maximum(count, np.float32(1.0), out=count)
    np.divide(total, count, out=total)
    np.subtract(values, total, out=total)
    return np.abs(total, out=total)


def confidence_map(*, disparity: np.ndarray, valid: np.ndarray, erp0: np.ndarray, axis: int,
                   round_trip: np.ndarray | None = None, search=None,
                   orthogonal: np.ndarray | None = None) -> np.ndarray:
    """``(H, W)`` float32 confidence in 0 .. 1 of every valid pixel, NaN elsewhere.

    Args:
        disparity: ``(H, W)`` float32 final disparity, pixels.
        valid: ``(H, W)`` bool.
        erp0: cam0's rectified image (uint8, grey or RGB).
        axis: the disparity axis.
        round_trip: ``(H, W)`` forward-backward miss, pixels, or None (no check).
        search: the :class:`~sphstereo_ros.disparity.search.SearchResult`, or None.
        orthogonal: ``(H, W)`` flow across the axis, pixels, NaN where invalid, or None
            (not measured).
    """
    grey = to_gray(erp0)
    energy = gradient_energy(grey, dx=int(axis == 0), dy=int(axis == 1))
    denominator = energy + np.float32(TEXTURE_ENERGY)  # texture: energy / (energy + 50)
    missing = 0
    if round_trip is not None:
        _penalise(denominator, np.minimum(round_trip, np.float32(1e3)), ROUND_TRIP_PX)
    else:
        missing += 1
    if search is not None:
        with np.errstate(invalid='ignore'):
            gap = np.abs(disparity - search.disparity)  # NaN where the search is silent
        _penalise(denominator, gap, max(AGREEMENT_PX, float(search.scale)))
    else:
        missing += 1
    if orthogonal is not None:
        _penalise(denominator, _departure(orthogonal, valid), ORTHOGONAL_PX)
    confidence = np.divide(energy, denominator, out=energy)
    if missing:
        confidence *= np.float32(NO_EVIDENCE ** missing)
    return np.where(valid, confidence, np.float32(np.nan)).astype(np.float32, copy=False)
