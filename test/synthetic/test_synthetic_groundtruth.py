"""Ground truth from geometry: disparity, range, sky, occlusion and field of view
(docs/conventions.md, "ERP grid" and "Disparity and range")."""
import math

import numpy as np
import pytest

from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.geometry.triangulation import range_from_disparity
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.primitives import Material, Plane, Sphere
from sphstereo_ros.synthetic.scenes import make_scene
from sphstereo_ros.synthetic.tracer import Scene, trace

MISALIGNMENT = (1.5, -2.0, 2.5)


def centres(rig):
    return np.stack([np.zeros(3), rig.cam1_centre])


def rect_ray(orientation, alpha, beta):
    """Unit rect ray of baseline angle alpha and epipolar angle beta (docs/conventions.md)."""
    ca = np.cos(alpha)
    if orientation == 'left_right':
        return np.stack([np.sin(alpha), ca * np.sin(beta), ca * np.cos(beta)], axis=-1)
    return np.stack([ca * np.sin(beta), np.sin(alpha), ca * np.cos(beta)], axis=-1)


def rect_angles(orientation, rays):
    """(alpha, beta) of rect rays, written from docs/conventions.md's definitions."""
    unit = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    x, y, z = np.moveaxis(unit, -1, 0)
    if orientation == 'left_right':
        return np.arcsin(np.clip(x, -1, 1)), np.arctan2(y, z)
    return np.arcsin(np.clip(y, -1, 1)), np.arctan2(x, z)


def pixel_of(grid, alpha, beta):
    """Continuous (alpha index, beta index) of angles: (a - a_min) / delta - 0.5."""
    return ((alpha - grid.alpha_range[0]) / grid.delta_alpha - 0.5,
            (beta - grid.beta_range[0]) / grid.delta_beta - 0.5)


@pytest.mark.parametrize('orientation, kind', [('left_right', 'room'),
                                               ('top_bottom', 'outdoor')])
def test_disparity_leads_cam1_to_the_same_point(orientation, kind):
    rig = make_rig(orientation=orientation, fisheye_size=160, erp_size=(128, 112),
                   misalignment_deg=MISALIGNMENT)
    scene = make_scene(kind, 11, camera_centres=centres(rig))
    gt = compute_ground_truth(scene, rig)
    grid = rig.erp
    alpha0, beta0 = grid.angle_maps()
    ok = gt.valid
    assert ok.mean() > 0.5
    # cam1's ERP pixel at alpha1 = alpha0 - d / f_alpha on the same row: its ray
    # goes rect -> cam1 (R_rect1^T) -> cam0 (R^T) and starts at cam1's centre.
    alpha1 = alpha0[ok] - gt.disparity[ok] / grid.f_alpha
    ray_cam1 = rect_ray(orientation, alpha1, beta0[ok]) @ rig.R_rect1
    ray_cam0 = ray_cam1 @ rig.rotation
    origin = -rig.rotation.T @ rig.translation
    seen = trace(scene, origin, ray_cam0).point
    a, b = rect_angles(orientation, seen @ rig.R_rect0.T)
    ia, ib = pixel_of(grid, a, b)
    index_a, index_b = pixel_of(grid, alpha0[ok], beta0[ok])
    assert np.abs(ia - index_a).max() < 1e-6
    assert np.abs(ib - index_b).max() < 1e-6
    # cam1's own view of the GT point (X1 = R X0 + t) lies on cam0's epipolar line.
    points = gt.range[ok, None] * (grid.rays_in_rect()[ok] @ rig.R_rect0)
    a1, b1 = rect_angles(orientation, (points @ rig.rotation.T + rig.translation)
                         @ rig.R_rect1.T)
    assert np.abs(pixel_of(grid, a1, b1)[1] - index_b).max() < 1e-6
    np.testing.assert_allclose((alpha0[ok] - a1) * grid.f_alpha, gt.disparity[ok], atol=1e-6)
    assert np.all(gt.disparity[ok] > 0.0)


def test_range_matches_spherical_triangulation_and_sky_is_infinite():
    rig = make_rig(orientation='left_right', fisheye_size=160, erp_size=(128, 128),
                   misalignment_deg=MISALIGNMENT)
    gt = compute_ground_truth(make_scene('outdoor', 4, camera_centres=centres(rig)), rig)
    assert 0.05 < gt.sky.mean() < 0.6
    assert np.all(gt.disparity[gt.sky] == 0.0) and np.all(np.isposinf(gt.range[gt.sky]))
    surface = gt.in_fov & ~gt.sky
    triangulated = range_from_disparity(gt.disparity, rig.erp, rig.baseline)
    np.testing.assert_allclose(triangulated[surface], gt.range[surface], rtol=2e-5)
    assert np.all(np.isnan(triangulated[gt.sky]))


def test_occlusion_is_the_segment_from_cam1_meeting_the_sphere():
    rig = make_rig(orientation='left_right', fisheye_size=160, erp_size=(160, 128),
                   misalignment_deg=MISALIGNMENT)
    centre, radius = np.array([0.15, 0.1, 1.2]), 0.3
    scene = Scene(primitives=(Plane(point=(0, 0, 3.0), normal=(0, 0, 1.0), material=Material()),
                              Sphere(centre=tuple(centre), radius=radius)))
    gt = compute_ground_truth(scene, rig)
    points = gt.range[..., None] * (rig.erp.rays_in_rect() @ rig.R_rect0)
    on_wall = gt.in_fov & (np.abs(points[..., 2] - 3.0) < 1e-9)
    c1 = rig.cam1_centre
    # Distance from the sphere centre to the segment c1 -> P, in closed form.
    seg = points - c1
    s = np.clip(np.einsum('hwi,i->hw', seg, centre - c1) / np.einsum('hwi,hwi->hw', seg, seg),
                0.0, 1.0)
    gap = np.linalg.norm(c1 + s[..., None] * seg - centre, axis=-1)
    clear_cut = on_wall & (np.abs(gap - radius) > 1e-6)
    expected = gap < radius
    assert expected[clear_cut].mean() > 0.005
    np.testing.assert_array_equal(gt.occluded[clear_cut], expected[clear_cut])
    # A point on the sphere is hidden from cam1 exactly when it faces away from c1.
    on_sphere = gt.in_fov & ~on_wall
    facing = np.einsum('hwi,hwi->hw', points - centre, c1 - points)
    clear_cut = on_sphere & (np.abs(facing) > 1e-6)
    assert (facing[clear_cut] < 0).any()
    np.testing.assert_array_equal(gt.occluded[clear_cut], facing[clear_cut] < 0)


def test_in_fov_is_both_lens_cones():
    fov = 150.0
    rig = make_rig(orientation='top_bottom', fisheye_size=160, erp_size=(128, 128), fov_deg=fov,
                   misalignment_deg=(0.0, 12.0, 0.0))
    scene = Scene(primitives=(Sphere(centre=(0, 0, 0), radius=8.0),))
    gt = compute_ground_truth(scene, rig)
    points = gt.range[..., None] * (rig.erp.rays_in_rect() @ rig.R_rect0)
    rays = rig.erp.rays_in_rect() @ rig.R_rect0
    hit = trace(scene, np.zeros(3), rays)
    in_cam1 = hit.point @ rig.rotation.T + rig.translation
    half = math.radians(fov / 2)
    theta0 = np.arccos(np.clip(rays[..., 2], -1, 1))
    theta1 = np.arccos(np.clip(in_cam1[..., 2] / np.linalg.norm(in_cam1, axis=-1), -1, 1))
    # Within two pixels of the image circle the image bounds (not the cone)
    # decide; camera_models owns that rule.
    margin = 2.0 / rig.cam0.intrinsics[0]
    clear_cut = (np.abs(theta0 - half) > margin) & (np.abs(theta1 - half) > margin)
    expected = (theta0 <= half) & (theta1 <= half)
    assert 0.3 < expected.mean() < 0.9
    np.testing.assert_array_equal(gt.in_fov[clear_cut], expected[clear_cut])
    assert np.all(np.isnan(gt.disparity[~gt.in_fov])) and np.all(np.isnan(points[~gt.in_fov]))
