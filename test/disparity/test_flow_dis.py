"""OpenCV DIS backend: sub-pixel accuracy and sign on analytically shifted textures."""
import cv2
import numpy as np
import pytest

from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.disparity.flow.dis import HAS_COARSEST_SCALE, match_brightness, pyramid_levels
from test_flow_texture import shifted_pair

# Border strip left out of the comparisons: there image1 shows content image0 never had.
MARGIN = 8


def interior(flow):
    return flow[MARGIN:-MARGIN, MARGIN:-MARGIN]


@pytest.mark.parametrize('shift', [(2.3, 0.0), (-1.6, 0.0), (0.0, 1.7), (0.0, -2.4), (1.2, -0.7)])
def test_default_dis_recovers_sub_pixel_shift_with_sign(shift):
    image0, image1 = shifted_pair((96, 128), shift, seed=3)
    flow = make_backend('dis')(image0, image1)
    assert flow.shape == (96, 128, 2) and flow.dtype == np.float32
    error = interior(flow) - np.asarray(shift, np.float32)
    # measured with OpenCV 5.1 and the default options: |mean error| <= 0.008 px, 99th
    # percentile of |error| <= 0.030 px, |error| <= 0.052 px everywhere
    assert np.abs(error.mean(axis=(0, 1))).max() < 0.03
    assert np.percentile(np.abs(error), 99) < 0.1


def test_rgb_input_is_converted_to_grey_inside():
    image0, image1 = shifted_pair((64, 96), (1.5, 0.0), seed=4, channels=3)
    flow = make_backend('dis')(image0, image1)
    assert abs(interior(flow)[..., 0].mean() - 1.5) < 0.05
    grey0 = np.rint(image0 @ np.array([0.299, 0.587, 0.114])).astype(np.uint8)
    grey1 = np.rint(image1 @ np.array([0.299, 0.587, 0.114])).astype(np.uint8)
    same = make_backend('dis')(grey0, grey1)
    assert np.abs(interior(flow - same)).mean() < 0.01


def test_backward_is_the_reverse_flow():
    image0, image1 = shifted_pair((64, 96), (0.0, 2.2), seed=6)
    backend = make_backend('dis')
    forward, backward = backend.forward_backward(image0, image1)
    np.testing.assert_array_equal(forward, backend(image0, image1))
    np.testing.assert_array_equal(backward, backend.backward(image0, image1))
    assert abs(interior(backward)[..., 1].mean() + 2.2) < 0.03


def test_options_reach_opencv_and_preset_fills_the_rest():
    backend = make_backend('dis', preset='fast', patch_size=12, patch_stride=5,
                           variational_refinement_alpha=15.0, use_spatial_propagation=False)
    assert backend.params['patch_size'] == 12 and backend.params['patch_stride'] == 5
    assert backend.params['variational_refinement_alpha'] == 15.0
    assert backend.params['use_spatial_propagation'] is False
    assert backend.params['finest_scale'] == 0  # our default, not the preset's 2
    assert backend.params['gradient_descent_iterations'] == 16  # from 'fast'
    assert make_backend('dis', finest_scale=None).params['finest_scale'] == 2  # 'ultrafast'
    assert make_backend('dis', patch_stride=None).params['patch_stride'] == 4  # 'ultrafast'
    default = make_backend('dis')
    assert default.preset == 'ultrafast' and default.params['patch_stride'] == 3
    assert default.match_brightness and default.blur_sigma == 0.0


@pytest.mark.parametrize('gain, offset', [(0.6, 30.0), (1.7, -40.0), (3.0, 10.0), (0.0, 90.0)])
def test_match_brightness_maps_mean_and_spread_pixel_for_pixel(gain, offset):
    rng = np.random.default_rng(3)
    reference = rng.integers(40, 200, (37, 53), dtype=np.uint8)
    image = np.clip(gain * reference.astype(np.float64) + offset + rng.normal(0, 3, (37, 53)),
                    0, 255).astype(np.uint8)
    mapped = match_brightness(image, reference)
    # per pixel: the linear map of image's mean and spread onto reference's, rounded half
    # up and clipped (the computation the table replaces)
    g = reference.std() / image.std() if image.std() > 0 else 1.0
    b = reference.mean() - g * image.mean()
    expected = np.clip(image.astype(np.float32) * np.float32(g) + np.float32(b + 0.5), 0, 255)
    assert mapped.dtype == np.uint8 and mapped.shape == image.shape
    assert np.array_equal(mapped, expected.astype(np.uint8))
    assert abs(float(mapped.mean()) - float(reference.mean())) < 1.5
    strided = match_brightness(image[:, ::2], reference[:, ::2])  # a non-contiguous view
    assert np.array_equal(strided, match_brightness(image[:, ::2].copy(), reference[:, ::2]))



def test_match_brightness_only_shifts_a_flat_image():
    reference = np.random.default_rng(4).integers(40, 200, (20, 30), dtype=np.uint8)
    flat = np.full((20, 30), 17, np.uint8)
    assert np.array_equal(match_brightness(flat, reference),
                          np.full((20, 30), int(reference.mean() + 0.5), np.uint8))


def test_matched_brightness_recovers_a_shift_between_cameras_of_different_gain():
    image0, image1 = shifted_pair((96, 128), (-2.6, 0.0), seed=7)
    darker = np.clip(0.6 * image1.astype(np.float32) + 30.0, 0, 255).astype(np.uint8)
    matched = make_backend('dis')(image0, darker)
    plain = make_backend('dis', match_brightness=False)(image0, darker)
    error = np.abs(interior(matched)[..., 0] + 2.6)
    # measured: median error 0.005 px matched, 0.16 px without (mean normalisation alone
    # removes the offset, not the gain)
    assert np.median(error) < 0.03
    assert np.median(error) < np.median(np.abs(interior(plain)[..., 0] + 2.6))
    grey0, grey1 = make_backend('dis').prepare(image0, darker)
    assert abs(float(grey1.mean()) - float(grey0.mean())) < 1.0
    assert abs(float(grey1.std()) - float(grey0.std())) < 1.0


def test_blur_smooths_both_images_before_matching():
    image0, image1 = shifted_pair((64, 96), (1.5, 0.0), seed=5)
    sharp = make_backend('dis', blur_sigma=0.0).prepare(image0, image1)
    soft = make_backend('dis', blur_sigma=1.5).prepare(image0, image1)
    for before, after in zip(sharp, soft):
        assert np.abs(np.diff(after.astype(int), axis=1)).mean() < \
            0.7 * np.abs(np.diff(before.astype(int), axis=1)).mean()
    flow = make_backend('dis', blur_sigma=1.5)(image0, image1)
    assert abs(interior(flow)[..., 0].mean() - 1.5) < 0.05


@pytest.mark.parametrize('options, message', [
    ({'preset': 'slow'}, r"preset must be one of \('ultrafast', 'fast', 'medium'\), got 'slow'"),
    ({'patch_size': 0}, 'patch_size must be finite and >= 1, got 0'),
    ({'patch_size': 4, 'patch_stride': 5}, 'patch_stride must be <= patch_size 4, got 5'),
    ({'variational_refinement_alpha': -1.0}, 'variational_refinement_alpha must be finite'),
    ({'use_mean_normalization': 1}, 'use_mean_normalization must be a bool, got 1'),
    ({'match_brightness': 'yes'}, "match_brightness must be a bool, got 'yes'"),
    ({'blur_sigma': -1.0}, 'blur_sigma must be finite and >= 0.0, got -1.0'),
    ({'seed': 'no_such_seed'}, r"seed must be one of \('search', 'none', 'sgbm'\), got 'no_such_seed'"),
    ({'seed': 'sgbm', 'seed_search_px': 20}, 'seed_search_px must be a multiple of 16'),
    ({'seed_search_px': 0}, 'seed_search_px must be finite and >= 16, got 0'),
    ({'seed_texture': -1.0}, 'seed_texture must be finite and >= 0.0'),
])
def test_bad_options_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        make_backend('dis', **options)


def test_image_too_small_for_patches_is_refused():
    image = np.zeros((15, 40), np.uint8)
    with pytest.raises(ValueError, match=r'at least 16x16 pixels, got 15x40'):
        make_backend('dis')(image, image)


@pytest.mark.parametrize('height, width, patch_size, coarsest', [
    (64, 64, 8, -1), (128, 96, 8, -1), (512, 512, 8, -1), (640, 640, 8, -1),
    (512, 1024, 8, -1), (1600, 1600, 8, -1), (640, 640, 12, -1), (512, 512, 8, 2),
    (640, 640, 8, 9)])
def test_pyramid_levels_are_the_levels_opencv_uses(height, width, patch_size, coarsest):
    """At the level pyramid_levels gives, OpenCV keeps the finest scale asked for; one
    level above it, it replaces the setting (what check_size refuses)."""
    if coarsest != -1 and not HAS_COARSEST_SCALE:
        pytest.skip(f'OpenCV {cv2.__version__} has no DISOpticalFlow.setCoarsestScale')
    image = np.zeros((height, width), np.uint8)
    levels = pyramid_levels(height, width, patch_size, coarsest)
    kept = {}
    for finest in (levels, levels + 1):
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
        dis.setPatchSize(patch_size)
        if HAS_COARSEST_SCALE:
            dis.setCoarsestScale(coarsest)
        dis.setFinestScale(finest)
        dis.calc(image, image, None)
        kept[finest] = (dis.getFinestScale(), dis.getPatchSize()) == (finest, patch_size)
    assert kept == {levels: True, levels + 1: False}


@pytest.mark.parametrize('option', ['finest_scale', 'backward_finest_scale'])
def test_a_finest_level_above_the_pyramid_is_refused_before_opencv_changes_it(option):
    image = np.zeros((128, 128), np.uint8)  # levels 0 .. 2 with 8 px patches
    backend = make_backend('dis', **{option: 3})
    for call in (backend, backend.backward, backend.forward_backward):
        with pytest.raises(ValueError, match=rf'^{option} 3 is above the coarsest pyramid '
                                             r'level 2 of DIS on 128 x 128 images '
                                             r'\(patch_size 8, coarsest_scale -1\); use at '
                                             r'most 2$'):
            call(image, image)
    assert backend.params[option] == 3  # OpenCV never saw it
    assert make_backend('dis', **{option: 2})(image, image).shape == (128, 128, 2)


def test_coarsest_scale_where_opencv_has_it_and_a_clear_error_where_not():
    if HAS_COARSEST_SCALE:
        assert make_backend('dis', coarsest_scale=2).params['coarsest_scale'] == 2
    else:
        with pytest.raises(ValueError, match='coarsest_scale needs OpenCV 4.13 or newer'):
            make_backend('dis', coarsest_scale=2)
        assert 'coarsest_scale' not in make_backend('dis').params


def test_backward_finest_scale_coarsens_only_the_backward_flow():
    image0, image1 = shifted_pair((96, 128), (2.3, 0.0), seed=8)
    same = make_backend('dis')
    coarse = make_backend('dis', backward_finest_scale=2)
    assert same.params['backward_finest_scale'] == same.params['finest_scale'] == 0
    assert coarse.params['backward_finest_scale'] == 2 and coarse.params['finest_scale'] == 0
    forward, backward = coarse.forward_backward(image0, image1)
    np.testing.assert_array_equal(forward, same(image0, image1))
    # The backward flow comes from a coarser pyramid level: still the reverse shift, but
    # not the full-resolution result.
    assert abs(interior(backward)[..., 0].mean() + 2.3) < 0.1
    assert np.abs(backward - same.backward(image0, image1)).max() > 1e-3
    # Equal to finest_scale: an OpenCV object of its own (the directions run at once),
    # identical results.
    equal = make_backend('dis', finest_scale=1, backward_finest_scale=1)
    assert equal._dis_backward is not equal._dis
    np.testing.assert_array_equal(equal.backward(image0, image1),
                                  make_backend('dis', finest_scale=1).backward(image0, image1))


@pytest.mark.parametrize('seeded', [False, True, 'sgbm'])
def test_both_directions_at_once_are_the_directions_one_after_the_other(seeded):
    """forward_backward computes the backward flow in a thread of its own: the same
    flows, bit for bit, as one after the other, from zero, from a start or from SGBM's
    seeds (one SGBM object: its two runs must not overlap), again and again."""
    if seeded == 'sgbm':  # big enough for the two SGBM runs to overlap if they could
        image0, image1 = near_object_pair(0, size=(320, 480))
        backend = make_backend('dis', axis=0, seed='sgbm', seed_search_px=64)
    else:
        image0, image1 = shifted_pair((96, 128), (2.3, 0.0))
        backend = make_backend('dis', finest_scale=1, backward_finest_scale=2)
    start = None
    if seeded is True:
        shift = np.zeros(image0.shape[:2] + (2,), np.float32)
        shift[..., 0] = 2.0
        start = (shift, -shift)
    runs = [backend.forward_backward(image0, image1, start=start) for _ in range(20)]
    backend.concurrent = False
    apart = backend.forward_backward(image0, image1, start=start)
    for together in runs:
        for a, b in zip(together, apart):
            np.testing.assert_array_equal(a, b)
    together = runs[0]
    assert backend.threads_started == 20  # the thread was used
    assert np.abs(together[0] - together[1]).max() > 1.0  # two directions, not one twice
    with pytest.raises(ValueError, match='backward_finest_scale'):
        make_backend('dis', backward_finest_scale=-1)


def test_backward_flow_of_its_own_level_keeps_the_other_options():
    backend = make_backend('dis', preset='fast', patch_size=12, patch_stride=5,
                           use_spatial_propagation=False, backward_finest_scale=3)
    forward, backward = backend._dis, backend._dis_backward
    assert backward is not forward and backward.getFinestScale() == 3
    for getter in ('getPatchSize', 'getPatchStride', 'getGradientDescentIterations',
                   'getVariationalRefinementIterations', 'getUseSpatialPropagation',
                   'getUseMeanNormalization') + (('getCoarsestScale',) if HAS_COARSEST_SCALE
                                                 else ()):
        assert getattr(backward, getter)() == getattr(forward, getter)(), getter


def near_object_pair(axis, disparity=40, size=(160, 256), seed=5):
    """A textured background at disparity 0 and a textured square 'near object' at
    ``disparity`` px (flow -disparity along ``axis``), uint8 grey."""
    rng = np.random.default_rng(seed)
    blur = lambda: cv2.GaussianBlur(rng.integers(0, 255, size).astype(np.float32), (0, 0), 1.5)
    back, obj = blur(), blur()
    image0, image1 = back.copy(), back.copy()
    rows, cols = slice(40, 120), slice(100, 180)
    moved = slice(100 - disparity, 180 - disparity)
    image0[rows, cols] = obj[rows, cols]
    image1[rows, moved] = obj[rows, cols]
    norm = lambda x: np.clip((x - x.mean()) / x.std() * 40 + 128, 0, 255).astype(np.uint8)
    pair = norm(image0), norm(image1)
    return pair if axis == 0 else tuple(np.ascontiguousarray(p.T) for p in pair)


@pytest.mark.parametrize('axis', (0, 1))
def test_sgbm_seed_finds_a_near_object_that_dis_alone_loses(axis):
    image0, image1 = near_object_pair(axis)
    inner = (slice(50, 110), slice(110, 170))
    inner = inner if axis == 0 else inner[::-1]
    plain = make_backend('dis', axis=axis)(image0, image1)[..., axis][inner]
    seeded_backend = make_backend('dis', axis=axis, seed='sgbm', seed_search_px=64)
    forward, backward = seeded_backend.forward_backward(image0, image1)
    # measured: DIS alone stays near 0 on the whole object; seeded, within 1e-3 px of -40
    assert np.mean(np.abs(plain + 40) > 1) > 0.9
    assert np.mean(np.abs(forward[..., axis][inner] + 40) < 0.1) > 0.99
    np.testing.assert_array_equal(forward, seeded_backend(image0, image1))
    np.testing.assert_array_equal(backward, seeded_backend.backward(image0, image1))
    # Seen from image1 the object is at +40 px, where it lies in image1.
    moved = (slice(50, 110), slice(70, 130))
    moved = moved if axis == 0 else moved[::-1]
    assert np.mean(np.abs(backward[..., axis][moved] - 40) < 0.1) > 0.99


def test_seed_only_where_there_is_texture_along_the_axis():
    backend = make_backend('dis', axis=0, seed='sgbm', seed_texture=50.0)
    grey = np.full((64, 96), 128, np.uint8)
    grey[:, 48:] = np.tile(np.array([60, 60, 200, 200], np.uint8), (64, 12))  # varies along u
    grey[:32, :48] = np.repeat(np.array([[60], [200]], np.uint8), 16, axis=0)  # along v only
    sgbm_flow = np.zeros((64, 96, 2), np.float32)
    sgbm_flow[..., 0] = -7.0
    sgbm_flow[60:, 80:, 0] = np.nan  # no SGBM match there
    start = backend.start_flow(sgbm_flow, grey)
    assert start.dtype == np.float32 and np.all(start[..., 1] == 0)
    assert np.all(start[:, :40, 0] == 0)  # flat, or texture only across the axis
    assert np.all(start[:, 56:80, 0] == -7.0)  # texture along the axis
    assert np.all(start[60:, 80:, 0] == 0)  # no match: no seed


def test_images_too_short_for_the_seed_search_are_refused():
    image = np.zeros((64, 80), np.uint8)
    backend = make_backend('dis', axis=0, seed='sgbm', seed_search_px=96)
    for call in (backend, backend.backward, backend.forward_backward):
        with pytest.raises(ValueError, match=r'seed_search_px 96 needs images of at least 99 '
                                             r'pixels along the disparity axis 0'):
            call(image, image)
    assert make_backend('dis', axis=1, seed='sgbm', seed_search_px=32)(image, image).shape == \
        (64, 80, 2)
