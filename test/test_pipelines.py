"""pipeline.path: the host or the device pipeline, for the node and the command line."""
import numpy as np
import pytest

from sphstereo_ros import config, params, pipelines
from sphstereo_ros.config import pipeline_config
from sphstereo_ros.device.pipeline import DevicePipeline
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.params import ConfigError
from test_node_support import (Harness, disparity_pixels, expected_image, render, small_rig,
                               write_small_params)


def flat_params(**extra):
    rig = make_rig(fisheye_size=160, erp_size=(64, 64))
    return {**config.rig_to_params(rig), **extra}


def path_of(**keys) -> str:
    """The path choose_path picks for these parameters on a small rig."""
    return pipelines.choose_path(pipeline_config(flat_params(**keys)))


@pytest.mark.parametrize('path, backend, cuda, expected', [
    ('host', 'raft_small', True, 'host'),
    ('device', 'raft_large', False, 'device'),
    ('auto', 'raft_small', True, 'device'),
    ('auto', 'raft_small', False, 'host'),
    ('auto', 'dis', True, 'host'),
])
def test_choose_path(monkeypatch, path, backend, cuda, expected):
    monkeypatch.setattr(pipelines, '_cuda_present', lambda: cuda)
    assert path_of(**{'pipeline.path': path, 'flow.backend': backend}) == expected


def test_choose_path_errors():
    with pytest.raises(ConfigError, match=r"pipeline.path: got 'no_such_path', expected "
                                          r"auto \| host"):
        path_of(**{'pipeline.path': 'no_such_path'})
    with pytest.raises(ConfigError, match="'device' runs RAFT, but flow.backend is 'dis'"):
        path_of(**{'pipeline.path': 'device', 'flow.backend': 'dis'})


def test_make_pipeline_builds_the_chosen_one(raft_small_weights):
    host = pipelines.make_pipeline(pipeline_config(flat_params(**{'device.compile': True})))
    assert isinstance(host, StereoPipeline)  # device.* keys are ignored on the host path
    device = pipelines.make_pipeline(pipeline_config(flat_params(**{
        'pipeline.path': 'device', 'flow.backend': 'raft_small',
        'flow.raft.checkpoint': str(raft_small_weights), 'flow.raft.iterations': 4})),
        with_erp=True)
    assert isinstance(device, DevicePipeline) and device.download_extras


def test_the_node_runs_the_device_path_on_request(tmp_path, raft_small_weights):
    rig = small_rig()
    path = write_small_params(tmp_path / 'device.yaml', rig, pipeline={'path': 'device'},
                              flow={'backend': 'raft_small',
                                    'raft': {'checkpoint': str(raft_small_weights),
                                             'iterations': 4}})
    harness = Harness(path)
    try:
        image0, image1 = render(rig)
        msg = harness.output(harness.send_pair(image0, image1), timeout_s=60.0)
        config_ = pipeline_config(params.load_params_file(path))
        expected = DevicePipeline.from_config(config_)(image0, image1)
        np.testing.assert_array_equal(disparity_pixels(msg), expected_image(expected))
        assert isinstance(harness.node._state.pipeline, DevicePipeline)
    finally:
        harness.close()


def test_a_dis_node_never_imports_torch(repo_root):
    """torch costs some 600 MiB of resident memory: a node on the CPU backend does
    without it (the node's parameter declarations and path choice included)."""
    import subprocess
    import sys
    code = ('import sys\n'
            'from sphstereo_ros import config\n'
            'from sphstereo_ros.geometry.rig import make_rig\n'
            'from sphstereo_ros.ros import disparity_node, node_params\n'
            'from sphstereo_ros.pipelines import make_pipeline\n'
            'rig = make_rig(fisheye_size=96, erp_size=(32, 32))\n'
            'make_pipeline(config.pipeline_config(config.rig_to_params(rig)))\n'
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    done = subprocess.run([sys.executable, '-c', code], cwd=repo_root, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_auto_keeps_a_cpu_raft_on_the_host_path(monkeypatch):
    monkeypatch.setattr(pipelines, '_cuda_present', lambda: True)
    # the speckle filter exists on the host path only: auto takes it there
    assert path_of(**{'flow.backend': 'raft_small', 'eacs.speckle_size': 100}) == 'host'
    assert path_of(**{'flow.backend': 'raft_small', 'flow.raft.device': 'cpu'}) == 'host'
    assert path_of(**{'flow.backend': 'raft_small', 'flow.raft.device': 'cuda:1'}) == 'device'


def test_outputs_that_need_the_range_get_it_on_the_device_path(raft_small_weights):
    device = pipelines.make_pipeline(pipeline_config(flat_params(**{
        'pipeline.path': 'device', 'flow.backend': 'raft_small',
        'flow.raft.checkpoint': str(raft_small_weights), 'device.compute_range': False})),
        with_range=True)
    assert device.compute_range


@pytest.mark.parametrize('key, value, message', [
    ('depth.min_range_m', 0.1, 'depth.min_range_m: got 0.1, expected 0 (no limit) or more '
                               'than the baseline 0.25 m'),
    ('eacs.consistency_check', 'false', "parameter eacs.consistency_check: got 'false', "
                                        'expected true | false'),
    ('eacs.consistency_px', None, 'eacs.consistency_px: expected a finite number >= 0, got '
                                  'None'),  # a YAML null
])
def test_pipeline_parameters_are_checked_not_coerced(key, value, message):
    with pytest.raises(ConfigError) as info:
        pipelines.make_pipeline(pipeline_config(flat_params(**{key: value})))
    assert message in str(info.value)


def test_declared_choices_are_the_backends_own():
    """The node declares the choices of the torch-side options without importing torch
    (test_a_dis_node_never_imports_torch); they must stay those the code accepts."""
    from sphstereo_ros.disparity.flow.raft import PRECISIONS
    from sphstereo_ros.device.raft import CORR_BLOCKS
    from sphstereo_ros.ros.node_params import SPECS
    choices = {spec.name: spec.choices for spec in SPECS}
    assert set(choices['flow.raft.precision']) == set(PRECISIONS)
    assert set(choices['device.corr']) == {'auto', *CORR_BLOCKS}


def test_a_raft_backend_without_weights_is_refused_unless_random_weights_are_asked_for():
    params = flat_params(**{'flow.backend': 'raft_small', 'flow.raft.device': 'cpu'})
    with pytest.raises(ConfigError, match="flow.backend 'raft_small' needs weights: set "
                                          'flow.raft.checkpoint'):
        pipelines.make_pipeline(pipeline_config(params))
    pipeline = pipelines.make_pipeline(pipeline_config(params), random_weights=True)
    assert pipeline.backend.random_init


def test_the_device_path_refuses_misspelt_eacs_and_depth_keys_as_the_host_path_does():
    for key in ('eacs.consistancy_px', 'depth.min_range'):
        with pytest.raises(ConfigError, match=f'{key}: unknown parameter'):
            DevicePipeline.from_config(pipeline_config(flat_params(**{
                'flow.backend': 'raft_small', key: 1.0})))

