"""Random materials and objects for the scene presets, drawn from a Generator.

Every function takes a `numpy.random.Generator` and draws a fixed sequence of
numbers from it, so a preset is a pure function of its seed.
"""
from __future__ import annotations

import math

import numpy as np

from .primitives import Box, Cylinder, Material, Primitive, Sphere, rotation_from_euler

# Nearest distance (metres) any surface may come to a camera centre.
CLEARANCE = 0.4


def log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """A number between low and high, uniform in log scale."""
    return float(math.exp(rng.uniform(math.log(low), math.log(high))))


def random_colour(rng: np.random.Generator, low: float, high: float) -> tuple:
    """An RGB colour with every channel in [low, high], biased towards one hue."""
    base = rng.uniform(low, high)
    tint = rng.uniform(-0.25, 0.25, size=3) * (high - low)
    return tuple(float(c) for c in np.clip(base + tint, low, high))


def random_material(rng: np.random.Generator, *, texture: float = 1.0,
                    patterns: bool = True) -> Material:
    """A material; `texture` in [0, 1] scales noise and pattern contrast."""
    pattern = rng.choice(['none', 'none', 'stripes', 'checker']) if patterns else 'none'
    return Material(colour_a=random_colour(rng, 0.05, 0.45),
                    colour_b=random_colour(rng, 0.55, 0.95),
                    noise_scale=log_uniform(rng, 0.3, 2.0),
                    noise_octaves=int(rng.integers(5, 9)),
                    noise_contrast=texture * rng.uniform(0.6, 1.0),
                    pattern=str(pattern),
                    pattern_period=log_uniform(rng, 0.06, 0.6),
                    pattern_axis=tuple(rng.normal(size=3)),
                    pattern_contrast=texture * rng.uniform(0.3, 0.6))


def flat_material(rng: np.random.Generator, *, contrast: float) -> Material:
    """A nearly uniform material: weak broad noise of the given contrast, no pattern."""
    grey = rng.uniform(0.35, 0.7)
    return Material(colour_a=random_colour(rng, grey - 0.1, grey),
                    colour_b=random_colour(rng, grey, grey + 0.1),
                    noise_scale=log_uniform(rng, 0.5, 3.0), noise_contrast=contrast)


def random_direction(rng: np.random.Generator, *, front_share: float = 0.85) -> np.ndarray:
    """(3,) unit direction, uniform on the front hemisphere (z > 0) with probability
    `front_share`, otherwise uniform on the whole sphere."""
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    front = rng.uniform() < front_share
    direction[2] = abs(direction[2]) if front else direction[2]
    return direction


def random_object(rng: np.random.Generator, centre: np.ndarray, size: float,
                  material: Material) -> Primitive:
    """A sphere, rotated box, capped cylinder, thin pole or thin bar about `centre`.

    size: metres, radius of the object's bounding sphere (thin ones are long).
    """
    shape = rng.choice(['sphere', 'box', 'cylinder', 'pole', 'bar'])
    angles = rng.uniform(-math.pi, math.pi, size=3)
    axis = rng.normal(size=3)
    centre = tuple(float(c) for c in centre)
    if shape == 'sphere':
        return Sphere(centre=centre, radius=size, material=material)
    if shape == 'box':
        half = size * rng.uniform(0.3, 1.0, size=3) / math.sqrt(3.0)
        return Box(centre=centre, half_size=tuple(half), rotation=rotation_from_euler(*angles),
                   material=material)
    if shape == 'cylinder':
        radius = size * rng.uniform(0.3, 0.7)
        return Cylinder(centre=centre, axis=tuple(axis), radius=radius,
                        half_length=math.sqrt(size * size - radius * radius), material=material)
    thin = min(size * 0.1, rng.uniform(0.01, 0.05))
    if shape == 'pole':
        return Cylinder(centre=centre, axis=tuple(axis), radius=thin,
                        half_length=math.sqrt(size * size - thin * thin), material=material)
    half = (thin, thin * rng.uniform(1.0, 3.0), size * 0.95)
    return Box(centre=centre, half_size=half, rotation=rotation_from_euler(*angles),
               material=material)


def clear_of_cameras(primitive: Primitive, camera_centres: np.ndarray) -> bool:
    """True when the bounding sphere stays CLEARANCE metres from every camera centre."""
    centre, radius = primitive.bounding_sphere()
    gaps = np.linalg.norm(np.asarray(camera_centres) - np.asarray(centre), axis=-1) - radius
    return bool(np.all(gaps > CLEARANCE))


def scatter_objects(rng: np.random.Generator, count: int, camera_centres: np.ndarray, *,
                    ranges: tuple[float, float], free_range, fits,
                    material_of) -> list[Primitive]:
    """Up to `count` objects with surface ranges within `ranges` metres of cam0.

    free_range(direction (3,)) -> metres of free space from cam0 that way (to
    the room's walls or the ground); objects are sized to fit in it.
    fits(primitive) -> bool: the preset's own placement rule.
    material_of(rng) -> Material. Draws that break a rule are dropped (the
    draws still happen, so the sequence stays fixed).
    """
    objects = []
    for _ in range(count):
        direction = random_direction(rng)
        space = min(ranges[1], free_range(direction))
        surface_range = log_uniform(rng, ranges[0], max(space, ranges[0] * 1.001))
        size = min(surface_range * rng.uniform(0.08, 0.35), 2.5, (space - surface_range) / 2)
        material = material_of(rng)
        primitive = random_object(rng, direction * (surface_range + max(size, 1e-3)),
                                  max(size, 1e-3), material)
        if size > 0.05 and clear_of_cameras(primitive, camera_centres) and fits(primitive):
            objects.append(primitive)
    return objects
