"""The full-range search (sphstereo_ros.disparity.search): it reaches the disparities
the minimum range allows, DIS started from it gets a near object right that DIS alone
puts too far, SGBM's automatic range covers the bound, and EACS's search rules."""
import math

import numpy as np
import pytest

from sphstereo_ros.config import EacsConfig, SearchConfig, pipeline_config
from sphstereo_ros.disparity.eacs import select_disparity
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.disparity.search import EpipolarSearch, SearchResult, search_bound
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.geometry.triangulation import max_disparity_map
from sphstereo_ros.params import ConfigError
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.primitives import Box, Material
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.tracer import Scene

BASELINE = 0.125
ORIENTATIONS = ('left_right', 'top_bottom')


def _noise(seed: int, shape) -> np.ndarray:
    """Smooth random texture, uint8 (blurred noise: matchable at every scale)."""
    import cv2
    rng = np.random.default_rng(seed)
    image = cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), 1.5)
    image = (image - image.mean()) / image.std() * 50 + 128
    return np.clip(image, 0, 255).astype(np.uint8)


@pytest.mark.parametrize('axis', [0, 1])
@pytest.mark.parametrize('scale', [1, 2, 4])
def test_the_search_finds_a_large_shift_near_its_bound(axis, scale):
    """A textured pair shifted by 70 px along the axis, with a bound of 76 px: the
    search's answer is the shift within a step of the reduced grid."""
    shift, size = 70, 192
    wide = _noise(axis, (size, size + shift) if axis == 0 else (size + shift, size))
    if axis == 0:  # cam0 pixel u sees what cam1 shows at u - shift
        image0, image1 = wide[:, :size], wide[:, shift:]
    else:
        image0, image1 = wide[:size, :], wide[shift:, :]
    image0, image1 = np.ascontiguousarray(image0), np.ascontiguousarray(image1)
    search = EpipolarSearch(axis=axis, shape=(size, size), max_disparity_px=76.0, scale=scale)
    assert search.scale == scale and (search.steps - 1) * scale >= 76
    found = search(image0, image1)
    inner = np.zeros((size, size), bool)
    if axis == 0:
        inner[8:-8, shift + 8:-8] = True
    else:
        inner[shift + 8:-8, 8:-8] = True
    answered = np.isfinite(found.disparity) & inner
    assert answered.sum() > 0.8 * inner.sum()
    error = np.abs(found.disparity[answered] - shift)
    assert np.mean(error <= scale) > 0.95, np.percentile(error, [50, 95])
    # the answer as a start: -d along the axis, nothing across it
    flow = found.flow(axis=axis)
    assert np.all(flow[..., 1 - axis] == 0)
    assert np.allclose(flow[..., axis][answered], -found.disparity[answered])


def test_the_search_takes_a_smaller_scale_on_a_short_grid_and_refuses_a_hopeless_one():
    search = EpipolarSearch(axis=0, shape=(64, 64), max_disparity_px=20.0, scale=4)
    assert search.scale == 2  # 16 reduced pixels cannot hold a search of 16 + 3
    with pytest.raises(ValueError, match='needs more than 16 px along the disparity axis'):
        EpipolarSearch(axis=0, shape=(16, 16), max_disparity_px=15.0, scale=4)
    with pytest.raises(ValueError, match='scale'):
        EpipolarSearch(axis=0, shape=(64, 64), max_disparity_px=20.0, scale=3)


def _near_board_pair(orientation: str):
    """A rig of 0.125 m baseline and a noise-textured board 0.17 m ahead (1.36 baselines)
    in front of a textured room: images and ground truth."""
    rig = make_rig(orientation=orientation, baseline=BASELINE, fisheye_size=200,
                   fov_deg=195.0, erp_size=(160, 160))
    texture = Material(colour_a=(0.1, 0.1, 0.1), colour_b=(0.9, 0.9, 0.9), noise_scale=0.3,
                       noise_octaves=6, noise_contrast=0.9)
    room = Box(centre=(0.0, 0.0, 0.0), half_size=(2.0, 1.5, 2.0), material=texture)
    board = Box(centre=tuple(np.array([0.0, 0.0, 0.17]) + rig.cam1_centre / 2 *
                             np.array([1.0, 1.0, 0.0])), half_size=(0.12, 0.12, 0.005),
                material=Material(colour_a=(0.1, 0.1, 0.1), colour_b=(0.9, 0.9, 0.9),
                                  noise_scale=0.05, noise_octaves=5, noise_contrast=0.9))
    scene = Scene(primitives=(room, board))
    image0, image1 = render_pair(scene, rig, supersampling=1)
    return rig, image0, image1, compute_ground_truth(scene, rig)


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_a_near_board_dis_alone_puts_too_far_is_right_from_the_search(orientation):
    rig, image0, image1, truth = _near_board_pair(orientation)
    board = np.isfinite(truth.disparity) & (truth.range < 0.3)
    assert board.sum() > 2000 and np.nanmax(truth.disparity[board]) > 30

    def scored(params):
        result = StereoPipeline.from_config(pipeline_config(
            {'depth.min_range_m': 0.15, **params}, rig=rig))(image0, image1)
        valid = board & np.isfinite(result.disparity)
        wrong = valid & (np.abs(result.disparity - truth.disparity) > 3.0)
        return valid.sum(), wrong.sum(), result

    # before the search and the confidence: valid, and too far
    valid, wrong, _ = scored({'flow.dis.seed': 'none', 'search.enabled': False,
                              'eacs.confidence_threshold': 0.0})
    assert valid > 0.1 * board.sum() and wrong > 0.9 * valid
    # the search alone gets it right
    valid, wrong, result = scored({'eacs.confidence_threshold': 0.0})
    assert valid > 0.5 * board.sum() and wrong < 0.02 * valid, (valid, wrong)
    # and the default threshold keeps it so, with fewer pixels
    valid, wrong, result = scored({})
    assert valid > 0.25 * board.sum() and wrong < 0.02 * valid, (valid, wrong)
    assert result.search is not None and result.timings['search'] > 0


@pytest.mark.parametrize('orientation', ORIENTATIONS)
@pytest.mark.parametrize('min_range', [0.0, 0.2, 0.6])
def test_sgbm_auto_covers_the_bound_at_every_pixel(orientation, min_range):
    rig = make_rig(orientation=orientation, baseline=BASELINE, fisheye_size=200,
                   fov_deg=195.0, erp_size=(160, 128))
    pipeline = StereoPipeline.from_config(pipeline_config(
        {'flow.backend': 'sgbm', 'depth.min_range_m': min_range}, rig=rig))
    backend = pipeline.backend
    nearest = min_range or SearchConfig().default_min_range_baselines * BASELINE
    bound = np.broadcast_to(max_disparity_map(rig.erp, BASELINE, nearest),
                            (rig.erp.height, rig.erp.width))
    reach = backend.min_disparity + backend.num_disparities - 1
    assert backend.auto and reach >= bound.max() and backend.num_disparities % 16 == 0
    assert reach - 16 < bound.max()  # the smallest multiple of 16 that covers it
    assert pipeline.notes == []


def test_an_explicit_sgbm_range_wins_with_a_warning_when_short():
    rig = make_rig(orientation='left_right', baseline=BASELINE, fisheye_size=200,
                   fov_deg=195.0, erp_size=(160, 128))
    pipeline = StereoPipeline.from_config(pipeline_config(
        {'flow.backend': 'sgbm', 'flow.sgbm.num_disparities': 16,
         'depth.min_range_m': 0.2}, rig=rig))
    assert pipeline.backend.num_disparities == 16 and len(pipeline.notes) == 1
    needed = 16 * math.ceil((math.floor(np.max(search_bound(rig.erp, BASELINE, 0.2, 1.5)))
                             + 1) / 16)
    assert pipeline.notes[0].startswith('flow.sgbm.num_disparities 16 searches up to 15 px')
    assert f'set it to {needed}, or 0 (auto)' in pipeline.notes[0]
    wide = StereoPipeline.from_config(pipeline_config(
        {'flow.backend': 'sgbm', 'flow.sgbm.num_disparities': needed,
         'depth.min_range_m': 0.2}, rig=rig))
    assert wide.notes == []


def _found(disparity, textured):
    disparity = np.asarray(disparity, np.float32)
    return SearchResult(disparity=disparity, backward=disparity,
                        textured=np.asarray(textured, bool))


def test_eacs_rejects_textured_pixels_without_an_answer_and_disagreements():
    # six pixels far enough from the edge that their matches lie inside the image
    width, at = 120, slice(110, 116)
    flow = np.zeros((1, width, 2), np.float32)
    flow[0, at, 0] = -np.array([10.0, 10.0, 10.0, 100.0, 10.0, 10.0])
    disparity = np.full((1, width), np.nan, np.float32)
    textured = np.zeros((1, width), bool)
    disparity[0, at] = [np.nan, np.nan, 15.0, 104.5, 14.0, 10.5]
    textured[0, at] = [True, False, True, True, True, True]
    result = select_disparity(flow, axis=0, in_view=np.ones((1, width), bool),
                              search=_found(disparity, textured), agreement_px=4.0)
    # 0: textured, no answer; 1: no texture, no say; 2: 5 px off; 3: 4.5 px but under 5 %
    # of 104.5; 4: 4 px exactly (kept); 5: agrees
    assert result.ambiguous[0, at].tolist() == [True, False, False, False, False, False]
    assert result.disagrees[0, at].tolist() == [False, False, True, False, False, False]
    assert result.valid[0, at].tolist() == [False, True, False, True, True, True]
    assert result.valid[0, :110].all()  # zero disparity, no texture: no say
    assert result.rejected() == {'occluded': 0, 'ambiguous': 1, 'disagrees': 1, 'speckles': 0}
    plain = select_disparity(flow, axis=0, in_view=np.ones((1, width), bool))
    assert plain.valid.all() and 'ambiguous' not in plain.rejected()


def test_search_settings_are_checked_and_the_search_can_be_switched_off():
    with pytest.raises(ConfigError, match='search.scale: got 3, expected 1, 2 or 4'):
        SearchConfig(scale=3)
    with pytest.raises(ConfigError, match='search.default_min_range_baselines'):
        pipeline_config({'search.default_min_range_baselines': 1.0},
                        rig=make_rig(erp_size=(64, 64), fisheye_size=80))
    with pytest.raises(ConfigError, match='search.seed: unknown parameter'):
        pipeline_config({'search.seed': 1}, rig=make_rig(erp_size=(64, 64), fisheye_size=80))
    with pytest.raises(ConfigError, match='eacs.ambiguity_check'):
        EacsConfig(ambiguity_check='yes')
    rig = make_rig(erp_size=(64, 64), fisheye_size=80)
    off = StereoPipeline.from_config(pipeline_config({'search.enabled': False}, rig=rig))
    image = _noise(3, (80, 80))
    result = off(image, image)
    assert off.search is None and result.search is None and 'ambiguous' not in result.rejected
    on = StereoPipeline.from_config(pipeline_config({}, rig=rig))
    assert on.search is not None and on.search.scale == 2  # 64 px: too short for 4
    assert on.search_min_range_m == pytest.approx(1.5 * rig.baseline)


def _periodic_board_pair(orientation: str):
    """The rig of :func:`_near_board_pair` and a board 1.36 baselines away covered in a
    pure checkerboard (cells of 15 mm, almost no other texture)."""
    rig = make_rig(orientation=orientation, baseline=BASELINE, fisheye_size=200,
                   fov_deg=195.0, erp_size=(160, 160))
    room = Box(centre=(0.0, 0.0, 0.0), half_size=(2.0, 1.5, 2.0),
               material=Material(colour_a=(0.1, 0.1, 0.1), colour_b=(0.9, 0.9, 0.9),
                                 noise_scale=0.3, noise_octaves=6, noise_contrast=0.9))
    board = Box(centre=tuple(np.array([0.0, 0.0, 0.17]) + rig.cam1_centre / 2 *
                             np.array([1.0, 1.0, 0.0])), half_size=(0.12, 0.12, 0.005),
                material=Material(colour_a=(0.1, 0.1, 0.1), colour_b=(0.9, 0.9, 0.9),
                                  noise_scale=0.05, noise_octaves=4, noise_contrast=0.03,
                                  pattern='checker', pattern_period=0.015,
                                  pattern_axis=(1.0, 0.0, 0.0), pattern_contrast=0.85))
    scene = Scene(primitives=(room, board))
    image0, image1 = render_pair(scene, rig, supersampling=1)
    return rig, image0, image1, compute_ground_truth(scene, rig)


@pytest.mark.xfail(strict=True, reason='the open near-range failure (docs/accuracy.md, '
                   '"Near range"): on a pure checkerboard close by, the search and DIS agree '
                   'on a match one period off, and part of it passes every check')
@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_a_near_pure_checkerboard_is_right_or_invalid(orientation):
    rig, image0, image1, truth = _periodic_board_pair(orientation)
    board = np.isfinite(truth.disparity) & (truth.range < 0.3)
    result = StereoPipeline.from_config(pipeline_config({'depth.min_range_m': 0.15},
                                                        rig=rig))(image0, image1)
    valid = board & np.isfinite(result.disparity)
    wrong = valid & (np.abs(result.disparity - truth.disparity) > 3.0)
    assert wrong.sum() <= 0.01 * board.sum(), (int(valid.sum()), int(wrong.sum()))
