"""DevicePipeline on the CPU: the same disparity as StereoPipeline with RAFT, options, parameters.

The two paths differ in one step by design: StereoPipeline remaps with cv2's
fixed-point maps (1/32 pixel, docs/benchmarks.md), the device path with exact
bilinear ``grid_sample``. The tolerances below were measured on these scenes
(docs/gpu.md, "Agreement with the CPU pipeline"); with the same ERP pair the
flows agree to 1e-5 px (test_raft_inference.py).
"""
import subprocess
import sys

import numpy as np
import pytest

from sphstereo_ros.config import (DeviceConfig, EacsConfig, SearchConfig, pipeline_config,
                                  rig_to_params)
from sphstereo_ros.device.pipeline import DevicePipeline
from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry.erp import remap
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.geometry.triangulation import range_from_disparity
from sphstereo_ros.params import ConfigError
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene
from test_flow_texture import texture


@pytest.fixture(scope='module')
def rig():
    return make_rig(fisheye_size=160, erp_size=(64, 64), misalignment_deg=(0.4, -0.7, 0.3))


@pytest.fixture(scope='module')
def raft(raft_small_weights):
    return make_backend('raft_small', checkpoint=raft_small_weights, iterations=4, device='cpu')


@pytest.fixture(scope='module')
def random_raft():
    # Plumbing only. Seeded: some random initialisations give a flow whose baseline channel
    # is negative nearly everywhere, so that every disparity is invalid (NaN) and two
    # frames could not be told apart.
    import torch
    torch.manual_seed(0)
    return make_backend('raft_small', iterations=1, device='cpu')


def scene_pair(rig, kind, seed=3):
    scene = make_scene(kind, seed, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    return render_pair(scene, rig, supersampling=1)


def smooth_pair(rig):
    v, u = np.mgrid[0:rig.cam0.height, 0:rig.cam0.width].astype(float)
    images = [texture(u * 0.3, v * 0.3, seed=s, channels=3) for s in (1, 2)]
    return [np.rint(i).astype(np.uint8) for i in images]


def test_remap_is_within_one_grey_level(rig, random_raft):
    pipeline = DevicePipeline(rig=rig, raft=random_raft, device=DeviceConfig(download_extras=True))
    image0, image1 = smooth_pair(rig)
    result = pipeline(image0, image1)
    for cam, (image, erp) in enumerate(((image0, result.erp0), (image1, result.erp1))):
        assert erp.shape == (64, 64, 3) and erp.dtype == np.uint8
        cpu = StereoPipeline(rig=rig, backend=random_raft).rectify(image0, image1)[cam]
        for expected in (remap(image, pipeline.maps, cam), cpu):  # float, fixed-point maps
            assert np.abs(erp.astype(int) - expected.astype(int)).max() <= 1


@pytest.mark.parametrize('kind', ['room', 'outdoor'])
def test_disparity_agrees_with_stereo_pipeline(rig, raft, kind):
    image0, image1 = scene_pair(rig, kind)
    eacs = EacsConfig(consistency_px=1.0, negative_tolerance_px=0.5,  # what was measured
                      confidence_threshold=0.0)  # the device path has no confidence
    # nor the full-range search and its ambiguity check
    expected = StereoPipeline(rig=rig, backend=raft, eacs=eacs,
                              search=SearchConfig(enabled=False))(image0, image1)
    result = DevicePipeline(rig=rig, raft=raft, eacs=eacs)(image0, image1)
    assert result.disparity.shape == (64, 64) and result.disparity.dtype == np.float32
    assert (result.valid != expected.valid).mean() < 0.03  # measured: 1.6 %, 1.1 %
    both = result.valid & expected.valid
    assert both.mean() > 0.5
    error = np.abs(result.disparity - expected.disparity)[both]
    assert error.mean() < 0.05 and np.percentile(error, 99) < 0.3  # measured: 0.02, 0.08
    assert abs(result.orthogonal_median - expected.orthogonal_median) < 0.05
    np.testing.assert_allclose(result.range_m, range_from_disparity(result.disparity, rig.erp,
                                                                    rig.baseline), rtol=1e-4)


def test_options_do_not_change_the_result(rig, raft):
    image0, image1 = scene_pair(rig, 'room', seed=4)
    plain = DevicePipeline(rig=rig, raft=raft, device=DeviceConfig(corr='full'))(image0, image1)
    for options in ({'corr': 'lowmem', 'corr_chunk_mb': 0.05}, {'channels_last': True}):
        pipeline = DevicePipeline(rig=rig, raft=raft, device=DeviceConfig(**options))
        assert pipeline.corr == options.get('corr', 'full')  # 'auto' is full at this size
        result = pipeline(image0, image1)
        assert (result.valid == plain.valid).mean() > 0.998
        same = result.valid & plain.valid
        np.testing.assert_allclose(result.disparity[same], plain.disparity[same], atol=1e-3)


def test_grey_input_equals_replicated_rgb(rig, random_raft):
    pipeline = DevicePipeline(rig=rig, raft=random_raft, device=DeviceConfig(download_extras=True))
    grey = [np.ascontiguousarray(i[..., 1]) for i in smooth_pair(rig)]
    result = pipeline(*grey)
    rgb = pipeline(*(np.repeat(g[..., None], 3, axis=2) for g in grey))
    assert result.erp0.shape == (64, 64)
    np.testing.assert_array_equal(result.erp0, rgb.erp0[..., 0])
    np.testing.assert_allclose(result.disparity, rgb.disparity, atol=1e-4, equal_nan=True)


def test_buffers_are_reused_and_results_are_copies(rig, random_raft):
    pipeline = DevicePipeline(rig=rig, raft=random_raft,
                              eacs=EacsConfig(consistency_check=False),
                              device=DeviceConfig(compute_range=False))
    first_pair, second_pair = scene_pair(rig, 'room'), scene_pair(rig, 'outdoor')
    first = pipeline(*first_pair)
    buffers, kept = pipeline._buffers, first.disparity.copy()
    second = pipeline(*second_pair)
    assert pipeline._buffers is buffers
    np.testing.assert_array_equal(first.disparity, kept)
    assert np.isfinite(first.disparity).any() and np.isfinite(second.disparity).any()
    assert not np.array_equal(first.disparity, second.disparity, equal_nan=True)
    assert second.range_m is None and second.erp0 is None and second.occluded is None
    assert {'stage', 'upload', 'rectify', 'flow', 'eacs', 'download', 'total'} <= set(
        second.timings)
    pipeline(*(np.ascontiguousarray(i[..., 0]) for i in first_pair))  # grey: a new layout
    assert pipeline._buffers is not buffers


def test_bad_images_are_refused(rig, random_raft):
    pipeline = DevicePipeline(rig=rig, raft=random_raft)
    good = np.zeros((160, 160, 3), np.uint8)
    with pytest.raises(ValueError, match='image1: expected 160 x 160 pixels'):
        pipeline(good, good[:, :150])
    with pytest.raises(ValueError, match='image0: expected a uint8'):
        pipeline(good.astype(np.float32), good)
    with pytest.raises(ValueError, match='as many channels'):
        pipeline(good, good[..., 0])


def test_corr_auto_follows_the_memory_budget(rig, random_raft):
    small = DevicePipeline(rig=rig, raft=random_raft, device=DeviceConfig(corr_budget_mb=0.01))
    large = DevicePipeline(rig=rig, raft=random_raft)
    assert (small.corr, large.corr) == ('lowmem', 'full')
    # 64 x 64 pads to 128 x 128: 16 x 16 features, fp32, a forward-backward pair.
    assert large.full_pyramid_bytes() == 4 * (256 * 256 + 2 * 256 * (64 + 16 + 4))


def params(rig, weights, **extra):
    return {**rig_to_params(rig), 'flow': {'backend': 'raft_small', 'raft': {
        'checkpoint': str(weights), 'iterations': 2, 'device': 'cpu'}}, **extra}


def test_from_config_reads_flow_raft_and_device_keys(rig, raft_small_weights):
    pipeline = DevicePipeline.from_config(pipeline_config(params(
        rig, raft_small_weights, device={'corr': 'lowmem', 'compute_range': False},
        eacs={'consistency_check': False})))
    assert pipeline.corr == 'lowmem' and not pipeline.compute_range
    assert not pipeline.consistency_check and pipeline.backend.iterations == 2
    assert pipeline.backend.weights_source == str(raft_small_weights)
    assert pipeline.device.type == 'cpu' and pipeline.precision == 'fp32'


@pytest.mark.parametrize('change, message', [
    ({'flow': {'backend': 'dis'}}, "flow.backend: the device path runs RAFT"),
    ({'device': {'graphs': True}}, 'device.graphs: unknown parameter'),
    ({'eacs': {'speckle_size': 100}}, 'eacs.speckle_size: the device path has no speckle'),
    ({'device': {'cuda_graphs': True}}, 'device path: device.cuda_graphs needs a CUDA device'),
    ({'device': {'channels_last': 'yes'}}, "device.channels_last: got 'yes', expected true"),
    ({'device': {'corr': 'sparse'}}, r"device.corr: got 'sparse', expected auto \| full \| lowmem"),
    ({'device': {'corr_chunk_mb': 0}}, 'device.corr_chunk_mb: got 0, expected number > 0'),
    ({'eacs': {'consistency_px': -1.0}}, 'eacs.consistency_px: got -1.0, expected number >= 0'),
    ({'flow': {'backend': 'raft_small', 'raft': {'precision': 'fp16', 'device': 'cpu'}}},
     'needs a CUDA device'),
])
def test_parsing_and_from_config_name_the_bad_parameter(rig, raft_small_weights, change, message):
    values = params(rig, raft_small_weights)
    for key, value in change.items():
        values[key] = value
    with pytest.raises(ConfigError, match=message):
        DevicePipeline.from_config(pipeline_config(values))


def test_a_cpu_run_never_initialises_cuda(rig):
    # A fresh interpreter, so that nothing else in the test session touched CUDA first.
    # torchvision itself imports triton's Python package (no CUDA needed for that): only
    # what the device path adds on top of torch and torchvision is checked.
    code = f"""
import sys, numpy as np, torch, torchvision
before = set(sys.modules)
from sphstereo_ros.device.pipeline import DevicePipeline
from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.config import rig_from_params
rig = rig_from_params({rig_to_params(rig)!r})
pipeline = DevicePipeline(rig=rig, raft=make_backend('raft_small', iterations=1, device='cpu'))
pipeline(np.zeros((160, 160, 3), np.uint8), np.zeros((160, 160, 3), np.uint8))
added = [m for m in set(sys.modules) - before
         if m.split('.')[0] in ('triton', 'cupy', 'pycuda', 'nvfuser')
         or m.startswith(('torch._inductor', 'torch.cuda'))]
print(torch.cuda.is_initialized(), sorted(added), pipeline._buffers.host_in[0].is_pinned())
"""
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split('\n')[-2] == 'False [] False'
