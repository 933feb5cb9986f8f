"""depth.min_range_m and depth.max_range_m bound the range pixel by pixel, on both
orientations and both paths: the range of a disparity depends on the baseline angle, so
one largest disparity for the whole grid let points about a baseline from cam0 through
near the poles of the baseline axis."""
import math

import numpy as np
import pytest

from sphstereo_ros.config import DepthConfig, EacsConfig, SearchConfig
from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.geometry.triangulation import (max_disparity_map, max_disparity_px,
                                                  points_in_cam0, range_from_angles,
                                                  range_from_disparity)
from sphstereo_ros.params import ConfigError
from sphstereo_ros.synthetic.dataset import generate_dataset
from sphstereo_ros.synthetic.reader import Dataset


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_the_limit_map_is_where_the_range_formula_reaches_the_minimum(orientation):
    grid = make_rig(orientation=orientation, fisheye_size=64, erp_size=(96, 80)).erp
    baseline, min_range = 0.25, 0.6
    limit = max_disparity_map(grid, baseline, min_range)
    along = grid.width if grid.disparity_axis == 0 else grid.height
    assert limit.shape == ((1, along) if grid.disparity_axis == 0 else (along, 1))
    alpha = grid.alpha_centres()
    delta = limit.ravel().astype(np.float64) / grid.f_alpha
    # at the limit the range is the minimum; a little above it, below the minimum
    np.testing.assert_allclose(range_from_angles(alpha, delta, baseline)[delta > 0],
                               min_range, rtol=1e-5)
    above = delta + 1e-3
    assert np.all(range_from_angles(alpha, above, baseline) < min_range)
    assert limit.max() == pytest.approx(max_disparity_px(grid, baseline, min_range), rel=2e-3)
    assert limit.ravel()[0] < 0.05 * limit.max()  # at the poles almost nothing passes
    assert max_disparity_map(grid, baseline, 0.0) == math.inf


@pytest.fixture(scope='module', params=['left_right', 'top_bottom'])
def room(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp('limits') / request.param
    generate_dataset(folder, orientation=request.param, frames=1, seed=3, erp_size=(128, 128),
                     fisheye_size=192, scene='room')
    data = Dataset(folder)
    return data.rig, data.read_frame(0)


def _run(rig, frame, **limits):
    # the full-range search reaches down to the minimum range by design, and the
    # confidence weighs a pixel against its valid neighbours, so both would answer
    # differently with and without a limit: off, the limits alone are compared
    pipeline = StereoPipeline(rig=rig, backend=make_backend('dis', seed='none'),
                              depth=DepthConfig(**limits), search=SearchConfig(enabled=False),
                              eacs=EacsConfig(confidence_threshold=0.0))
    return pipeline(frame.image0, frame.image1)


def test_no_range_or_point_closer_than_the_minimum_and_the_rest_kept(room):
    rig, frame = room
    free = _run(rig, frame)
    # the defect: near the poles, disparities within the grid-wide bound had ranges
    # down to a fraction of the minimum
    bound = max_disparity_px(rig.erp, rig.baseline, 1.0)
    with np.errstate(invalid='ignore'):
        leaked = (free.disparity <= bound) & (free.range_m < 1.0)
    assert leaked.sum() > 50
    limited = _run(rig, frame, min_range_m=1.0)
    with np.errstate(invalid='ignore'):
        assert not np.any(limited.range_m < 1.0)
        implied = range_from_disparity(limited.disparity, rig.erp, rig.baseline)
        assert not np.any(implied < 1.0)  # the disparity is refused too, not just the range
    points = points_in_cam0(limited.range_m, rig.erp, rig.R_rect0)
    norms = np.linalg.norm(points.reshape(-1, 3), axis=1)
    assert np.nanmin(norms) >= 1.0 - 1e-5
    # exactly the pixels whose range was below the minimum are refused; the rest are kept
    with np.errstate(invalid='ignore'):
        refused = free.range_m < 1.0
        kept = free.range_m >= 1.0 + 1e-4  # clear of float32 rounding at the bound
    assert np.isnan(limited.range_m[refused]).all()
    np.testing.assert_array_equal(limited.range_m[kept], free.range_m[kept])
    # and against the ground truth, the refused pixels were mostly wrong ones: what is
    # truly beyond the minimum and not occluded is still measured, within a few percent
    far = np.isfinite(frame.range) & (frame.range > 1.2) & ~frame.occluded
    measured = far & np.isfinite(limited.range_m)
    assert measured.sum() > 0.9 * far.sum()
    error = np.abs(limited.range_m - frame.range)[measured] / frame.range[measured]
    assert np.median(error) < 0.05


def test_the_maximum_range_drops_far_ranges_and_keeps_their_disparity(room):
    rig, frame = room
    free = _run(rig, frame)
    limited = _run(rig, frame, max_range_m=2.0)
    with np.errstate(invalid='ignore'):
        assert not np.any(limited.range_m > 2.0)
        dropped = free.range_m > 2.0
    assert dropped.sum() > 100
    np.testing.assert_array_equal(limited.disparity, free.disparity)
    near = np.isfinite(free.range_m) & ~dropped
    np.testing.assert_array_equal(limited.range_m[near], free.range_m[near])


def test_limits_that_contradict_each_other_are_refused():
    with pytest.raises(ConfigError, match=r'depth.max_range_m: got 1.0, expected 0 \(no limit\) '
                                          r'or more than depth.min_range_m 2.0'):
        DepthConfig(min_range_m=2.0, max_range_m=1.0)
    with pytest.raises(ConfigError, match='depth.max_range_m: expected a finite number >= 0'):
        DepthConfig(max_range_m=-1.0)


def test_the_device_path_applies_the_same_limits():
    torch = pytest.importorskip('torch')
    from sphstereo_ros.device.pipeline import DevicePipeline
    rig = make_rig(fisheye_size=96, erp_size=(64, 64))
    torch.manual_seed(0)
    raft = make_backend('raft_small', iterations=1, device='cpu')  # random: limits only
    image = np.random.default_rng(0).integers(0, 255, (96, 96, 3), dtype=np.uint8)
    shifted = np.roll(image, -3, axis=1)
    limits = dict(min_range_m=0.6, max_range_m=3.0)
    host = StereoPipeline(rig=rig, backend=raft, depth=DepthConfig(**limits))(image, shifted)
    device = DevicePipeline(rig=rig, raft=raft, depth=DepthConfig(**limits))(image, shifted)
    for result in (host, device):
        with np.errstate(invalid='ignore'):
            assert not np.any(result.range_m < 0.6) and not np.any(result.range_m > 3.0)
            implied = range_from_disparity(result.disparity, rig.erp, rig.baseline)
            assert not np.any(implied < 0.6)
