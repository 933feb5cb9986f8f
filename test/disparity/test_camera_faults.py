"""A blinded or duplicated camera gives holes, not zero-disparity free space."""
import numpy as np
import pytest

from sphstereo_ros.disparity.camera_faults import camera_fault
from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene

RIG = make_rig(fisheye_size=160, erp_size=(96, 96))


def pair(kind='room', seed=3):
    scene = make_scene(kind, seed, camera_centres=np.stack([np.zeros(3), RIG.cam1_centre]))
    return render_pair(scene, RIG, supersampling=1)


def capped(seed=0):
    """A covered lens: dark, with sensor noise of 2 grey levels."""
    rng = np.random.default_rng(seed)
    return (rng.normal(10, 2, (160, 160, 3))).clip(0, 255).astype(np.uint8)


@pytest.fixture(scope='module')
def pipeline():
    return StereoPipeline(rig=RIG, backend=make_backend('dis'))


@pytest.mark.parametrize('make, words', [
    (lambda: (np.zeros((160, 160, 3), np.uint8), pair()[1]), 'cam0 blinded'),
    (lambda: (pair()[0], capped()), 'cam1 blinded'),
    (lambda: (pair()[0], pair()[0]), 'cam0 and cam1 send the same image'),
])
def test_a_faulty_camera_gives_an_all_invalid_frame_that_says_why(pipeline, make, words):
    """A black camera once gave 100 % valid zero disparity: free space as far as the
    robot could tell."""
    result = pipeline(*make())
    assert result.fault is not None and result.fault.startswith(words), result.fault
    assert not result.valid.any() and np.isnan(result.disparity).all()
    assert np.isnan(result.range_m).all()


@pytest.mark.parametrize('kind', ['room', 'outdoor', 'lowtex'])
def test_real_scenes_are_no_fault(pipeline, kind):
    for seed in (1, 2):
        result = pipeline(*pair(kind, seed))
        assert result.fault is None, (kind, seed, result.fault)
        # matched as usual (a faulted frame has no valid pixel; the confidence threshold
        # keeps about a quarter of a weakly textured room)
        assert result.valid.mean() > 0.15


def test_the_check_needs_what_both_cameras_see():
    erp = np.zeros((8, 8), np.uint8)
    assert camera_fault(erp, erp, np.zeros((8, 8), bool)) is None  # nothing seen: no verdict


@pytest.mark.parametrize('sigma', [1.5, 3.0])
def test_a_covered_lens_with_sensor_noise_on_the_grid_is_blinded(sigma):
    """Noise of a few grey levels straight on the ERP image has strong pixel gradients;
    averaged over 4 x 4 pixels it has none, texture keeps its own."""
    rng = np.random.default_rng(1)
    noisy = rng.normal(20, sigma, (96, 96)).clip(0, 255).astype(np.uint8)
    erp = StereoPipeline(rig=RIG, backend=make_backend('dis')).rectify(*pair())[0]
    seen = np.ones((96, 96), bool)
    assert camera_fault(noisy, erp[..., 0], seen).startswith('cam0 blinded')
    assert camera_fault(erp[..., 0], erp[..., 1], seen) is None
