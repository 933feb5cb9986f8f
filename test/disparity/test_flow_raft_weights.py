"""RAFT weight loading: original-layout key mapping, torchvision files, named weights, errors."""
import numpy as np
import pytest
import torch

from sphstereo_ros.disparity.flow import raft_weights
from sphstereo_ros.disparity.flow.base import make_backend
from test_flow_texture import shifted_pair

CONV = ('weight', 'bias')
BATCH_NORM = ('weight', 'bias', 'running_mean', 'running_var', 'num_batches_tracked')


def original_large_keys() -> list[str]:
    """Key names of the authors' RAFT (large) state dict, written out from its architecture.

    BasicEncoder: conv1, norm1, three layers of two residual blocks (the first block of
    layers 2 and 3 downsamples and keeps its norm as both norm3 and downsample.1), conv2.
    fnet uses instance norm (no tensors), cnet batch norm.
    """
    keys = []
    for net, norm in (('fnet', ()), ('cnet', BATCH_NORM)):
        keys += [f'{net}.conv1.{p}' for p in CONV] + [f'{net}.norm1.{p}' for p in norm]
        for layer in (1, 2, 3):
            for block in (0, 1):
                prefix = f'{net}.layer{layer}.{block}'
                keys += [f'{prefix}.conv{i}.{p}' for i in (1, 2) for p in CONV]
                keys += [f'{prefix}.norm{i}.{p}' for i in (1, 2) for p in norm]
                if layer > 1 and block == 0:
                    keys += [f'{prefix}.norm3.{p}' for p in norm]
                    keys += [f'{prefix}.downsample.0.{p}' for p in CONV]
                    keys += [f'{prefix}.downsample.1.{p}' for p in norm]
        keys += [f'{net}.conv2.{p}' for p in CONV]
    update = ['encoder.convc1', 'encoder.convc2', 'encoder.convf1', 'encoder.convf2',
              'encoder.conv', 'gru.convz1', 'gru.convr1', 'gru.convq1', 'gru.convz2',
              'gru.convr2', 'gru.convq2', 'flow_head.conv1', 'flow_head.conv2', 'mask.0', 'mask.2']
    keys += [f'update_block.{name}.{p}' for name in update for p in CONV]
    return ['module.' + key for key in keys]


@pytest.fixture(scope='module')
def pair():
    return shifted_pair((64, 96), (2.0, 0.0), seed=11, channels=3)


def test_original_checkpoint_equals_same_tensors_loaded_by_name(raft_small_weights, tmp_path,
                                                                pair):
    original = torch.load(raft_small_weights, map_location='cpu', weights_only=True)
    assert all(key.startswith('module.') for key in original)
    # Independent of the mapping under test: the file's tensors come in the order of
    # torchvision's raft_small state dict, so pair them up by position, checking shapes.
    names = list(raft_weights.build_model('small').state_dict())
    assert len(names) == len(original) == 106
    by_name = dict(zip(names, original.values()))
    assert all(by_name[n].shape == s for n, s in raft_weights.expected_shapes('small').items())
    torchvision_file = tmp_path / 'raft_small_torchvision.pth'
    torch.save(by_name, torchvision_file)
    mapped = make_backend('raft_small', checkpoint=raft_small_weights, iterations=4,
                          device='cpu')
    by_file = make_backend('raft_small', checkpoint=torchvision_file, iterations=4, device='cpu')
    np.testing.assert_array_equal(mapped(*pair), by_file(*pair))
    for name, tensor in mapped._model.state_dict().items():
        assert torch.equal(tensor, by_name[name]), name


def test_original_large_layout_maps_onto_torchvision_raft_large(tmp_path, pair):
    keys = original_large_keys()
    mapped = {raft_weights.original_key_to_torchvision(k.removeprefix('module.'), 'large')
              for k in keys}
    assert mapped == set(raft_weights.expected_shapes('large'))
    # An original-layout file made from a random torchvision model must reproduce it.
    torch.manual_seed(3)
    source = make_backend('raft_large', iterations=2, device='cpu')
    state = source._model.state_dict()
    original = {k: state[raft_weights.original_key_to_torchvision(k[7:], 'large')] for k in keys}
    torch.save(original, tmp_path / 'raft-things.pth')
    loaded = make_backend('raft_large', checkpoint=tmp_path / 'raft-things.pth', iterations=2,
                          device='cpu')
    np.testing.assert_array_equal(loaded(*pair), source(*pair))
    # the two copies of a downsample norm must agree
    norm3 = 'module.cnet.layer2.0.norm3.weight'
    original[norm3] = original[norm3] + 1.0  # a new tensor: the two keys shared one
    torch.save(original, tmp_path / 'bad.pth')
    copy = 'context_encoder.layer2.0.downsample.1.weight'
    with pytest.raises(raft_weights.WeightsError, match=f"disagrees with another copy of '{copy}"):
        make_backend('raft_large', checkpoint=tmp_path / 'bad.pth', device='cpu')


def test_random_tensor_dict_is_refused_naming_file_and_variant(tmp_path):
    path = tmp_path / 'random.pth'
    torch.save({'layer.weight': torch.randn(3, 3), 'layer.bias': torch.randn(3)}, path)
    with pytest.raises(raft_weights.WeightsError) as error:
        make_backend('raft_small', checkpoint=path, device='cpu')
    message = str(error.value)
    assert str(path) in message and 'raft_small' in message
    assert "neither the original layout ('module.fnet.conv1.weight')" in message
    assert 'oint flow.raft.checkpoint (--weights on the command line) at a raft_small file' \
        in message and "'C_T_V2'" in message


def test_wrong_shapes_are_listed(tmp_path):
    state = raft_weights.build_model('small').state_dict()
    state['update_block.flow_head.conv2.bias'] = torch.zeros(3)
    path = tmp_path / 'shapes.pth'
    torch.save(state, path)
    with pytest.raises(raft_weights.WeightsError,
                       match=r'1 shape mismatches .*flow_head.conv2.bias \(3,\) != \(2,\)'):
        make_backend('raft_small', checkpoint=path, device='cpu')


def test_truncated_file_is_refused(raft_small_weights, tmp_path):
    path = tmp_path / 'truncated.pth'
    path.write_bytes(raft_small_weights.read_bytes()[:100_000])
    with pytest.raises(raft_weights.WeightsError,
                       match=rf'checkpoint file {path} for raft_small could not be read .*trunc'):
        make_backend('raft_small', checkpoint=path, device='cpu')


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(raft_weights.WeightsError,
                       match=rf'checkpoint file {tmp_path}/none.pth for raft_large does not exis'):
        make_backend('raft_large', checkpoint=tmp_path / 'none.pth', device='cpu')


def test_large_request_with_small_checkpoint_says_which_it_is(raft_small_weights):
    with pytest.raises(raft_weights.WeightsError) as error:
        make_backend('raft_large', checkpoint=raft_small_weights, device='cpu')
    message = str(error.value)
    assert f'{raft_small_weights} does not match raft_large (original layout)' in message
    assert "The file holds raft_small weights: use backend 'raft_small'" in message


def test_named_weights_not_cached_and_no_download_say_where_to_put_them(tmp_path, monkeypatch):
    monkeypatch.setenv('TORCH_HOME', str(tmp_path))
    expected = tmp_path / 'hub' / 'checkpoints' / 'raft_small_C_T_V2-01064c6d.pth'
    assert raft_weights.cached_weights_path('small', 'DEFAULT') == expected
    with pytest.raises(raft_weights.WeightsError) as error:
        make_backend('raft_small', weights='C_T_V2', download=False, device='cpu')
    message = str(error.value)
    assert "weights 'C_T_V2' for raft_small are not in the torch cache" in message
    assert f'copy https://download.pytorch.org/models/{expected.name} to {expected}' in message
    with pytest.raises(raft_weights.WeightsError,
                       match=r"one of \('C_T_V1', 'C_T_V2', 'DEFAULT'\), got 'things'"):
        make_backend('raft_small', weights='things', device='cpu')


def test_named_weights_are_read_from_the_torch_cache(raft_small_weights, tmp_path, monkeypatch,
                                                     pair):
    monkeypatch.setenv('TORCH_HOME', str(tmp_path))
    cached = raft_weights.cached_weights_path('small', 'C_T_V2')
    cached.parent.mkdir(parents=True)
    torch.save(raft_weights.read_checkpoint(raft_small_weights, 'small'), cached)
    named = make_backend('raft_small', weights='DEFAULT', download=False, iterations=4,
                         device='cpu')
    assert named.weights_source == 'torchvision Raft_Small_Weights.C_T_V2'
    assert not named.random_init
    by_path = make_backend('raft_small', checkpoint=raft_small_weights, iterations=4,
                           device='cpu')
    np.testing.assert_array_equal(named(*pair), by_path(*pair))


def test_backend_output_equals_torchvision_raft_small_run_by_hand(raft_small_weights):
    """The original-format file through the backend gives what torchvision's own raft_small
    module gives with the same tensors loaded by name, on inputs normalised by hand."""
    from torchvision.models.optical_flow import raft_small

    original = torch.load(raft_small_weights, map_location='cpu', weights_only=True)
    model = raft_small(weights=None)
    names = list(model.state_dict())
    # paired by position (the file lists the tensors in torchvision's order), not through
    # the backend's key mapping
    model.load_state_dict(dict(zip(names, original.values())))
    model.eval()
    # 128 x 128 needs no padding (a multiple of 8 and the smallest size the backend pads to)
    image0, image1 = shifted_pair((128, 128), (2.5, -1.0), seed=12, channels=3)
    tensors = [torch.from_numpy(i).permute(2, 0, 1)[None].float() / 127.5 - 1.0
               for i in (image0, image1)]
    with torch.no_grad():
        expected = model(*tensors, num_flow_updates=5)[-1][0].permute(1, 2, 0).numpy()
    backend = make_backend('raft_small', checkpoint=raft_small_weights, iterations=5,
                           device='cpu')
    np.testing.assert_allclose(backend(image0, image1), expected, atol=1e-4)
    assert np.abs(np.median(expected[..., 0]) - 2.5) < 0.5, 'pretrained weights, not random'


def test_a_folder_given_as_checkpoint_is_called_a_folder(tmp_path):
    with pytest.raises(raft_weights.WeightsError,
                       match=rf'checkpoint file {tmp_path} for raft_small is a folder, not a file'):
        make_backend('raft_small', checkpoint=tmp_path, device='cpu')
    with pytest.raises(raft_weights.WeightsError, match='absent.pth for raft_small does not exist'):
        make_backend('raft_small', checkpoint=tmp_path / 'absent.pth', device='cpu')


def test_a_device_as_checkpoint_is_named_for_what_it_is():
    """/dev/zero was called a file that "does not exist"."""
    from sphstereo_ros.disparity.flow.raft_weights import WeightsError, read_checkpoint
    with pytest.raises(WeightsError, match='/dev/zero for raft_small is not a regular file'):
        read_checkpoint('/dev/zero', 'small')
