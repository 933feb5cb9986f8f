"""Ray-primitive intersections against closed-form distances, and the tracer."""
import math

import numpy as np
import pytest

from sphstereo_ros.synthetic.primitives import (Box, Cylinder, Material, Plane, Sphere,
                                                rotation_from_euler)
from sphstereo_ros.synthetic.tracer import CHUNK, Scene, surface_normals, trace

Z = np.array([0.0, 0.0, 1.0])


def hit_distance(primitive, origin, direction):
    hit = trace(Scene(primitives=(primitive,)), np.asarray(origin, float),
                np.asarray(direction, float)[None])
    return float(hit.distance[0])


def test_sphere_front_back_and_miss():
    sphere = Sphere(centre=(0.0, 0.0, 5.0), radius=1.0)
    assert hit_distance(sphere, (0, 0, 0), Z) == pytest.approx(4.0, abs=1e-12)
    assert hit_distance(sphere, (0, 0, 5), Z) == pytest.approx(1.0, abs=1e-12)  # from inside
    assert hit_distance(sphere, (0, 0, 7), Z) == math.inf  # behind the ray
    assert hit_distance(sphere, (1.001, 0, 0), Z) == math.inf  # passes beside it
    # An oblique chord: offset 0.6 from the centre line -> t = 5 - sqrt(1 - 0.36).
    assert hit_distance(sphere, (0.6, 0, 0), Z) == pytest.approx(5.0 - 0.8, abs=1e-12)


def test_axis_aligned_and_rotated_box():
    box = Box(centre=(0.0, 0.0, 4.0), half_size=(1.0, 1.0, 0.5))
    assert hit_distance(box, (0, 0, 0), Z) == pytest.approx(3.5, abs=1e-12)
    assert hit_distance(box, (0.5, -0.9, 0), Z) == pytest.approx(3.5, abs=1e-12)
    assert hit_distance(box, (1.2, 0, 0), Z) == math.inf
    # Turned 45 degrees about y, a ray along z meets the vertical edge first,
    # half a face diagonal (sqrt(2) for a 2 m cube) in front of the centre.
    turned = Box(centre=(0.0, 0.0, 4.0), half_size=(1.0, 1.0, 1.0),
                 rotation=rotation_from_euler(0.0, math.pi / 4, 0.0))
    assert hit_distance(turned, (0, 0, 0), Z) == pytest.approx(4.0 - math.sqrt(2.0), abs=1e-12)
    # Seen from inside, a box is a room: the ray meets the wall it leaves by.
    room = Box(centre=(0.0, 0.0, 1.0), half_size=(3.0, 2.0, 4.0))
    assert hit_distance(room, (0, 0, 0), Z) == pytest.approx(5.0, abs=1e-12)
    assert hit_distance(room, (0, 0, 0), (1.0, 0, 0)) == pytest.approx(3.0, abs=1e-12)
    assert hit_distance(room, (0, 0, 0), (0, 0, -1.0)) == pytest.approx(3.0, abs=1e-12)


def test_capped_cylinder_side_cap_and_miss():
    upright = Cylinder(centre=(0.0, 0.0, 5.0), axis=(0, 1, 0), radius=0.5, half_length=1.0)
    assert hit_distance(upright, (0, 0, 0), Z) == pytest.approx(4.5, abs=1e-12)
    # Above the top cap (y = -1 is up in the optical frame) the ray misses.
    assert hit_distance(upright, (0, -1.01, 0), Z) == math.inf
    # Down the axis: the cap at y = -1 from above, at distance 2 from y = -3.
    assert hit_distance(upright, (0, -3, 5), (0, 1, 0)) == pytest.approx(2.0, abs=1e-12)
    # A slanted ray through the cap rim region: enters the cap plane inside the rim.
    direction = np.array([0.0, 1.0, 0.2]) / math.hypot(1.0, 0.2)
    t_cap = 2.0 * math.hypot(1.0, 0.2)
    assert hit_distance(upright, (0, -3, 4.7), direction) == pytest.approx(t_cap, abs=1e-12)
    # Along z through a tilted cylinder (axis in the x-z plane at 30 deg from x).
    tilted = Cylinder(centre=(0.0, 0.0, 5.0), axis=(math.cos(0.5), 0, math.sin(0.5)),
                      radius=0.4, half_length=3.0)
    expected = 5.0 - 0.4 / math.cos(0.5)  # the side is 0.4 / cos(angle) from the centre along z
    assert hit_distance(tilted, (0, 0, 0), Z) == pytest.approx(expected, abs=1e-12)


def test_plane_and_disc():
    ground = Plane(point=(0.0, 1.5, 0.0), normal=(0.0, -1.0, 0.0))
    down = np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)
    assert hit_distance(ground, (0, 0, 0), down) == pytest.approx(1.5 * math.sqrt(2), abs=1e-12)
    assert hit_distance(ground, (0, 0, 0), (0, -1.0, 1.0)) == math.inf  # upwards
    assert hit_distance(ground, (0, 0, 0), Z) == math.inf  # parallel
    disc = Plane(point=(0.0, 1.5, 0.0), normal=(0.0, -1.0, 0.0), radius=1.0)
    assert hit_distance(disc, (0, 0, 0), down) == math.inf  # lands 1.5 m out
    assert hit_distance(disc, (0, 0, 0), (0, 1.0, 0.5)) == pytest.approx(
        1.5 * math.hypot(1.0, 0.5), abs=1e-12)


def test_nearest_of_several_and_ray_starting_on_a_surface():
    scene = Scene(primitives=(Sphere(centre=(0, 2.0, 10.0), radius=1.0),
                              Box(centre=(0, 0, 4.0), half_size=(0.5, 0.5, 0.5)),
                              Plane(point=(0, 0, 20.0), normal=(0, 0, 1.0))))
    hit = trace(scene, np.zeros(3), np.array([Z, [0, 0.2, 1.0], [0, 0, -1.0]]))
    assert hit.primitive.tolist() == [1, 0, -1]
    assert hit.distance[0] == pytest.approx(3.5)
    assert np.isinf(hit.distance[2]) and np.all(np.isnan(hit.point[2]))
    # From a point on the box's far face outwards, the box itself is not hit again.
    again = trace(scene, np.array([0, 0, 4.5]), Z[None])
    assert again.primitive[0] == 2 and again.distance[0] == pytest.approx(15.5)


def test_hits_lie_on_surfaces_with_nothing_nearer():
    """Random rays: the hit point satisfies the surface equation and the segment
    before it is free of the primitive (an independent check of nearest hits)."""
    rng = np.random.default_rng(3)
    sphere = Sphere(centre=(0.3, -0.2, 4.0), radius=1.3)
    box = Box(centre=(-0.5, 0.4, 6.0), half_size=(1.0, 0.7, 1.5),
              rotation=rotation_from_euler(0.3, -0.8, 0.5))
    dirs = rng.normal(size=(4000, 3)) * [0.3, 0.3, 1.0] + [0, 0, 1.0]
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    for primitive, inside in ((sphere, lambda p: np.linalg.norm(p - sphere.centre, axis=-1)
                               < sphere.radius),
                              (box, lambda p: np.all(np.abs((p - box.centre) @ np.array(
                                  box.rotation)) < box.half_size, axis=-1))):
        hit = trace(Scene(primitives=(primitive,)), np.zeros(3), dirs)
        rows = np.isfinite(hit.distance)
        assert 200 < rows.sum() < 3800
        fractions = np.linspace(0.0, 0.999, 50)[:, None, None]
        before = fractions * hit.point[rows][None]
        assert not inside(before).any()
        # Just past the surface the ray is inside the solid.
        assert inside(hit.point[rows] + 1e-6 * dirs[rows]).all()
        if primitive is sphere:
            radius = np.linalg.norm(hit.point[rows] - sphere.centre, axis=-1)
            assert np.abs(radius - sphere.radius).max() < 1e-12


def test_chunked_and_per_ray_origins_agree():
    rng = np.random.default_rng(1)
    scene = Scene(primitives=(Sphere(centre=(0, 0, 3.0), radius=1.0),
                              Cylinder(centre=(1, 0, 4.0), axis=(0, 1, 1), radius=0.3,
                                       half_length=1.0),
                              Box(centre=(0, 0, 0), half_size=(5, 5, 5))))
    dirs = rng.normal(size=(7 * (CHUNK // 7 + 100), 3))  # more than one chunk
    origin = np.array([0.1, -0.2, 0.05])
    shared = trace(scene, origin, dirs.reshape(-1, 7, 3))
    per_ray = trace(scene, np.broadcast_to(origin, dirs.shape).copy(), dirs)
    assert shared.distance.shape == (len(dirs) // 7, 7)
    np.testing.assert_allclose(shared.distance.ravel(), per_ray.distance, rtol=1e-12)
    np.testing.assert_array_equal(shared.primitive.ravel(), per_ray.primitive)


def test_normals_are_unit_and_outward():
    scene = Scene(primitives=(Sphere(centre=(0, 0, 3.0), radius=1.0),
                              Box(centre=(0, 2, 3.0), half_size=(1, 0.5, 1),
                                  rotation=rotation_from_euler(0.2, 0.3, 0.1)),
                              Cylinder(centre=(0, -2, 3.0), axis=(0, 1, 0.3), radius=0.5,
                                       half_length=0.6)))
    rng = np.random.default_rng(2)
    dirs = rng.normal(size=(5000, 3)) * [0.6, 1.0, 0.3] + [0, 0, 1.0]
    hit = trace(scene, np.zeros(3), dirs)
    rows = hit.primitive >= 0
    normals = surface_normals(scene, hit.primitive[rows], hit.point[rows])
    np.testing.assert_allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-9)
    # Seen from outside, every hit surface faces the camera.
    unit = dirs[rows] / np.linalg.norm(dirs[rows], axis=-1, keepdims=True)
    assert np.all(np.einsum('ni,ni->n', normals, unit) < 1e-9)
    assert set(np.unique(hit.primitive[rows])) == {0, 1, 2}


@pytest.mark.parametrize('make, message', [
    (lambda: Sphere(centre=(0, 0, 1), radius=-1.0), 'radius'),
    (lambda: Box(centre=(0, 0, 1), half_size=(1, 0, 1)), 'half_size'),
    (lambda: Box(centre=(0, 0, 1), half_size=(1, 1, 1), rotation=((2, 0, 0), (0, 1, 0),
                                                                   (0, 0, 1))), 'rotation'),
    (lambda: Cylinder(centre=(0, 0, 1), axis=(0, 0, 0), radius=1, half_length=1), 'axis'),
    (lambda: Plane(point=(0, 0, 1), normal=(0, 1)), 'normal'),
    (lambda: Material(pattern='dots'), 'pattern'),
    (lambda: Material(colour_a=(0, 2, 0)), 'colour_a'),
    (lambda: trace(Scene(primitives=()), np.zeros(3), np.zeros((4, 2))), 'dirs'),
    (lambda: trace(Scene(primitives=()), np.zeros((2, 3)), np.ones((4, 3))), 'origins'),
])
def test_bad_input_names_the_argument(make, message):
    with pytest.raises(ValueError, match=message):
        make()
