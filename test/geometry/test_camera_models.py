"""Camera models: OpenCV agreement, round trips over the whole field of view,
batch shapes and validity (docs/conventions.md, "Camera models")."""
import math

import cv2
import numpy as np
import pytest

from sphstereo_ros.geometry.camera_models import MODELS, CameraParams, project, unproject

K4 = (0.021, -0.0063, 0.0011, -0.00012)  # a real 195-220 degree lens has terms of this size

#: One example camera per model of the registry (camera_models.MODELS).
EXAMPLES = {
    'equidistant': CameraParams(model='equidistant', width=780, height=760,
                                intrinsics=(190.0, 191.0, 391.3, 378.7), distortion=K4,
                                fov_deg=210.0),
    'double_sphere': CameraParams(model='double_sphere', width=780, height=760,
                                  intrinsics=(150.0, 151.0, 390.0, 380.0),
                                  distortion=(-0.2, 0.58), fov_deg=195.0),
    'unified': CameraParams(model='unified', width=780, height=760,
                            intrinsics=(250.0, 251.0, 390.0, 380.0), distortion=(0.9,),
                            fov_deg=190.0),
    'plumb_bob': CameraParams(model='plumb_bob', width=640, height=480,
                              intrinsics=(300.0, 301.0, 321.5, 238.2),
                              distortion=(-0.28, 0.07, 0.0005, -0.0003, -0.004), fov_deg=80.0),
    'rational_polynomial': CameraParams(
        model='rational_polynomial', width=640, height=480,
        intrinsics=(300.0, 301.0, 321.5, 238.2),
        distortion=(0.42, -0.05, 0.0004, -0.0002, 0.002, 0.71, 0.01, 0.004), fov_deg=80.0),
    'equirectangular': CameraParams(model='equirectangular', width=720, height=360),
}
PINHOLE = [name for name in MODELS if MODELS[name].max_fov_deg <= 180.0]


def test_every_model_has_an_example_and_a_complete_record():
    """The tests below run on every model of the registry: each needs an example here."""
    assert set(EXAMPLES) == set(MODELS)
    for name, model in MODELS.items():
        cam = EXAMPLES[name]
        assert model.name == name and cam.model == name
        assert len(cam.intrinsics) == len(model.intrinsics), name
        assert len(cam.distortion) == len(model.distortion), name
        assert model.equivalent and callable(model.project) and callable(model.unproject)
        with pytest.raises(ValueError, match=f'model {name!r} expects {len(model.distortion)}'):
            CameraParams(model=name, width=cam.width, height=cam.height,
                         intrinsics=cam.intrinsics, distortion=(*cam.distortion, 0.0))


def random_rays(rng, n, max_theta_deg):
    """Unit rays uniform in angle from +z up to max_theta_deg (beyond 90 included)."""
    theta = np.radians(rng.uniform(0, max_theta_deg, n))
    phi = rng.uniform(-math.pi, math.pi, n)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)


def k_matrix(cam):
    fx, fy, cx, cy = cam.intrinsics
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def test_equidistant_matches_cv2_fisheye_projection():
    cam = EXAMPLES['equidistant']
    rays = random_rays(np.random.default_rng(1), 500, 85.0)  # cv2.fisheye: z > 0 only
    points = rays * np.random.default_rng(2).uniform(0.5, 30.0, (500, 1))
    expected, _ = cv2.fisheye.projectPoints(points[:, None, :], np.zeros(3), np.zeros(3),
                                            k_matrix(cam), np.array(K4))
    pixels, valid = project(points, cam)
    assert valid.all()
    np.testing.assert_allclose(pixels, expected[:, 0, :], atol=1e-6, rtol=0)


def test_equidistant_matches_cv2_fisheye_unprojection():
    cam = EXAMPLES['equidistant']
    rays = random_rays(np.random.default_rng(3), 500, 80.0)
    pixels, _ = project(rays, cam)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    normalised = cv2.fisheye.undistortPoints(pixels[:, None, :], k_matrix(cam), np.array(K4),
                                             criteria=criteria)[:, 0, :]
    reference = np.concatenate([normalised, np.ones((500, 1))], axis=1)
    reference /= np.linalg.norm(reference, axis=1, keepdims=True)
    ours, valid = unproject(pixels, cam)
    assert valid.all()
    # atan2 of |a x b| and a . b: arccos loses digits near 0 (sqrt(eps) = 1.5e-8).
    angle = np.arctan2(np.linalg.norm(np.cross(ours, reference), axis=1), np.sum(ours * reference, axis=1))
    assert angle.max() < 1e-9
    np.testing.assert_allclose(ours, rays, atol=1e-12)


@pytest.mark.parametrize('name', PINHOLE)
def test_pinhole_models_match_cv2_project_and_undistort_points(name):
    cam = EXAMPLES[name]
    rays = random_rays(np.random.default_rng(11), 500, 35.0)  # inside the image too
    points = rays * np.random.default_rng(12).uniform(0.5, 30.0, (500, 1))
    distortion = np.array(cam.distortion)
    expected, _ = cv2.projectPoints(points[:, None, :], np.zeros(3), np.zeros(3),
                                    k_matrix(cam), distortion)
    pixels, valid = project(points, cam)
    assert valid.all()
    np.testing.assert_allclose(pixels, expected[:, 0, :], atol=1e-6, rtol=0)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    normalised = cv2.undistortPoints(pixels[:, None, :], k_matrix(cam), distortion,
                                     criteria=criteria)[:, 0, :]
    reference = np.concatenate([normalised, np.ones((500, 1))], axis=1)
    reference /= np.linalg.norm(reference, axis=1, keepdims=True)
    ours, valid = unproject(pixels, cam)
    assert valid.all()
    np.testing.assert_allclose(ours, reference, atol=1e-7)
    np.testing.assert_allclose(ours, rays, atol=1e-10)


@pytest.mark.parametrize('name', PINHOLE)
def test_a_pinhole_model_refuses_a_half_sphere_and_what_lies_behind(name):
    cam = EXAMPLES[name]
    with pytest.raises(ValueError, match=rf"fov_deg: got 180.0, expected less than 180 for "
                                         rf"model '{name}'"):
        CameraParams(model=name, width=cam.width, height=cam.height,
                     intrinsics=cam.intrinsics, distortion=cam.distortion, fov_deg=180.0)
    assert not project(np.array([[0.1, 0.0, -1.0], [0.0, 0.0, 0.0]]), cam)[1].any()


@pytest.mark.parametrize('name', sorted(MODELS))
def test_round_trip_over_whole_field_of_view(name):
    cam = EXAMPLES[name]
    # a hair inside the outermost pixel centres: a pinhole image is lens up to its edges,
    # where a round trip may land 1e-14 px outside
    u, v = np.meshgrid(np.linspace(1e-6, cam.width - 1 - 1e-6, 97),
                       np.linspace(1e-6, cam.height - 1 - 1e-6, 89))
    pixels = np.stack([u, v], -1)
    rays, valid = unproject(pixels, cam)
    assert valid.mean() > 0.4, 'the test grid should mostly cover the lens'
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    back, valid_back = project(rays, cam)
    assert valid_back[valid].all()
    err = np.abs(back - pixels)[valid]
    if MODELS[name].panorama:  # the seam: u = -0.5 and u = width - 0.5 are one column
        err[:, 0] = np.minimum(err[:, 0], np.abs(err[:, 0] - cam.width))
    assert err.max() < 1e-6
    theta = np.degrees(np.arccos(np.clip(rays[..., 2], -1, 1)))[valid]
    if not MODELS[name].panorama and MODELS[name].max_fov_deg > 180.0:
        assert theta.max() > 94.0, 'round trip must include rays beyond 90 degrees'
    elif not MODELS[name].panorama:  # a pinhole model: up to its field of view
        assert theta.max() > cam.fov_deg / 2 - 1.0


@pytest.mark.parametrize('name', sorted(MODELS))
def test_rays_round_trip_beyond_ninety_degrees(name):
    cam = EXAMPLES[name]
    limit = 179.0 if MODELS[name].panorama else cam.fov_deg / 2 - 0.01
    rays = random_rays(np.random.default_rng(4), 2000, limit)
    pixels, valid = project(rays * 3.7, cam)
    assert valid.all()
    back, valid_back = unproject(pixels, cam)
    assert valid_back.all()
    np.testing.assert_allclose(back, rays, atol=1e-9)


@pytest.mark.parametrize('name', sorted(MODELS))
@pytest.mark.parametrize('shape', [(3,), (7, 3), (2, 5, 4, 3)])
def test_batch_shapes(name, shape):
    cam = EXAMPLES[name]
    rays = random_rays(np.random.default_rng(5), int(np.prod(shape[:-1])), 60).reshape(shape)
    pixels, valid = project(rays, cam)
    assert pixels.shape == shape[:-1] + (2,) and valid.shape == shape[:-1]
    assert pixels.dtype == np.float64 and valid.dtype == bool
    back, valid_back = unproject(pixels, cam)
    assert back.shape == shape and valid_back.shape == shape[:-1]
    flat, _ = project(rays.reshape(-1, 3), cam)
    np.testing.assert_array_equal(flat.reshape(pixels.shape), pixels)


@pytest.mark.parametrize('name', [m for m in MODELS if not MODELS[m].panorama])
def test_outside_field_of_view_is_invalid(name):
    cam = EXAMPLES[name]
    half = cam.fov_deg / 2
    inside = random_rays(np.random.default_rng(6), 200, half - 0.5)
    theta = np.radians(np.linspace(half + 0.5, 179.0, 200))
    outside = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], -1)
    assert project(inside, cam)[1].all()
    assert not project(outside, cam)[1].any()
    assert not project(np.zeros((4, 3)), cam)[1].any()
    corners = np.array([[-0.5, -0.5], [cam.width - 0.5, cam.height - 0.5]])
    outside_image = np.array([[-3.0, 10.0], [cam.width + 2.0, 5.0], [5.0, cam.height + 1.0]])
    assert not unproject(outside_image, cam)[1].any()
    rays, valid = unproject(corners, cam)  # the image corners lie outside the lens circle
    assert not valid.any()
    np.testing.assert_array_equal(rays, [[0, 0, 1.0], [0, 0, 1.0]])


def test_image_circle_corners_invalid_and_rays_finite():
    cam = CameraParams(model='equidistant', width=400, height=400,
                       intrinsics=(120.0, 120.0, 199.5, 199.5), distortion=(0, 0, 0, 0),
                       fov_deg=190.0)
    rays, valid = unproject(np.array([[0.0, 0.0], [199.5, 199.5], [399.0, 199.5]]), cam)
    # Corner: theta = 282 px / 120 = 2.35 rad = 135 deg > 95 deg; centre: +z; edge: 95.3 deg.
    np.testing.assert_array_equal(valid, [False, True, False])
    np.testing.assert_allclose(rays[1], [0, 0, 1], atol=1e-15)
    assert np.all(np.isfinite(rays))


def test_double_sphere_unprojection_without_solution_is_invalid():
    cam = CameraParams(model='double_sphere', width=2000, height=2000,
                       intrinsics=(100.0, 100.0, 1000.0, 1000.0), distortion=(0.0, 0.8),
                       fov_deg=360.0)
    # alpha > 0.5: only r^2 <= 1 / (2 alpha - 1) = 1.667 has a solution (r <= 129 px here).
    rays, valid = unproject(np.array([[1000.0 + 120.0, 1000.0], [1000.0 + 140.0, 1000.0]]), cam)
    np.testing.assert_array_equal(valid, [True, False])


def test_equirectangular_axes_and_pixel_centres():
    cam = EXAMPLES['equirectangular']
    w, h = cam.width, cam.height
    rays = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, -1.0, 0.001], [0, 0, -1.0]])
    pixels, valid = project(rays, cam)
    assert valid.all()
    np.testing.assert_allclose(pixels[0], [w / 2 - 0.5, h / 2 - 0.5], atol=1e-9)
    np.testing.assert_allclose(pixels[1], [3 * w / 4 - 0.5, h / 2 - 0.5], atol=1e-9)
    assert abs(pixels[2, 1] - (-0.5)) < 0.2  # straight up: the top edge of row 0
    np.testing.assert_allclose(pixels[3, 0], -0.5, atol=1e-9)  # longitude -180 at the left edge
    centre_ray, _ = unproject(np.array([0.0, 0.0]), cam)
    lon, lat = math.degrees(math.atan2(centre_ray[0], centre_ray[2])), math.degrees(math.asin(-centre_ray[1]))
    np.testing.assert_allclose([lon, lat], [-180 + 180 / w, 90 - 90 / h], atol=1e-9)


@pytest.mark.parametrize('kwargs, match', [
    (dict(model='no_such_model'), r"model: got 'no_such_model'"),
    (dict(distortion=(0.1, 0.2)), r'distortion: got 2 values'),
    (dict(intrinsics=(100.0, 100.0, 50.0)), r'intrinsics: got 3 values'),
    (dict(width=0), r'width: got 0'),
    (dict(fov_deg=0.0), r'fov_deg: got 0.0'),
    (dict(intrinsics=(-1.0, 100.0, 50.0, 50.0)), r'fx, fy'),
    # finite but impossible (a CameraInfo with K garbled): the whole field of view on a
    # pixel, a few pixels of it on the image, a principal point far off the image
    (dict(intrinsics=(1e-9, 1e-9, 49.5, 49.5)), r'fx = 1e-09 px is no focal length of a lens '
                                                r'on a 100 x 100 image: expected 1 \.\. 2500 px'),
    (dict(intrinsics=(1e12, 50.0, 49.5, 49.5)), r'fx = 1e\+12 px is no focal length'),
    (dict(intrinsics=(50.0, 1e12, 49.5, 49.5)), r'fy = 1e\+12 px is no focal length'),
    (dict(intrinsics=(50.0, 50.0, -1e9, 49.5)), r'principal point \(cx, cy\) = \(-1e\+09, '
                                                r'49.5\) lies outside the 100 x 100 image'),
    (dict(intrinsics=(50.0, 50.0, 49.5, 100.5)), r'principal point'),
])
def test_bad_parameters_are_named(kwargs, match):
    base = dict(model='equidistant', width=100, height=100, intrinsics=(50.0, 50.0, 49.5, 49.5),
                distortion=(0.0, 0.0, 0.0, 0.0), fov_deg=180.0)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        CameraParams(**base)


@pytest.mark.parametrize('model, focal, distortion', [
    ('equidistant', 0.59, (0.0, 0.0, 0.0, 0.0)),   # 195 degrees filling the image
    ('equidistant', 0.3, (0.0, 0.0, 0.0, 0.0)),    # a small image circle
    ('double_sphere', 1.45, (-0.2, 0.59)),         # Kalibr's double-sphere example
    ('unified', 2.9, (1.0,)),
])
def test_real_lenses_pass_the_plausibility_check(model, focal, distortion):
    camera = CameraParams(model=model, width=752, height=480, distortion=distortion,
                          intrinsics=(focal * 240, focal * 240, 376.0, 240.0), fov_deg=180.0)
    assert camera.intrinsics[0] == focal * 240


def test_bad_array_shapes_are_rejected():
    with pytest.raises(ValueError, match=r'points_in_camera: expected shape \(\.\.\., 3\)'):
        project(np.zeros((4, 2)), EXAMPLES['unified'])
    with pytest.raises(ValueError, match=r'pixels: expected shape \(\.\.\., 2\)'):
        unproject(np.zeros((4, 3)), EXAMPLES['unified'])


def test_camera_params_compare_by_value_and_hash_whatever_sequences_they_got():
    from sphstereo_ros.geometry.camera_models import CameraParams
    from_yaml = CameraParams(model='equidistant', width=64, height=64,
                             intrinsics=[20, 20, 31.5, 31.5], distortion=[0, 0, 0, 0])
    from_info = CameraParams(model='equidistant', width=64, height=64,
                             intrinsics=(20.0, 20.0, 31.5, 31.5),
                             distortion=(0.0, 0.0, 0.0, 0.0))
    assert from_yaml == from_info and hash(from_yaml) == hash(from_info)
    assert from_yaml.intrinsics == (20.0, 20.0, 31.5, 31.5)
    assert all(type(v) is float for v in from_yaml.intrinsics + from_yaml.distortion)
