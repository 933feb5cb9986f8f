"""EACS (channel, sign, validity, consistency, orthogonal figures) and the metrics."""
import cv2
import numpy as np
import pytest

from sphstereo_ros import schema
from sphstereo_ros.disparity.eacs import consistent, percentiles, remove_speckles, select_disparity
from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.disparity.metrics import disparity_metrics, mean_metrics


def texture(h, w, seed=0):
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (h // 4, w // 4), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC), (0, 0), 1.0)


def shifted(image, du, dv):
    """image1(u, v) = image0(u - du, v - dv): content moves by (+du, +dv)."""
    h, w = image.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    return cv2.remap(image, u - du, v - dv, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize('axis', [0, 1])
def test_known_shift_along_the_axis_gives_positive_disparity(axis):
    """cam1 sees a point at alpha1 = alpha0 - delta: content moves by -d along the axis."""
    image0 = texture(96, 128)
    d = 2.25
    image1 = shifted(image0, -d if axis == 0 else 0.0, -d if axis == 1 else 0.0)
    flow = make_backend('dis')(image0, image1)
    inner = np.zeros(image0.shape, bool)
    inner[12:-12, 12:-12] = True
    result = select_disparity(flow, axis=axis, in_view=inner)
    assert np.nanmedian(result.disparity) == pytest.approx(d, abs=0.05)
    assert result.orthogonal_median < 0.05
    assert np.isnan(result.disparity[~inner]).all() and not result.valid[~inner].any()


@pytest.mark.parametrize('axis', [0, 1])
def test_shift_across_the_axis_shows_in_the_orthogonal_figures(axis):
    image0 = texture(96, 128, seed=1)
    across = 1.5
    image1 = shifted(image0, across if axis == 1 else 0.0, across if axis == 0 else 0.0)
    flow = make_backend('dis')(image0, image1)
    inner = np.zeros(image0.shape, bool)
    inner[12:-12, 12:-12] = True
    result = select_disparity(flow, axis=axis, in_view=inner)
    assert result.orthogonal_median == pytest.approx(across, abs=0.1)
    assert result.orthogonal_p95 >= result.orthogonal_median
    assert np.nanmedian(np.abs(result.disparity)) < 0.1


def test_validity_rules_on_a_constructed_flow():
    flow = np.zeros((4, 6, 2), np.float32)
    flow[..., 0] = -3.0                 # d = 3 everywhere
    flow[0, 0, 0] = np.nan              # no match
    flow[0, 1, 0] = 0.3                 # d = -0.3: noise about infinity -> 0
    flow[0, 2, 0] = 2.0                 # d = -2: invalid
    flow[0, 3, 1] = np.inf              # non-finite orthogonal channel
    flow[0, 1, 0] = 0.3                 # d = -0.3: noise about infinity -> 0
    flow[1, 5, 0] = -5.0                # beyond the maximum disparity, inside the image
    flow[2, 2, 0] = -2.5                # the match at u = -0.5: the image's edge
    flow[3, 3, 1] = 0.6                 # across the axis to v = 3.6: past the edge
    flow[2, 4, 1] = -2.5                # across the axis to v = -0.5: the edge
    in_view = np.ones((4, 6), bool)
    in_view[3, 5] = False
    r = select_disparity(flow, axis=0, in_view=in_view, max_disparity_px=4.0)
    assert r.disparity[0, 1] == 0.0 and r.valid[0, 1]
    # (r, u) with u < 3: d = 3 takes the match off the image's left edge
    for pixel in [(0, 0), (0, 2), (0, 3), (1, 5), (3, 5), (1, 0), (3, 2), (3, 3)]:
        assert not r.valid[pixel] and np.isnan(r.disparity[pixel]), pixel
    assert r.disparity[2, 2] == 2.5 and r.disparity[2, 4] == 3.0
    assert r.disparity[1, 3] == 3.0 and r.disparity.dtype == np.float32
    assert r.valid.sum() == 10  # (0, 1), (0, 4), (0, 5), (1, 3), (1, 4), (2, 2..5), (3, 4)
    with pytest.raises(ValueError, match=r'flow: expected shape \(H, W, 2\)'):
        select_disparity(flow[..., 0], axis=0, in_view=in_view)
    with pytest.raises(ValueError, match='axis: expected 0 or 1'):
        select_disparity(flow, axis=2, in_view=in_view)
    with pytest.raises(ValueError, match='in_view: expected shape'):
        select_disparity(flow, axis=0, in_view=in_view[:2])


def test_forward_backward_check_marks_inconsistent_pixels():
    h, w = 20, 30
    forward = np.zeros((h, w, 2), np.float32)
    forward[..., 0] = -4.0
    backward = np.zeros((h, w, 2), np.float32)
    backward[..., 0] = 4.0
    backward[:, 10:14, 0] = -1.0        # pixels u0 = 14..17 land here: they fail
    ok = consistent(forward, backward, threshold_px=1.0)
    assert not ok[:, 14:18].any() and ok[:, 20:].all()
    assert not ok[:, :4].any(), 'a round trip leaving the image is not consistent'
    r = select_disparity(forward, axis=0, in_view=np.ones((h, w), bool), backward_flow=backward)
    assert r.occluded[:, 14:18].all() and not r.valid[:, 14:18].any()


def _plane_with_speckle():
    """A tilted plane (d = 5 + 0.02 u) with a planted 3 x 3 speckle at d = 9 and a
    20 x 20 block at d = 12: one step of 4 px or more from the plane around each."""
    h, w = 60, 80
    disparity = (5.0 + 0.02 * np.arange(w, dtype=np.float32))[None].repeat(h, 0)
    disparity[10:13, 10:13] = 9.0
    disparity[30:50, 40:60] = 12.0
    return disparity, np.ones((h, w), bool)


def test_speckle_filter_removes_small_isolated_regions_only():
    disparity, valid = _plane_with_speckle()
    kept = remove_speckles(disparity, valid, max_size=100, max_diff_px=0.5)
    assert not kept[10:13, 10:13].any(), 'the 9-pixel speckle is removed'
    assert kept[30:50, 40:60].all(), 'a 400-pixel region is larger than max_size: kept'
    assert kept.sum() == valid.sum() - 9, 'the smooth plane (0.02 px steps) is one region'
    # a region larger than max_size, or steps within max_diff_px, are not speckles
    assert remove_speckles(disparity, valid, max_size=8, max_diff_px=0.5).all()
    assert remove_speckles(disparity, valid, max_size=100, max_diff_px=5.0).all()
    assert not remove_speckles(disparity, valid, max_size=400, max_diff_px=0.5)[30:50, 40:60].any()
    # invalid pixels separate regions and are never made valid
    valid[:, 20] = False
    kept = remove_speckles(disparity, valid, max_size=100, max_diff_px=0.5)
    assert not kept[:, 20].any() and kept[:, :10].all()


def test_speckle_filter_in_select_disparity():
    disparity, in_view = _plane_with_speckle()
    in_view[:7], in_view[:, :7] = False, False  # where d > 6 px leads off the image
    flow = np.stack([-disparity, np.zeros_like(disparity)], axis=-1)
    off = select_disparity(flow, axis=0, in_view=in_view)
    assert (off.valid == in_view).all() and not off.speckles.any(), 'off by default'
    on = select_disparity(flow, axis=0, in_view=in_view, speckle_size=100,
                          speckle_range_px=0.5)
    assert on.speckles[10:13, 10:13].all() and on.speckles.sum() == 9
    assert np.isnan(on.disparity[10:13, 10:13]).all() and not on.valid[10:13, 10:13].any()
    assert not on.occluded.any(), 'speckles are not occlusions'
    # along v (top_bottom) the same
    on_v = select_disparity(np.stack([np.zeros_like(disparity), -disparity], axis=-1), axis=1,
                            in_view=in_view, speckle_size=100)
    assert (on_v.speckles == on.speckles).all()


def test_metrics_against_hand_computed_values():
    gt = np.array([[10.0, 10.0, 10.0, 100.0], [np.nan, 2.0, 2.0, 2.0]])
    est = np.array([[10.5, 13.5, np.nan, 104.0], [1.0, 2.0, 8.0, 2.0]])
    m = disparity_metrics(est, gt)
    errors = np.array([0.5, 3.5, 4.0, 0.0, 6.0, 0.0])
    assert m['count'] == 6 and m['gt_count'] == 7
    assert m['MAE'] == pytest.approx(errors.mean())
    assert m['RMSE'] == pytest.approx(np.sqrt((errors ** 2).mean()))
    assert m['px1'] == pytest.approx(100 * 3 / 6) and m['px3'] == pytest.approx(100 * 3 / 6)
    assert m['px5'] == pytest.approx(100 / 6)
    # D1: > 3 px and > 5 %: 3.5 of 10 yes, 4.0 of 100 no (4 %), 6.0 of 2 yes.
    assert m['D1_all'] == pytest.approx(100 * 2 / 6)
    assert m['density'] == pytest.approx(100 * 6 / 7)
    skip_sky = disparity_metrics(est, gt, gt_valid=np.array([[1, 1, 1, 0], [1, 1, 1, 1]], bool))
    assert skip_sky['count'] == 5
    both = mean_metrics([m, skip_sky])
    assert both['count'] == 11
    assert both['MAE'] == pytest.approx((errors.sum() + errors[[0, 1, 3, 4, 5]].sum()) / 11)
    with pytest.raises(ValueError, match='estimate: expected the ground truth shape'):
        disparity_metrics(est[:1], gt)


@pytest.mark.parametrize('axis', [0, 1])
@pytest.mark.parametrize('backend', [n for n, r in schema.BACKENDS.items() if not r.is_raft])
def test_known_shift_with_the_consistency_check_on_every_cpu_backend(axis, backend):
    """Sign and channel through forward and backward flow; the check keeps a rigid shift."""
    image0 = texture(96, 128, seed=2)
    d = 3.5
    image1 = shifted(image0, -d if axis == 0 else 0.0, -d if axis == 1 else 0.0)
    small = {'sgbm': {'num_disparities': 16}}  # a search range for the 128 px rows
    flow_backend = make_backend(backend, axis=axis, **small.get(backend, {}))
    forward, backward = flow_backend.forward_backward(image0, image1)
    inner = np.zeros(image0.shape, bool)
    inner[12:-12, 20:-20] = True
    result = select_disparity(forward, axis=axis, in_view=inner, backward_flow=backward,
                              consistency_px=1.0)
    assert result.valid[inner].mean() > 0.95
    assert np.nanmedian(result.disparity) == pytest.approx(d, abs=0.1)
    # the other axis' channel would read 0 (and a wrong sign -3.5)
    assert np.nanmedian(-forward[..., 1 - axis][inner]) == pytest.approx(0.0, abs=0.1)


def test_orthogonal_figures_are_median_and_p95_of_valid_pixels():
    rng = np.random.default_rng(4)
    flow = np.zeros((30, 40, 2), np.float32)
    flow[..., 0] = -2.0
    flow[..., 1] = rng.normal(0.0, 0.7, (30, 40))
    in_view = np.ones((30, 40), bool)
    in_view[:, :10] = False
    flow[5, 20, 0] = 5.0          # negative disparity: invalid, its orthogonal value unused
    flow[6, 20, 1] = 20.0         # far across the axis, yet inside the image: valid
    r = select_disparity(flow, axis=0, in_view=in_view)
    kept = np.abs(flow[..., 1][in_view])
    kept = np.delete(kept, np.flatnonzero(~r.valid[in_view]))
    assert r.orthogonal_median == pytest.approx(np.percentile(kept, 50))
    assert r.orthogonal_p95 == pytest.approx(np.percentile(kept, 95))
    assert r.valid[6, 20] and not r.valid[5, 20]
    none = select_disparity(flow, axis=0, in_view=np.zeros((30, 40), bool))
    assert np.isnan(none.orthogonal_median) and np.isnan(none.orthogonal_p95)


def _percentile_cases():
    rng = np.random.default_rng(11)
    noise = np.abs(rng.normal(0, 1, 300_000)).astype(np.float32)
    periodic = np.where(np.arange(200_000) % 16 == 0, 0.0, 5.0 + rng.random(200_000))
    return {
        'noise': noise,
        'ties': np.round(noise * 4) / 4,
        'sorted': np.sort(noise),
        'reversed': np.sort(noise)[::-1].copy(),
        'constant': np.full(100_000, 0.25, np.float32),
        'small': noise[:1000],
        'periodic (the strided sample sees only zeros)': periodic,
        'float64 with a NaN': np.concatenate([noise.astype(np.float64), [np.nan]]),
    }


@pytest.mark.parametrize('case', list(_percentile_cases()))
def test_percentiles_are_numpys(case):
    values = _percentile_cases()[case]
    q = (0.0, 5.0, 50.0, 95.0, 100.0)
    got, expected = percentiles(values, q), np.percentile(values, q)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0, equal_nan=True)
    assert got.shape == (5,)


@pytest.mark.parametrize('q', [-1.0, 100.5, float('nan')])
def test_percentiles_refuse_what_numpy_refuses(q):
    with pytest.raises(ValueError, match=r'percentiles must be in \[0, 100\]'):
        percentiles(np.arange(100_000, dtype=np.float32), (50.0, q))
