"""Closed-form ray intersections and surface normals, one primitive at a time.

Every `*_distance` function takes ray origins (3,) (one origin for all rays)
or (N, 3), unit directions (N, 3), float64 metres, and returns (N,) float64:
the distance to the first surface crossing farther than T_MIN, or +inf where
the ray misses. Misses and singular cases (a ray parallel to a face) are
handled with IEEE infinities and np.where, never with Python branches.
"""
from __future__ import annotations

import numpy as np

from .primitives import Box, Cylinder, Plane, Sphere

# Crossings nearer than this (metres) are ignored: a ray that starts on a
# surface (an occlusion ray aimed back at a point) must not hit it again there.
T_MIN = 1e-9


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum('...i,...i->...', a, b)


def _first_positive(near: np.ndarray, far: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """Nearest of two crossings beyond T_MIN where `hit`, else +inf."""
    t = np.where(near > T_MIN, near, far)
    return np.where(hit & (t > T_MIN), t, np.inf)


def plane_distance(origins, dirs, plane: Plane) -> np.ndarray:
    """Distance along `dirs` to a two-sided plane (disc if its radius is finite)."""
    normal = np.asarray(plane.normal)
    point = np.asarray(plane.point)
    denom = dirs @ normal
    with np.errstate(divide='ignore', invalid='ignore'):
        t = ((point - origins) @ normal) / denom
    t = np.where(np.isfinite(t) & (t > T_MIN), t, np.inf)
    offset = origins + np.where(np.isfinite(t), t, 0.0)[:, None] * dirs - point
    inside = _dot(offset, offset) <= plane.radius ** 2
    return np.where(inside, t, np.inf)


def sphere_distance(origins, dirs, sphere: Sphere) -> np.ndarray:
    """Distance along `dirs` to the sphere surface (the far side from inside)."""
    to_origin = origins - np.asarray(sphere.centre)
    b = dirs @ to_origin if to_origin.ndim == 1 else _dot(dirs, to_origin)
    c = _dot(to_origin, to_origin) - sphere.radius ** 2
    disc = b * b - c
    root = np.sqrt(np.maximum(disc, 0.0))
    return _first_positive(-b - root, -b + root, disc >= 0.0)


def box_distance(origins, dirs, box: Box) -> np.ndarray:
    """Distance along `dirs` to an oriented box (its wall when seen from inside)."""
    rotation = np.asarray(box.rotation)
    half = np.asarray(box.half_size)
    local_origins = (origins - np.asarray(box.centre)) @ rotation
    local_dirs = dirs @ rotation
    with np.errstate(divide='ignore', invalid='ignore'):
        inverse = 1.0 / local_dirs
        t_low = (-half - local_origins) * inverse
        t_high = (half - local_origins) * inverse
    # fmin/fmax skip the NaN of 0 * inf (an origin exactly on a face plane).
    near = np.max(np.fmin(t_low, t_high), axis=-1)
    far = np.min(np.fmax(t_low, t_high), axis=-1)
    return _first_positive(near, far, near <= far)


def cylinder_distance(origins, dirs, cylinder: Cylinder) -> np.ndarray:
    """Distance along `dirs` to a capped cylinder (side or caps, whichever first)."""
    axis = np.asarray(cylinder.axis)
    to_origin = origins - np.asarray(cylinder.centre)
    along_d = dirs @ axis
    along_o = to_origin @ axis
    a = 1.0 - along_d * along_d
    b = (dirs @ to_origin if to_origin.ndim == 1 else _dot(dirs, to_origin)) - along_d * along_o
    c = _dot(to_origin, to_origin) - along_o * along_o - cylinder.radius ** 2
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    candidates = []
    with np.errstate(divide='ignore', invalid='ignore'):
        for sign in (-1.0, 1.0):
            t_side = (-b + sign * root) / a
            height = along_o + t_side * along_d
            ok = (disc >= 0.0) & (a > 1e-15) & (np.abs(height) <= cylinder.half_length)
            candidates.append(np.where(ok & (t_side > T_MIN), t_side, np.inf))
            t_cap = (sign * cylinder.half_length - along_o) / along_d
            radial_sq = c + cylinder.radius ** 2 + 2.0 * t_cap * b + t_cap * t_cap * a
            ok = np.isfinite(t_cap) & (radial_sq <= cylinder.radius ** 2)
            candidates.append(np.where(ok & (t_cap > T_MIN), t_cap, np.inf))
    return np.min(np.stack(candidates), axis=0)


def plane_normals(points: np.ndarray, plane: Plane) -> np.ndarray:
    """(N, 3) unit normals at surface points (N, 3)."""
    return np.broadcast_to(np.asarray(plane.normal), points.shape)


def sphere_normals(points: np.ndarray, sphere: Sphere) -> np.ndarray:
    """(N, 3) outward unit normals at surface points (N, 3)."""
    return (points - np.asarray(sphere.centre)) / sphere.radius


def box_normals(points: np.ndarray, box: Box) -> np.ndarray:
    """(N, 3) outward unit normals: the box axis of the face each point lies on."""
    rotation = np.asarray(box.rotation)
    local = (points - np.asarray(box.centre)) @ rotation / np.asarray(box.half_size)
    face = np.argmax(np.abs(local), axis=-1)
    sign = np.sign(np.take_along_axis(local, face[:, None], axis=-1))
    return rotation.T[face] * sign


def cylinder_normals(points: np.ndarray, cylinder: Cylinder) -> np.ndarray:
    """(N, 3) outward unit normals: radial on the side, +-axis on the caps."""
    axis = np.asarray(cylinder.axis)
    offset = points - np.asarray(cylinder.centre)
    height = offset @ axis
    radial = offset - height[:, None] * axis
    radial_norm = np.linalg.norm(radial, axis=-1)
    # A point is on a cap when it is nearer the cap plane than the side, in
    # units of the respective size.
    on_cap = (cylinder.half_length - np.abs(height)) < (cylinder.radius - radial_norm)
    side = radial / np.maximum(radial_norm, 1e-300)[:, None]
    cap = np.sign(height)[:, None] * axis
    return np.where(on_cap[:, None], cap, side)


DISTANCE = {Plane: plane_distance, Sphere: sphere_distance, Box: box_distance,
            Cylinder: cylinder_distance}
NORMALS = {Plane: plane_normals, Sphere: sphere_normals, Box: box_normals,
           Cylinder: cylinder_normals}
