"""Disparity accuracy against ground truth (docs/conventions.md, "Metrics").

Errors are taken over pixels valid in the ground truth (finite, not sky) and
marked valid by the estimate; ``density`` is the share of ground-truth-valid
pixels the estimate marks valid. Rates are in percent, as in published tables.
"""
from __future__ import annotations

import numpy as np

#: Key names of :func:`disparity_metrics`, in table order.
KEYS = ('MAE', 'MSE', 'RMSE', 'D1_all', 'px1', 'px3', 'px5', 'density')


def disparity_metrics(estimate: np.ndarray, ground_truth: np.ndarray,
                      gt_valid: np.ndarray = None) -> dict:
    """MAE, MSE, RMSE (pixels), D1_all, px1, px3, px5, density (percent).

    Args:
        estimate: ``(H, W)`` disparity in pixels, NaN where the estimate is invalid.
        ground_truth: ``(H, W)`` disparity in pixels, NaN where undefined.
        gt_valid: optional ``(H, W)`` bool of pixels to score (for example
            excluding sky or occlusions); default: where ``ground_truth`` is finite.

    Returns:
        A dict with the keys of :data:`KEYS` (floats; NaN where nothing is scored),
        ``count`` (the number of scored pixels) and ``gt_count`` (of
        ground-truth-valid pixels).
    """
    estimate = np.asarray(estimate, np.float64)
    ground_truth = np.asarray(ground_truth, np.float64)
    if estimate.shape != ground_truth.shape:
        raise ValueError(f'estimate: expected the ground truth shape {ground_truth.shape}, '
                         f'got {estimate.shape}')
    gt_ok = np.isfinite(ground_truth)
    if gt_valid is not None:
        gt_ok &= np.asarray(gt_valid, bool)
    scored = gt_ok & np.isfinite(estimate)
    err = np.abs(estimate[scored] - ground_truth[scored])
    n_gt, n = int(gt_ok.sum()), int(scored.sum())
    result = dict.fromkeys(KEYS, float('nan'))
    result['count'], result['gt_count'] = n, n_gt
    if n_gt:
        result['density'] = 100.0 * n / n_gt
    if n:
        gt = np.abs(ground_truth[scored])
        result.update(
            MAE=float(err.mean()), MSE=float((err ** 2).mean()),
            RMSE=float(np.sqrt((err ** 2).mean())),
            D1_all=100.0 * float(np.mean((err > 3.0) & (err > 0.05 * gt))),
            px1=100.0 * float(np.mean(err > 1.0)), px3=100.0 * float(np.mean(err > 3.0)),
            px5=100.0 * float(np.mean(err > 5.0)))
    return result


def mean_metrics(per_frame: list) -> dict:
    """Pixel-count-weighted mean of per-frame metric dicts (as one big image)."""
    out = {}
    for key in ('count', 'gt_count'):
        out[key] = int(sum(m[key] for m in per_frame))
    for key in KEYS:
        # Density is a share of ground-truth pixels, the rest shares of scored pixels.
        counts = np.array([m['gt_count' if key == 'density' else 'count'] for m in per_frame], float)
        values = np.array([m[key] for m in per_frame], float)
        ok = np.isfinite(values) & (counts > 0)
        out[key] = float(np.average(values[ok], weights=counts[ok])) if ok.any() else float('nan')
    if per_frame:
        out['RMSE'] = float(np.sqrt(out['MSE']))
    return out


#: The shares of pixels removed along a sparsification curve, 0 .. 0.95 by 0.05.
SPARSIFICATION_STEPS = tuple(i / 20.0 for i in range(20))


def sparsification(errors: np.ndarray, order: np.ndarray,
                   steps=SPARSIFICATION_STEPS) -> np.ndarray:
    """Mean error of the pixels kept when the first ``step`` share of ``order`` is
    removed, for each step: the sparsification curve (Ilg et al. 2018).

    Args:
        errors: ``(N,)`` absolute errors of the valid pixels.
        order: ``(N,)`` indices into ``errors``, the pixel to remove first first (the
            least confident; the largest error for the oracle's curve).
        steps: shares removed, each in [0, 1).

    Returns:
        ``(len(steps),)`` float64 (NaN for no pixels).
    """
    errors = np.asarray(errors, np.float64)
    if errors.size == 0:
        return np.full(len(steps), np.nan)
    ordered = errors[np.asarray(order)]
    tail = np.cumsum(ordered[::-1])[::-1]  # sum of the errors from position i on
    out = []
    for step in steps:
        if not 0.0 <= step < 1.0:
            raise ValueError(f'steps: expected shares in [0, 1), got {step!r}')
        start = min(int(round(step * errors.size)), errors.size - 1)
        out.append(tail[start] / (errors.size - start))
    return np.asarray(out)


def ause(errors: np.ndarray, confidence: np.ndarray, steps=SPARSIFICATION_STEPS) -> dict:
    """Sparsification by ``confidence`` against the oracle's (by the error itself):
    both curves and the area between them (AUSE, trapezoids over the steps; 0 = the
    confidence ranks pixels as the errors do).

    Returns:
        ``{'steps', 'by_confidence', 'oracle', 'ause'}`` (lists of floats, and a float).
    """
    errors = np.asarray(errors, np.float64)
    confidence = np.asarray(confidence, np.float64)
    if errors.shape != confidence.shape:
        raise ValueError(f'confidence: expected shape {errors.shape}, got {confidence.shape}')
    by_confidence = sparsification(errors, np.argsort(confidence, kind='stable'), steps)
    oracle = sparsification(errors, np.argsort(-errors, kind='stable'), steps)
    gap = by_confidence - oracle
    area = float(np.trapezoid(gap, steps)) if errors.size else float('nan')
    return {'steps': list(steps), 'by_confidence': by_confidence.tolist(),
            'oracle': oracle.tolist(), 'ause': area}
