"""The baseline-aligned equirectangular (ERP) grid and the remap maps onto it.

docs/conventions.md, "ERP grid": for a unit ray ``d`` in the rect frame the baseline
angle is ``alpha = asin(d . e_axis)`` and the epipolar angle ``beta`` its
rotation about the baseline. ``left_right`` puts alpha on the columns (u) and
beta on the rows (v); ``top_bottom`` the other way round. Pixel ``i`` of ``n``
over ``[a_min, a_max]`` is centred at ``a_min + (i + 0.5) * delta``.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from .camera_models import model_of, project

ORIENTATIONS = ('left_right', 'top_bottom')


@dataclass(frozen=True)
class ErpGrid:
    """An ERP grid in the rect frame.

    Attributes:
        orientation: ``left_right`` (disparity along u) or ``top_bottom`` (along v).
        width, height: size in pixels.
        alpha_range: ``(min, max)`` baseline angle in radians, within [-pi/2, pi/2].
        beta_range: ``(min, max)`` epipolar angle in radians, within [-pi, pi].
    """

    orientation: str
    width: int
    height: int
    alpha_range: tuple = (-math.pi / 2, math.pi / 2)
    beta_range: tuple = (-math.pi / 2, math.pi / 2)

    @property
    def disparity_axis(self) -> int:
        """Image axis of the disparity: 0 for u (columns), 1 for v (rows)."""
        return 0 if self.orientation == 'left_right' else 1

    @property
    def _alpha_count(self) -> int:
        return self.width if self.disparity_axis == 0 else self.height

    @property
    def _beta_count(self) -> int:
        return self.height if self.disparity_axis == 0 else self.width

    @property
    def delta_alpha(self) -> float:
        """Pixel pitch along the disparity axis, radians per pixel."""
        return (self.alpha_range[1] - self.alpha_range[0]) / self._alpha_count

    @property
    def delta_beta(self) -> float:
        """Pixel pitch across the disparity axis, radians per pixel."""
        return (self.beta_range[1] - self.beta_range[0]) / self._beta_count

    @property
    def f_alpha(self) -> float:
        """Pixels per radian along the disparity axis (``DisparityImage.f``)."""
        return 1.0 / self.delta_alpha

    def alpha_centres(self) -> np.ndarray:
        """``(n_alpha,)`` float64 baseline angles of the pixel centres, radians."""
        return self.alpha_range[0] + (np.arange(self._alpha_count) + 0.5) * self.delta_alpha

    def beta_centres(self) -> np.ndarray:
        """``(n_beta,)`` float64 epipolar angles of the pixel centres, radians."""
        return self.beta_range[0] + (np.arange(self._beta_count) + 0.5) * self.delta_beta

    def angle_maps(self):
        """``(alpha, beta)``, each ``(H, W)`` float64 radians, of every pixel centre."""
        a, b = self.alpha_centres(), self.beta_centres()
        if self.disparity_axis == 0:
            return np.broadcast_to(a[None, :], (self.height, self.width)), \
                np.broadcast_to(b[:, None], (self.height, self.width))
        return np.broadcast_to(a[:, None], (self.height, self.width)), \
            np.broadcast_to(b[None, :], (self.height, self.width))

    def rays_of_angles(self, alpha, beta) -> np.ndarray:
        """Unit rays ``(..., 3)`` in the rect frame for angles ``alpha``, ``beta`` (radians)."""
        alpha, beta = np.asarray(alpha, float), np.asarray(beta, float)
        ca = np.cos(alpha)
        if self.disparity_axis == 0:  # e_axis = x, beta = atan2(y, z)
            return np.stack([np.sin(alpha), ca * np.sin(beta), ca * np.cos(beta)], axis=-1)
        return np.stack([ca * np.sin(beta), np.sin(alpha), ca * np.cos(beta)], axis=-1)

    def rays_in_rect(self) -> np.ndarray:
        """``(H, W, 3)`` float64 unit rays of the pixel centres in the rect frame."""
        # Sines and cosines of the 1-D angle lists, combined by outer products:
        # the same rays as rays_of_angles(*angle_maps()), several times faster.
        a, b = self.alpha_centres(), self.beta_centres()
        sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
        if self.disparity_axis == 0:  # columns alpha, rows beta
            along = np.broadcast_to(sa[None, :], (self.height, self.width))
            rays = np.stack([along, np.outer(sb, ca), np.outer(cb, ca)], axis=-1)
        else:  # columns beta, rows alpha
            along = np.broadcast_to(sa[:, None], (self.height, self.width))
            rays = np.stack([np.outer(ca, sb), along, np.outer(ca, cb)], axis=-1)
        return rays

    def angles_of_rays(self, rays_in_rect):
        """``(alpha, beta)`` in radians of rays ``(..., 3)`` in the rect frame (any length)."""
        rays = np.asarray(rays_in_rect, float)
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        if self.disparity_axis == 0:
            return np.arctan2(x, np.hypot(y, z)), np.arctan2(y, z)
        return np.arctan2(y, np.hypot(x, z)), np.arctan2(x, z)

    def pixels_of_angles(self, alpha, beta) -> np.ndarray:
        """Continuous pixel coordinates ``(..., 2)`` ``(u, v)`` of angles in radians."""
        ia = (np.asarray(alpha, float) - self.alpha_range[0]) / self.delta_alpha - 0.5
        ib = (np.asarray(beta, float) - self.beta_range[0]) / self.delta_beta - 0.5
        return np.stack([ia, ib] if self.disparity_axis == 0 else [ib, ia], axis=-1)


@dataclass(frozen=True)
class ErpMaps:
    """Remap maps from each camera's image to the ERP grid.

    ``map0``/``map1`` are ``(H, W, 2)`` float32 fisheye pixel coordinates
    ``(u, v)`` for every ERP pixel (``-1`` where invalid), ``valid0``/``valid1``
    ``(H, W)`` bool where that camera sees the ERP ray, ``valid = valid0 & valid1``.
    ``wrap0``/``wrap1`` say that the source is a 360 panorama (wrap at the seam).
    """

    map0: np.ndarray
    map1: np.ndarray
    valid0: np.ndarray
    valid1: np.ndarray
    wrap0: bool = False
    wrap1: bool = False

    @property
    def valid(self) -> np.ndarray:
        return self.valid0 & self.valid1

    def camera(self, cam: int):
        """``(map, valid, wrap)`` of camera 0 or 1."""
        if cam not in (0, 1):
            raise ValueError(f'cam: expected 0 or 1, got {cam!r}')
        return (self.map0, self.valid0, self.wrap0) if cam == 0 else \
            (self.map1, self.valid1, self.wrap1)


def check_overlap(maps: ErpMaps) -> None:
    """``ValueError`` when no ERP pixel is seen by both cameras: every disparity would
    be invalid (intrinsics or extrinsics that cannot be the rig's)."""
    if not maps.valid.any():
        raise ValueError('no pixel of the ERP grid is seen by both cameras: check the '
                         'intrinsics (focal length, principal point, distortion), the field '
                         'of view and the extrinsics')


def load_mask(camera) -> np.ndarray:
    """bool ``(height, width)`` of ``camera.mask``: True where a pixel may be used (the
    PNG's non-zero pixels; any channel count, 8 or 16 bit).

    Raises:
        ValueError: ``mask: ...`` naming the file: missing, not an image, or not of the
            camera's size.
    """
    path = camera.mask
    if not os.path.isfile(path):
        raise ValueError(f'mask: {path}: no such file (a PNG of the image size; an '
                         'absolute path, or relative to the working folder)')
    image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f'mask: {path}: not a readable image')
    if image.shape[:2] != (camera.height, camera.width):
        raise ValueError(f'mask: {path}: {image.shape[1]} x {image.shape[0]} pixels, the '
                         f'camera is {camera.width} x {camera.height}')
    usable = image != 0
    return usable.any(axis=2) if usable.ndim == 3 else usable


def _masked(pixels: np.ndarray, valid: np.ndarray, camera) -> np.ndarray:
    """``valid`` less the ERP pixels whose camera pixel (nearest) the mask excludes."""
    usable = load_mask(camera)
    u = np.clip(np.rint(pixels[..., 0]), 0, camera.width - 1).astype(np.intp)
    v = np.clip(np.rint(pixels[..., 1]), 0, camera.height - 1).astype(np.intp)
    return valid & usable[v, u]


def build_maps(rig) -> ErpMaps:
    """Precompute the float32 maps of both cameras of ``rig`` onto ``rig.erp``.

    Built once per rig (about 1 s for 1600 x 1600, docs/benchmarks.md). A camera's mask
    (``CameraParams.mask``) removes its pixels: their ERP pixels are invalid, and sampled
    as 0.
    """
    rays = rig.erp.rays_in_rect()

    def one_camera(cam, r_rect):
        # rays_in_cam = R_rect^T @ rays_in_rect, written as a row-vector product.
        pixels, valid = project(rays @ r_rect, cam)
        if cam.mask:  # masked pixels: never sampled (black), never valid
            valid = _masked(pixels, valid, cam)
        if model_of(cam).panorama:
            # Within half a pixel of a pole: sample the polar row itself, since the
            # remap's column wrap must not wrap rows onto the other pole.
            pixels[..., 1] = np.clip(pixels[..., 1], 0.0, cam.height - 1.0)
        return np.where(valid[..., None], pixels, -1.0).astype(np.float32), valid

    # numpy releases the GIL in its array loops: one thread per camera.
    with ThreadPoolExecutor(max_workers=2) as pool:
        (map0, valid0), (map1, valid1) = pool.map(
            one_camera, (rig.cam0, rig.cam1), (rig.R_rect0, rig.R_rect1))
    maps, valids = (map0, map1), (valid0, valid1)
    return ErpMaps(map0=maps[0], map1=maps[1], valid0=valids[0], valid1=valids[1],
                   wrap0=model_of(rig.cam0).panorama, wrap1=model_of(rig.cam1).panorama)


def remap(image: np.ndarray, maps: ErpMaps, cam: int, *, fixed_point=None) -> np.ndarray:
    """Resample one camera's image onto the ERP grid with ``cv2.remap`` (bilinear).

    Args:
        image: ``(h, w)`` or ``(h, w, C)`` array of the camera's image (any dtype
            ``cv2.remap`` takes: uint8, uint16, float32).
        maps: from :func:`build_maps`.
        cam: 0 or 1.
        fixed_point: optional ``(m1, m2)`` from :func:`fixed_point_maps`, faster.

    Returns:
        The ERP image, same dtype and channels, ``(H, W[, C])``; 0 where invalid.
    """
    map_xy, _, wrap = maps.camera(cam)
    border = cv2.BORDER_WRAP if wrap else cv2.BORDER_CONSTANT
    m1, m2 = fixed_point if fixed_point is not None else (map_xy, None)
    return cv2.remap(image, m1, m2, cv2.INTER_LINEAR, borderMode=border, borderValue=0)


def fixed_point_maps(maps: ErpMaps, cam: int):
    """cv2's fixed-point form ``(CV_16SC2, CV_16UC1)`` of one camera's map.

    Sub-pixel positions are quantised to 1/32 pixel (at most 1/64 px off), so
    a sample differs from the float-map one by at most |gradient| / 64 per axis
    plus rounding: at most one grey level on 8-bit images of smooth content
    (test/geometry/test_erp_remap.py). Remapping is faster (docs/benchmarks.md).
    """
    map_xy, _, _ = maps.camera(cam)
    return cv2.convertMaps(map_xy, None, cv2.CV_16SC2)
