"""RAFT backend: plumbing with random weights (shapes, padding, dtypes, errors), accuracy
with the shared pretrained raft_small weights."""
import numpy as np
import pytest
import torch

from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.disparity.flow.raft import pad_to_multiple, resolve_device, unpad
from test_flow_texture import shifted_pair



@pytest.fixture(scope='module')
def random_small():
    torch.manual_seed(0)
    return make_backend('raft_small', iterations=4, device='cpu')


@pytest.fixture(scope='module')
def pretrained_small(raft_small_weights):
    return make_backend('raft_small', checkpoint=raft_small_weights, iterations=6, device='cpu')


def test_random_init_is_flagged(random_small):
    assert random_small.random_init and random_small.weights_source is None
    assert random_small.name == 'raft_small' and random_small.device == 'cpu'


@pytest.mark.parametrize('shape', [(61, 77), (64, 96), (61, 77, 3), (130, 136, 3)])
def test_flow_has_input_size_and_dtype_for_any_size(random_small, shape):
    rng = np.random.default_rng(1)
    image0, image1 = (rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(2))
    flow = random_small(image0, image1)
    assert flow.shape == shape[:2] + (2,) and flow.dtype == np.float32
    assert np.isfinite(flow).all()


def test_grey_input_equals_replicated_rgb(random_small):
    image0, image1 = shifted_pair((64, 96), (1.0, 0.0), seed=2)
    grey = random_small(image0, image1)
    rgb = random_small(*(np.repeat(image[..., None], 3, axis=2) for image in (image0, image1)))
    np.testing.assert_array_equal(grey, rgb)


def test_numpy_call_wraps_flow_torch(random_small):
    image0, image1 = shifted_pair((61, 77), (1.0, 0.0), seed=3, channels=3)
    tensors = [torch.from_numpy(image).permute(2, 0, 1)[None].float()
               for image in (image0, image1)]
    flow = random_small.flow_torch(*tensors)
    assert flow.shape == (1, 2, 61, 77) and flow.dtype == torch.float32
    np.testing.assert_array_equal(flow[0].permute(1, 2, 0).numpy(), random_small(image0, image1))


def test_forward_backward_is_one_batch_of_both_directions(random_small):
    image0, image1 = shifted_pair((64, 96), (2.0, 0.0), seed=4)
    forward, backward = random_small.forward_backward(image0, image1)
    np.testing.assert_allclose(forward, random_small(image0, image1), atol=1e-4)
    np.testing.assert_allclose(backward, random_small.backward(image0, image1), atol=1e-4)


def test_padding_replicates_edges_and_unpads_exactly():
    images = torch.arange(2 * 3 * 61 * 77, dtype=torch.float32).reshape(2, 3, 61, 77)
    padded, pads = pad_to_multiple(images)
    assert padded.shape == (2, 3, 128, 128) and pads == (25, 26, 33, 34)
    assert torch.equal(unpad(padded, pads), images)
    # top rows repeat the first row; left columns repeat the first column
    assert torch.equal(padded[..., 0, 25:102], images[..., 0, :].expand(2, 3, 77))
    assert torch.equal(padded[..., 40, :25], images[..., 7, :1].expand(2, 3, 25))
    larger, pads = pad_to_multiple(torch.zeros(1, 3, 130, 200))
    assert larger.shape == (1, 3, 136, 200) and pads == (0, 0, 3, 3)


def test_bad_inputs_are_refused(random_small):
    image = np.zeros((64, 96, 3), np.uint8)
    with pytest.raises(ValueError, match='image0 must have dtype uint8, got float32'):
        random_small(image.astype(np.float32), image)
    with pytest.raises(ValueError, match=r'image1 must have the shape of image0'):
        random_small(image, image[:, :90])
    tensor = torch.zeros(1, 3, 64, 96)
    with pytest.raises(ValueError,
                       match=r'images0 must be a float tensor \(B, 3, H, W\), got torch.uint8'):
        random_small.flow_torch(tensor.to(torch.uint8), tensor)
    with pytest.raises(ValueError, match=r'images1 must be a float tensor .*\(3, 64, 96\)'):
        random_small.flow_torch(tensor, tensor[0])
    with pytest.raises(ValueError,
                       match=r'images1 must have the shape of images0 \(1, 3, 64, 96\)'):
        random_small.flow_torch(tensor, tensor[..., :90])


@pytest.mark.parametrize('options, message', [
    ({'device': 'cpu', 'precision': 'fp16'}, "precision 'fp16' needs a CUDA device"),
    ({'device': 'cpu', 'precision': 'bf16'}, "use precision 'fp32' on the CPU"),
    ({'precision': 'fp64'}, r"precision must be one of \('fp32', 'fp16', 'bf16'\), got 'fp64'"),
    ({'device': 'gpu'}, "device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got 'gpu'"),
    ({'iterations': 0}, 'iterations must be finite and >= 1, got 0'),
    ({'checkpoint': 'a.pth', 'weights': 'C_T_V2'}, 'give checkpoint or weights, not both'),
])
def test_bad_options_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        make_backend('raft_small', **options)


def test_device_resolution():
    assert resolve_device('cpu') == 'cpu'
    assert resolve_device('auto') == ('cuda:0' if torch.cuda.is_available() else 'cpu')
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    with pytest.raises(ValueError,
                       match=f"device 'cuda:{count}' is not available: .* {count} CUDA"):
        resolve_device(f'cuda:{count}')


def test_raft_large_builds_with_random_weights():
    backend = make_backend('raft_large', iterations=2, device='cpu')
    assert backend.name == 'raft_large' and backend.random_init
    image = np.zeros((64, 64), np.uint8)
    assert backend(image, image).shape == (64, 64, 2)


@pytest.mark.parametrize('shift, shape', [((2.3, 0.0), (96, 128)), ((0.0, -1.7), (96, 128)),
                                          ((-3.6, 0.4), (61, 77))])
def test_pretrained_raft_small_recovers_shift_with_sign(pretrained_small, shift, shape):
    assert not pretrained_small.random_init
    image0, image1 = shifted_pair(shape, shift, seed=3, channels=3)
    flow = pretrained_small(image0, image1)[8:-8, 8:-8]
    error = flow.mean(axis=(0, 1)) - np.asarray(shift)
    # measured with 6 iterations: |mean error| <= 0.29 px per channel (RAFT small is
    # coarser than DIS on this texture); a sign error would be off by 2 * |shift| >= 1.4
    assert np.abs(error).max() < 0.5
    assert np.median(np.abs(flow - np.asarray(shift))) < 0.5


@pytest.mark.cuda
def test_cuda_half_precision_matches_fp32(raft_small_weights):
    image0, image1 = shifted_pair((96, 128), (2.3, 0.0), seed=3, channels=3)
    fp32 = make_backend('raft_small', checkpoint=raft_small_weights, iterations=6, device='cuda')
    for precision in ('fp16', 'bf16'):
        other = make_backend('raft_small', checkpoint=raft_small_weights, iterations=6,
                             device='cuda', precision=precision)
        assert np.abs(other(image0, image1) - fp32(image0, image1)).mean() < 0.1
    tensors = [torch.from_numpy(i).permute(2, 0, 1)[None].float().cuda()
               for i in (image0, image1)]
    assert fp32.flow_torch(*tensors).device.type == 'cuda'
