"""Baseline-aligned rectification: epipolar lines become ERP rows / columns for a
misaligned rig, disparity is positive and gives back the range (docs/conventions.md)."""
import math

import numpy as np
import pytest

from sphstereo_ros.geometry.camera_models import unproject
from sphstereo_ros.geometry.erp import ErpGrid, build_maps
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.geometry.triangulation import (max_disparity_px, points_in_cam0,
                                                  range_from_angles, range_from_disparity)

ORIENTATIONS = ['left_right', 'top_bottom']


def misaligned_rig(orientation, **kwargs):
    """5 degrees of misalignment about each axis and a baseline tilted 3 degrees."""
    options = dict(orientation=orientation, baseline=0.3, fisheye_size=200, fov_deg=200.0,
                   erp_size=(160, 120), misalignment_deg=(5.0, 5.0, 5.0), baseline_tilt_deg=3.0)
    options.update(kwargs)
    return make_rig(**options)


def scene_points(rng, n=3000):
    """Points in front of cam0 (within 80 deg of the axis), 0.5 m to 50 m away."""
    theta = np.radians(rng.uniform(0, 80, n))
    phi = rng.uniform(-math.pi, math.pi, n)
    rays = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    return rays * np.exp(rng.uniform(math.log(0.5), math.log(50.0), (n, 1)))


def erp_pixels(rig, points_cam0):
    """ERP pixels of 3-D points (cam0 coordinates) as seen from cam0 and from cam1."""
    grid = rig.erp
    points_cam1 = points_cam0 @ rig.rotation.T + rig.translation
    rect0 = points_cam0 @ rig.R_rect0.T
    rect1 = points_cam1 @ rig.R_rect1.T
    return [grid.pixels_of_angles(*grid.angles_of_rays(r)) for r in (rect0, rect1)]


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_epipolar_lines_are_erp_rows_or_columns(orientation):
    rig = misaligned_rig(orientation)
    assert not np.allclose(rig.R_rect1, np.eye(3), atol=0.05), 'the rig must be misaligned'
    pix0, pix1 = erp_pixels(rig, scene_points(np.random.default_rng(0)))
    across = 1 - rig.erp.disparity_axis
    assert np.abs(pix0[:, across] - pix1[:, across]).max() < 1e-6


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_without_rectification_epipolar_lines_are_not_straight(orientation):
    """The same points without the rect rotations are off by pixels: the test has teeth."""
    rig = misaligned_rig(orientation)
    points = scene_points(np.random.default_rng(1))
    grid = rig.erp
    naive = [grid.pixels_of_angles(*grid.angles_of_rays(p))
             for p in (points, points @ rig.rotation.T + rig.translation)]
    assert np.abs(naive[0][:, 1 - grid.disparity_axis] - naive[1][:, 1 - grid.disparity_axis]).max() > 1.0


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_disparity_is_positive_and_gives_back_the_range(orientation):
    rig = misaligned_rig(orientation)
    points = scene_points(np.random.default_rng(2))
    pix0, pix1 = erp_pixels(rig, points)
    axis = rig.erp.disparity_axis
    disparity = pix0[:, axis] - pix1[:, axis]  # d = (alpha0 - alpha1) * f_alpha
    assert (disparity > 0).all()
    alpha0 = rig.erp.angles_of_rays(points @ rig.R_rect0.T)[0]
    rng = range_from_angles(alpha0, disparity / rig.erp.f_alpha, rig.baseline)
    np.testing.assert_allclose(rng, np.linalg.norm(points, axis=1), rtol=1e-9)


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_disparity_shrinks_to_zero_at_infinity(orientation):
    rig = misaligned_rig(orientation)
    direction = np.array([0.2, -0.1, 1.0]) / np.linalg.norm([0.2, -0.1, 1.0])
    far = [np.subtract(*[p[0, rig.erp.disparity_axis] for p in erp_pixels(rig, direction[None] * r)])
           for r in (1.0, 10.0, 1e6)]
    assert far[0] > far[1] > far[2] > 0 and far[2] < 1e-4


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_float32_range_matches_the_float64_law_of_sines(orientation):
    """range_from_disparity computes in float32 with per-row/column tables; it must agree
    with the float64 formula from a thousandth of a pixel to a point next to the lens."""
    grid = ErpGrid(orientation, 96, 80)
    alpha0, _ = grid.angle_maps()
    disparity = np.geomspace(1e-3, 60.0, grid.width * grid.height).reshape(
        grid.height, grid.width)
    disparity = disparity.T.copy().reshape(grid.height, grid.width)  # all sizes everywhere
    expected = range_from_angles(alpha0, disparity / grid.f_alpha, 0.3)
    got = range_from_disparity(disparity.astype(np.float32), grid, 0.3)
    positive = expected > 0
    assert positive.mean() > 0.9
    np.testing.assert_allclose(got[positive], expected[positive], rtol=2e-5)
    assert np.isnan(got[~positive]).all()


def test_range_of_a_disparity_next_to_half_a_turn_is_invalid():
    """A disparity a few float32 steps below pi * f_alpha (a point behind cam1) has no
    range, also on a cropped grid whose pi * f_alpha is not a whole number of pixels;
    ranges given as lists work like tuples."""
    for alpha_range in ([-1.2, 1.3], (-math.pi / 2, math.pi / 2), [-0.7, 0.9]):
        grid = ErpGrid('left_right', 40, 8, alpha_range=alpha_range)
        limit = np.float32(math.pi * grid.f_alpha)
        below = [limit]
        for _ in range(6):
            below.append(np.nextafter(below[-1], np.float32(0)))
        disparity = np.full((8, 40), np.float32(5.0))
        disparity[:7, :] = np.array(below, np.float32)[:, None]
        rng = range_from_disparity(disparity, grid, 0.25)
        assert np.isnan(rng[:7]).all(), alpha_range
        assert np.isfinite(rng[7]).any()


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_range_map_and_points_on_the_grid(orientation):
    rig = misaligned_rig(orientation)
    grid = rig.erp
    rays = grid.rays_in_rect()
    true_range = 2.0 + rays[..., 2]  # any smooth positive range field, metres
    points_rect = true_range[..., None] * rays
    c1_rect = rig.R_rect0 @ rig.cam1_centre
    alpha1 = grid.angles_of_rays(points_rect - c1_rect)[0]
    alpha0 = grid.angles_of_rays(rays)[0]
    disparity = (alpha0 - alpha1) * grid.f_alpha
    disparity[0, :5] = np.nan
    disparity[1, :5] = -1.0
    disparity[2, :5] = 0.0
    rng = range_from_disparity(disparity, grid, rig.baseline)
    assert rng.dtype == np.float32 and np.isnan(rng[:3, :5]).all()
    np.testing.assert_allclose(rng[3:], true_range[3:], rtol=1e-6)
    pts = points_in_cam0(rng, grid, rig.R_rect0)
    np.testing.assert_allclose(pts[3:], (points_rect @ rig.R_rect0)[3:], rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match='disparity_px: expected shape'):
        range_from_disparity(disparity[:-1], grid, rig.baseline)


def test_max_disparity_bounds_every_point_beyond_the_minimum_range():
    rig = misaligned_rig('top_bottom')
    points = scene_points(np.random.default_rng(3))
    points = points[np.linalg.norm(points, axis=1) >= 1.0]
    pix0, pix1 = erp_pixels(rig, points)
    disparity = pix0[:, 1] - pix1[:, 1]
    bound = max_disparity_px(rig.erp, rig.baseline, 1.0)
    assert disparity.max() <= bound and disparity.max() > 0.8 * bound


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_maps_point_each_erp_pixel_at_its_own_ray(orientation):
    """Unprojecting map0/map1 and rotating into the rect frame lands on the ERP pixel."""
    rig = misaligned_rig(orientation)
    maps = build_maps(rig)
    grid = rig.erp
    target = np.stack(np.meshgrid(np.arange(grid.width), np.arange(grid.height)), -1)
    for cam, map_xy, valid, r_rect in ((rig.cam0, maps.map0, maps.valid0, rig.R_rect0),
                                       (rig.cam1, maps.map1, maps.valid1, rig.R_rect1)):
        rays, ok = unproject(map_xy.astype(np.float64), cam)
        assert valid.mean() > 0.9 and ok[valid].all()
        pixels = grid.pixels_of_angles(*grid.angles_of_rays(rays @ r_rect.T))
        # float32 maps: 1e-4 px of a 200 px fisheye is about 2e-4 ERP px.
        assert np.abs(pixels - target)[valid].max() < 2e-3


def test_pixel_centres_follow_the_remap_convention():
    grid = ErpGrid(orientation='left_right', width=4, height=2)
    np.testing.assert_allclose(np.degrees(grid.alpha_centres()), [-67.5, -22.5, 22.5, 67.5])
    np.testing.assert_allclose(np.degrees(grid.beta_centres()), [-45.0, 45.0])
    np.testing.assert_allclose(grid.pixels_of_angles(-math.pi / 2, 0.0), [-0.5, 0.5])
    assert grid.f_alpha == pytest.approx(4 / math.pi)
    tb = ErpGrid(orientation='top_bottom', width=4, height=2)
    alpha, beta = tb.angle_maps()
    assert alpha.shape == (2, 4) and np.degrees(alpha[0, 0]) == pytest.approx(-45.0)
    assert np.degrees(beta[0, 0]) == pytest.approx(-67.5) and tb.disparity_axis == 1
    assert tb.f_alpha == pytest.approx(2 / math.pi)
    # top_bottom at the defaults is the latitude-longitude panorama: row 0 looks up (-y).
    assert tb.rays_in_rect()[0, 1, 1] < 0


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_ideal_rig_has_identity_rect_rotations(orientation):
    rig = make_rig(orientation=orientation, fisheye_size=64, erp_size=(32, 32))
    np.testing.assert_allclose(rig.R_rect0, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(rig.R_rect1, np.eye(3), atol=1e-15)


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_fast_rays_equal_the_formula(orientation):
    grid = ErpGrid(orientation=orientation, width=37, height=23, alpha_range=(-1.2, 1.4),
                   beta_range=(-2.0, 0.5))
    np.testing.assert_allclose(grid.rays_in_rect(), grid.rays_of_angles(*grid.angle_maps()),
                               atol=1e-15)
    alpha, beta = grid.angles_of_rays(grid.rays_in_rect())
    np.testing.assert_allclose(np.stack([alpha, beta]), np.stack(grid.angle_maps()), atol=1e-12)
