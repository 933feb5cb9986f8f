"""The rotation fit of sphstereo_ros.calibration: exact on exact matches, and recovering a
known turn of cam1 from rendered pairs in each orientation."""
import numpy as np
import pytest

from sphstereo_ros.calibration.refine import calibrate
from sphstereo_ros.calibration.rotation import (Correspondences, TooFewMatches,
                                                corrected_rig, estimate_rotation,
                                                rotation_error_deg, turn_cam1)
from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene

TURN_DEG = (0.6, -0.8, 0.5)





def exact_matches(truth, believed, count=3000, seed=0):
    """Matches as a perfect matcher gives them on ``believed``'s ERP grids: points seen by
    the true cameras, cam1's ray put into the rect frame with the believed rotation."""
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(count, 3))
    directions[:, 2] = np.abs(directions[:, 2]) + 0.5  # in front
    points = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    points *= rng.uniform(1.0, 10.0, (count, 1))
    r_rect0 = believed.R_rect0
    in_cam1 = points @ truth.rotation.T + truth.translation
    rays1 = in_cam1 @ (r_rect0 @ believed.rotation.T).T  # believed R_rect1
    rays1 /= np.linalg.norm(rays1, axis=1, keepdims=True)
    _, beta0 = believed.erp.angles_of_rays(points @ r_rect0.T)
    return Correspondences(beta0=beta0, rays1=rays1)


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_exact_matches_give_the_turn_back_exactly(orientation):
    truth = make_rig(orientation=orientation, fisheye_size=64, erp_size=(64, 64))
    believed = turn_cam1(truth, TURN_DEG)
    estimate = estimate_rotation(exact_matches(truth, believed), believed.erp)
    assert rotation_error_deg(corrected_rig(believed, estimate.phi), truth) < 1e-7
    assert estimate.residual_before_px > 0.1 and estimate.residual_after_px < 1e-6
    assert np.all(np.degrees(estimate.sigma) < 1e-6)
    # cam1's centre, and so the baseline and the rect frame, are kept
    np.testing.assert_allclose(corrected_rig(believed, estimate.phi).cam1_centre,
                               truth.cam1_centre, atol=1e-12)


def test_too_few_matches_are_refused():
    truth = make_rig(fisheye_size=64, erp_size=(64, 64))
    with pytest.raises(TooFewMatches, match='150 valid matches away from the poles; at '
                                            'least 200 are needed'):
        estimate_rotation(exact_matches(truth, truth, count=150), truth.erp)


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_a_known_turn_is_recovered_from_a_rendered_pair(orientation):
    truth = make_rig(orientation=orientation, fisheye_size=240, erp_size=(192, 192))
    scene = make_scene('room', 4, camera_centres=np.stack([np.zeros(3), truth.cam1_centre]))
    pair = render_pair(scene, truth, supersampling=1)
    believed = turn_cam1(truth, TURN_DEG)
    assert rotation_error_deg(believed, truth) > 1.1
    found = calibrate(believed, [pair], backend=make_backend('dis'))
    # bound: what DIS on one 192 x 192 frame supports (a fifth of its 0.94 mrad pitch)
    assert rotation_error_deg(found.rig, truth) < 0.05, rotation_error_deg(found.rig, truth)
    assert found.residual_before_px > 0.5 and found.residual_after_px < 0.25
    np.testing.assert_allclose(found.correction_deg, -np.array(TURN_DEG), atol=0.05)
    assert np.all(found.sigma_deg < 0.05)
