"""PipelineProcess: the pipeline in a child process gives the pipeline's results, bit for
bit, reports the child's errors as the pipeline's own, survives a killed child, rebuilds for
another rig and leaves no process or shared memory behind."""
import dataclasses
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from sphstereo_ros import config, params
from sphstereo_ros.config import pipeline_config
from sphstereo_ros.disparity.pipeline import PipelineResult, StereoPipeline
from sphstereo_ros.params import ConfigError
from sphstereo_ros.pipeline_process import PipelineProcess, PipelineProcessError
from test_node_support import render, small_rig

#: The search's answer stays in the child (PipelineResult.search is None there).
FIELDS = [f.name for f in dataclasses.fields(PipelineResult) if f.name != 'search']


def flat_of(rig, **extra):
    return {**params.flatten(config.rig_to_params(rig)), 'flow.backend': 'dis', **extra}


def same_rig(a, b) -> bool:
    return params.flatten(config.rig_to_params(a)) == params.flatten(config.rig_to_params(b))


def assert_same(result, expected):
    for name in FIELDS:
        got, want = getattr(result, name), getattr(expected, name)
        if name == 'timings':
            assert set(got) == set(want) and all(v > 0 for v in got.values())
        elif isinstance(want, np.ndarray):
            assert got.dtype == want.dtype and got.shape == want.shape, name
            np.testing.assert_array_equal(got, want, err_msg=name)
        else:
            assert got == want or (np.isnan(got) and np.isnan(want)), name


def shm_exists(name: str) -> bool:
    return Path('/dev/shm', name.lstrip('/')).exists()


@pytest.fixture
def process_of():
    made = []

    def make(flat, **needs):
        made.append(PipelineProcess(pipeline_config(flat), **needs))
        return made[-1]
    yield make
    for p in made:
        p.close()


@pytest.mark.parametrize('orientation', ('left_right', 'top_bottom'))
def test_results_are_the_pipelines_bit_for_bit(process_of, orientation):
    rig = small_rig(orientation)
    flat = flat_of(rig)
    proc = process_of(flat)
    local = StereoPipeline.from_config(pipeline_config(flat))
    assert proc.kind == 'StereoPipeline' and proc.pid != os.getpid()
    assert (proc.backend.name, proc.backend.device) == ('dis', 'cpu')
    assert same_rig(proc.rig, local.rig) and proc.min_range_m == local.min_range_m
    np.testing.assert_array_equal(proc.maps.valid, local.maps.valid)
    for seed in (3, 4):  # a second frame reuses the segments
        image0, image1 = render(rig, seed=seed)
        result = proc(image0, image1)
        assert_same(result, local(image0, image1))
        assert np.isfinite(result.disparity).mean() > 0.5
    # The arrays are the caller's own: the next frame does not change them.
    kept = result.disparity.copy()
    proc(*render(rig, seed=5))
    np.testing.assert_array_equal(result.disparity, kept)


def test_grey_images_and_the_childs_errors(process_of):
    rig = small_rig()
    proc = process_of(flat_of(rig))
    grey = [image.mean(axis=2).astype(np.uint8) for image in render(rig)]
    assert_same(proc(*grey), StereoPipeline.from_config(pipeline_config(flat_of(rig)))(*grey))
    with pytest.raises(ValueError, match='160 x 160'):
        proc(grey[0][:100], grey[1])
    proc.check_images(*grey)
    with pytest.raises(ValueError, match='160 x 160'):
        proc.check_images(grey[0][:, :100], grey[1])
    # A larger pair than before: the input segment grows.
    with pytest.raises(ValueError, match='160 x 160'):
        proc(np.zeros((400, 400, 3), np.uint8), np.zeros((400, 400, 3), np.uint8))
    assert_same(proc(*grey), StereoPipeline.from_config(pipeline_config(flat_of(rig)))(*grey))


def test_bad_parameters_are_a_config_error_at_construction():
    # within the schema's ranges, refused by DIS itself in the child
    with pytest.raises(ConfigError, match="flow.backend 'dis'.*patch_stride must be <= "
                                          'patch_size'):
        PipelineProcess(pipeline_config(flat_of(small_rig(), **{'flow.dis.patch_size': 4,
                                                                'flow.dis.patch_stride': 8})))


def test_a_killed_child_fails_one_call_and_the_next_starts_a_new_one(process_of):
    rig = small_rig()
    proc = process_of(flat_of(rig))
    images = render(rig)
    expected = proc(*images)
    old_pid, old_out = proc.pid, proc._out.name
    os.kill(old_pid, signal.SIGKILL)
    with pytest.raises(PipelineProcessError, match='ended'):
        proc(*images)
    assert proc.pid is None and not shm_exists(old_out)  # its result segment freed
    assert_same(proc(*images), expected)
    assert proc.pid not in (None, old_pid)


def test_rebuild_for_another_rig_keeps_the_old_one_on_error(process_of):
    rig = small_rig()
    proc = process_of(flat_of(rig))
    other = small_rig(fov_deg=185.0, distortion=(0.01, -0.002, 0.0, 0.0))
    images = render(other)
    assert proc.rebuild(pipeline_config(flat_of(other))) is proc
    assert same_rig(proc.rig, StereoPipeline.from_config(pipeline_config(flat_of(other))).rig)
    assert not same_rig(proc.rig, rig)
    assert_same(proc(*images), StereoPipeline.from_config(pipeline_config(flat_of(other)))(*images))
    with pytest.raises(ValueError):  # refused while parsing, before the child sees it
        proc.rebuild(pipeline_config(flat_of(other, **{'cam0.fov_deg': -5.0})))
    # A rig that parses but that the child's pipeline refuses: no ERP pixel (the grid
    # looks backwards, beyond both fields of view) is seen by both cameras.
    behind = pipeline_config(flat_of(other, **{'erp.beta_range_deg': [170.0, 180.0]}))
    with pytest.raises(ValueError, match='seen by both cameras'):
        proc.rebuild(behind)
    assert same_rig(proc.rig, StereoPipeline.from_config(pipeline_config(flat_of(other))).rig)
    assert_same(proc(*images), StereoPipeline.from_config(pipeline_config(flat_of(other)))(*images))


def test_close_ends_the_child_and_frees_the_shared_memory():
    rig = small_rig()
    proc = PipelineProcess(pipeline_config(flat_of(rig)))
    process = proc._process
    proc(*render(rig))
    names = [proc._images.shm.name, proc._out.name]
    assert all(shm_exists(name) for name in names)
    proc.close()
    assert not process.is_alive() and process.exitcode == 0
    assert not any(shm_exists(name) for name in names)
    proc.close()  # twice is harmless


def test_submit_then_collect_and_results_without_the_parts_left_out(process_of):
    rig = small_rig()
    flat = flat_of(rig)
    proc = process_of(flat, with_erp=False, with_range=False)
    images = render(rig)
    expected = StereoPipeline.from_config(pipeline_config(flat))(*images)
    with pytest.raises(RuntimeError, match='nothing submitted'):
        proc.collect()
    proc.submit(*images)
    assert proc.pending
    with pytest.raises(RuntimeError, match='not been collected'):
        proc.submit(*images)
    with pytest.raises(RuntimeError, match='not been collected'):
        proc.rebuild(pipeline_config(flat))
    result = proc.collect()
    assert not proc.pending
    assert result.erp0 is None and result.erp1 is None and result.range_m is None
    np.testing.assert_array_equal(result.disparity, expected.disparity)
    np.testing.assert_array_equal(result.valid, expected.valid)
    assert result.orthogonal_median == expected.orthogonal_median


def test_the_child_ends_quietly_when_its_caller_has_gone():
    """A Ctrl-C while the child builds its pipeline: the node is gone when the child
    reports 'ready'; the child returns instead of dying with a BrokenPipeError."""
    import multiprocessing
    import signal as signals
    from sphstereo_ros.pipeline_process import _serve
    caller, child = multiprocessing.Pipe()
    caller.close()
    before = signals.getsignal(signals.SIGINT)
    try:
        _serve(child, flat_of(small_rig()), {'with_erp': False, 'with_range': False})
    finally:
        signals.signal(signals.SIGINT, before)  # _serve ignores SIGINT, as a child does
        child.close()
