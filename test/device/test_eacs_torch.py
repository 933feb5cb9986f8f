"""EACS and range on tensors (eacs_torch.py, triangulation_torch.py) against the numpy versions."""
import math

import numpy as np
import pytest
import torch

from sphstereo_ros.device.eacs import masked_percentiles, select_disparity_torch
from sphstereo_ros.device.triangulation import alpha0_tensor, range_from_disparity_torch
from sphstereo_ros.disparity.eacs import select_disparity
from sphstereo_ros.geometry.erp import ErpGrid
from sphstereo_ros.geometry.triangulation import range_from_disparity

SETTINGS = dict(negative_tolerance_px=0.5, max_disparity_px=6.0)


def flows(seed, *, integer: bool, shape=(48, 64)):
    """Forward and backward flows of a smooth disparity, with noise, NaN and a bad patch."""
    rng = np.random.default_rng(seed)
    h, w = shape
    v, u = np.mgrid[0:h, 0:w]
    d = 3 + 2 * np.sin(u / 7.0) + np.cos(v / 5.0)
    forward = np.stack([-d + rng.normal(0, 0.3, shape), rng.normal(0, 0.3, shape)], -1)
    backward = np.stack([d + rng.normal(0, 0.4, shape), rng.normal(0, 0.3, shape)], -1)
    forward[10:20, 30:40, 0] += 5.0  # a patch that fails the round trip
    forward[2:6, 50:60, 0] = 0.3     # slightly negative disparity: sky
    if integer:
        forward, backward = np.round(forward), np.round(backward)
    forward[5, 5] = np.nan
    in_view = rng.random(shape) > 0.1
    return forward.astype(np.float32), backward.astype(np.float32), in_view


def both(forward, backward, in_view, axis, consistency_px):
    expected = select_disparity(forward, axis=axis, in_view=in_view, backward_flow=backward,
                                consistency_px=consistency_px, **SETTINGS)
    got = select_disparity_torch(torch.from_numpy(forward).permute(2, 0, 1), axis=axis,
                                 in_view=torch.from_numpy(in_view),
                                 backward_flow=torch.from_numpy(backward).permute(2, 0, 1),
                                 consistency_px=consistency_px, **SETTINGS)
    return expected, got


@pytest.mark.parametrize('axis', [0, 1])
def test_integer_flows_give_exactly_the_numpy_result(axis):
    # Integer flows sample whole pixels, where cv2's 1/32-pixel interpolation table and
    # exact bilinear sampling agree; 1.1 px keeps round trips off the threshold itself.
    expected, got = both(*flows(1, integer=True), axis, 1.1)
    np.testing.assert_array_equal(got.valid.numpy(), expected.valid)
    np.testing.assert_array_equal(got.occluded.numpy(), expected.occluded)
    assert expected.occluded.sum() > 100 and expected.valid.sum() > 1000
    np.testing.assert_array_equal(got.disparity.numpy(), expected.disparity)
    np.testing.assert_allclose(got.orthogonal.numpy(),
                               [expected.orthogonal_median, expected.orthogonal_p95], atol=1e-6)


@pytest.mark.parametrize('axis', [0, 1])
def test_fractional_flows_differ_only_by_interpolation_rounding(axis):
    expected, got = both(*flows(2, integer=False), axis, 1.0)
    disagree = got.occluded.numpy() != expected.occluded
    assert disagree.mean() < 0.01
    np.testing.assert_array_equal(got.valid.numpy() | disagree, expected.valid | disagree)
    same = got.valid.numpy() & expected.valid
    np.testing.assert_allclose(got.disparity.numpy()[same], expected.disparity[same], atol=1e-6)
    np.testing.assert_allclose(got.orthogonal.numpy(),
                               [expected.orthogonal_median, expected.orthogonal_p95], atol=0.02)


def test_without_backward_flow_nothing_is_occluded():
    forward, _, in_view = flows(3, integer=False)
    expected = select_disparity(forward, axis=0, in_view=in_view, **SETTINGS)
    got = select_disparity_torch(torch.from_numpy(forward).permute(2, 0, 1), axis=0,
                                 in_view=torch.from_numpy(in_view), **SETTINGS)
    assert not got.occluded.any()
    np.testing.assert_array_equal(got.valid.numpy(), expected.valid)
    np.testing.assert_allclose(got.disparity.numpy(), expected.disparity, atol=1e-6)


@pytest.mark.parametrize('count', [1, 2, 7, 1000])
def test_masked_percentiles_equal_numpy(count):
    rng = np.random.default_rng(count)
    values = rng.normal(size=2 * count).astype(np.float32)
    mask = np.zeros(2 * count, bool)
    mask[rng.choice(2 * count, count, replace=False)] = True
    got = masked_percentiles(torch.from_numpy(values), torch.from_numpy(mask), (50.0, 95.0))
    np.testing.assert_allclose(got.numpy(), np.percentile(values[mask], [50, 95]), atol=1e-6)


def test_masked_percentiles_of_nothing_are_nan():
    got = masked_percentiles(torch.ones(5), torch.zeros(5, dtype=torch.bool), (50.0, 95.0))
    assert torch.isnan(got).all()


def test_range_equals_numpy():
    grid = ErpGrid(orientation='top_bottom', width=40, height=30)
    rng = np.random.default_rng(4)
    disparity = rng.uniform(-1.0, 8.0, (30, 40)).astype(np.float32)
    disparity[3, :5] = np.nan
    disparity[4, :5] = 0.0
    disparity[5, :5] = math.pi * grid.f_alpha + 1.0  # delta beyond pi
    expected = range_from_disparity(disparity, grid, 0.25)
    got = range_from_disparity_torch(torch.from_numpy(disparity),
                                     alpha0_tensor(grid, device='cpu'),
                                     f_alpha=grid.f_alpha, baseline=0.25).numpy()
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    np.testing.assert_allclose(got, expected, rtol=1e-4)


def test_bad_shapes_are_refused():
    flow = torch.zeros(2, 8, 9)
    with pytest.raises(ValueError, match=r'flow: expected shape \(2, H, W\)'):
        select_disparity_torch(torch.zeros(8, 9, 2), axis=0, in_view=torch.ones(8, 9, dtype=bool))
    with pytest.raises(ValueError, match='in_view'):
        select_disparity_torch(flow, axis=0, in_view=torch.ones(9, 8, dtype=bool))
    with pytest.raises(ValueError, match='axis'):
        select_disparity_torch(flow, axis=2, in_view=torch.ones(8, 9, dtype=bool))
    with pytest.raises(ValueError, match='backward_flow'):
        select_disparity_torch(flow, axis=0, in_view=torch.ones(8, 9, dtype=bool),
                               backward_flow=torch.zeros(2, 8, 8))
    with pytest.raises(ValueError, match='disparity_px'):
        range_from_disparity_torch(torch.zeros(3, 4), torch.zeros(4, 3), f_alpha=1.0,
                                   baseline=1.0)


def test_inside_image_equals_numpy():
    from sphstereo_ros.disparity.eacs import inside_image
    from sphstereo_ros.device.eacs import inside_image_torch
    rng = np.random.default_rng(9)
    flow = rng.uniform(-40, 40, (30, 50, 2)).astype(np.float32)
    flow[3, 4] = np.nan
    flow[0, 0] = (-0.5, -0.5)   # exactly on the edge: inside
    flow[0, 1] = (48.5, 29.5)   # to (49.5, 29.5): inside
    flow[0, 2] = (47.6, 0.0)    # to (49.6, 0): outside
    expected = inside_image(flow)
    got = inside_image_torch(torch.from_numpy(flow).permute(2, 0, 1)).numpy()
    np.testing.assert_array_equal(got, expected)
    assert expected[0, 0] and expected[0, 1] and not expected[0, 2] and not expected[3, 4]
    assert 0.2 < expected.mean() < 0.8
