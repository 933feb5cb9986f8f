"""Pictures: colour maps, epipolar lines and the pipeline overview."""
import numpy as np
import pytest

from sphstereo_ros.disparity.visualize import (colour_disparity, colour_error, epipolar_lines,
                                               overview)

GREEN = (0, 255, 0)


def test_invalid_disparity_is_black_and_the_scale_saturates():
    disparity = np.array([[np.nan, 0.0, 5.0, 10.0, 20.0]], np.float32)
    picture = colour_disparity(disparity, max_px=10.0)
    assert picture.shape == (1, 5, 3) and picture.dtype == np.uint8
    assert not picture[0, 0].any() and picture[0, 1].any()
    np.testing.assert_array_equal(picture[0, 3], picture[0, 4])  # 10 and 20 px: hottest
    assert not np.array_equal(picture[0, 1], picture[0, 2])
    error = colour_error(np.array([[np.nan, 0.0, 3.0, -9.0]]))
    assert tuple(error[0, 0]) == (60, 20, 0) and error[0, 1].max() <= 5  # inferno: near black
    np.testing.assert_array_equal(error[0, 2], error[0, 3])  # |error| >= max_px: brightest


@pytest.mark.parametrize('axis', [0, 1])
def test_epipolar_lines_follow_the_disparity_axis(axis):
    erp = np.full((90, 90), 100, np.uint8)
    picture = epipolar_lines(erp, axis, count=8)
    green = np.all(picture == GREEN, axis=-1)
    lines = np.flatnonzero(green.all(axis=1 - axis))
    # axis 0 (left_right): whole rows are green; axis 1 (top_bottom): whole columns.
    assert len(lines) == 8 and np.all(np.diff(lines) == 10)
    assert green.sum() == 8 * 90
    assert erp.max() == 100  # the input is left alone


def test_overview_stacks_three_rows_of_two_tiles():
    rng = np.random.default_rng(0)
    fisheye = rng.integers(0, 256, (200, 200, 3), np.uint8)
    erp = rng.integers(0, 256, (64, 80, 3), np.uint8)
    disparity = np.full((64, 80), 4.0, np.float32)
    disparity[:, :10] = np.nan
    truth = disparity + 0.5
    picture = overview(fisheye0=fisheye, fisheye1=fisheye, erp0=erp, erp1=erp,
                       disparity=disparity, ground_truth=truth, disparity_axis=0, tile=128,
                       title='test')
    assert picture.shape == (128 // 12 + 3 * 128, 256, 3)
    body = picture[128 // 12:]
    disparity_tile = body[256:, :128]
    # Invalid columns (the left eighth) are black below the caption.
    assert not disparity_tile[40:, :12].any() and disparity_tile[40:, 24:].any()
    without_truth = overview(fisheye0=fisheye, fisheye1=fisheye, erp0=erp, erp1=erp,
                             disparity=disparity, disparity_axis=1, tile=128)
    assert without_truth.shape == (3 * 128, 256, 3)
    validity = without_truth[256:, 128:]
    assert not validity[40:, :12].any() and np.all(validity[40:, 24:] == 255)
