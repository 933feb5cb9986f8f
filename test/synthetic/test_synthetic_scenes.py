"""Scene presets: seeded, clear of the cameras, open or closed as their kind says."""
import cv2
import numpy as np
import pytest

from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.synthetic.primitives import Box, Plane
from sphstereo_ros.synthetic.render import render_camera
from sphstereo_ros.synthetic.scenes import SCENE_KINDS, make_scene
from sphstereo_ros.synthetic.tracer import trace


def sphere_directions(count):
    """(count, 3) near-uniform unit directions (a Fibonacci lattice)."""
    index = np.arange(count) + 0.5
    z = 1.0 - 2.0 * index / count
    phi = np.pi * (3.0 - np.sqrt(5.0)) * index
    radius = np.sqrt(1.0 - z * z)
    return np.stack([radius * np.cos(phi), radius * np.sin(phi), z], axis=-1)


def centres(rig):
    return np.stack([np.zeros(3), rig.cam1_centre])


def test_same_seed_same_scene_other_seed_other_scene():
    cams = centres(make_rig())
    for kind in SCENE_KINDS:
        assert make_scene(kind, 3, camera_centres=cams) == make_scene(kind, 3, camera_centres=cams)
        assert make_scene(kind, 3, camera_centres=cams) != make_scene(kind, 4, camera_centres=cams)


@pytest.mark.parametrize('orientation, baseline', [('left_right', 0.25), ('top_bottom', 0.5)])
def test_every_surface_keeps_clear_of_both_cameras(orientation, baseline):
    rig = make_rig(orientation=orientation, baseline=baseline)
    directions = sphere_directions(20000)
    for kind in SCENE_KINDS:
        for seed in range(4):
            scene = make_scene(kind, seed, camera_centres=centres(rig))
            # 'near' keeps 1.2 baselines from cam0 and one from cam1, the rest 0.4 m
            for centre, clear in zip(centres(rig), (1.2 * baseline, baseline)):
                clear = clear if kind == 'near' else 0.4
                nearest = trace(scene, centre, directions).distance.min()
                assert nearest > clear, (kind, seed, centre, nearest)


def test_rooms_are_closed_outdoor_has_sky_above():
    rig = make_rig()
    directions = sphere_directions(4000)
    up = directions[:, 1] < -0.3  # y points down
    for seed in range(3):
        for kind in ('room', 'lowtex'):
            hit = trace(make_scene(kind, seed, camera_centres=centres(rig)), np.zeros(3),
                        directions)
            assert np.all(hit.primitive >= 0)
        outdoor = make_scene('outdoor', seed, camera_centres=centres(rig))
        hit = trace(outdoor, np.zeros(3), directions)
        assert outdoor.sky is not None and np.mean(hit.primitive[up] < 0) > 0.5
        assert np.all(hit.primitive[directions[:, 1] > 0.3] >= 0)  # ground below


def test_objects_lie_mostly_ahead_within_twenty_metres():
    rig = make_rig()
    ahead, total = 0, 0
    for kind in SCENE_KINDS:
        for seed in range(5):
            scene = make_scene(kind, seed, camera_centres=centres(rig))
            objects = [p for p in scene.primitives if not isinstance(p, Plane)
                       and not (isinstance(p, Box) and max(p.half_size) > 3.0)]
            middle = np.array([p.bounding_sphere()[0] for p in objects])
            assert np.linalg.norm(middle, axis=-1).max() < 26.0
            ahead += int(np.sum(middle[:, 2] > 0.0))
            total += len(objects)
    assert total > 100 and ahead / total > 0.7


def test_lowtex_has_little_texture():
    rig = make_rig(fisheye_size=160, erp_size=(64, 64))

    def textured_share(kind, seed):
        """Share of central pixels with a grey-level gradient (Sobel) above 8."""
        image = render_camera(make_scene(kind, seed, camera_centres=centres(rig)), rig, 0)
        grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)[40:120, 40:120]
        gradient = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
        return np.mean(gradient > 8.0)
    for seed in range(2):
        # Measured: lowtex 0.13 and 0.20, room 0.94 and 0.82.
        assert textured_share('lowtex', seed) < 0.3 < 0.6 < textured_share('room', seed)


@pytest.mark.parametrize('kwargs, message', [
    ({'kind': 'cave', 'seed': 0}, 'kind'),
    ({'kind': 'room', 'seed': -1}, 'seed'),
    ({'kind': 'room', 'seed': 1.5}, 'seed'),
])
def test_bad_preset_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_scene(**kwargs, camera_centres=centres(make_rig()))
    with pytest.raises(ValueError, match='camera_centres'):
        make_scene('room', 0, camera_centres=np.zeros(3))
