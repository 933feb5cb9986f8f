"""RaftInference (flow/raft_inference.py): torchvision RAFT's final flow, both directions."""
import numpy as np
import pytest
import torch

from sphstereo_ros.device import raft as raft_inference
from sphstereo_ros.device.raft import RaftInference
from sphstereo_ros.disparity.flow import raft_weights
from test_flow_texture import shifted_pair


@pytest.fixture(scope='module')
def pretrained_small(raft_small_weights):
    model = raft_weights.build_model('small').eval()
    model.load_state_dict(raft_weights.read_checkpoint(raft_small_weights, 'small'))
    return model


@pytest.fixture(scope='module')
def random_large():
    torch.manual_seed(0)  # random weights: the radius-4, batch-norm variant's plumbing only
    return raft_weights.build_model('large').eval()


def pair(shape=(128, 136), shift=(2.0, 0.5), seed=4):
    images = shifted_pair(shape, shift, seed=seed, channels=3)
    return [torch.from_numpy(i).permute(2, 0, 1)[None].float() * (2 / 255) - 1 for i in images]


def torchvision_flow(model, image0, image1, iterations):
    with torch.no_grad():
        return model(image0, image1, num_flow_updates=iterations)[-1]


@pytest.mark.parametrize('corr', ['full', 'lowmem'])
@pytest.mark.parametrize('which', ['pretrained_small', 'random_large'])
def test_both_directions_match_two_torchvision_calls(request, which, corr):
    model = request.getfixturevalue(which)
    image0, image1 = pair()
    runner = RaftInference(model, iterations=3, corr=corr)
    with torch.no_grad():
        flows = runner(image0, image1, both_directions=True)
        forward_only = runner(image0, image1)
    assert flows.shape == (2, 2, 128, 136) and flows.dtype == torch.float32
    torch.testing.assert_close(flows[:1], torchvision_flow(model, image0, image1, 3),
                               atol=1e-3, rtol=0)
    torch.testing.assert_close(flows[1:], torchvision_flow(model, image1, image0, 3),
                               atol=1e-3, rtol=0)
    torch.testing.assert_close(forward_only, flows[:1], atol=1e-4, rtol=0)


def test_batches_of_several_pairs(pretrained_small):
    (a0, a1), (b0, b1) = pair(seed=5), pair(shift=(-1.0, 0.0), seed=6)
    runner = RaftInference(pretrained_small, iterations=2)
    with torch.no_grad():
        flows = runner(torch.cat([a0, b0]), torch.cat([a1, b1]), both_directions=True)
    expected = [torchvision_flow(pretrained_small, *p, 2) for p in
                ((a0, a1), (b0, b1), (a1, a0), (b1, b0))]
    torch.testing.assert_close(flows, torch.cat(expected), atol=1e-3, rtol=0)


def test_compiled_path_gives_the_same_flow(pretrained_small, monkeypatch):
    # The 'eager' backend runs TorchDynamo's tracing without code generation: it checks
    # that the compiled modules trace, quickly, on any machine (inductor is timed on GPUs).
    monkeypatch.setattr(raft_inference, 'COMPILE_BACKEND', 'eager')
    image0, image1 = pair()
    runner = RaftInference(pretrained_small, iterations=2, compile=True)
    with torch.no_grad():
        flows = runner(image0, image1, both_directions=True)
    plain = RaftInference(pretrained_small, iterations=2)
    with torch.no_grad():
        torch.testing.assert_close(flows, plain(image0, image1, both_directions=True),
                                   atol=1e-5, rtol=0)
    assert type(runner.update_block).__name__ == 'OptimizedModule'


def test_bad_arguments_are_refused(pretrained_small):
    with pytest.raises(ValueError, match='iterations must be an int >= 1'):
        RaftInference(pretrained_small, iterations=0)
    with pytest.raises(ValueError, match="corr must be one of"):
        RaftInference(pretrained_small, iterations=1, corr='sparse')
    runner = RaftInference(pretrained_small, iterations=1)
    with pytest.raises(ValueError, match='multiples of 8'):
        runner(torch.zeros(1, 3, 128, 130), torch.zeros(1, 3, 128, 130))
    with pytest.raises(ValueError, match='one shape'):
        runner(torch.zeros(1, 3, 128, 128), torch.zeros(1, 3, 128, 136))
    assert np.isfinite(runner(torch.zeros(1, 3, 128, 128),
                              torch.zeros(1, 3, 128, 128)).detach().numpy()).all()
