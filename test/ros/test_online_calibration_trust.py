"""Online calibration applies only a correction it can trust (docs/calibration.md): random
noise, unrelated pairs, a weakly textured scene, a blinded camera and a duplicated one
move nothing, SGBM says it cannot measure, and a real turn is still corrected. The real
pipeline (DIS) computes every frame; the tracker is disparity_node's."""
import numpy as np
import pytest

from sphstereo_ros.calibration.rotation import rotation_error_deg, turn_cam1
from sphstereo_ros.config import pipeline_config, rig_to_params
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.ros.online_calibration import CalibrationTracker
from sphstereo_ros.schema import defaults
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene

TRUTH = make_rig(fisheye_size=200, erp_size=(128, 128))
SETTINGS = defaults('calibration')


def scene_pair(rig_seen_by, kind='room', seed=3):
    scene = make_scene(kind, seed, camera_centres=np.stack([np.zeros(3),
                                                            rig_seen_by.cam1_centre]))
    return render_pair(scene, rig_seen_by, supersampling=1)


def run(rig, pairs, backend='dis', frames=15):
    """The tracker after ``frames`` frames of ``pairs`` (in turn) through the pipeline of
    ``rig``; waits for a build it started."""
    config = pipeline_config({**rig_to_params(rig), 'flow': {'backend': backend}})
    pipeline = StereoPipeline.from_config(config)
    tracker = CalibrationTracker(SETTINGS, rig, current=rig, needs={},
                                 measurable=pipeline.measures_orthogonal, backend=backend)
    for index in range(frames):
        tracker.observe(pipeline, config, pipeline(*pairs[index % len(pairs)]))
        tracker.wait_built(30.0)
        if tracker.take_ready() is not None:
            break
    return tracker


def values_of(tracker):
    status = tracker.status('calibration', 'rig')
    return status, {kv.key: kv.value for kv in status.values}


def noise_pair(seed):
    rng = np.random.default_rng(seed)
    return tuple((rng.random((200, 200, 3)) * 255).astype(np.uint8) for _ in range(2))


@pytest.mark.parametrize('name, pairs', [
    ('random noise', [noise_pair(seed) for seed in range(3)]),
    ('unrelated pairs', [(scene_pair(TRUTH, seed=1)[0], scene_pair(TRUTH, seed=2)[1]),
                         (scene_pair(TRUTH, seed=4)[0], scene_pair(TRUTH, seed=5)[1])]),
    ('weak texture', [scene_pair(TRUTH, 'lowtex', seed) for seed in (1, 2)]),
])
def test_garbage_applies_no_correction_to_a_correct_rig(name, pairs):
    """Once, 4 s of noise applied corrections of up to 0.75 degrees, unrelated pairs 1
    degree and a weakly textured scene 0.35: every output then used a rig that far off."""
    tracker = run(TRUTH, pairs)
    status, values = values_of(tracker)
    assert tracker._applied == 0, (name, values)
    assert rotation_error_deg(tracker._current, TRUTH) == 0.0


def test_a_blinded_or_duplicated_camera_is_left_out():
    black = np.zeros((200, 200, 3), np.uint8)
    image0, _ = scene_pair(TRUTH)
    tracker = run(TRUTH, [(black, black), (image0, image0)], frames=6)
    _, values = values_of(tracker)
    assert tracker._applied == 0 and values['Frames held'] == '0'
    assert int(values['Frames left out: no texture']) == 3
    assert int(values['Frames left out: no parallax']) == 3


def test_sgbm_says_it_cannot_measure_instead_of_a_perfect_fit():
    """With SGBM (no flow across the baseline) a rig 5 degrees off was reported OK,
    'corrected by 0.0000 deg'."""
    believed = turn_cam1(TRUTH, [3.0, -3.0, 3.0])
    tracker = run(believed, [scene_pair(TRUTH)], backend='sgbm', frames=8)
    status, values = values_of(tracker)
    assert ord(status.level) == 1 and 'measures no flow across the baseline' in status.message
    assert tracker._applied == 0 and values['Frames held'] == '0'


def test_a_real_turn_is_still_corrected():
    believed = turn_cam1(TRUTH, [0.5, -0.6, 0.4])
    tracker = run(believed, [scene_pair(TRUTH)])
    assert tracker._applied == 1
    assert rotation_error_deg(tracker._current, TRUTH) < 0.1 < \
        rotation_error_deg(believed, TRUTH)
