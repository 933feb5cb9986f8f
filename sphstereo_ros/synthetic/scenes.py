"""Scene presets drawn from a seed around a forward-looking rig.

World frame = cam0's optical frame (x right, y down, z forward), cam0 at the
origin. Kinds:

- 'room': a closed room (a box seen from inside) with textured walls, floor
  and ceiling, wall panels, and objects from 0.5 m to 9 m;
- 'outdoor': a ground disc, open sky (range inf, disparity 0), buildings,
  trees, poles and objects from 0.5 m to 20 m;
- 'lowtex': a room with nearly uniform surfaces and few, weakly textured
  objects (a hard case for optical flow);
- 'near': a textured room with boards, boxes and balls 1.2 to 4 baselines from cam0,
  most of them covered in periodic patterns (checkerboards, tiles, stripes, shelves):
  large disparities and matches one period off (the near-range benchmark).

No surface comes within `objects.CLEARANCE` metres of either camera centre, except in
'near', whose objects keep 1.2 baselines from cam0 and one baseline from cam1.
"""
from __future__ import annotations

import math

import numpy as np

from .objects import (CLEARANCE, clear_of_cameras, flat_material, log_uniform, random_colour,
                      random_material, scatter_objects)
from .primitives import Box, Cylinder, Material, Plane, Sky, Sphere, rotation_from_euler
from .tracer import Scene, nearest_hits

SCENE_KINDS = ('room', 'outdoor', 'lowtex', 'near')
#: The kinds of a 'mixed' dataset, in turn (the standard benchmark's; 'near' has its own).
MIXED_KINDS = ('room', 'outdoor', 'lowtex')
#: Nearest and farthest surface range from cam0 of the 'near' scene's objects, baselines.
NEAR_RANGE_BASELINES = (1.2, 4.0)
#: Weak-texture level of the 'lowtex' room: its walls get broad noise of contrast
#: 0.04 * level (floor 0.05, ceiling 0.02 times the level): weak but matchable.
LOWTEX_LEVEL = 6.0


def _inside_box(box: Box, margin: float):
    """Placement rule: the primitive's bounding sphere lies `margin` inside `box`."""
    def fits(primitive) -> bool:
        centre, radius = primitive.bounding_sphere()
        local = (np.asarray(centre) - np.asarray(box.centre)) @ np.asarray(box.rotation)
        return bool(np.all(np.abs(local) + radius + margin <= np.asarray(box.half_size)))
    return fits


def _room_shell(rng, camera_centres, *, weak: float | None) -> tuple[Box, list]:
    """The room box around the cameras plus floor and ceiling planes.

    weak: None for fully textured surfaces, else the level of weak texture
    (flat materials of noise contrast 0.04 / 0.05 / 0.02 times it).
    """
    low, high = camera_centres.min(axis=0), camera_centres.max(axis=0)
    margin = CLEARANCE + 0.3
    below, above = rng.uniform(1.0, 1.6), rng.uniform(1.0, 2.5)
    left, right = rng.uniform(1.5, 6.0), rng.uniform(1.5, 6.0)
    behind, ahead = rng.uniform(1.0, 4.0), rng.uniform(6.0, 20.0)
    lo = np.minimum(low - margin, low - np.array([left, above, behind]))
    hi = np.maximum(high + margin, high + np.array([right, below, ahead]))
    # Turned about cam0 (the origin), so the cameras keep their wall distances.
    rotation = np.asarray(rotation_from_euler(0.0, rng.uniform(-0.15, 0.15), 0.0))
    textured = weak is None
    material = random_material(rng) if textured else flat_material(rng, contrast=0.04 * weak)
    # The box reaches 0.5 m past the floor and ceiling planes, which cover its
    # top and bottom faces with their own materials (no coincident surfaces).
    room = Box(centre=tuple(rotation @ ((lo + hi) / 2)),
               half_size=tuple((hi - lo) / 2 + [0.0, 0.5, 0.0]),
               rotation=tuple(map(tuple, rotation)), material=material)
    floor_material = (random_material(rng) if textured
                      else flat_material(rng, contrast=0.05 * weak))
    ceiling_material = (random_material(rng, patterns=False) if textured
                        else flat_material(rng, contrast=0.02 * weak))
    shell = [Plane(point=(0.0, float(hi[1]), 0.0), normal=(0.0, -1.0, 0.0),
                   material=floor_material),
             Plane(point=(0.0, float(lo[1]), 0.0), normal=(0.0, 1.0, 0.0),
                   material=ceiling_material)]
    return room, shell


def _panels(rng, room: Box, count: int, *, weak: float | None) -> list[Box]:
    """Thin boxes 2 cm off the room's side and far walls (posters, doors); `weak` as
    in `_room_shell`."""
    panels = []
    half = np.asarray(room.half_size)
    rotation = np.asarray(room.rotation)
    for _ in range(count):
        wall = int(rng.integers(0, 3))  # 0: -x, 1: +x, 2: far wall (+z)
        width, height = rng.uniform([0.2, 0.2], [1.2, 1.5])
        local = np.array([rng.uniform(-1, 1) * (half[0] - 1.5),
                          rng.uniform(-0.4, 0.4) * half[1],
                          rng.uniform(-1, 1) * (half[2] - 1.5)])
        across = 0 if wall < 2 else 2
        local[across] = (-1.0 if wall == 0 else 1.0) * (half[across] - 0.03)
        size = np.array([width, height, width])
        size[across] = 0.01
        material = (random_material(rng) if weak is None
                    else flat_material(rng, contrast=0.05 * weak))
        panels.append(Box(centre=tuple(rotation @ local + np.asarray(room.centre)),
                          half_size=tuple(size), rotation=room.rotation, material=material))
    return panels


def _free_range(shell: list):
    """free_range(direction) of `scatter_objects`: distance from cam0 to the shell."""
    scene = Scene(primitives=tuple(shell))

    def free_range(direction: np.ndarray) -> float:
        distance, _ = nearest_hits(scene, np.zeros(3), direction[None, :])
        return float(distance[0])
    return free_range


def room_scene(rng, camera_centres) -> list:
    """Primitives of a textured room with objects."""
    room, shell = _room_shell(rng, camera_centres, weak=None)
    panels = _panels(rng, room, int(rng.integers(3, 7)), weak=None)
    objects = scatter_objects(rng, int(rng.integers(12, 20)), camera_centres, ranges=(0.5, 9.0),
                              free_range=_free_range([room, *shell]),
                              fits=_inside_box(room, 0.0), material_of=random_material)
    return [room, *shell, *panels, *objects]


def lowtex_scene(rng, camera_centres) -> list:
    """Primitives of a room of nearly uniform surfaces and weak objects."""
    room, shell = _room_shell(rng, camera_centres, weak=LOWTEX_LEVEL)
    panels = _panels(rng, room, 2, weak=LOWTEX_LEVEL)
    objects = scatter_objects(rng, int(rng.integers(4, 8)), camera_centres, ranges=(0.6, 8.0),
                              free_range=_free_range([room, *shell]),
                              fits=_inside_box(room, 0.0),
                              material_of=lambda r: flat_material(r, contrast=0.3))
    return [room, *shell, *panels, *objects]


def _on_ground(ground_y: float):
    def fits(primitive) -> bool:
        centre, radius = primitive.bounding_sphere()
        return centre[1] + radius < ground_y
    return fits


def _buildings_and_trees(rng, ground_y: float, camera_centres) -> list:
    """Large boxes (buildings) and trunk + crown trees standing on the ground."""
    items = []
    for _ in range(int(rng.integers(3, 7))):
        heading = rng.uniform(-1.4, 1.4)
        distance = rng.uniform(9.0, 20.0)
        half = np.array([rng.uniform(1.5, 5.0), rng.uniform(2.5, 8.0), rng.uniform(1.5, 5.0)])
        centre = np.array([distance * math.sin(heading), ground_y - half[1],
                           distance * math.cos(heading)])
        items.append(Box(centre=tuple(centre), half_size=tuple(half),
                         rotation=rotation_from_euler(0.0, rng.uniform(-0.6, 0.6), 0.0),
                         material=random_material(rng)))
    for _ in range(int(rng.integers(2, 6))):
        heading = rng.uniform(-1.5, 1.5)
        distance = log_uniform(rng, 2.5, 18.0)
        base = np.array([distance * math.sin(heading), ground_y, distance * math.cos(heading)])
        height = rng.uniform(1.5, 3.5)
        trunk = Cylinder(centre=tuple(base - [0, height / 2, 0]), axis=(0, 1, 0),
                         radius=rng.uniform(0.08, 0.25), half_length=height / 2,
                         material=random_material(rng, patterns=False))
        crown = Sphere(centre=tuple(base - [0, height + 0.8, 0]), radius=rng.uniform(0.8, 1.8),
                       material=random_material(rng))
        items += [p for p in (trunk, crown) if clear_of_cameras(p, camera_centres)]
    return items


def outdoor_scene(rng, camera_centres) -> list:
    """Primitives of an open scene: ground disc, buildings, trees, poles, objects."""
    ground_y = float(camera_centres[:, 1].max()) + rng.uniform(1.0, 1.8)
    ground = Plane(point=(0.0, ground_y, 0.0), normal=(0.0, -1.0, 0.0), radius=60.0,
                   material=random_material(rng))
    items = _buildings_and_trees(rng, ground_y, camera_centres)
    poles = [Cylinder(centre=(float(x), ground_y - 2.5, float(z)), axis=(0, 1, 0),
                      radius=float(rng.uniform(0.02, 0.07)), half_length=2.5,
                      material=random_material(rng))
             for x, z in rng.uniform([-6, 1.5], [6, 15], size=(int(rng.integers(2, 6)), 2))]
    poles = [p for p in poles if clear_of_cameras(p, camera_centres)]
    objects = scatter_objects(rng, int(rng.integers(8, 14)), camera_centres, ranges=(0.5, 20.0),
                              free_range=_free_range([ground]), fits=_on_ground(ground_y),
                              material_of=random_material)
    return [ground, *items, *poles, *objects]


def periodic_material(rng, *, period: float) -> Material:
    """A strongly periodic material of cell or stripe width ``period`` metres:
    checkerboard, tiles (checker with a fine grout-like noise), stripes or shelves
    (stripes along one axis); a third of them with almost no other texture, so that a
    match one period off is as good as the right one."""
    kind = rng.choice(['checker', 'tiles', 'stripes', 'shelves'])
    pure = rng.uniform() < 1.0 / 3.0
    noise = rng.uniform(0.02, 0.06) if pure else rng.uniform(0.25, 0.6)
    axis = {'shelves': (0.0, 1.0, 0.0)}.get(str(kind), tuple(rng.normal(size=3)))
    return Material(colour_a=random_colour(rng, 0.05, 0.35),
                    colour_b=random_colour(rng, 0.6, 0.95),
                    noise_scale=log_uniform(rng, 0.02, 0.3) if kind == 'tiles'
                    else log_uniform(rng, 0.1, 1.0),
                    noise_octaves=int(rng.integers(4, 8)), noise_contrast=float(noise),
                    pattern='checker' if kind in ('checker', 'tiles') else 'stripes',
                    pattern_period=float(period), pattern_axis=axis,
                    pattern_contrast=float(rng.uniform(0.5, 0.85)))


def _near_objects(rng, camera_centres, count: int, fits) -> list:
    """Up to ``count`` boards, boxes and balls whose surfaces lie 1.2 to 4 baselines
    from cam0 (:data:`NEAR_RANGE_BASELINES`) and more than a baseline from cam1, in the
    front 60 degrees; their patterns repeat every 2 to 12 degrees seen from cam0."""
    baseline = float(np.linalg.norm(camera_centres[1] - camera_centres[0]))
    low, high = NEAR_RANGE_BASELINES
    items = []
    for _ in range(count):
        yaw, pitch = rng.uniform(-1.0, 1.0), rng.uniform(-0.8, 0.8)
        direction = np.array([math.sin(yaw) * math.cos(pitch), math.sin(pitch),
                              math.cos(yaw) * math.cos(pitch)])
        surface = log_uniform(rng, low * baseline * 1.02, high * baseline)
        size = surface * rng.uniform(0.3, 0.8)
        period = surface * math.radians(rng.uniform(2.0, 12.0))
        material = (periodic_material(rng, period=period) if rng.uniform() < 0.8
                    else random_material(rng))
        shape = rng.choice(['board', 'board', 'box', 'ball'])
        angles = rng.uniform(-0.5, 0.5, size=3)
        if shape == 'board':  # a thin panel roughly facing the rig
            half = (size, size * rng.uniform(0.5, 1.0), 0.01)
            turn = np.asarray(rotation_from_euler(pitch * -1.0 + angles[0], yaw + angles[1],
                                                  angles[2]))
            item = Box(centre=tuple(direction * (surface + 0.01)), half_size=half,
                       rotation=tuple(map(tuple, turn)), material=material)
        elif shape == 'box':
            half = tuple(size * rng.uniform(0.3, 0.6, size=3))
            item = Box(centre=tuple(direction * (surface + float(np.linalg.norm(half)))),
                       half_size=half, rotation=rotation_from_euler(*angles),
                       material=material)
        else:
            radius = size * 0.6
            item = Sphere(centre=tuple(direction * (surface + radius)), radius=radius,
                          material=material)
        gaps = [_distance(item, centre) for centre in camera_centres]
        if gaps[0] >= low * baseline and gaps[1] >= baseline and fits(item):
            items.append(item)
    return items


def _distance(item, point: np.ndarray) -> float:
    """Metres from ``point`` to the nearest point of a Box or Sphere ``item``."""
    offset = np.asarray(point, float) - np.asarray(item.centre)
    if isinstance(item, Sphere):
        return float(np.linalg.norm(offset) - item.radius)
    local = np.abs(offset @ np.asarray(item.rotation)) - np.asarray(item.half_size)
    return float(np.linalg.norm(np.maximum(local, 0.0)))


def near_scene(rng, camera_centres) -> list:
    """Primitives of a textured room with periodic objects close to the rig."""
    room, shell = _room_shell(rng, camera_centres, weak=None)
    panels = _panels(rng, room, int(rng.integers(2, 5)), weak=None)
    near = _near_objects(rng, camera_centres, int(rng.integers(14, 22)), _inside_box(room, 0.0))
    return [room, *shell, *panels, *near]


_BUILDERS = {'room': room_scene, 'outdoor': outdoor_scene, 'lowtex': lowtex_scene,
             'near': near_scene}


def make_scene(kind: str, seed: int, *, camera_centres) -> Scene:
    """A scene preset of `kind` (one of SCENE_KINDS) drawn from integer `seed`.

    camera_centres: (2, 3) metres, cam0 (the origin) and cam1 (rig.cam1_centre),
    kept clear of every surface. Same arguments => identical scene.
    """
    if kind not in _BUILDERS:
        raise ValueError(f'kind: expected one of {SCENE_KINDS}, got {kind!r}')
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f'seed: expected a non-negative integer, got {seed!r}')
    centres = np.asarray(camera_centres, dtype=np.float64)
    if centres.shape != (2, 3) or not np.all(np.isfinite(centres)):
        raise ValueError(f'camera_centres: expected (2, 3) finite metres, got {centres.shape}')
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), SCENE_KINDS.index(kind)]))
    sky = Sky(zenith=(0.3, 0.5, 0.85), horizon=(0.8, 0.85, 0.92),
              cloud_contrast=float(rng.uniform(0.2, 0.5))) if kind == 'outdoor' else None
    return Scene(primitives=tuple(_BUILDERS[kind](rng, centres)), sky=sky, kind=kind,
                 seed=int(seed))
