"""The confidence of every valid pixel (sphstereo_ros.disparity.confidence), the threshold
that acts on it, and the sparsification figures that judge it
(sphstereo_ros.disparity.metrics)."""
import numpy as np
import pytest

from sphstereo_ros.config import EacsConfig, pipeline_config
from sphstereo_ros.disparity.confidence import confidence_map
from sphstereo_ros.disparity.metrics import ause, sparsification
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.geometry.triangulation import points_in_rect
from sphstereo_ros.params import ConfigError
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene


@pytest.fixture(scope='module', params=['left_right', 'top_bottom'])
def scene_pair(request):
    """Two rendered frames (a room and a near scene) of a small rig, with truth."""
    rig = make_rig(orientation=request.param, baseline=0.2, fisheye_size=240,
                   fov_deg=195.0, erp_size=(192, 192))
    centres = np.stack([np.zeros(3), rig.cam1_centre])
    frames = []
    for kind, seed in (('room', 5), ('near', 6)):
        scene = make_scene(kind, seed, camera_centres=centres)
        frames.append((*render_pair(scene, rig, supersampling=1, seed=seed),
                       compute_ground_truth(scene, rig)))
    return rig, frames


def _run(rig, frames, **params):
    pipeline = StereoPipeline.from_config(pipeline_config(params, rig=rig))
    return [pipeline(image0, image1) for image0, image1, _ in frames]


def test_the_mean_error_falls_as_the_confidence_rises(scene_pair):
    rig, frames = scene_pair
    errors, confidences = [], []
    for result, (_, _, truth) in zip(_run(rig, frames, **{'eacs.confidence_threshold': 0.0}),
                                     frames):
        kept = np.isfinite(result.disparity) & np.isfinite(truth.disparity)
        assert np.array_equal(np.isfinite(result.confidence), result.valid)
        assert np.nanmin(result.confidence) >= 0 and np.nanmax(result.confidence) <= 1
        errors.append(np.abs(result.disparity - truth.disparity)[kept])
        confidences.append(result.confidence[kept])
    errors, confidences = np.concatenate(errors), np.concatenate(confidences)
    assert errors.size > 5000
    edges = np.quantile(confidences, [0.0, 0.25, 0.5, 0.75, 1.0])
    means = [errors[(confidences >= a) & (confidences <= b)].mean()
             for a, b in zip(edges[:-1], edges[1:])]
    assert all(low > high for low, high in zip(means, means[1:])), means
    curve = ause(errors, confidences)
    assert 0 < curve['ause'] < 0.5 * errors.mean()  # ranks far better than chance


def test_the_threshold_removes_exactly_the_pixels_below_it_from_every_output(scene_pair):
    rig, frames = scene_pair
    threshold = 0.3
    plain = _run(rig, frames, **{'eacs.confidence_threshold': 0.0})
    cut = _run(rig, frames, **{'eacs.confidence_threshold': threshold})
    for before, after in zip(plain, cut):
        low = before.valid & (before.confidence < threshold)
        assert low.any() and (before.valid & ~low).any()
        assert np.array_equal(after.valid, before.valid & ~low)
        assert after.rejected['low_confidence'] == int(low.sum())
        for name in ('disparity', 'range_m', 'confidence'):
            a, b = getattr(after, name), getattr(before, name)
            assert np.isnan(a[low]).all(), name
            np.testing.assert_array_equal(a[~low], b[~low], err_msg=name)
        points = points_in_rect(after.range_m, rig.erp)
        assert np.isnan(points[low]).all()
        np.testing.assert_array_equal(points[~low], points_in_rect(before.range_m,
                                                                   rig.erp)[~low])


def test_missing_evidence_lowers_the_confidence():
    grey = np.tile((np.arange(64) * 37 % 256).astype(np.uint8), (32, 1))
    disparity = np.full((32, 64), 5.0, np.float32)
    valid = np.ones((32, 64), bool)
    valid[0, 0] = False
    full = confidence_map(disparity=disparity, valid=valid, erp0=grey, axis=0,
                          round_trip=np.zeros((32, 64), np.float32))
    without_check = confidence_map(disparity=disparity, valid=valid, erp0=grey, axis=0)
    assert np.isnan(full[0, 0]) and np.isnan(without_check[0, 0])
    np.testing.assert_allclose(without_check[valid], 0.5 * full[valid], rtol=1e-6)
    missed = confidence_map(disparity=disparity, valid=valid, erp0=grey, axis=0,
                            round_trip=np.full((32, 64), 1.0, np.float32))
    np.testing.assert_allclose(missed[valid], 0.5 * full[valid], rtol=1e-6)  # 1 px: half
    flat = confidence_map(disparity=disparity, valid=valid, erp0=np.full((32, 64), 9, np.uint8),
                          axis=0)
    assert np.all(flat[valid] == 0)  # no texture, no confidence


def test_sparsification_and_ause_on_known_rankings():
    errors = np.array([4.0, 3.0, 2.0, 1.0])
    steps = (0.0, 0.25, 0.5, 0.75)
    assert sparsification(errors, np.array([0, 1, 2, 3]), steps).tolist() == \
        [2.5, 2.0, 1.5, 1.0]
    perfect = ause(errors, -errors, steps)
    assert perfect['ause'] == 0 and perfect['by_confidence'] == perfect['oracle']
    worst = ause(errors, errors, steps)  # the most confident pixels are the worst
    assert worst['by_confidence'] == [2.5, 3.0, 3.5, 4.0] and worst['ause'] > 0
    with pytest.raises(ValueError, match='confidence: expected shape'):
        ause(errors, errors[:2])


def test_the_threshold_is_checked():
    with pytest.raises(ConfigError, match='eacs.confidence_threshold'):
        EacsConfig(confidence_threshold=1.5)
    with pytest.raises(ConfigError, match='eacs.confidence_threshold'):
        EacsConfig(confidence_threshold=-0.1)
    assert EacsConfig().confidence_threshold == 0.3
