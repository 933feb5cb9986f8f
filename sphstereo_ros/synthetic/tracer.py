"""Nearest-hit ray tracing over a scene of analytic primitives.

The tracer processes rays in chunks (bounded memory) on a small thread pool
(NumPy releases the GIL inside its loops). Within a chunk every bounded
primitive is first culled with its bounding sphere for all rays at once (a
matrix product), then intersected exactly only with the rays that may hit it;
unbounded primitives (planes) are intersected with every ray.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, NamedTuple

import numpy as np

from .intersect import DISTANCE, NORMALS
from .primitives import Primitive, Sky

CHUNK = 1 << 15


@dataclass(frozen=True, kw_only=True)
class Scene:
    """Primitives in world (= cam0) coordinates, metres, plus an optional sky.

    primitives: tuple of Plane | Sphere | Box | Cylinder; a primitive's id is
    its index here. sky: None for a closed scene (a miss then renders black).
    kind, seed: provenance of a generated preset ('' and -1 when hand-built).
    """

    primitives: tuple[Primitive, ...]
    sky: Sky | None = None
    kind: str = ''
    seed: int = -1

    @cached_property
    def _bounds(self):
        bounded = [i for i, p in enumerate(self.primitives) if p.bounding_sphere()]
        centres = np.array([self.primitives[i].bounding_sphere()[0] for i in bounded],
                           dtype=np.float64).reshape(-1, 3)
        radii = np.array([self.primitives[i].bounding_sphere()[1] for i in bounded])
        unbounded = [i for i, p in enumerate(self.primitives) if not p.bounding_sphere()]
        return np.array(bounded, dtype=np.int64), centres, radii, unbounded


class Hit(NamedTuple):
    """Result of `trace`, with the leading shape `...` of the rays.

    distance: float64 metres along the unit ray, +inf where nothing is hit.
    primitive: int64 index into scene.primitives, -1 where nothing is hit.
    point: (..., 3) float64 world point, NaN where nothing is hit.
    """

    distance: np.ndarray
    primitive: np.ndarray
    point: np.ndarray


def worker_count() -> int:
    """Threads used for rendering: the CPUs this process may run on."""
    return max(1, len(os.sched_getaffinity(0)))


def map_chunks(function: Callable[[slice], None], count: int, *, chunk: int = CHUNK) -> None:
    """Call `function(slice)` for consecutive slices covering range(count), in threads."""
    slices = [slice(start, min(start + chunk, count)) for start in range(0, count, chunk)]
    with ThreadPoolExecutor(max_workers=worker_count()) as pool:
        list(pool.map(function, slices))  # list() re-raises a worker's exception


def _candidates(origins: np.ndarray, dirs: np.ndarray, centres: np.ndarray,
                radii: np.ndarray) -> np.ndarray:
    """(K, N) bool: rays (N) that may meet each bounding sphere (K).

    A ray from outside a sphere meets it iff its projection b on the direction
    to the centre satisfies b > 0 and b^2 >= |c - o|^2 - r^2; from inside it
    always does. Radii are padded so that no grazing hit is culled.
    """
    padded = (radii * (1.0 + 1e-9) + 1e-9)[:, None]
    if origins.ndim == 1:
        to_centre = centres - origins
        b = to_centre @ dirs.T
        gap = np.einsum('ki,ki->k', to_centre, to_centre)[:, None] - padded * padded
        # b >= sqrt(gap) covers both cases: gap < 0 (inside) gives -inf.
        return b >= np.where(gap > 0.0, np.sqrt(np.maximum(gap, 0.0)), -np.inf)
    b = centres @ dirs.T - np.einsum('ni,ni->n', dirs, origins)[None, :]
    gap = (np.einsum('ki,ki->k', centres, centres)[:, None] - 2.0 * (centres @ origins.T)
           + np.einsum('ni,ni->n', origins, origins)[None, :]) - padded * padded
    return ((b > 0.0) & (b * b >= gap)) | (gap < 0.0)


def nearest_hits(scene: Scene, origins: np.ndarray, dirs: np.ndarray):
    """Single-threaded core of `trace` for flat rays.

    origins: (3,) or (N, 3); dirs: (N, 3) unit, float64 metres. Returns
    (distance (N,) float64, +inf on a miss; primitive (N,) int64, -1 on a miss).
    """
    count = dirs.shape[0]
    best = np.full(count, np.inf)
    ids = np.full(count, -1, dtype=np.int64)
    bounded, centres, radii, unbounded = scene._bounds
    for index in unbounded:
        primitive = scene.primitives[index]
        t = DISTANCE[type(primitive)](origins, dirs, primitive)
        closer = t < best
        best[closer] = t[closer]
        ids[closer] = index
    mask = _candidates(origins, dirs, centres, radii)
    for row, index in enumerate(bounded):
        rays = np.flatnonzero(mask[row])
        primitive = scene.primitives[index]
        sub_origins = origins if origins.ndim == 1 else origins[rays]
        t = DISTANCE[type(primitive)](sub_origins, dirs[rays], primitive)
        closer = t < best[rays]
        best[rays[closer]] = t[closer]
        ids[rays[closer]] = index
    return best, ids


def trace(scene: Scene, origins, dirs) -> Hit:
    """Nearest hit of each ray with the scene.

    origins: (3,) shared by all rays, or (..., 3) one per ray; metres, world.
    dirs: (..., 3) directions (normalised here, so distance is metric).
    Returns a `Hit` with the leading shape of `dirs`.
    """
    dirs = np.asarray(dirs, dtype=np.float64)
    origins = np.asarray(origins, dtype=np.float64)
    if dirs.shape[-1:] != (3,):
        raise ValueError(f'dirs: expected shape (..., 3), got {dirs.shape}')
    if origins.shape != (3,) and origins.shape != dirs.shape:
        raise ValueError(f'origins: expected shape (3,) or {dirs.shape}, got {origins.shape}')
    shape = dirs.shape[:-1]
    flat_dirs = dirs.reshape(-1, 3)
    flat_dirs = flat_dirs / np.linalg.norm(flat_dirs, axis=-1, keepdims=True)
    flat_origins = origins if origins.ndim == 1 else origins.reshape(-1, 3)
    distance = np.empty(flat_dirs.shape[0])
    primitive = np.empty(flat_dirs.shape[0], dtype=np.int64)

    def run(part: slice) -> None:
        sub_origins = flat_origins if flat_origins.ndim == 1 else flat_origins[part]
        distance[part], primitive[part] = nearest_hits(scene, sub_origins, flat_dirs[part])

    map_chunks(run, flat_dirs.shape[0])
    point = flat_origins + np.where(np.isfinite(distance), distance, np.nan)[:, None] * flat_dirs
    return Hit(distance.reshape(shape), primitive.reshape(shape), point.reshape(shape + (3,)))


def surface_normals(scene: Scene, primitive: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals at hit points (N, 3) of primitives (N,) int; 0 for misses."""
    normals = np.zeros_like(point)
    for index in np.unique(primitive[primitive >= 0]):
        rows = np.flatnonzero(primitive == index)
        shape = scene.primitives[index]
        normals[rows] = NORMALS[type(shape)](point[rows], shape)
    return normals
