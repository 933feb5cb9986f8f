"""Rendered images agree with the geometric ground truth; photometric model;
sub-pixel sampling; 360 cameras."""
import math

import cv2
import numpy as np
import pytest

from sphstereo_ros.geometry.camera_models import CameraParams
from sphstereo_ros.geometry.erp import ErpGrid, build_maps, remap
from sphstereo_ros.geometry.rig import Rig, make_rig, rotation_from_euler_deg
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.primitives import Box, Cylinder, Material, Sphere
from sphstereo_ros.synthetic.render import (Photometric, render_camera, render_linear, render_pair,
                                            sample_offsets)
from sphstereo_ros.synthetic.scenes import make_scene
from sphstereo_ros.synthetic.tracer import Scene

MISALIGNMENT = (1.0, -2.0, 1.5)
SMOOTH = Material(colour_a=(0.1, 0.15, 0.1), colour_b=(0.9, 0.85, 0.9), noise_scale=0.8)


def smooth_scene():
    """A room with noise-only surfaces: no sharp texture edges, few depth edges."""
    return Scene(primitives=(Box(centre=(0.0, 0.3, 3.0), half_size=(4.0, 2.0, 6.0),
                                 material=SMOOTH),
                             Sphere(centre=(0.6, 0.4, 1.6), radius=0.45, material=SMOOTH),
                             Cylinder(centre=(-1.2, 0.0, 3.0), axis=(0, 1, 0), radius=0.5,
                                      half_length=1.5, material=SMOOTH)))


def erp_grey(image, maps, cam):
    return cv2.cvtColor(remap(image, maps, cam), cv2.COLOR_RGB2GRAY).astype(np.float32)


def warp_along_disparity(erp1, disparity, axis):
    """cam1's ERP sampled at cam0's pixel minus the disparity along the disparity axis."""
    v, u = np.mgrid[0:erp1.shape[0], 0:erp1.shape[1]].astype(np.float32)
    d = np.nan_to_num(disparity).astype(np.float32)
    map_x, map_y = (u - d, v) if axis == 0 else (u, v - d)
    return cv2.remap(erp1, map_x, map_y, cv2.INTER_LINEAR)


def comparison_mask(gt, maps, erp0):
    """Valid, non-occluded pixels 2 px from any invalid one, with < 0.5 px of
    disparity change in their 5x5 neighbourhood (no depth edge) and texture."""
    kernel = np.ones((5, 5), np.uint8)
    disparity = np.where(gt.in_fov, gt.disparity, 0.0).astype(np.float32)
    flat_depth = (cv2.dilate(disparity, kernel) - cv2.erode(disparity, kernel)) < 0.5
    inner = cv2.erode((gt.valid & maps.valid).astype(np.uint8), kernel).astype(bool)
    gradient = np.hypot(cv2.Sobel(erp0, cv2.CV_32F, 1, 0), cv2.Sobel(erp0, cv2.CV_32F, 0, 1))
    return inner & flat_depth & (gradient > 8.0)


def agreement(scene, rig, shifts=(0.0,)):
    """Per disparity shift (pixels added to the GT), (mean, p95) of |warped cam1
    ERP - cam0 ERP| in grey levels over `comparison_mask`; and the pixel count."""
    image0, image1 = render_pair(scene, rig)
    gt = compute_ground_truth(scene, rig)
    maps = build_maps(rig)
    erp0, erp1 = erp_grey(image0, maps, 0), erp_grey(image1, maps, 1)
    mask = comparison_mask(gt, maps, erp0)
    errors = [np.abs(warp_along_disparity(erp1, gt.disparity + shift, rig.erp.disparity_axis)
                     - erp0)[mask] for shift in shifts]
    return [(float(e.mean()), float(np.percentile(e, 95))) for e in errors], int(mask.sum())


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_smooth_scene_images_match_ground_truth_closely(orientation):
    rig = make_rig(orientation=orientation, fisheye_size=256, erp_size=(160, 160),
                   misalignment_deg=MISALIGNMENT)
    ((mean, p95), (shifted_mean, _)), count = agreement(smooth_scene(), rig, (0.0, 0.25))
    assert count > 10000
    # Measured (mean, p95): left_right (1.11, 3.49), top_bottom (1.16, 3.95).
    assert mean < 1.35 and p95 < 4.6
    # The comparison notices a quarter-pixel disparity error (measured 2.7 x).
    assert shifted_mean > 2.0 * mean


# (mean, p95) grey levels. Measured for seed 7 (left_right / top_bottom):
# room (1.30, 5.2) / (1.54, 6.1); outdoor (1.79, 7.8) / (1.47, 6.0);
# lowtex (2.34, 10.6) / (1.47, 7.9): its weak noise leaves the shading steps at
# creases and panel edges as the strongest texture, which resampling aliases most.
PRESET_BOUNDS = {'room': (1.85, 7.2), 'outdoor': (2.1, 9.2), 'lowtex': (3.3, 15.8)}


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
@pytest.mark.parametrize('kind', ['room', 'outdoor', 'lowtex'])
def test_preset_images_match_ground_truth(orientation, kind):
    rig = make_rig(orientation=orientation, fisheye_size=256, erp_size=(128, 128),
                   misalignment_deg=MISALIGNMENT)
    scene = make_scene(kind, 7, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    ((mean, p95),), count = agreement(scene, rig)
    assert count > 500
    bound_mean, bound_p95 = PRESET_BOUNDS[kind]
    assert mean < bound_mean and p95 < bound_p95


def test_360_cameras_render_and_agree():
    camera = CameraParams(model='equirectangular', width=320, height=160)
    grid = ErpGrid(orientation='left_right', width=160, height=160,
                   beta_range=(-math.pi, math.pi))
    rotation = rotation_from_euler_deg(*MISALIGNMENT)
    rig = Rig(orientation='left_right', rotation=rotation,
              translation=-rotation @ np.array([0.25, 0.0, 0.0]), cam0=camera, cam1=camera,
              erp=grid)
    ((mean, p95), (shifted_mean, _)), count = agreement(smooth_scene(), rig, (0.0, 0.25))
    assert count > 10000
    assert mean < 0.95 and p95 < 2.9  # measured (0.78, 2.38)
    assert shifted_mean > 2.0 * mean
    # Every ray of a 360 camera sees the room: no black pixels.
    assert render_camera(smooth_scene(), rig, 0).max(axis=-1).min() > 0


def test_sub_pixel_offsets_are_fixed_and_centred():
    np.testing.assert_array_equal(sample_offsets(2), [[-0.25, -0.25], [0.25, -0.25],
                                                      [-0.25, 0.25], [0.25, 0.25]])
    three = sample_offsets(3)
    assert three.shape == (9, 2) and np.allclose(three.mean(axis=0), 0.0)
    assert np.abs(three).max() == pytest.approx(1.0 / 3.0)
    with pytest.raises(ValueError, match='supersampling'):
        sample_offsets(0)


def test_outside_the_lens_is_black_inside_is_lit():
    rig = make_rig(fisheye_size=96, erp_size=(64, 64))
    image = render_camera(smooth_scene(), rig, 1)
    assert image.dtype == np.uint8 and image.shape == (96, 96, 3)
    assert not image[:6, :6].any() and not image[-6:, -6:].any()
    assert image[30:66, 30:66].min() > 0


def test_photometric_gain_offset_and_seeded_noise():
    rig = make_rig(fisheye_size=128, erp_size=(64, 64))
    scene = smooth_scene()
    plain = render_camera(scene, rig, 0).astype(float)
    lit = plain > 0
    brighter = render_camera(scene, rig, 0, photometric=Photometric(gain=1.2, offset=-10.0))
    unclipped = lit & (1.2 * plain - 10.0 > 1.0) & (1.2 * plain - 10.0 < 254.0)
    # Rounding twice (the plain image, then the affine one) costs at most 0.5 * 1.2 + 0.5.
    assert np.abs(brighter - (1.2 * plain - 10.0))[unclipped].max() <= 1.1
    noisy = Photometric(noise_sigma=4.0)
    first = render_camera(scene, rig, 0, photometric=noisy, rng=np.random.default_rng(5))
    again = render_camera(scene, rig, 0, photometric=noisy, rng=np.random.default_rng(5))
    other = render_camera(scene, rig, 0, photometric=noisy, rng=np.random.default_rng(6))
    np.testing.assert_array_equal(first, again)
    assert np.any(first != other)
    residual = (first - plain)[lit & (plain > 20) & (plain < 235)]
    assert abs(residual.std() - 4.0) < 0.3 and abs(residual.mean()) < 0.2
    linear = render_linear(scene, rig, 0)
    assert linear.dtype == np.float64 and 0.0 <= linear.min() and linear.max() <= 1.0
    with pytest.raises(ValueError, match='rng'):
        render_camera(scene, rig, 0, photometric=noisy)
    with pytest.raises(ValueError, match='gain'):
        Photometric(gain=0.0)
