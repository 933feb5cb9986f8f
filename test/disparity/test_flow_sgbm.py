"""OpenCV SGBM backend along each ERP axis: flow form, sign, invalid pixels, backward."""
import numpy as np
import pytest

from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.disparity.flow.sgbm import SgbmFlow
from test_flow_texture import shifted_pair

SHAPE = (96, 128)
NUM_DISPARITIES = 16


def along(flow, axis):
    """The axis channel, NaN outside the part of each line SGBM can match."""
    channel = flow[..., axis]
    start = NUM_DISPARITIES + 4
    return channel[8:-8, start:-8] if axis == 0 else channel[start:-8, 8:-8]


@pytest.mark.parametrize('axis', [0, 1])
@pytest.mark.parametrize('disparity', [5.0, 4.4])
def test_sgbm_disparity_along_axis_as_negative_flow(axis, disparity):
    # cam1 sees content at u0 - d: image1's content is image0's moved by -d along the axis
    shift = (-disparity, 0.0) if axis == 0 else (0.0, -disparity)
    image0, image1 = shifted_pair(SHAPE, shift, seed=2)
    flow = make_backend('sgbm', axis=axis, num_disparities=NUM_DISPARITIES)(image0, image1)
    assert flow.shape == SHAPE + (2,) and flow.dtype == np.float32
    channel = along(flow, axis)
    assert np.isfinite(channel).mean() > 0.9
    # measured: the mean lands within 0.17 px of a sub-pixel disparity (SGBM's parabola fit
    # pulls towards whole pixels) and within 0.004 px of a whole one
    bound = 0.02 if disparity.is_integer() else 0.3
    assert abs(np.nanmean(channel) + disparity) < bound
    other = flow[..., 1 - axis]
    np.testing.assert_array_equal(other[np.isfinite(other)], 0.0)
    np.testing.assert_array_equal(np.isnan(other), np.isnan(flow[..., axis]))


@pytest.mark.parametrize('axis', [0, 1])
def test_sgbm_matches_up_to_the_border_and_refuses_partners_outside(axis):
    image0, image1 = shifted_pair(SHAPE, (-3.0, 0.0) if axis == 0 else (0.0, -3.0), seed=8)
    flow = make_backend('sgbm', axis=axis, num_disparities=NUM_DISPARITIES)(image0, image1)
    channel = flow[..., axis] if axis == 0 else flow[..., axis].T
    # no match kept points outside image1 (pixels 0..2, whose partner u0 - 3 lies outside,
    # are invalid or matched to a wrong pixel inside: widening cannot recover them)
    columns = np.arange(channel.shape[1])[None, :]
    assert not (columns + channel < -0.5).any()
    # the next ones, inside OpenCV's own unmatched band of num_disparities pixels, are
    # matched because the images are widened there
    band = channel[8:-8, 4:NUM_DISPARITIES]
    assert np.isfinite(band).mean() > 0.9
    assert np.nanmedian(np.abs(band + 3.0)) < 0.1


@pytest.mark.parametrize('axis', [0, 1])
def test_sgbm_backward_flow_points_back(axis):
    shift = (-6.0, 0.0) if axis == 0 else (0.0, -6.0)
    image0, image1 = shifted_pair(SHAPE, shift, seed=9)
    backend = make_backend('sgbm', axis=axis, num_disparities=NUM_DISPARITIES)
    forward, backward = backend.forward_backward(image0, image1)
    assert abs(np.nanmean(along(forward, axis)) + 6.0) < 0.02
    # backward is flow from image1 to image0; its unmatched border is at the far end
    channel = backward[..., axis]
    stop = -(NUM_DISPARITIES + 4)
    inner = channel[8:-8, 8:stop] if axis == 0 else channel[8:stop, 8:-8]
    assert np.isfinite(inner).mean() > 0.9
    assert abs(np.nanmean(inner) - 6.0) < 0.02


@pytest.mark.parametrize('options, message', [
    ({'num_disparities': 24}, 'num_disparities must be a multiple of 16, got 24'),
    ({'block_size': 4}, 'block_size must be odd and <= 255, got 4'),
    ({'p1': 100, 'p2': 50}, 'p2 must be greater than p1 = 100, got 50'),
    ({'mode': 'fast'}, r"mode must be one of \('sgbm', 'hh', 'sgbm_3way', 'hh4'\), got 'fast'"),
])
def test_bad_sgbm_options_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        make_backend('sgbm', **options)
    with pytest.raises(ValueError, match='axis must be 0 or 1, got 2'):
        SgbmFlow(axis=2)


def test_lines_shorter_than_search_range_are_refused():
    image = np.zeros((100, 20), np.uint8)
    with pytest.raises(ValueError, match=r'at least 19 pixels along it .*got shape \(100, 18\)'):
        make_backend('sgbm', axis=0, num_disparities=16, block_size=5)(image[:, :18],
                                                                       image[:, :18])
    make_backend('sgbm', axis=1, num_disparities=16)(image, image)  # 100 rows suffice on axis 1


def test_a_pipeline_too_short_for_the_search_range_stops_at_construction():
    from sphstereo_ros.geometry.rig import make_rig
    from sphstereo_ros.disparity.pipeline import StereoPipeline
    rig = make_rig(fisheye_size=96, erp_size=(64, 64))
    with pytest.raises(ValueError, match=r"^erp.width x erp.height: 64 x 64 is too small for "
                                         r"flow backend 'sgbm' as set \(sgbm along "
                                         r'axis 0 needs images of at least 99 pixels'):
        StereoPipeline(rig=rig, backend=make_backend('sgbm', axis=0, num_disparities=96))
    StereoPipeline(rig=rig, backend=make_backend('sgbm', axis=0, num_disparities=48))

