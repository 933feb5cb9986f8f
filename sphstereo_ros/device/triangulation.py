"""Range from an ERP disparity on a device, as ``triangulation.range_from_disparity``.

docs/conventions.md, "Disparity and range": ``r0 = B cos(alpha0 - delta) / sin(delta)`` with
``delta = d / f_alpha``. Fixed-shape tensor operations only (CUDA-graph safe).
"""
from __future__ import annotations

import math

import numpy as np
import torch

from ..geometry.erp import ErpGrid


def alpha0_tensor(grid: ErpGrid, *, device) -> torch.Tensor:
    """``(H, W)`` float32 baseline angle of every ERP pixel centre, radians, on ``device``."""
    alpha0, _ = grid.angle_maps()
    return torch.from_numpy(np.ascontiguousarray(alpha0, dtype=np.float32)).to(device)


def range_from_disparity_torch(disparity_px: torch.Tensor, alpha0: torch.Tensor, *,
                               f_alpha: float, baseline: float, min_range: float = 0.0,
                               max_range: float = 0.0) -> torch.Tensor:
    """``(H, W)`` float32 range from cam0 in metres, NaN where invalid.

    Args:
        disparity_px: ``(H, W)`` float32 ERP disparity, NaN (or <= 0) where invalid.
        alpha0: ``(H, W)`` from :func:`alpha0_tensor`.
        f_alpha: pixels per radian along the disparity axis; baseline: metres.

    Invalid as in the numpy version: non-finite or non-positive disparity,
    ``delta >= pi``, a non-positive range, or a range below ``min_range`` or above
    ``max_range`` (either 0: no limit).
    """
    if disparity_px.shape != alpha0.shape:
        raise ValueError(f'disparity_px: expected shape {tuple(alpha0.shape)}, '
                         f'got {tuple(disparity_px.shape)}')
    valid = torch.isfinite(disparity_px) & (disparity_px > 0)
    delta = torch.where(valid, disparity_px, 1.0) / f_alpha
    valid &= delta < math.pi
    delta = torch.where(valid, delta, 1.0)
    rng = baseline * torch.cos(alpha0 - delta) / torch.sin(delta)
    valid &= rng > 0
    if min_range > 0:
        valid &= rng >= min_range
    if max_range > 0:
        valid &= rng <= max_range
    return torch.where(valid, rng, torch.full_like(rng, math.nan))
