"""The stereo rig: two cameras, their extrinsics and the rect rotations.

docs/conventions.md, "Frames and rig" and "Rect frame":
``T_cam1_cam0 = (R, t)`` maps cam0 points to cam1 (``X1 = R @ X0 + t``); cam1's
centre in cam0 is ``c1 = -R.T @ t``; the baseline direction ``e_b = c1 / |c1|``
becomes the rect x axis (``left_right``) or y axis (``top_bottom``), and the rect
z axis is cam0's optical axis (or an explicit reference direction) made
orthogonal to it. ``R_rect0`` maps cam0 rays into the rect frame,
``R_rect1 = R_rect0 @ R.T`` maps cam1 rays into the same frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..params import ConfigError
from .camera_models import CameraParams
from .erp import ORIENTATIONS, ErpGrid

__all__ = ['ConfigError', 'Rig', 'make_rig', 'rotation_from_euler_deg', 'validate_rig']

#: Peak memory per ERP pixel of building the maps and running the host pipeline, bytes:
#: about 270 measured (peak resident size of ``sphstereo disparity`` and of ``sphstereo
#: rectify`` at 500 x 500 and 1500 x 1500 ERP, docs/benchmarks.md), with a margin.
ERP_BYTES_PER_PIXEL = 300
#: The most memory an ERP grid may need (maps and buffers), MiB: a grid that needs more is
#: refused before anything is allocated.
ERP_MEMORY_BUDGET_MB = 8192


def erp_memory_mb(width: int, height: int) -> float:
    """About how much memory, MiB, the maps and per-frame buffers of a width x height ERP
    grid take at their peak (:data:`ERP_BYTES_PER_PIXEL`)."""
    return float(width) * float(height) * ERP_BYTES_PER_PIXEL / 2 ** 20


#: Closest angle (degrees) between the baseline and the rect z reference.
MIN_REFERENCE_ANGLE_DEG = 25.0
#: Largest angle (degrees) between the baseline and the axis its orientation names.
MAX_ORIENTATION_ERROR_DEG = 30.0
ORTHONORMAL_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class Rig:
    """A calibrated two-camera rig with its ERP grid.

    Attributes:
        orientation: ``left_right`` or ``top_bottom``.
        rotation: ``(3, 3)`` float64 ``R`` of ``T_cam1_cam0``.
        translation: ``(3,)`` float64 ``t`` of ``T_cam1_cam0``, metres.
        cam0, cam1: intrinsics of the reference (left/top) and the other camera.
        erp: the ERP grid of the rectified pair.
        reference_direction: ``(3,)`` direction in cam0 that the rect z axis
            follows, or ``None`` for cam0's optical axis.
    """

    orientation: str
    rotation: np.ndarray
    translation: np.ndarray
    cam0: CameraParams
    cam1: CameraParams
    erp: ErpGrid
    reference_direction: np.ndarray = None
    _rect: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, 'rotation', np.asarray(self.rotation, float).reshape(3, 3))
        object.__setattr__(self, 'translation', np.asarray(self.translation, float).reshape(3))
        validate_rig(self)
        object.__setattr__(self, '_rect', rect_rotation(
            self.baseline_direction, self.orientation, self.reference_direction))

    @property
    def cam1_centre(self) -> np.ndarray:
        """``(3,)`` centre of cam1 in cam0 coordinates, metres (``-R.T @ t``)."""
        return -self.rotation.T @ self.translation

    @property
    def baseline(self) -> float:
        """Baseline length ``B`` in metres (``DisparityImage.t``)."""
        return float(np.linalg.norm(self.cam1_centre))

    @property
    def baseline_direction(self) -> np.ndarray:
        """``(3,)`` unit vector ``e_b`` from cam0 to cam1 in cam0 coordinates."""
        return self.cam1_centre / self.baseline

    @property
    def R_rect0(self) -> np.ndarray:  # noqa: N802 (the name of docs/conventions.md)
        """``(3, 3)``: ``rays_in_rect = R_rect0 @ rays_in_cam0``."""
        return self._rect

    @property
    def R_rect1(self) -> np.ndarray:  # noqa: N802
        """``(3, 3)``: ``rays_in_rect = R_rect1 @ rays_in_cam1``."""
        return self._rect @ self.rotation.T


def quaternion_from_matrix(rotation: np.ndarray) -> tuple:
    """``(x, y, z, w)`` unit quaternion of a ``(3, 3)`` rotation matrix, ``w >= 0``."""
    m = np.asarray(rotation, float)
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i], q[j], q[k] = s / 4, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
    q = np.asarray(q, float) / np.linalg.norm(q)
    return tuple(float(v) for v in (q if q[3] >= 0 else -q))


def rect_quaternion(rig: 'Rig') -> tuple:
    """``(x, y, z, w)``: the rotation of the rect frame in cam0's frame (``R_rect0.T``, the
    rect axes in cam0 coordinates), the transform from cam0's frame to the rect frame as
    ROS tools take it (parent cam0, child rect, no translation)."""
    return quaternion_from_matrix(rig.R_rect0.T)


def static_transform_command(rig: 'Rig', parent: str, child: str, cam: int = 0) -> str:
    """The ``static_transform_publisher`` line that publishes the rect frame on /tf_static
    (``cam`` 1: cam1's rect frame in cam1's frame, ``R_rect1``)."""
    rotation = rig.R_rect0 if cam == 0 else rig.R_rect1
    return transform_command(quaternion_from_matrix(rotation.T), parent, child)


def transform_command(quaternion, parent: str, child: str) -> str:
    """The ``static_transform_publisher`` line of a pure rotation ``(x, y, z, w)``: the
    pose of ``child`` in ``parent``."""
    x, y, z, w = (round(float(v), 9) + 0.0 for v in quaternion)
    return ('ros2 run tf2_ros static_transform_publisher --x 0 --y 0 --z 0 '
            f'--qx {x:.9f} --qy {y:.9f} --qz {z:.9f} --qw {w:.9f} '
            f'--frame-id {parent} --child-frame-id {child}')


def rect_rotation(e_b: np.ndarray, orientation: str, reference=None) -> np.ndarray:
    """``R_rect0`` (rows: rect x, y, z in cam0 coordinates) for baseline ``e_b``.

    Raises:
        ConfigError: when the reference direction lies within
            :data:`MIN_REFERENCE_ANGLE_DEG` of the baseline.
    """
    z0 = np.array([0.0, 0.0, 1.0]) if reference is None else np.asarray(reference, float)
    z0 = z0 / np.linalg.norm(z0)
    angle = math.degrees(math.acos(min(1.0, abs(float(z0 @ e_b)))))
    if angle < MIN_REFERENCE_ANGLE_DEG:
        key = 'rig.reference_direction' if reference is not None else 'rig.translation'
        raise ConfigError(
            f'{key}: the rect z reference {np.round(z0, 4).tolist()} lies {angle:.1f} deg from '
            f'the baseline {np.round(e_b, 4).tolist()}; it must be at least '
            f'{MIN_REFERENCE_ANGLE_DEG:.0f} deg away. Set rig.reference_direction to a direction '
            'in cam0 coordinates (roughly where the rig looks) that is not along the baseline.')
    z = z0 - (z0 @ e_b) * e_b
    z /= np.linalg.norm(z)
    if orientation == 'left_right':
        x = e_b
        y = np.cross(z, x)
    else:
        y = e_b
        x = np.cross(y, z)
    return np.stack([x, y, z])


def validate_rig(rig: Rig) -> None:
    """Check extrinsics, orientation and grid; raise :class:`ConfigError` naming the key."""
    if rig.orientation not in ORIENTATIONS:
        raise ConfigError(f"rig.orientation: got {rig.orientation!r}, "
                          f"expected one of {', '.join(ORIENTATIONS)}")
    r = rig.rotation
    if not np.all(np.isfinite(r)):
        raise ConfigError(f'rig.rotation: got {r.ravel().tolist()}, expected finite values')
    err = float(np.abs(r @ r.T - np.eye(3)).max())
    if err > ORTHONORMAL_TOL or abs(np.linalg.det(r) - 1.0) > ORTHONORMAL_TOL:
        raise ConfigError(
            f'rig.rotation: got {r.ravel().tolist()} (|R R^T - I| = {err:.2e}, det = '
            f'{np.linalg.det(r):.6f}); expected a rotation matrix, orthonormal with det +1 '
            f'(tolerance {ORTHONORMAL_TOL:g}), row-major')
    c1 = rig.cam1_centre
    if not np.all(np.isfinite(c1)) or np.linalg.norm(c1) <= 1e-9:
        raise ConfigError(f'rig.translation: got {rig.translation.tolist()}, expected a finite, '
                          'non-zero baseline (metres)')
    if rig.reference_direction is not None:
        ref = np.asarray(rig.reference_direction, float)
        if ref.shape != (3,) or not np.all(np.isfinite(ref)) or np.linalg.norm(ref) == 0:
            raise ConfigError(f'rig.reference_direction: got {ref.tolist()}, expected 3 finite '
                              'numbers, not all zero (or empty for the optical axis)')
    else:
        e_b = c1 / np.linalg.norm(c1)
        angle = math.degrees(math.acos(min(1.0, abs(float(e_b[2])))))
        if angle < MIN_REFERENCE_ANGLE_DEG:
            raise ConfigError(
                f'rig.reference_direction: required here: cam0\'s optical axis lies {angle:.1f} '
                f'deg from the baseline {np.round(e_b, 4).tolist()} (less than '
                f'{MIN_REFERENCE_ANGLE_DEG:.0f}), so it cannot define the rect z axis; give a '
                'direction in cam0 coordinates (roughly where the rig looks) that is not along '
                'the baseline')
        _check_orientation(rig.orientation, e_b)
    if rig.erp.orientation != rig.orientation:
        raise ConfigError(f'erp.orientation: got {rig.erp.orientation!r}, expected '
                          f'{rig.orientation!r} (the rig orientation)')
    validate_grid(rig.erp)


def _check_orientation(orientation: str, e_b: np.ndarray) -> None:
    axis, words = (np.array([1.0, 0, 0]), 'right of (+x)') if orientation == 'left_right' \
        else (np.array([0, 1.0, 0]), 'below (+y)')
    angle = math.degrees(math.acos(float(np.clip(e_b @ axis, -1, 1))))
    if angle > MAX_ORIENTATION_ERROR_DEG:
        raise ConfigError(
            f'rig.translation: the baseline direction {np.round(e_b, 4).tolist()} (cam1 seen from '
            f'cam0) is {angle:.1f} deg from {orientation}, which expects cam1 {words} cam0 within '
            f'{MAX_ORIENTATION_ERROR_DEG:.0f} deg. Check the direction of T_cam1_cam0 '
            '(X1 = R X0 + t), swap the cameras, or choose the other rig.orientation.')


def validate_grid(grid: ErpGrid) -> None:
    """Check the ERP size (also against :data:`ERP_MEMORY_BUDGET_MB`, before anything is
    allocated) and the angle ranges; raise :class:`ConfigError`."""
    for name in ('width', 'height'):
        value = getattr(grid, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ConfigError(f'erp.{name}: got {value!r}, expected a positive integer')
    need_mb = erp_memory_mb(grid.width, grid.height)
    if need_mb > ERP_MEMORY_BUDGET_MB:
        raise ConfigError(f'erp.width x erp.height: {grid.width} x {grid.height} needs about '
                          f'{need_mb / 1024:.1f} GiB for its maps and per-frame buffers, more '
                          f'than the {ERP_MEMORY_BUDGET_MB / 1024:g} GiB budget; use a smaller '
                          'grid')
    for name, limit in (('alpha_range', 90.0), ('beta_range', 180.0)):
        lo, hi = (math.degrees(v) for v in getattr(grid, name))
        if not (-limit - 1e-9 <= lo < hi <= limit + 1e-9):
            raise ConfigError(f'erp.{name}_deg: got [{lo:g}, {hi:g}], expected '
                              f'-{limit:g} <= min < max <= {limit:g}')


def rotation_from_euler_deg(rx: float, ry: float, rz: float) -> np.ndarray:
    """``(3, 3)`` rotation ``Rz @ Ry @ Rx`` from angles in degrees (for tests and rigs)."""
    ax, ay, az = (math.radians(v) for v in (rx, ry, rz))
    cx, sx, cy, sy, cz, sz = (math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay),
                              math.cos(az), math.sin(az))
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rot_z @ rot_y @ rot_x


def make_rig(*, orientation: str = 'left_right', baseline: float = 0.25,
             fisheye_size: int = 640, fov_deg: float = 195.0, erp_size=(512, 512),
             misalignment_deg=(0.0, 0.0, 0.0), baseline_tilt_deg: float = 0.0,
             distortion=(0.0, 0.0, 0.0, 0.0)) -> Rig:
    """A typical rig of two forward-looking equidistant fisheyes.

    The image circle of ``fov_deg`` fills the image width. ``misalignment_deg``
    rotates cam1 (``R`` of ``T_cam1_cam0`` as Euler angles x, y, z);
    ``baseline_tilt_deg`` tilts the baseline out of the ideal axis (towards z).

    Raises:
        ConfigError: a baseline, image size or field of view that is not positive.
    """
    for name, value in (('baseline', baseline), ('fisheye_size', fisheye_size),
                        ('fov_deg', fov_deg)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or value <= 0:
            raise ConfigError(f'{name}: got {value!r}, expected a positive number')
    f = (fisheye_size / 2.0) / math.radians(fov_deg / 2.0)
    c = (fisheye_size - 1) / 2.0
    cam = CameraParams(model='equidistant', width=fisheye_size, height=fisheye_size,
                       intrinsics=(f, f, c, c), distortion=tuple(distortion), fov_deg=fov_deg)
    tilt = math.radians(baseline_tilt_deg)
    axis = np.array([1.0, 0, 0]) if orientation == 'left_right' else np.array([0, 1.0, 0])
    centre = baseline * (math.cos(tilt) * axis + math.sin(tilt) * np.array([0, 0, 1.0]))
    rotation = rotation_from_euler_deg(*misalignment_deg)
    grid = ErpGrid(orientation=orientation, width=int(erp_size[0]), height=int(erp_size[1]))
    return Rig(orientation=orientation, rotation=rotation, translation=-rotation @ centre,
               cam0=cam, cam1=cam, erp=grid)
