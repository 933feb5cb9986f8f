"""Procedural surface colour as a function of the world point.

Because colour depends only on the 3-D surface point (and, for the sky, only
on the ray direction), both cameras see exactly the same pattern: the
images agree with the geometric ground truth up to sampling. Noise is
multi-octave value noise on an integer lattice whose corner values come from
an integer hash (no tables, no per-pixel Python). Octaves finer than the
pixel footprint at the point's range from cam0 are faded out, which is still
a function of the point alone and keeps aliasing down.
"""
from __future__ import annotations

import numpy as np

from .primitives import PATTERNS, Sky
from .tracer import Scene, surface_normals

# Amplitude ratio of successive octaves: fine detail stays visible close up.
PERSISTENCE = 0.65
# Pixels per noise lattice cell (per stripe period) below which an octave (a
# pattern) is faded out; fully present from twice that. Resampling to the ERP
# grid and warping keep texture of this scale without aliasing.
NOISE_MIN_PIXELS = 1.5
PATTERN_MIN_PIXELS = 3.0
# Fractal noise has a standard deviation near 0.37; this gain spreads it over
# most of the colour_a..colour_b range.
NOISE_GAIN = 0.8
LIGHT = np.array([0.3, -1.0, -0.4]) / np.linalg.norm([0.3, -1.0, -0.4])
AMBIENT = 0.6
# Checker cells are offset by these fractions of a period so that a surface
# lying exactly on a cell boundary (z = 5.0 with period 0.5) does not flicker.
_CHECKER_PHASE = np.array([0.3137, 0.1729, 0.2718])
_AXIS_KEYS = (np.uint32(0x9E3779B1), np.uint32(0x85EBCA77), np.uint32(0xC2B2AE3D))


def _mix(h: np.ndarray) -> np.ndarray:
    """Avalanche a uint32 array (xor-shift / odd-multiply rounds)."""
    h = h ^ (h >> np.uint32(15))
    h = h * np.uint32(0x2C1B3C6D)
    h = h ^ (h >> np.uint32(12))
    h = h * np.uint32(0x297A2D39)
    return h ^ (h >> np.uint32(15))


def value_noise(points: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Trilinear value noise with smoothstep fade.

    points: (N, 3) float64 lattice coordinates; seeds: (N,) uint32 per-point
    lattice seed. Returns (N,) float64 in [0, 1).
    """
    cell = np.floor(points)
    frac = points - cell
    fade = frac * frac * (3.0 - 2.0 * frac)
    lattice = cell.astype(np.int64).astype(np.uint32)
    keys = [(lattice[:, axis] * prime, (lattice[:, axis] + np.uint32(1)) * prime)
            for axis, prime in enumerate(_AXIS_KEYS)]
    corners = np.empty((8, points.shape[0]))
    for corner in range(8):
        bx, by, bz = corner & 1, (corner >> 1) & 1, (corner >> 2) & 1
        h = _mix(keys[0][bx] ^ keys[1][by] ^ keys[2][bz] ^ seeds)
        corners[corner] = h * (1.0 / 4294967296.0)
    fx, fy, fz = fade[:, 0], fade[:, 1], fade[:, 2]
    x = corners[0::2] + fx * (corners[1::2] - corners[0::2])
    y = x[0::2] + fy * (x[1::2] - x[0::2])
    return y[0] + fz * (y[1] - y[0])


def _band_weight(feature: np.ndarray, footprint: np.ndarray, lowest: float) -> np.ndarray:
    """1 where a feature spans >= 2 * lowest footprints, 0 below lowest, smooth between."""
    x = np.clip(feature / (footprint * lowest) - 1.0, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def fractal_noise(points: np.ndarray, scale: np.ndarray, octaves: np.ndarray,
                  footprint: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Multi-octave noise, mean 0, octaves faded below the pixel footprint.

    points: (N, 3) metres; scale: (N,) metres, coarsest feature size; octaves:
    (N,) int, how many octaves (each half the size of the last, amplitude
    PERSISTENCE times the last); footprint: (N,) metres covered by one pixel
    at the point; seeds: (N,) uint32.

    Octaves are nearly independent, so the sum is divided by the root of the
    summed squared amplitudes present (never by less than the coarsest
    octave's): the result has about the spread of one octave (std ~0.37) near
    and far alike, and fades out only when the coarsest octave goes.
    """
    total = np.zeros(points.shape[0])
    present = np.zeros(points.shape[0])
    for octave in range(int(octaves.max(initial=0))):
        feature = scale / 2.0 ** octave
        amplitude = PERSISTENCE ** octave
        weight = _band_weight(feature, footprint, NOISE_MIN_PIXELS) * (octave < octaves)
        rows = np.flatnonzero(weight > 0.0)
        noise = value_noise(points[rows] / feature[rows, None] + 0.5 * octave,
                            seeds[rows] + np.uint32(octave))
        total[rows] += amplitude * weight[rows] * (2.0 * noise - 1.0)
        present[rows] += (amplitude * weight[rows]) ** 2
    return total / np.sqrt(np.maximum(present, 1.0))


def _pattern_factor(points, codes, period, axis, contrast, footprint) -> np.ndarray:
    """(N,) multiplier in [1 - contrast, 1] from stripes or checker cells."""
    phase = points / period[:, None]
    stripes = np.floor(np.einsum('ni,ni->n', phase, axis)) % 2.0
    checker = np.floor(phase + _CHECKER_PHASE).sum(axis=-1) % 2.0
    dark = np.where(codes == PATTERNS.index('stripes'), stripes,
                    np.where(codes == PATTERNS.index('checker'), checker, 0.0))
    fade = _band_weight(period, footprint, PATTERN_MIN_PIXELS)
    return 1.0 - contrast * fade * dark


def _material_table(scene: Scene) -> dict[str, np.ndarray]:
    materials = [p.material for p in scene.primitives]
    return {
        'colour_a': np.array([m.colour_a for m in materials]).reshape(-1, 3),
        'colour_b': np.array([m.colour_b for m in materials]).reshape(-1, 3),
        'scale': np.array([m.noise_scale for m in materials]),
        'octaves': np.array([m.noise_octaves for m in materials], dtype=np.int64),
        'contrast': np.array([m.noise_contrast for m in materials]),
        'code': np.array([PATTERNS.index(m.pattern) for m in materials]),
        'period': np.array([m.pattern_period for m in materials]),
        'axis': np.array([m.pattern_axis for m in materials]).reshape(-1, 3),
        'pattern_contrast': np.array([m.pattern_contrast for m in materials]),
    }


def shade_surfaces(scene: Scene, primitive: np.ndarray, point: np.ndarray,
                   pixel_pitch: float) -> np.ndarray:
    """(N, 3) float64 RGB in [0, 1] of hit points (N, 3) on primitives (N,) (all >= 0).

    pixel_pitch: radians per image sample, sets the footprint |point| * pitch.
    """
    table = {key: value[primitive] for key, value in _material_table(scene).items()}
    footprint = np.maximum(np.linalg.norm(point, axis=-1), 1e-3) * pixel_pitch
    seeds = _mix(primitive.astype(np.uint32) + np.uint32(max(scene.seed, 0) * 7919 % 2 ** 32))
    noise = fractal_noise(point, table['scale'], table['octaves'], footprint, seeds)
    blend = np.clip(0.5 + NOISE_GAIN * table['contrast'] * noise, 0.0, 1.0)[:, None]
    colour = table['colour_a'] + blend * (table['colour_b'] - table['colour_a'])
    colour *= _pattern_factor(point, table['code'], table['period'], table['axis'],
                              table['pattern_contrast'], footprint)[:, None]
    normals = surface_normals(scene, primitive, point)
    light = AMBIENT + (1.0 - AMBIENT) * np.abs(normals @ LIGHT)
    return colour * light[:, None]


def shade_sky(sky: Sky, dirs: np.ndarray, pixel_pitch: float) -> np.ndarray:
    """(N, 3) float64 RGB in [0, 1] of the sky along unit world directions (N, 3)."""
    up = np.clip((-dirs[:, 1] + 0.05) / 0.6, 0.0, 1.0)
    colour = np.asarray(sky.horizon) + up[:, None] * (np.asarray(sky.zenith)
                                                     - np.asarray(sky.horizon))
    count = dirs.shape[0]
    clouds = fractal_noise(dirs, np.full(count, 0.5), np.full(count, 4),
                           np.full(count, pixel_pitch), np.full(count, 0xC10D, dtype=np.uint32))
    cover = (sky.cloud_contrast * np.clip(1.5 * clouds + 0.3, 0.0, 1.0))[:, None]
    return colour + cover * (1.0 - colour)
