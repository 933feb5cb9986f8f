"""Correlation blocks (flow/corr.py, flow/corr_lowmem.py) against torchvision's CorrBlock.

Both are drop-in replacements: the same features from the same feature maps
and centroids (channel order included), and so the same RAFT flow with the
same weights.
"""
import math

import numpy as np
import pytest
import torch
from torchvision.models.optical_flow.raft import CorrBlock

from sphstereo_ros.device.corr import FullCorrBlock
from sphstereo_ros.device.corr_lowmem import LowMemCorrBlock
from sphstereo_ros.device.raft import full_pyramid_bytes
from sphstereo_ros.disparity.flow import raft_weights
from test_flow_texture import shifted_pair


def full(**kw):
    return FullCorrBlock(**kw)


def lowmem(**kw):
    # A small chunk bound makes several chunks per level even at these sizes.
    return LowMemCorrBlock(chunk_bytes=20_000, **kw)


BLOCKS = [full, lowmem]


def feature_maps(seed, shape=(2, 16, 17, 22)):
    generator = torch.Generator().manual_seed(seed)
    return (torch.randn(shape, generator=generator), torch.randn(shape, generator=generator))


def centroids(seed, batch, h, w):
    """Centroids inside, near and beyond the borders (zero padding matters there)."""
    generator = torch.Generator().manual_seed(seed)
    scale = torch.tensor([w + 12.0, h + 12.0]).view(1, 2, 1, 1)
    return torch.rand(batch, 2, h, w, generator=generator) * scale - 6.0


def reference(fmap1, fmap2, coords, radius):
    block = CorrBlock(num_levels=4, radius=radius)
    block.build_pyramid(fmap1, fmap2)
    return block.index_pyramid(coords)


@pytest.mark.parametrize('make', BLOCKS)
@pytest.mark.parametrize('radius', [3, 4])
def test_lookup_matches_torchvision(make, radius):
    fmap1, fmap2 = feature_maps(1)
    coords = centroids(2, 2, 17, 22)
    block = make(num_levels=4, radius=radius)
    block.build_pyramid(fmap1, fmap2)
    features = block.index_pyramid(coords)
    expected = reference(fmap1, fmap2, coords, radius)
    assert block.out_channels == 4 * (2 * radius + 1) ** 2 == features.shape[1]
    assert features.shape == expected.shape and features.dtype == torch.float32
    torch.testing.assert_close(features, expected, atol=2e-5, rtol=1e-5)


@pytest.mark.parametrize('make', BLOCKS)
def test_pair_equals_pyramid_of_both_orders(make):
    fmap0, fmap1 = feature_maps(3, shape=(1, 16, 18, 20))
    coords = centroids(4, 2, 18, 20)
    block = make(num_levels=4, radius=4)
    block.build_pair(fmap0, fmap1)
    expected = reference(torch.cat([fmap0, fmap1]), torch.cat([fmap1, fmap0]), coords, 4)
    torch.testing.assert_close(block.index_pyramid(coords), expected, atol=2e-5, rtol=1e-5)


def test_pair_stores_level0_once_and_lowmem_stores_no_volume():
    fmap0, fmap1 = feature_maps(5, shape=(1, 16, 32, 32))
    block = FullCorrBlock(num_levels=4, radius=4)
    block.build_pair(fmap0, fmap1)
    pixels = 32 * 32
    coarse = pixels * (16 * 16 + 8 * 8 + 4 * 4)
    assert block.pyramid_bytes() == 4 * (pixels * pixels + 2 * coarse)
    assert block.pyramid_bytes() == full_pyramid_bytes(256, 256, itemsize=4,
                                                       both_directions=True)
    lean = LowMemCorrBlock(num_levels=4, radius=4)
    lean.build_pair(fmap0, fmap1)
    assert lean.pyramid_bytes() < block.pyramid_bytes() / 10


def test_full_pyramid_sizes_at_1600():
    # docs/gpu.md: the sizes quoted there (6.4 GB level 0, 8.5 GB for one fp32 pyramid)
    # and why a half-precision pair fits an 8 GB budget.
    assert full_pyramid_bytes(1600, 1600, itemsize=4, both_directions=False) == \
        pytest.approx(8.5e9, rel=0.01)
    assert 4 * 200 ** 4 == pytest.approx(6.4e9)
    assert full_pyramid_bytes(1600, 1600, itemsize=2, both_directions=True) < 5.4e9


@pytest.mark.parametrize('make', BLOCKS)
def test_far_and_nan_centroids_give_zero_features(make):
    fmap1, fmap2 = feature_maps(6, shape=(1, 16, 16, 16))
    block = make(num_levels=4, radius=3)
    block.build_pyramid(fmap1, fmap2)
    coords = torch.full((1, 2, 16, 16), 1e9)
    coords[0, :, :8] = math.nan
    coords[0, 0, 12:] = -1e9
    features = block.index_pyramid(coords)
    assert torch.equal(features, torch.zeros_like(features))


def test_lowmem_chunking_does_not_change_features():
    fmap1, fmap2 = feature_maps(7)
    coords = centroids(8, 2, 17, 22)
    results = []
    for chunk_bytes in (1, 10_000, 1 << 30):
        block = LowMemCorrBlock(num_levels=4, radius=4, chunk_bytes=chunk_bytes)
        block.build_pyramid(fmap1, fmap2)
        results.append(block.index_pyramid(coords))
    torch.testing.assert_close(results[0], results[2], atol=1e-6, rtol=0)
    torch.testing.assert_close(results[1], results[2], atol=1e-6, rtol=0)


@pytest.mark.parametrize('make', BLOCKS)
def test_bad_use_is_refused(make):
    block = make(num_levels=4, radius=3)
    with pytest.raises(ValueError, match='build_pyramid'):
        block.index_pyramid(torch.zeros(1, 2, 16, 16))
    with pytest.raises(ValueError, match='one shape'):
        block.build_pyramid(torch.zeros(1, 8, 16, 16), torch.zeros(1, 8, 16, 17))
    with pytest.raises(ValueError, match='at least 16 pixels'):
        block.build_pyramid(torch.zeros(1, 8, 15, 16), torch.zeros(1, 8, 15, 16))
    with pytest.raises(ValueError, match='chunk_bytes'):
        LowMemCorrBlock(chunk_bytes=0)


def swapped_flow(model, block, image0, image1, iterations):
    """model's flow with its corr_block replaced by block (restored afterwards)."""
    original = model.corr_block
    model.corr_block = block
    try:
        with torch.no_grad():
            return model(image0, image1, num_flow_updates=iterations)[-1]
    finally:
        model.corr_block = original


def test_swapped_blocks_keep_the_flow_of_pretrained_raft_small(raft_small_weights):
    model = raft_weights.build_model('small').eval()
    model.load_state_dict(raft_weights.read_checkpoint(raft_small_weights, 'small'))
    images = [torch.from_numpy(np.repeat(image[..., None], 3, 2)).permute(2, 0, 1)[None]
              .float() * (2 / 255) - 1 for image in shifted_pair((128, 136), (2.5, 0.5), seed=3)]
    with torch.no_grad():
        expected = model(*images, num_flow_updates=4)[-1]
    # The pretrained model moves towards the shift (the comparison is about real flow;
    # 4 iterations do not converge).
    assert 1.8 < float(expected[0, 0, 32:96, 32:96].median()) < 3.0
    for block in (FullCorrBlock(num_levels=4, radius=3), LowMemCorrBlock(num_levels=4, radius=3)):
        flow = swapped_flow(model, block, *images, iterations=4)
        torch.testing.assert_close(flow, expected, atol=1e-3, rtol=0)


def test_swapped_blocks_keep_the_flow_of_raft_large():
    torch.manual_seed(0)  # random weights: plumbing of the radius-4 variant only
    model = raft_weights.build_model('large').eval()
    image0 = torch.rand(1, 3, 128, 128) * 2 - 1
    image1 = torch.roll(image0, 3, dims=-1)
    with torch.no_grad():
        expected = model(image0, image1, num_flow_updates=2)[-1]
    for block in (FullCorrBlock(num_levels=4, radius=4), LowMemCorrBlock(num_levels=4, radius=4)):
        flow = swapped_flow(model, block, image0, image1, iterations=2)
        torch.testing.assert_close(flow, expected, atol=1e-4, rtol=0)
