"""The fisheye camera models: their formulas and their records (used through
``camera_models``).

Each ``project_*`` takes ``(..., 3)`` points and returns ``(pixels, valid)``;
each ``unproject_*`` takes ``(..., 2)`` pixels and returns ``(rays, valid)``
with unit rays. Field-of-view and image-bounds checks are added by the caller.
Singular points are handled with ``np.where``, never with branches on data. Each model's
:class:`~sphstereo_ros.geometry.camera_record.CameraModel` follows its formulas;
:data:`MODELS` lists them.
"""
from __future__ import annotations

import numpy as np

from .camera_record import CameraModel

#: The intrinsics of every fisheye model, pixels.
PINHOLE_TERMS = ('fx', 'fy', 'cx', 'cy')

#: Newton steps of the Kannala-Brandt inverse; 12 reach 1e-12 rad for the
#: distortion of real 180-220 degree lenses (|k_i| < 0.1).
NEWTON_STEPS = 12


def _focal(params):
    fx, fy, cx, cy = (float(v) for v in params.intrinsics)
    return fx, fy, cx, cy


def _to_pixels(mx, my, params):
    fx, fy, cx, cy = _focal(params)
    return np.stack([fx * mx + cx, fy * my + cy], axis=-1)


def _from_pixels(pixels, params):
    fx, fy, cx, cy = _focal(params)
    return (pixels[..., 0] - cx) / fx, (pixels[..., 1] - cy) / fy


# --- equidistant (Kannala-Brandt) -------------------------------------------

def _kb_poly(theta, k):
    t2 = theta * theta
    value = theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
    slope = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
    return value, slope


def project_equidistant(points, params):
    k = [float(v) for v in params.distortion]
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    r = np.hypot(x, y)
    theta = np.arctan2(r, z)  # atan2 keeps angles past 90 degrees right
    theta_d, slope = _kb_poly(theta, k)
    # theta_d / r -> 1 / z on the optical axis (theta ~ r / z).
    safe_r = np.where(r > 1e-15, r, 1.0)
    scale = np.where(r > 1e-15, theta_d / safe_r, 1.0 / np.where(z > 0, z, 1.0))
    valid = (slope > 0) & (np.linalg.norm(points, axis=-1) > 0)
    return _to_pixels(x * scale, y * scale, params), valid


def unproject_equidistant(pixels, params):
    k = [float(v) for v in params.distortion]
    mx, my = _from_pixels(pixels, params)
    theta_d = np.hypot(mx, my)
    theta = np.clip(theta_d, 0.0, np.pi)
    for _ in range(NEWTON_STEPS):
        value, slope = _kb_poly(theta, k)
        theta = np.clip(theta - (value - theta_d) / np.where(slope > 1e-9, slope, 1e-9), 0.0, np.pi)
    value, slope = _kb_poly(theta, k)
    valid = (np.abs(value - theta_d) < 1e-9) & (slope > 0)
    safe = np.where(theta_d > 1e-15, theta_d, 1.0)
    s = np.where(theta_d > 1e-15, np.sin(theta) / safe, 1.0)
    rays = np.stack([mx * s, my * s, np.cos(theta)], axis=-1)
    return rays, valid


EQUIDISTANT = CameraModel(
    name='equidistant', intrinsics=PINHOLE_TERMS, distortion=('k1', 'k2', 'k3', 'k4'),
    project=project_equidistant, unproject=unproject_equidistant,
    equivalent='OpenCV `cv2.fisheye`, ROS `equidistant`, Kalibr `pinhole-equi`: `theta_d = '
               'theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`; unprojection '
               f'by {NEWTON_STEPS} Newton steps')


# --- double sphere (Usenko, Demmel, Cremers 2018) ---------------------------

def project_double_sphere(points, params):
    xi, alpha = (float(v) for v in params.distortion)
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    d1 = np.linalg.norm(points, axis=-1)
    zx = xi * d1 + z
    d2 = np.sqrt(x * x + y * y + zx * zx)
    denom = alpha * d2 + (1 - alpha) * zx
    w1 = alpha / (1 - alpha) if alpha <= 0.5 else (1 - alpha) / alpha
    w2 = (w1 + xi) / np.sqrt(2 * w1 * xi + xi * xi + 1)
    valid = (z > -w2 * d1) & (denom > 0)
    safe = np.where(valid, denom, 1.0)
    return _to_pixels(x / safe, y / safe, params), valid


def unproject_double_sphere(pixels, params):
    xi, alpha = (float(v) for v in params.distortion)
    mx, my = _from_pixels(pixels, params)
    r2 = mx * mx + my * my
    radicand = 1 - (2 * alpha - 1) * r2
    valid = radicand >= 0
    mz = (1 - alpha * alpha * r2) / (alpha * np.sqrt(np.maximum(radicand, 0)) + 1 - alpha)
    disc = mz * mz + (1 - xi * xi) * r2
    valid &= disc >= 0
    factor = (mz * xi + np.sqrt(np.maximum(disc, 0))) / (mz * mz + r2)
    rays = np.stack([factor * mx, factor * my, factor * mz - xi], axis=-1)
    return _normalise(rays, valid)


def check_double_sphere(distortion: tuple) -> None:
    xi, alpha = distortion
    if not (-1.0 <= xi <= 1.0) or not (0.0 <= alpha < 1.0):
        raise ValueError(f'distortion: double_sphere (xi, alpha) = ({xi}, {alpha}), '
                         'expected -1 <= xi <= 1 and 0 <= alpha < 1')


DOUBLE_SPHERE = CameraModel(
    name='double_sphere', intrinsics=PINHOLE_TERMS, distortion=('xi', 'alpha'),
    project=project_double_sphere, unproject=unproject_double_sphere,
    check=check_double_sphere, equivalent='Usenko et al. 2018, Kalibr `ds`')


# --- unified (Mei 2007) -----------------------------------------------------

def project_unified(points, params):
    xi = float(params.distortion[0])
    d = np.linalg.norm(points, axis=-1)
    denom = points[..., 2] + xi * d
    w = xi if xi <= 1 else 1 / xi
    valid = (points[..., 2] > -w * d) & (denom > 0)
    safe = np.where(valid, denom, 1.0)
    return _to_pixels(points[..., 0] / safe, points[..., 1] / safe, params), valid


def unproject_unified(pixels, params):
    xi = float(params.distortion[0])
    mx, my = _from_pixels(pixels, params)
    r2 = mx * mx + my * my
    disc = 1 + (1 - xi * xi) * r2
    valid = disc >= 0
    factor = (xi + np.sqrt(np.maximum(disc, 0))) / (1 + r2)
    rays = np.stack([factor * mx, factor * my, factor - xi], axis=-1)
    return _normalise(rays, valid)


def check_unified(distortion: tuple) -> None:
    if distortion[0] < 0.0:
        raise ValueError(f'distortion: unified xi = {distortion[0]}, expected xi >= 0')


UNIFIED = CameraModel(
    name='unified', intrinsics=PINHOLE_TERMS, distortion=('xi',), project=project_unified,
    unproject=unproject_unified, check=check_unified,
    equivalent='Mei 2007, Kalibr `omni` without tangential terms')


def _normalise(rays, valid):
    norm = np.linalg.norm(rays, axis=-1, keepdims=True)
    valid = valid & (norm[..., 0] > 0)
    return rays / np.where(norm > 0, norm, 1.0), valid


#: The fisheye models, in the order of the docs.
MODELS = (EQUIDISTANT, DOUBLE_SPHERE, UNIFIED)
