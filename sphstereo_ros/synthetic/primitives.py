"""Analytic scene primitives and the material each one carries.

All coordinates are world coordinates in metres. The world frame is cam0's
optical frame (x right, y down, z forward; see docs/conventions.md), so a scene is
built directly around the rig. Primitives are frozen dataclasses with
keyword-only fields; vectors are stored as tuples of floats so that a scene
is hashable and cheap to compare.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PATTERNS = ('none', 'stripes', 'checker')
MAX_OCTAVES = 8

_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _vector(name: str, value, *, unit: bool = False) -> tuple[float, float, float]:
    """Return `value` as a tuple of 3 finite floats (normalised if `unit`)."""
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ValueError(f'{name}: expected 3 finite floats, got {value!r}')
    if unit:
        norm = float(np.linalg.norm(array))
        if norm < 1e-12:
            raise ValueError(f'{name}: expected a non-zero direction, got {value!r}')
        array = array / norm
    return tuple(float(x) for x in array)


def _colour(name: str, value) -> tuple[float, float, float]:
    colour = _vector(name, value)
    if min(colour) < 0.0 or max(colour) > 1.0:
        raise ValueError(f'{name}: expected RGB values in [0, 1], got {colour}')
    return colour


def _fraction(name: str, value) -> float:
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f'{name}: expected a value in [0, 1], got {value!r}')
    return float(value)


def _positive(name: str, value, *, allow_inf: bool = False) -> float:
    value = float(value)
    if not value > 0.0 or (math.isinf(value) and not allow_inf) or math.isnan(value):
        raise ValueError(f'{name}: expected a positive finite number, got {value!r}')
    return value


@dataclass(frozen=True, kw_only=True)
class Material:
    """Surface appearance, evaluated at world points by `textures.shade_surfaces`.

    colour_a, colour_b: RGB in [0, 1]; the noise value blends between them.
    noise_scale: metres, feature size of the coarsest noise octave.
    noise_octaves: 1..MAX_OCTAVES octaves, each half the size of the last.
    noise_contrast: in [0, 1]; 0 gives the flat mean of the two colours.
    pattern: 'none' | 'stripes' | 'checker', a sharp-edged overlay.
    pattern_period: metres, width of one stripe pair or checker cell.
    pattern_axis: direction across the stripes (normalised on construction).
    pattern_contrast: in [0, 1], how much the dark pattern cells are darkened.
    """

    colour_a: tuple[float, float, float] = (0.2, 0.2, 0.2)
    colour_b: tuple[float, float, float] = (0.8, 0.8, 0.8)
    noise_scale: float = 0.5
    noise_octaves: int = 4
    noise_contrast: float = 1.0
    pattern: str = 'none'
    pattern_period: float = 0.25
    pattern_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    pattern_contrast: float = 0.0

    def __post_init__(self):
        for name in ('colour_a', 'colour_b'):
            object.__setattr__(self, name, _colour(name, getattr(self, name)))
        for name in ('noise_scale', 'pattern_period'):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        object.__setattr__(self, 'pattern_axis',
                           _vector('pattern_axis', self.pattern_axis, unit=True))
        for name in ('noise_contrast', 'pattern_contrast'):
            object.__setattr__(self, name, _fraction(name, getattr(self, name)))
        if not isinstance(self.noise_octaves, (int, np.integer)) or \
                not 1 <= self.noise_octaves <= MAX_OCTAVES:
            raise ValueError(f'noise_octaves: expected an integer in [1, {MAX_OCTAVES}], '
                             f'got {self.noise_octaves!r}')
        if self.pattern not in PATTERNS:
            raise ValueError(f'pattern: expected one of {PATTERNS}, got {self.pattern!r}')


@dataclass(frozen=True, kw_only=True)
class Plane:
    """The plane through `point` with normal `normal`, two-sided.

    radius: metres; when finite the plane is cut to the disc of that radius
    about `point` (a bounded ground, so that the far horizon shows sky).
    """

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    material: Material = field(default_factory=Material)
    radius: float = math.inf

    def __post_init__(self):
        object.__setattr__(self, 'point', _vector('point', self.point))
        object.__setattr__(self, 'normal', _vector('normal', self.normal, unit=True))
        object.__setattr__(self, 'radius', _positive('radius', self.radius, allow_inf=True))

    def bounding_sphere(self):
        """Unbounded: None (the tracer tests every ray against a plane)."""
        return None


@dataclass(frozen=True, kw_only=True)
class Sphere:
    """A sphere of `radius` metres about `centre`."""

    centre: tuple[float, float, float]
    radius: float
    material: Material = field(default_factory=Material)

    def __post_init__(self):
        object.__setattr__(self, 'centre', _vector('centre', self.centre))
        object.__setattr__(self, 'radius', _positive('radius', self.radius))

    def bounding_sphere(self) -> tuple[tuple[float, float, float], float]:
        """(centre, radius) of a sphere enclosing the primitive, metres."""
        return self.centre, self.radius


@dataclass(frozen=True, kw_only=True)
class Box:
    """An oriented box: world = rotation @ local + centre, |local_i| <= half_size_i.

    rotation: 3x3 rotation whose columns are the box axes in world coordinates.
    Seen from inside (a camera within it) the box is a room: the tracer
    returns the exit distance, i.e. the wall.
    """

    centre: tuple[float, float, float]
    half_size: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...] = _IDENTITY
    material: Material = field(default_factory=Material)

    def __post_init__(self):
        object.__setattr__(self, 'centre', _vector('centre', self.centre))
        half = _vector('half_size', self.half_size)
        if min(half) <= 0.0:
            raise ValueError(f'half_size: expected positive values, got {half}')
        object.__setattr__(self, 'half_size', half)
        rotation = np.asarray(self.rotation, dtype=np.float64)
        if (rotation.shape != (3, 3) or not np.allclose(rotation.T @ rotation, np.eye(3),
                                                        atol=1e-9)
                or np.linalg.det(rotation) < 0.0):
            raise ValueError(f'rotation: expected a 3x3 rotation matrix, got {self.rotation!r}')
        object.__setattr__(self, 'rotation', tuple(tuple(float(x) for x in row)
                                                   for row in rotation))

    def bounding_sphere(self) -> tuple[tuple[float, float, float], float]:
        """(centre, radius) of a sphere enclosing the primitive, metres."""
        return self.centre, float(np.linalg.norm(self.half_size))


@dataclass(frozen=True, kw_only=True)
class Cylinder:
    """A finite cylinder with flat caps.

    centre: midpoint of the axis; axis: its direction (normalised);
    radius, half_length: metres (the caps sit at centre +- half_length * axis).
    """

    centre: tuple[float, float, float]
    axis: tuple[float, float, float]
    radius: float
    half_length: float
    material: Material = field(default_factory=Material)

    def __post_init__(self):
        object.__setattr__(self, 'centre', _vector('centre', self.centre))
        object.__setattr__(self, 'axis', _vector('axis', self.axis, unit=True))
        object.__setattr__(self, 'radius', _positive('radius', self.radius))
        object.__setattr__(self, 'half_length', _positive('half_length', self.half_length))

    def bounding_sphere(self) -> tuple[tuple[float, float, float], float]:
        """(centre, radius) of a sphere enclosing the primitive, metres."""
        return self.centre, math.hypot(self.radius, self.half_length)


@dataclass(frozen=True, kw_only=True)
class Sky:
    """Sky seen by rays that hit nothing; a function of direction only.

    zenith, horizon: RGB in [0, 1]; cloud_contrast in [0, 1] scales a soft
    direction-only noise so that the sky is not perfectly flat.
    """

    zenith: tuple[float, float, float] = (0.35, 0.55, 0.9)
    horizon: tuple[float, float, float] = (0.85, 0.9, 0.95)
    cloud_contrast: float = 0.3

    def __post_init__(self):
        for name in ('zenith', 'horizon'):
            object.__setattr__(self, name, _colour(name, getattr(self, name)))
        object.__setattr__(self, 'cloud_contrast', _fraction('cloud_contrast',
                                                             self.cloud_contrast))


Primitive = Plane | Sphere | Box | Cylinder


def rotation_from_euler(rx: float, ry: float, rz: float) -> tuple[tuple[float, ...], ...]:
    """Rotation matrix Rz @ Ry @ Rx for angles in radians, as nested tuples."""
    cx, sx, cy, sy, cz, sz = (math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry),
                              math.cos(rz), math.sin(rz))
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return tuple(tuple(float(x) for x in row) for row in rot_z @ rot_y @ rot_x)
