"""The pinhole camera models with OpenCV's (and ROS's) polynomial distortion, for lenses
under 180 degrees: their formulas and their records (used through ``camera_models``).

``plumb_bob`` is OpenCV's five-term model (k1, k2, p1, p2, k3), ``rational_polynomial``
its eight-term one (k1, k2, p1, p2, k3, k4, k5, k6): the ``distortion_model`` names and
``D`` of a ROS CameraInfo, so a driver's calibration reads as it is. For a normalised
point ``(x, y) = (X / Z, Y / Z)`` and ``r^2 = x^2 + y^2``::

    radial = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
    x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y

A point is valid in front of the camera (``Z > 0``) where the radial distortion still
grows with the radius (beyond, the polynomial folds back and the calibration says
nothing). Unprojection inverts the distortion by Newton steps on the two coordinates.
"""
from __future__ import annotations

import numpy as np

from .camera_record import CameraModel
from .fisheye import PINHOLE_TERMS, _from_pixels, _to_pixels

#: Newton steps of the inverse distortion; 8 reach 1e-12 of the normalised coordinates
#: for the distortion of real lenses within their calibrated field.
NEWTON_STEPS = 8
#: The residual, in normalised coordinates, under which an inverse counts as found.
INVERSE_TOLERANCE = 1e-9


def _terms(params) -> tuple:
    d = [float(v) for v in params.distortion] + [0.0] * 8
    return tuple(d[:8])  # k1 k2 p1 p2 k3 k4 k5 k6


def _distort(x, y, d):
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    s = x * x + y * y
    top = 1 + s * (k1 + s * (k2 + s * k3))
    bottom = 1 + s * (k4 + s * (k5 + s * k6))
    radial = top / np.where(bottom != 0, bottom, 1e-300)
    xd = x * radial + 2 * p1 * x * y + p2 * (s + 2 * x * x)
    yd = y * radial + p1 * (s + 2 * y * y) + 2 * p2 * x * y
    # d(r radial)/dr: the radial part still grows with the radius
    dtop = k1 + s * (2 * k2 + s * 3 * k3)
    dbottom = k4 + s * (2 * k5 + s * 3 * k6)
    slope = radial + 2 * s * (dtop * bottom - top * dbottom) / np.where(bottom != 0,
                                                                         bottom ** 2, 1e-300)
    return xd, yd, (bottom > 0) & (radial > 0) & (slope > 0)


def project_pinhole(points, params):
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    front = z > 0
    safe = np.where(front, z, 1.0)
    xd, yd, ok = _distort(x / safe, y / safe, _terms(params))
    return _to_pixels(xd, yd, params), front & ok


def unproject_pinhole(pixels, params):
    d = _terms(params)
    mx, my = _from_pixels(pixels, params)
    x, y = mx.copy(), my.copy()
    h = 1e-7
    for _ in range(NEWTON_STEPS):
        fx, fy, _ = _distort(x, y, d)
        ex, ey = fx - mx, fy - my
        ax, ay, _ = _distort(x + h, y, d)
        bx, by, _ = _distort(x, y + h, d)
        j11, j21, j12, j22 = (ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h
        det = j11 * j22 - j12 * j21
        det = np.where(np.abs(det) > 1e-12, det, 1e-12)
        x = x - (j22 * ex - j12 * ey) / det
        y = y - (j11 * ey - j21 * ex) / det
    fx, fy, ok = _distort(x, y, d)
    valid = ok & (np.hypot(fx - mx, fy - my) < INVERSE_TOLERANCE)
    rays = np.stack([x, y, np.ones_like(x)], axis=-1)
    norm = np.linalg.norm(rays, axis=-1, keepdims=True)
    return rays / norm, valid & np.isfinite(norm[..., 0])


PLUMB_BOB = CameraModel(
    name='plumb_bob', intrinsics=PINHOLE_TERMS, distortion=('k1', 'k2', 'p1', 'p2', 'k3'),
    project=project_pinhole, unproject=unproject_pinhole, max_fov_deg=180.0,
    equivalent='OpenCV `cv2.calibrateCamera`, ROS `plumb_bob` (radial-tangential, Kalibr '
               '`pinhole-radtan` with k3 = 0): a pinhole lens under 180 degrees')
RATIONAL_POLYNOMIAL = CameraModel(
    name='rational_polynomial', intrinsics=PINHOLE_TERMS,
    distortion=('k1', 'k2', 'p1', 'p2', 'k3', 'k4', 'k5', 'k6'),
    project=project_pinhole, unproject=unproject_pinhole, max_fov_deg=180.0,
    equivalent='OpenCV `CALIB_RATIONAL_MODEL`, ROS `rational_polynomial`: a pinhole lens '
               'under 180 degrees')

#: The pinhole models, in the order of the docs.
MODELS = (PLUMB_BOB, RATIONAL_POLYNOMIAL)
