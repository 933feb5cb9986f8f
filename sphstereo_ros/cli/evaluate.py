"""``sphstereo eval``: the pipeline over a dataset folder, scored against its ground truth."""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from ..disparity.metrics import KEYS, disparity_metrics, mean_metrics
from ..params import load_params_file
from ..schema import GEOMETRY_SECTIONS
from ..synthetic.reader import Dataset, DatasetError
from .common import CliError, check_output_file, write_text
from .disparity import add_backend_arguments, pipeline_from_args

HELP = 'evaluate the pipeline on a dataset folder with ground truth (MAE, D1-all, ...)'


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser('eval', help=HELP, description=HELP + '.')
    parser.add_argument('--dataset', required=True, help='dataset folder (sphstereo generate)')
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


def score_frame(result, frame) -> dict:
    """Metrics of one frame over ground-truth pixels that are not sky; plus the
    non-occluded share (``noc``) and the orthogonal residual."""
    scored = np.isfinite(frame.disparity)
    if frame.sky is not None:
        scored &= ~frame.sky
    metrics = disparity_metrics(result.disparity, frame.disparity, scored)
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
    try:
        dataset = Dataset(args.dataset)
    except DatasetError as exc:
        raise CliError(f'--dataset {exc}') from None
    pipeline = pipeline_from_args(_settings(args), args, rig=dataset.rig)
    count = len(dataset) if args.frames is None else min(args.frames, len(dataset))
    per_frame, seconds = [], 0.0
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
            metrics = score_frame(result, frame)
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
    print(f'fps {mean["fps"]:.2f} (whole path, rectification included)')
