"""``sphstereo eval``: the pipeline over a dataset folder, scored against its ground truth."""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from ..disparity.metrics import KEYS, ause, disparity_metrics, mean_metrics
from ..params import load_params_file
from ..schema import GEOMETRY_SECTIONS
from ..synthetic.reader import Dataset, DatasetError
from .common import CliError, check_output_file, write_text
from .disparity import add_backend_arguments, pipeline_from_args

HELP = 'evaluate the pipeline on a dataset folder with ground truth (MAE, D1-all, ...)'


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser('eval', help=HELP, description=HELP + '.')
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--dataset', help='dataset folder (sphstereo generate)')
    source.add_argument('--bag', help="a rosbag2 of outputs with the ground truth: score its "
                        '/disparity against /gt/disparity of the same stamp (sphstereo '
                        'generate --bag, then sphstereo bag ... --copy-inputs)')
    parser.add_argument('--params', help="parameter YAML for the pipeline settings (flow.*, "
                        "eacs.*); the rig always comes from the dataset's rig.yaml")
    parser.add_argument('--json', help='write per-frame and mean figures to this JSON file')
    parser.add_argument('--frames', type=int, help='evaluate only the first N frames')
    parser.add_argument('--progress', action='store_true',
                        help='show the progress bar on stderr even when it is not a terminal '
                        '(by default it is shown only on a terminal)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    add_backend_arguments(parser)
    parser.set_defaults(func=run)


#: The per-frame figures over non-occluded pixels (``<key>_noc``).
NOC_KEYS = ('MAE', 'D1_all', 'density')
#: Parameter keys that describe the rig; ``eval`` takes them from the dataset alone.
GEOMETRY_PREFIXES = tuple(f'{section}.' for section in GEOMETRY_SECTIONS)


#: The range bands of the near-range figures, in baselines from cam0: (name, low, high).
BANDS = (('under_2B', 0.0, 2.0), ('2B_to_4B', 2.0, 4.0), ('over_4B', 4.0, np.inf))


def wrong_valid(result, frame) -> np.ndarray:
    """``(H, W)`` bool: valid in ``result`` yet wrong, more than 3 px in disparity and
    more than 5 % in range off (docs/conventions.md, "Metrics"): the pixels a robot
    would drive into."""
    with np.errstate(invalid='ignore', divide='ignore'):
        error = np.abs(result.disparity - frame.disparity)
        off = np.abs(result.range_m - frame.range) / frame.range
        return np.isfinite(result.disparity) & (error > 3.0) & ~(off <= 0.05)


def band_counts(result, frame, scored: np.ndarray, baseline: float) -> dict:
    """Per range band (:data:`BANDS`, the true range in baselines): scored pixels,
    valid ones and wrong-valid ones (:func:`wrong_valid`), counted."""
    wrong = wrong_valid(result, frame)
    valid = np.isfinite(result.disparity)
    with np.errstate(invalid='ignore'):
        ratio = frame.range / baseline
    counts = {}
    for name, low, high in BANDS:
        inside = scored & (ratio >= low) & (ratio < high)
        counts[name] = {'scored': int(inside.sum()), 'valid': int((inside & valid).sum()),
                        'wrong_valid': int((inside & wrong).sum())}
    return counts


def pooled_bands(per_frame: list) -> dict:
    """Density and wrong-valid share (percent of the scored pixels) per band, pooled
    over the frames."""
    out = {}
    for name, _, _ in BANDS:
        scored = sum(m['bands'][name]['scored'] for m in per_frame)
        valid = sum(m['bands'][name]['valid'] for m in per_frame)
        wrong = sum(m['bands'][name]['wrong_valid'] for m in per_frame)
        out[name] = {'scored': scored,
                     'density': 100.0 * valid / scored if scored else float('nan'),
                     'wrong_valid': 100.0 * wrong / scored if scored else float('nan')}
    return out


def score_frame(result, frame, baseline: float | None = None) -> dict:
    """Metrics of one frame over ground-truth pixels that are not sky; plus the
    non-occluded share (``noc``), the orthogonal residual, the pixels each EACS rule
    rejected (``rejected``) and, with the rig's ``baseline`` and a range in the result,
    the figures per range band (``bands``)."""
    scored = np.isfinite(frame.disparity)
    if frame.sky is not None:
        scored &= ~frame.sky
    metrics = disparity_metrics(result.disparity, frame.disparity, scored)
    metrics['rejected'] = dict(getattr(result, 'rejected', {}) or {})
    if baseline is not None and result.range_m is not None:
        metrics['bands'] = band_counts(result, frame, scored, baseline)
    if frame.occluded is not None:
        noc = disparity_metrics(result.disparity, frame.disparity, scored & ~frame.occluded)
        metrics.update({f'{k}_noc': noc[k] for k in NOC_KEYS + ('count', 'gt_count')})
    metrics['orthogonal_median'] = result.orthogonal_median
    metrics['orthogonal_p95'] = result.orthogonal_p95
    return metrics


def run(args) -> int:
    if args.frames is not None and args.frames < 1:
        raise CliError(f'--frames: expected a positive number of frames, got {args.frames}')
    if args.json:
        check_output_file(args.json, '--json')  # before every frame is computed
    if args.bag:
        return _run_bag(args)
    try:
        dataset = Dataset(args.dataset)
    except DatasetError as exc:
        raise CliError(f'--dataset {exc}') from None
    pipeline = pipeline_from_args(_settings(args), args, rig=dataset.rig)
    count = len(dataset) if args.frames is None else min(args.frames, len(dataset))
    per_frame, seconds = [], 0.0
    errors, confidences = [], []  # of the valid scored pixels, for the sparsification
    show = not args.quiet and (args.progress or sys.stderr.isatty())
    try:
        for index in range(count):
            try:
                frame = dataset.read_frame(index)
            except DatasetError as exc:
                raise CliError(f'--dataset {exc}') from None
            start = time.perf_counter()
            result = pipeline(frame.image0, frame.image1)
            seconds += time.perf_counter() - start
            metrics = score_frame(result, frame, dataset.rig.baseline)
            if getattr(result, 'confidence', None) is not None:
                kept = np.isfinite(result.disparity) & np.isfinite(frame.disparity)
                if frame.sky is not None:
                    kept &= ~frame.sky
                errors.append(np.abs(result.disparity - frame.disparity)[kept])
                confidences.append(result.confidence[kept])
            metrics['frame'] = frame.name
            per_frame.append(metrics)
            if show:
                _progress(index + 1, count, metrics)
    finally:
        if show and per_frame:  # end the progress line, also before an error message
            print(file=sys.stderr)
    mean = mean_metrics(per_frame)
    mean['fps'] = count / seconds if seconds > 0 else float('nan')
    noc = [{k: m.get(f'{k}_noc', float('nan')) for k in KEYS + ('count', 'gt_count')}
           for m in per_frame if 'MAE_noc' in m]
    if noc:  # pooled over the pixels of all frames, like the figures over all pixels
        pooled = mean_metrics(noc)
        mean.update({f'{k}_noc': pooled[k] for k in NOC_KEYS + ('count', 'gt_count')})
    # A per-frame figure: the mean of the frames' medians (frames with no valid pixel
    # have none).
    values = [m['orthogonal_median'] for m in per_frame if np.isfinite(m['orthogonal_median'])]
    mean['orthogonal_median'] = float(np.mean(values)) if values else float('nan')
    reasons = {}
    for m in per_frame:
        for reason, count in m['rejected'].items():
            reasons[reason] = reasons.get(reason, 0) + count
    gt_count = mean['gt_count']
    mean['rejected'] = {reason: 100.0 * count / gt_count if gt_count else float('nan')
                        for reason, count in reasons.items()}
    if per_frame and all('bands' in m for m in per_frame):
        mean['bands'] = pooled_bands(per_frame)
    if errors and sum(e.size for e in errors):
        mean['sparsification'] = ause(np.concatenate(errors), np.concatenate(confidences))
    _print_table(per_frame, mean, pipeline.backend.name, dataset.path)
    if args.json:
        summary = {'dataset': str(dataset.path), 'backend': pipeline.backend.name,
                   'frames': per_frame, 'mean': mean}
        write_text(args.json, json.dumps(_finite_or_null(summary), indent=2,
                                         allow_nan=False), '--json')
    return 0


def _finite_or_null(value):
    """``value`` with every NaN or infinite float replaced by None (JSON null): strict
    JSON has no NaN, and a frame where nothing is scored has no MAE."""
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_null(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _settings(args) -> dict:
    """The settings of ``--params`` for the dataset's rig: every rig, camera and ERP key
    of the settings file is left out (the ground truth belongs to the dataset's rig)."""
    settings = load_params_file(args.params) if args.params else {}
    return {k: v for k, v in settings.items() if not k.startswith(GEOMETRY_PREFIXES)}


def _progress(done: int, total: int, metrics: dict) -> None:
    width = 24
    bar = '#' * (width * done // total) + '-' * (width - width * done // total)
    print(f'\r[{bar}] {done}/{total}  MAE {metrics["MAE"]:.3f} px  D1 {metrics["D1_all"]:.2f} %',
          end='', file=sys.stderr, flush=True)


def _print_table(per_frame, mean, backend, path) -> None:
    print(f'dataset {path}, backend {backend}')
    header = ['frame'] + list(KEYS) + ['orth_med']
    print(' '.join(f'{h:>9}' for h in header))
    for m in per_frame + [dict(mean, frame='mean')]:
        cells = [f'{m["frame"]:>9}'] + [f'{m[k]:9.3f}' for k in KEYS]
        cells.append(f'{m.get("orthogonal_median", float("nan")):9.3f}')
        print(' '.join(cells))
    if mean.get('rejected'):
        print('rejected by EACS, per cent of the number of scored pixels: ' + ', '.join(
            f'{reason} {share:.2f}' for reason, share in mean['rejected'].items()))
    for name, band in mean.get('bands', {}).items():
        if band['scored']:
            print(f'range {name.replace("_", " ")}: density {band["density"]:.1f} %, '
                  f'wrong-valid {band["wrong_valid"]:.2f} % of {band["scored"]} pixels')
    if 'sparsification' in mean:
        curve = mean['sparsification']
        print(f'confidence: AUSE {curve["ause"]:.4f} px (MAE of the kept pixels with the '
              f'least confident 0 / 25 / 50 / 75 % removed: ' + ' / '.join(
                  f'{curve["by_confidence"][i]:.3f}' for i in (0, 5, 10, 15)) +
              '; oracle ' + ' / '.join(f'{curve["oracle"][i]:.3f}' for i in (0, 5, 10, 15))
              + ')')
    print(f'fps {mean["fps"]:.2f} (whole path, rectification included)')


def _run_bag(args) -> int:
    """``--bag``: the figures of every ``/disparity`` of a bag against its ``/gt/disparity``
    of the same stamp (what the two images alone give: no range bands, no non-occluded
    share, no sparsification)."""
    from ..ros.recording import BagError, bag_disparities  # rclpy, rosbags: only here
    if args.params or args.backend or args.weights or args.device or args.iterations:
        raise CliError('--bag scores what the bag holds: --params and the backend options '
                       'apply to --dataset only')
    try:
        pairs = bag_disparities(args.bag)
    except BagError as exc:
        raise CliError(str(exc)) from None
    if args.frames is not None:
        pairs = pairs[:args.frames]
    per_frame = []
    for stamp_ns, estimate, truth in pairs:
        metrics = disparity_metrics(estimate, truth)
        metrics['frame'] = str(stamp_ns)
        per_frame.append(metrics)
    mean = mean_metrics(per_frame)
    print(f'bag {args.bag}: {len(per_frame)} disparities with ground truth (frames by '
          'stamp, ns)')
    header = ['frame'] + list(KEYS)
    print(' '.join(f'{h:>20}' if h == 'frame' else f'{h:>9}' for h in header))
    for m in per_frame + [dict(mean, frame='mean')]:
        print(' '.join([f'{m["frame"]:>20}'] + [f'{m[k]:9.3f}' for k in KEYS]))
    if args.json:
        write_text(args.json, json.dumps(_finite_or_null(
            {'bag': str(args.bag), 'frames': per_frame, 'mean': mean}), indent=2,
            allow_nan=False), '--json')
    return 0
