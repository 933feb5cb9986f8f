"""Post-processing of the EACS disparity on the standard benchmark: what each candidate does.

Reproduces docs/accuracy.md, "Post-processing tried".

    .venv/bin/python benchmarks/experiments/postprocess_eacs.py [--frames N]

On `std512_left_right` and `std512_top_bottom`, the default DIS flows (forward and backward)
are computed once per frame; every candidate then starts from the EACS disparity of the
default (`select_disparity` with the check off, then the round trip of each pixel) and is
scored as `sphstereo eval` scores (`score_frame` semantics: ground truth finite and not
sky, occluded pixels count). Printed per candidate and orientation: MAE px, D1-all %,
density %, and the median time of the post-processing step per 512 x 512 frame.

Candidates (docs/accuracy.md, "Post-processing tried"):

- check T: the consistency check at T px alone (the default is 3);
- speckle S R (check T): `eacs.remove_speckles` after the check: valid regions of at most
  S pixels joined by disparity steps of at most R px are marked invalid (the pipeline's
  `eacs.speckle_size`, `eacs.speckle_range_px`);
- median K: every valid pixel replaced by the median of the valid pixels of its K x K
  window; median K T replace / invalid: only pixels more than T px from that median,
  replaced by it or marked invalid;
- two-threshold S K T: pixels within S px round trip, plus pixels within 3 px whose
  disparity is within T px of the median of the former in their K x K window;
- fill K: holes of at most K pixels along the epipolar line, between two valid pixels
  that agree within 1 px, filled by linear interpolation;
- orthogonal T (check C): after the check at C px, pixels whose flow across the baseline
  axis (the channel EACS drops, 0 on a calibrated rig) exceeds T px marked invalid.

``--only TEXT`` runs the candidates whose name contains TEXT.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from sphstereo_ros.config import PipelineConfig  # noqa: E402
from sphstereo_ros.disparity.eacs import remove_speckles, round_trip_px, select_disparity  # noqa: E402
from sphstereo_ros.disparity.metrics import disparity_metrics, mean_metrics  # noqa: E402
from sphstereo_ros.disparity.pipeline import StereoPipeline  # noqa: E402
from sphstereo_ros.synthetic.benchmark import benchmark_dataset  # noqa: E402
from sphstereo_ros.synthetic.reader import Dataset  # noqa: E402

BENCHMARKS = ('std512_left_right', 'std512_top_bottom')


def window_median(disparity: np.ndarray, valid: np.ndarray, k: int) -> np.ndarray:
    """Median of the valid pixels of each k x k window (NaN where there are none)."""
    r = k // 2
    padded = np.pad(np.where(valid, disparity, np.inf), r, constant_values=np.inf)
    windows = np.sort(sliding_window_view(padded, (k, k)).reshape(*disparity.shape, k * k), -1)
    count = np.isfinite(windows).sum(-1)
    lo = np.take_along_axis(windows, np.maximum((count - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = np.take_along_axis(windows, np.maximum(count // 2, 0)[..., None], -1)[..., 0]
    return np.where(count > 0, 0.5 * (lo + hi), np.nan)


def fill_holes(disparity, valid, in_view, axis: int, k: int, agree_px: float = 1.0):
    """Fill runs of at most k invalid pixels along the epipolar line (see the docstring)."""
    d, v, iv = (disparity, valid, in_view) if axis == 0 else (disparity.T, valid.T, in_view.T)
    h, w = d.shape
    index = np.broadcast_to(np.arange(w), (h, w))
    prev = np.maximum.accumulate(np.where(v, index, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(v, index, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    d_prev, d_next = d[rows, np.clip(prev, 0, w - 1)], d[rows, np.clip(nxt, 0, w - 1)]
    hole = ~v & iv & (prev >= 0) & (nxt < w) & (nxt - prev - 1 <= k) & \
        (np.abs(d_prev - d_next) <= agree_px)
    t = (index - prev) / np.maximum(nxt - prev, 1)
    filled = np.where(hole, d_prev + t * (d_next - d_prev), d)
    out = (filled, v | hole)
    return out if axis == 0 else (out[0].T, out[1].T)


def candidates():
    """name -> f(disparity, unchecked validity, round trip, frame context) -> (d, valid)."""
    def check(t):
        return lambda d, v, miss, c: (d, v & (miss <= t))

    def speckle(size, rng, t=3.0):
        return lambda d, v, miss, c: (d, remove_speckles(d, v & (miss <= t), max_size=size,
                                                         max_diff_px=rng))

    def median(k, t=None, mode='replace'):
        def run(d, v, miss, c):
            v = v & (miss <= 3.0)
            med = window_median(d, v, k)
            if t is None:
                return np.where(v, med, d), v
            bad = v & np.isfinite(med) & (np.abs(d - med) > t)
            return (np.where(bad, med, d), v) if mode == 'replace' else (d, v & ~bad)
        return run

    def two_threshold(strict, k, t):
        def run(d, v, miss, c):
            sure = v & (miss <= strict)
            med = window_median(d, sure, k)
            loose = v & (miss <= 3.0) & ~sure & np.isfinite(med) & (np.abs(d - med) <= t)
            return d, sure | loose
        return run

    def fill(k):
        return lambda d, v, miss, c: fill_holes(d, v & (miss <= 3.0), c['in_view'],
                                                c['axis'], k)

    out = {f'check {t:g}': check(t) for t in (1.0, 2.0, 3.0, 4.0)}
    for t in (1.0, 2.0, 3.0, 4.0):
        for size, rng in ((200, 0.5), (1000, 0.5), (1000, 0.25), (2000, 0.25)):
            out[f'speckle {size} {rng:g} (check {t:g})'] = speckle(size, rng, t)
    for k in (3, 5):
        out[f'median {k}'] = median(k)
        for t in (0.5, 1.0):
            for mode in ('replace', 'invalid'):
                out[f'median {k} {t:g} {mode}'] = median(k, t, mode)
    for strict in (1.0, 1.5):
        for t in (0.5, 1.0):
            out[f'two-threshold {strict:g} 5 {t:g}'] = two_threshold(strict, 5, t)
    for k in (2, 4, 8, 16):
        out[f'fill {k}'] = fill(k)
    for check_px in (2.0, 3.0):
        for t in (0.5, 1.0, 2.0):
            out[f'orthogonal {t:g} (check {check_px:g})'] = orthogonal(t, check_px)
    return out


def orthogonal(t: float, check_px: float):
    return lambda d, v, miss, c: (d, v & (miss <= check_px) & (c['orthogonal'] <= t))


def load(name: str, frames: int | None):
    dataset = Dataset(benchmark_dataset(name))
    pipeline = StereoPipeline.from_config(PipelineConfig(rig=dataset.rig))
    context = {'in_view': pipeline.maps.valid, 'axis': pipeline.rig.erp.disparity_axis}
    loaded = []
    for index in range(len(dataset) if frames is None else min(frames, len(dataset))):
        frame = dataset.read_frame(index)
        erp0, erp1 = pipeline.rectify(frame.image0, frame.image1)
        forward, backward = pipeline.backend.forward_backward(erp0, erp1)
        eacs = select_disparity(forward, axis=context['axis'], in_view=context['in_view'],
                                negative_tolerance_px=pipeline.eacs.negative_tolerance_px)
        scored = np.isfinite(frame.disparity)
        if frame.sky is not None:
            scored &= ~frame.sky
        loaded.append((np.nan_to_num(eacs.disparity).astype(np.float32), eacs.valid,
                       round_trip_px(forward, backward), frame.disparity, scored,
                       {**context, 'orthogonal': np.abs(forward[..., 1 - context['axis']])}))
    return loaded, context


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--frames', type=int, help='first N frames of each benchmark')
    parser.add_argument('--only', default='', help='candidates whose name contains this')
    args = parser.parse_args(argv)
    benches = {name: load(name, args.frames) for name in BENCHMARKS}
    print('candidate | ' + ' | '.join(f'{n[7:]} MAE / D1 / dens. / ms' for n in BENCHMARKS))
    for label, step in candidates().items():
        if args.only not in label:
            continue
        cells = []
        for frames, context in benches.values():
            scores, seconds = [], []
            for disparity, valid, miss, truth, scored, frame_context in frames:
                start = time.perf_counter()
                d, v = step(disparity, valid, miss, frame_context)
                seconds.append(time.perf_counter() - start)
                scores.append(disparity_metrics(np.where(v, d, np.nan), truth, scored))
            m = mean_metrics(scores)
            cells.append(f"{m['MAE']:.3f} / {m['D1_all']:.2f} / {m['density']:.1f} / "
                         f'{1e3 * np.median(seconds):.1f}')
        print(f'{label} | ' + ' | '.join(cells), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
