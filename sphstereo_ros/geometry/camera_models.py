"""Fisheye and 360 camera models as pure functions over arrays.

Every model is a pair ``project(points_in_camera, params) -> (pixels, valid)`` and
``unproject(pixels, params) -> (unit_rays, valid)`` (docs/conventions.md, "Camera models").
Arrays may have any leading batch shape; the last axis holds the coordinates.
The camera frame is the ROS optical frame (x right, y down, z forward, metres);
pixel coordinates put integer values at pixel centres (the ``cv2.remap``
convention). ``valid`` is False where the model has no solution, outside the
lens's field of view (a cone of ``fov_deg`` about +z) and outside the image
(beyond the outermost pixel centres).

Each model is one :class:`~sphstereo_ros.geometry.camera_record.CameraModel` record
(its terms, formulas, check and a line of docs): the fisheye ones in
:mod:`~sphstereo_ros.geometry.fisheye`, ``equirectangular`` (a full 360 x 180 degree
panorama in the camera frame; no intrinsics, no distortion, every ray valid) here.
:data:`MODELS` holds them all; :func:`markdown_table` is the models table of
docs/conventions.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from . import fisheye as _fe
from . import pinhole as _pinhole
from .camera_record import CameraModel


@dataclass(frozen=True)
class CameraParams:
    """Intrinsic calibration of one camera.

    Attributes:
        model: one of :data:`MODELS`.
        width, height: image size in pixels.
        intrinsics: ``(fx, fy, cx, cy)`` in pixels; ``()`` for ``equirectangular``.
        distortion: model-specific terms, see the module docstring.
        fov_deg: full field of view of the lens in degrees (a cone about +z);
            ignored by ``equirectangular``.
        mask: path of a PNG of the image's size, zero where a pixel is not usable (the
            robot's body, the lens rim, a bracket); ``''``: none. Read where the maps are
            built (:func:`~sphstereo_ros.geometry.erp.load_mask`).
    """

    model: str
    width: int
    height: int
    intrinsics: tuple = ()
    distortion: tuple = ()
    fov_deg: float = 180.0
    mask: str = ''

    def __post_init__(self):
        check_params(self)
        # Tuples of floats whatever sequence was given: cameras compare equal by value
        # (a YAML list and a CameraInfo tuple alike) and can be cache keys.
        for name in ('intrinsics', 'distortion'):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))

    def close_to(self, other: 'CameraParams') -> bool:
        """True when ``other`` is this camera up to a calibration's numeric noise: the same
        model, size and field of view, intrinsics within :data:`INTRINSICS_TOLERANCE_PX`
        and distortion terms within :data:`DISTORTION_TOLERANCE`. Maps of two such cameras
        differ by far less than 0.01 px, so a driver whose CameraInfo jitters in the last
        digits does not make the maps rebuilt."""
        if not isinstance(other, CameraParams) or (self.model, self.width, self.height,
                                                   self.mask) != (
                other.model, other.width, other.height, other.mask) or \
                len(self.intrinsics) != len(other.intrinsics) or \
                len(self.distortion) != len(other.distortion):
            return False
        return (abs(self.fov_deg - other.fov_deg) <= 1e-9 and
                all(abs(a - b) <= INTRINSICS_TOLERANCE_PX
                    for a, b in zip(self.intrinsics, other.intrinsics)) and
                all(abs(a - b) <= DISTORTION_TOLERANCE
                    for a, b in zip(self.distortion, other.distortion)))


#: Intrinsics (fx, fy, cx, cy) closer than this, pixels, are one calibration: moving the
#: principal point or the focal length by it moves no ERP sample by more than about
#: 2e-4 px (a ray at most ~2 rad off the axis).
INTRINSICS_TOLERANCE_PX = 1e-4
#: Distortion terms closer than this are one calibration (k4 times theta^9 stays below
#: 1e-3 px for a 600 px focal length within 1.7 rad of the axis).
DISTORTION_TOLERANCE = 1e-8


def check_params(params: CameraParams) -> None:
    """Raise ``ValueError`` naming the field when ``params`` is not usable."""
    if not isinstance(params.model, str) or params.model not in MODELS:
        raise ValueError(f"model: got {params.model!r}, expected one of {', '.join(MODELS)}")
    model = MODELS[params.model]
    for name in ('width', 'height'):
        value = getattr(params, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(f'{name}: got {value!r}, expected a positive integer')
    for name in ('intrinsics', 'distortion'):
        values, count = getattr(params, name), len(getattr(model, name))
        if not isinstance(values, (tuple, list, np.ndarray)):
            raise ValueError(f'{name}: got {values!r}, expected a list of {count} numbers')
        values = tuple(values)
        if not all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool)
                   for v in values):
            raise ValueError(f'{name}: got {list(values)}, expected numbers')
        if len(values) != count:
            raise ValueError(f'{name}: got {len(values)} values {list(values)}, model '
                             f'{params.model!r} expects {count}')
        if not all(math.isfinite(float(v)) for v in values):
            raise ValueError(f'{name}: got {list(values)}, expected finite numbers')
    if params.intrinsics and (params.intrinsics[0] <= 0 or params.intrinsics[1] <= 0):
        raise ValueError(f'intrinsics: got fx, fy = {params.intrinsics[:2]}, expected > 0')
    if params.intrinsics:
        _check_plausible(params)
    if not model.panorama:
        if isinstance(params.fov_deg, bool) or \
                not isinstance(params.fov_deg, (int, float, np.number)) or \
                not (0.0 < float(params.fov_deg) <= 360.0):
            raise ValueError(f'fov_deg: got {params.fov_deg!r}, expected 0 < fov_deg <= 360')
        if model.max_fov_deg < 360.0 and not float(params.fov_deg) < model.max_fov_deg:
            raise ValueError(f'fov_deg: got {params.fov_deg!r}, expected less than '
                             f'{model.max_fov_deg:g} for model {model.name!r} (a pinhole lens '
                             'sees less than a half-sphere; a fisheye model fits a wider one)')
    model.check(tuple(params.distortion))
    if not isinstance(params.mask, str):
        raise ValueError(f'mask: got {params.mask!r}, expected the path of a PNG, or empty')


#: fx and fy, in multiples of half the image's shorter side, that a lens can have:
#: about 0.6 for a 195 degree fisheye whose circle fills the image, 1 for 90 degrees
#: across, 2-3 for a unified-model camera; far outside, the calibration is a mistake
#: (the whole field of view on a few pixels, or a few pixels of it on the image).
FOCAL_RANGE = (0.02, 50.0)


def _check_plausible(params: CameraParams) -> None:
    """``ValueError`` for intrinsics no lens on this image size can have: a principal
    point outside the image, or a focal length outside :data:`FOCAL_RANGE`."""
    fx, fy, cx, cy = (float(v) for v in params.intrinsics[:4])
    w, h = params.width, params.height
    if not (0.0 <= cx <= w and 0.0 <= cy <= h):
        raise ValueError(f'intrinsics: the principal point (cx, cy) = ({cx:g}, {cy:g}) lies '
                         f'outside the {w} x {h} image')
    half = min(w, h) / 2.0
    low, high = FOCAL_RANGE[0] * half, FOCAL_RANGE[1] * half
    for name, f in (('fx', fx), ('fy', fy)):
        if not low <= f <= high:
            raise ValueError(f'intrinsics: {name} = {f:g} px is no focal length of a lens on a '
                             f'{w} x {h} image: expected {low:g} .. {high:g} px '
                             f'({FOCAL_RANGE[0]:g} to {FOCAL_RANGE[1]:g} times half its '
                             'shorter side)')


def project(points_in_camera: np.ndarray, params: CameraParams):
    """Project 3-D points (or rays) into the image.

    Args:
        points_in_camera: ``(..., 3)`` points in the camera frame, metres (any
            non-zero scale: only the direction matters).
        params: the camera's :class:`CameraParams`.

    Returns:
        ``pixels`` ``(..., 2)`` float64 ``(u, v)`` and ``valid`` ``(...)`` bool.
        Invalid entries hold finite but meaningless pixels.
    """
    points = _as_last(points_in_camera, 3, 'points_in_camera')
    model = model_of(params)
    pixels, valid = model.project(points, params)
    if not model.panorama:
        valid &= _inside_fov(points, params.fov_deg)
    valid &= _inside_image(pixels, params) & np.all(np.isfinite(pixels), axis=-1)
    return np.where(np.isfinite(pixels), pixels, -1.0), valid


def unproject(pixels: np.ndarray, params: CameraParams):
    """Turn pixels into unit rays in the camera frame.

    Args:
        pixels: ``(..., 2)`` ``(u, v)`` pixel coordinates.
        params: the camera's :class:`CameraParams`.

    Returns:
        ``unit_rays`` ``(..., 3)`` float64 and ``valid`` ``(...)`` bool. Invalid
        entries hold a finite unit vector (``+z``) so callers need no NaN checks.
    """
    pixels = _as_last(pixels, 2, 'pixels')
    model = model_of(params)
    rays, valid = model.unproject(pixels, params)
    if not model.panorama:
        valid &= _inside_fov(rays, params.fov_deg)
    valid &= _inside_image(pixels, params) & np.all(np.isfinite(rays), axis=-1)
    rays = np.where(valid[..., None], rays, np.array([0.0, 0.0, 1.0]))
    return rays, valid


def _as_last(array, size: int, name: str) -> np.ndarray:
    array = np.asarray(array, dtype=np.float64)
    if array.ndim < 1 or array.shape[-1] != size:
        raise ValueError(f'{name}: expected shape (..., {size}), got {array.shape}')
    return array


def _inside_fov(rays: np.ndarray, fov_deg: float) -> np.ndarray:
    """True where the angle from +z is within half the field of view.

    Compared through the cosine (``z >= |p| cos(fov / 2)``), which stays right
    past 90 degrees, where the cosine is negative.
    """
    limit = math.cos(min(math.radians(float(fov_deg)) / 2.0, math.pi))
    return rays[..., 2] >= np.linalg.norm(rays, axis=-1) * limit - 1e-12


def _inside_image(pixels: np.ndarray, params: CameraParams) -> np.ndarray:
    """Within the outermost pixel centres: bilinear sampling there needs no border."""
    u, v = pixels[..., 0], pixels[..., 1]
    if model_of(params).panorama:  # the whole sphere: every ray is in the image
        return (u >= -0.5) & (u <= params.width - 0.5) & (v >= -0.5) & (v <= params.height - 0.5)
    return (u >= 0) & (u <= params.width - 1) & (v >= 0) & (v <= params.height - 1)


def _project_equirect(points: np.ndarray, params: CameraParams):
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    lon = np.arctan2(x, z)
    lat = np.arctan2(-y, np.hypot(x, z))  # = asin(-y / |p|), stable near the poles
    lon = np.where(lon >= math.pi, lon - 2 * math.pi, lon)
    u = (lon + math.pi) * params.width / (2 * math.pi) - 0.5
    v = (math.pi / 2 - lat) * params.height / math.pi - 0.5
    return np.stack([u, v], axis=-1), np.linalg.norm(points, axis=-1) > 0


def _unproject_equirect(pixels: np.ndarray, params: CameraParams):
    lon = (pixels[..., 0] + 0.5) * (2 * math.pi / params.width) - math.pi
    lat = math.pi / 2 - (pixels[..., 1] + 0.5) * (math.pi / params.height)
    rays = np.stack([np.cos(lat) * np.sin(lon), -np.sin(lat), np.cos(lat) * np.cos(lon)],
                    axis=-1)
    return rays, np.ones(pixels.shape[:-1], bool)


EQUIRECTANGULAR = CameraModel(
    name='equirectangular', intrinsics=(), distortion=(), project=_project_equirect,
    unproject=_unproject_equirect, equivalent='a 360 camera', panorama=True)

#: Every camera model, by name (``camN.model``'s choices, in this order).
MODELS = MappingProxyType({m.name: m for m in (*_fe.MODELS, *_pinhole.MODELS,
                                                EQUIRECTANGULAR)})


def model_of(params: CameraParams) -> CameraModel:
    """The record of ``params.model``."""
    return MODELS[params.model]


def terms_text(names: tuple) -> str:
    """``[k1, k2]`` of a model's term names, as the parameter descriptions show them."""
    return f"[{', '.join(names)}]"


def markdown_table() -> str:
    """The models table of docs/conventions.md, one row per record."""
    rows = ['| model | `intrinsics` | `distortion` | equivalent |', '|---|---|---|---|']
    rows += [f"| `{m.name}` | {', '.join(m.intrinsics) or '(none)'} | "
             f"{', '.join(m.distortion) or '(none)'} | {m.equivalent} |"
             for m in MODELS.values()]
    return '\n'.join(rows)
