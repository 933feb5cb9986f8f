"""DevicePipeline on a CUDA device against the same pipeline on the CPU (marked ``cuda``).

Skipped on machines without CUDA (conftest.py). The disparity tolerances per
precision are the ones docs/gpu.md states; they had not been checked on a GPU
when they were written (docs/benchmarks.md, "GPU"), so a failure here is a
finding about the tolerance or the code, to be read, not a flake.
"""
import numpy as np
import pytest

from sphstereo_ros.config import DeviceConfig
from sphstereo_ros.device.pipeline import DevicePipeline
from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene
from test_flow_texture import texture

#: The device options of a pipeline whose results carry the ERP pair and occlusions.
EXTRAS = DeviceConfig(download_extras=True)

pytestmark = pytest.mark.cuda

# Mean |d_gpu - d_cpu| over pixels valid in both, pixels. fp32 runs cuDNN's TF32
# convolutions on Ampere and later GPUs, hence not ~1e-5.
TOLERANCE_PX = {'fp32': 0.03, 'fp16': 0.05, 'bf16': 0.15}


@pytest.fixture(scope='module')
def rig():
    return make_rig(fisheye_size=256, erp_size=(192, 192), misalignment_deg=(0.4, -0.7, 0.3))


@pytest.fixture(scope='module')
def scene_pair(rig):
    scene = make_scene('room', 3, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    return render_pair(scene, rig, supersampling=1)


@pytest.fixture(scope='module')
def cpu_result(rig, scene_pair, raft_small_weights):
    raft = make_backend('raft_small', checkpoint=raft_small_weights, iterations=6, device='cpu')
    return DevicePipeline(rig=rig, raft=raft, device=EXTRAS)(*scene_pair)


def gpu_pipeline(rig, weights, precision='fp32', **options):
    raft = make_backend('raft_small', checkpoint=weights, iterations=6, device='cuda',
                        precision=precision)
    return DevicePipeline(rig=rig, raft=raft,
                          device=DeviceConfig(download_extras=True, **options))


def mean_error(result, reference):
    both = result.valid & reference.valid
    assert (result.valid == reference.valid).mean() > 0.97 and both.mean() > 0.3
    return float(np.abs(result.disparity - reference.disparity)[both].mean())


def test_gpu_remap_is_within_one_grey_level_of_the_cpu(rig, raft_small_weights):
    v, u = np.mgrid[0:256, 0:256].astype(float)
    images = [np.rint(texture(u * 0.3, v * 0.3, seed=s, channels=3)).astype(np.uint8)
              for s in (1, 2)]
    cpu_raft = make_backend('raft_small', checkpoint=raft_small_weights, iterations=1,
                            device='cpu')
    cpu = DevicePipeline(rig=rig, raft=cpu_raft, device=EXTRAS)(*images)
    gpu = gpu_pipeline(rig, raft_small_weights)(*images)
    for a, b in ((gpu.erp0, cpu.erp0), (gpu.erp1, cpu.erp1)):
        assert np.abs(a.astype(int) - b.astype(int)).max() <= 1


@pytest.mark.parametrize('precision', ['fp32', 'fp16', 'bf16'])
def test_gpu_disparity_agrees_with_the_cpu(rig, scene_pair, cpu_result, raft_small_weights,
                                           precision):
    result = gpu_pipeline(rig, raft_small_weights, precision)(*scene_pair)
    assert mean_error(result, cpu_result) < TOLERANCE_PX[precision]


@pytest.mark.parametrize('options', [{'corr': 'lowmem'}, {'channels_last': True},
                                     {'compile': True}])
def test_options_keep_the_fp16_disparity(rig, scene_pair, raft_small_weights, options):
    reference = gpu_pipeline(rig, raft_small_weights, 'fp16', corr='full')(*scene_pair)
    result = gpu_pipeline(rig, raft_small_weights, 'fp16', **options)(*scene_pair)
    assert mean_error(result, reference) < 0.01


def test_cuda_graph_replays_new_frames(rig, scene_pair, raft_small_weights):
    eager = gpu_pipeline(rig, raft_small_weights, 'fp16')
    graphed = gpu_pipeline(rig, raft_small_weights, 'fp16', cuda_graphs=True)
    other = [np.ascontiguousarray(np.flip(image, axis=1)) for image in scene_pair]
    for images in (scene_pair, other, scene_pair):
        expected, result = eager(*images), graphed(*images)
        assert 'device' in result.timings and graphed._buffers.graph is not None
        assert mean_error(result, expected) < 1e-3


def test_host_buffers_are_pinned(rig, scene_pair, raft_small_weights):
    pipeline = gpu_pipeline(rig, raft_small_weights)
    pipeline(*scene_pair)
    buffers = pipeline._buffers
    assert all(t.is_pinned() for t in buffers.host_in) and buffers.host_out.is_pinned()
    assert all(t.is_cuda for t in buffers.device_in) and buffers.device_out.is_cuda


@pytest.mark.parametrize('precision', ['fp16', 'fp32'])
def test_raft_large_at_1600_fits_8_gb(precision):
    import torch

    rig = make_rig(fisheye_size=1280, erp_size=(1600, 1600))
    torch.manual_seed(0)  # random weights: memory only
    raft = make_backend('raft_large', iterations=12, device='cuda', precision=precision)
    pipeline = DevicePipeline(rig=rig, raft=raft)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (1280, 1280, 3), dtype=np.uint8) for _ in range(2)]
    torch.cuda.reset_peak_memory_stats()
    pipeline(*images)
    assert torch.cuda.max_memory_allocated() <= 8 * 2 ** 30, pipeline.corr
