"""Range and 3-D points from an ERP disparity map (spherical triangulation).

docs/conventions.md, "Disparity and range": a pixel at baseline angle ``alpha0`` with
angular disparity ``delta = d / f_alpha > 0`` was seen from cam1 at
``alpha1 = alpha0 - delta``; the law of sines in the triangle (cam0, cam1,
point) gives the range from cam0 ``r0 = B * cos(alpha1) / sin(delta)``.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .erp import ErpGrid


def range_from_disparity(disparity_px: np.ndarray, grid: ErpGrid, baseline: float, *,
                         min_disparity_px: float = 0.0, min_range: float = 0.0,
                         max_range: float = 0.0) -> np.ndarray:
    """Range from cam0 in metres for every ERP pixel.

    Args:
        disparity_px: ``(H, W)`` disparity in ERP pixels (NaN or -1 where invalid).
        grid: the ERP grid the disparity lives on.
        baseline: ``B`` in metres.
        min_disparity_px: disparities at or below this are invalid.
        min_range, max_range: ranges below / above these are invalid (0: no limit).

    Returns:
        ``(H, W)`` float32 range in metres, NaN where the disparity is invalid
        (non-finite or ``<= min_disparity_px``) or the range outside the limits.
    """
    disparity = np.asarray(disparity_px, dtype=np.float32)
    if disparity.shape != (grid.height, grid.width):
        raise ValueError(f'disparity_px: expected shape {(grid.height, grid.width)}, '
                         f'got {disparity.shape}')
    if not (math.isfinite(baseline) and baseline > 0):
        raise ValueError(f'baseline: expected a positive number of metres, got {baseline!r}')
    cos_alpha0, sin_alpha0 = _alpha0_tables(grid.orientation, grid.width, grid.height,
                                            tuple(grid.alpha_range))
    threshold = max(float(min_disparity_px), 0.0)
    # cos(alpha0 - delta) / sin(delta) = cos(alpha0) / tan(delta) + sin(alpha0): the
    # per-pixel work is one tangent in float32; the sines and cosines of alpha0 are
    # per row or column and built once per grid. Computed for every pixel in place (an
    # invalid one gives NaN, inf or a negative range, all refused below): no masked
    # copies of the disparity.
    with np.errstate(invalid='ignore', divide='ignore'):
        delta = disparity * np.float32(1.0 / grid.f_alpha)
        # NaN and negative angles as 0 first (fmax drops NaN): a NaN takes the tangent's
        # slow path, ten times the cost of a number
        rng = np.tan(np.fmax(delta, np.float32(0.0)))
        np.divide(cos_alpha0, rng, out=rng)
        rng += sin_alpha0
        rng *= np.float32(baseline)
        valid = disparity > 0 if threshold == 0 else disparity.astype(np.float64) > threshold
        valid &= delta < np.float32(math.pi)  # float32(pi) is above pi: a tangent of 9e-8
        valid &= rng > 0
        if min_range > 0:
            valid &= rng >= min_range
        if max_range > 0:
            valid &= rng <= max_range
    rng[~valid] = np.nan
    return rng


@functools.lru_cache(maxsize=8)
def _alpha0_tables(orientation: str, width: int, height: int,
                   alpha_range: tuple) -> tuple[np.ndarray, np.ndarray]:
    """``cos(alpha0)``, ``sin(alpha0)`` of an ERP grid as float32, shaped to broadcast over
    it (a row for ``left_right``, a column for ``top_bottom``); read-only."""
    grid = ErpGrid(orientation, width, height, alpha_range=alpha_range)
    alpha = grid.alpha_centres()
    shape = (1, width) if grid.disparity_axis == 0 else (height, 1)
    tables = tuple(np.ascontiguousarray(f(alpha).reshape(shape), dtype=np.float32)
                   for f in (np.cos, np.sin))
    for table in tables:
        table.setflags(write=False)
    return tables


def range_from_angles(alpha0, delta, baseline: float):
    """``r0 = B cos(alpha0 - delta) / sin(delta)``, metres, for angles in radians.

    Pure formula over arrays; no validity handling (``delta`` must be > 0).
    """
    return baseline * np.cos(np.asarray(alpha0) - delta) / np.sin(delta)


def max_disparity_px(grid: ErpGrid, baseline: float, min_range: float) -> float:
    """The largest disparity (pixels) a point at ``min_range`` metres can have.

    ``sin(delta) = B cos(alpha1) / r0 <= B / r0``, so ``delta <= asin(B / r0)``.
    """
    if not (min_range > baseline > 0):
        raise ValueError(f'min_range: expected more than the baseline {baseline} m, '
                         f'got {min_range!r}')
    return math.asin(baseline / min_range) * grid.f_alpha


def max_disparity_map(grid: ErpGrid, baseline: float, min_range: float):
    """The largest disparity (pixels) of a point at least ``min_range`` metres from cam0,
    pixel by pixel: float32 shaped to broadcast over the grid (a row for ``left_right``,
    a column for ``top_bottom``), or ``math.inf`` for no limit (``min_range`` 0).

    The range ``r0 = B (cos(alpha0) / tan(delta) + sin(alpha0))`` falls as ``delta``
    grows (``cos(alpha0) >= 0`` on every grid), so ``r0 >= r_min`` exactly where
    ``tan(delta) <= B cos(alpha0) / (r_min - B sin(alpha0))``. Near the baseline's poles
    the bound goes to 0: there every point is about ``B`` from cam0, whatever its
    disparity. Its largest value, where ``alpha1 = 0``, is :func:`max_disparity_px`.
    """
    if min_range == 0:
        return math.inf
    if not (min_range > baseline > 0):
        raise ValueError(f'min_range: expected more than the baseline {baseline} m, '
                         f'got {min_range!r}')
    alpha = grid.alpha_centres()
    delta = np.arctan2(baseline * np.cos(alpha), min_range - baseline * np.sin(alpha))
    limit = np.maximum(delta, 0.0) * grid.f_alpha
    shape = (1, grid.width) if grid.disparity_axis == 0 else (grid.height, 1)
    # float32 rounded down: a disparity that passes never gives a range below min_range
    return np.nextafter(limit.astype(np.float32), np.float32(0)).reshape(shape)


def points_in_rect(range_m: np.ndarray, grid: ErpGrid) -> np.ndarray:
    """``(H, W, 3)`` float32 points in the rect frame (NaN where the range is NaN)."""
    rays = grid.rays_in_rect()
    return (np.asarray(range_m, np.float64)[..., None] * rays).astype(np.float32)


def cam0_rays(grid: ErpGrid, r_rect0: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` float32 unit rays of the ERP pixels in cam0 coordinates (a function
    of the rig only: compute it once and pass it to :func:`points_in_cam0`). Float32: a
    point is a float32 product, and the rays' rounding (6e-8 relative) moves a point at
    50 m by 3 micrometres."""
    return (grid.rays_in_rect() @ np.asarray(r_rect0, float)).astype(np.float32)


def points_in_cam0(range_m: np.ndarray, grid: ErpGrid, r_rect0: np.ndarray, *,
                   rays: np.ndarray = None) -> np.ndarray:
    """``(H, W, 3)`` float32 points in cam0 coordinates: ``R_rect0.T @ p_rect``, the
    float32 product of the range and :func:`cam0_rays`.

    ``rays``: :func:`cam0_rays` of the same grid and rotation, when the caller has them.
    """
    rays_cam0 = cam0_rays(grid, r_rect0) if rays is None else rays
    return np.asarray(range_m, np.float32)[..., None] * np.asarray(rays_cam0, np.float32)
