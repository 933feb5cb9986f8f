"""Accuracy of the disparity pipeline on the standard benchmark, one table per orientation.

    .venv/bin/python benchmarks/bench_accuracy.py [--rows default,dis_medium,sgbm,raft_small]
        [--frames N] [--json results.json] [--regions] [--error-images DIR] [--speed]

Every row is one `sphstereo eval` run on `std512_left_right` and `std512_top_bottom`
(generated into the benchmark cache on first use); the command of each is printed, so any
figure can be reproduced alone. Rows (ROWS below):

- default: the pipeline with no options at all (what the node and the command line run);
- default_strict: the same with the consistency check at 1 px (fewer, better pixels);
- speckle: the default flow, check at 4 px and the speckle filter (regions of at most
  1000 pixels, steps of at most 0.5 px): about the default's density, fewer errors;
- speckle_strict: check at 2 px, speckle filter 2000 pixels / 0.25 px: against
  default_strict;
- dis_medium: OpenCV's medium DIS preset as OpenCV defines it, with the check at 1 px: the
  untuned reference;
- realtime: the default with DIS stopping at half resolution (flow.dis.finest_scale 1), with
  which disparity_node ran at 10.6-18.2 Hz on two CPU cores (docs/benchmarks.md);
- realtime_fast_check: realtime with the backward flow of the consistency check one
  pyramid level coarser still (flow.dis.backward_finest_scale 2), a third less CPU: the
  recommended real-time setting;
- seeded: the default with DIS started from SGBM where the image has texture
  (flow.dis.seed sgbm);
- sgbm: OpenCV semi-global matching along the epipolar lines, search range 96 px (the
  benchmark's largest disparity is about 80 px);
- raft_small: RAFT-small with the pretrained weights of ../shared/models/raft-small.pth on the
  CPU, 12 iterations.

Beside the mean of all frames the script prints MAE and D1-all per scene kind (room,
outdoor, lowtex) and over non-occluded pixels; --regions adds the figures by region
(occluded, near a depth boundary, near the ERP poles, the rest; see `regions`), running the
pipeline of each row once more. --error-images writes, per row and frame, the
rectified cam0 image beside the absolute error (black 0 px .. white 3 px and more; blue:
marked invalid; green: marked valid where the ground truth says occluded). --speed times the
default and the seeded pipeline per frame at 512 x 512 (benchmark frames) and at 640 x 640
(the rig of config/left_right.yaml, one rendered frame).
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sphstereo_ros.cli import main as sphstereo  # noqa: E402
from sphstereo_ros.cli.disparity import pipeline_from_args  # noqa: E402
from sphstereo_ros.cli.evaluate import _settings  # noqa: E402
from sphstereo_ros.config import load_rig, pipeline_config  # noqa: E402
from sphstereo_ros.disparity.metrics import mean_metrics  # noqa: E402
from sphstereo_ros.disparity.pipeline import StereoPipeline  # noqa: E402
from sphstereo_ros.params import load_params_file  # noqa: E402
from sphstereo_ros.synthetic.benchmark import benchmark_dataset  # noqa: E402
from sphstereo_ros.synthetic.dataset import generate_dataset  # noqa: E402
from sphstereo_ros.synthetic.reader import Dataset  # noqa: E402

BENCHMARKS = ('std512_left_right', 'std512_top_bottom')
WEIGHTS = ROOT.parent / 'shared' / 'models' / 'raft-small.pth'
#: OpenCV 5.1's medium DIS preset written out (DisFlow's defaults differ), consistency 1 px.
DIS_MEDIUM = {'flow.dis.preset': 'medium', 'flow.dis.finest_scale': 1,
              'flow.dis.patch_size': 8, 'flow.dis.patch_stride': 3,
              'flow.dis.gradient_descent_iterations': 25,
              'flow.dis.variational_refinement_iterations': 5,
              'flow.dis.variational_refinement_alpha': 20.0,
              'flow.dis.variational_refinement_gamma': 10.0,
              'flow.dis.variational_refinement_delta': 5.0,
              'flow.dis.use_mean_normalization': True, 'flow.dis.use_spatial_propagation': True,
              'flow.dis.match_brightness': False, 'flow.dis.blur_sigma': 0.0,
              'eacs.consistency_check': True, 'eacs.consistency_px': 1.0,
              'eacs.negative_tolerance_px': 0.5}
#: row -> (settings written to a --params file, extra command-line arguments)
ROWS = {
    'default': ({}, []),
    'default_strict': ({'eacs.consistency_check': True, 'eacs.consistency_px': 1.0}, []),
    'speckle': ({'eacs.consistency_px': 4.0, 'eacs.speckle_size': 1000,
                 'eacs.speckle_range_px': 0.5}, []),
    'speckle_strict': ({'eacs.consistency_px': 2.0, 'eacs.speckle_size': 2000,
                        'eacs.speckle_range_px': 0.25}, []),
    'dis_medium': (DIS_MEDIUM, []),
    'realtime': ({'flow.dis.finest_scale': 1}, []),
    'realtime_fast_check': ({'flow.dis.finest_scale': 1, 'flow.dis.backward_finest_scale': 2},
                            []),
    'seeded': ({'flow.dis.seed': 'sgbm'}, []),
    'sgbm': ({'flow.sgbm.num_disparities': 96}, ['--backend', 'sgbm']),
    'raft_small': ({}, ['--backend', 'raft_small', '--weights', str(WEIGHTS),
                        '--iterations', '12', '--device', 'cpu']),
}
KINDS = ('room', 'outdoor', 'lowtex')


def params_file(settings: dict, folder: Path, name: str) -> Path | None:
    """A ``ros__parameters`` YAML holding ``settings`` (None when there are none)."""
    if not settings:
        return None
    path = folder / f'{name}.yaml'
    path.write_text(yaml.safe_dump({'disparity_node': {'ros__parameters': settings}}))
    return path


def eval_argv(dataset: Path, params: Path | None, extra: list, json_path: Path, frames):
    argv = ['eval', '--dataset', str(dataset), '--quiet', '--json', str(json_path)]
    argv += ['--params', str(params)] if params else []
    argv += ['--frames', str(frames)] if frames else []
    return argv + extra


def run_row(name: str, dataset: Path, folder: Path, frames) -> dict:
    settings, extra = ROWS[name]
    params = params_file(settings, folder, name)
    json_path = folder / f'{name}_{dataset.name}.json'
    argv = eval_argv(dataset, params, extra, json_path, frames)
    print('$ sphstereo ' + ' '.join(argv), file=sys.stderr, flush=True)
    with contextlib.redirect_stdout(io.StringIO()):
        code = sphstereo(argv)
    if code:
        raise SystemExit(f'{name} on {dataset}: sphstereo eval exited {code}')
    summary = json.loads(json_path.read_text())
    summary['settings'], summary['argv'] = settings, argv
    summary['kinds'] = per_kind(summary['frames'], Dataset(dataset).meta)
    return summary


def per_kind(frames: list, meta: dict) -> dict:
    kind_of = {f['name']: f['scene'] for f in meta.get('frames', [])}
    out = {}
    for kind in KINDS:
        chosen = [f for f in frames if kind_of.get(f['frame']) == kind]
        if chosen:
            mean = mean_metrics(chosen)
            out[kind] = {k: mean[k] for k in ('MAE', 'D1_all', 'density')}
    return out


def table(name: str, results: dict) -> str:
    lines = [f'### {name}', '',
             '| row | MAE px | RMSE px | D1-all % | >1 px % | >3 px % | density % | '
             'orth. med px | fps |', '|---|---|---|---|---|---|---|---|---|']
    for row, summary in results.items():
        m = summary['mean']
        lines.append(f"| {row} | {m['MAE']:.3f} | {m['RMSE']:.3f} | {m['D1_all']:.2f} | "
                     f"{m['px1']:.2f} | {m['px3']:.2f} | {m['density']:.1f} | "
                     f"{m['orthogonal_median']:.3f} | {m['fps']:.2f} |")
    lines += ['', '| row | ' + ' | '.join(f'{k} MAE / D1 / dens.' for k in KINDS) +
              ' | non-occluded MAE / D1 / dens. |', '|---|' + '---|' * (len(KINDS) + 1)]
    for row, summary in results.items():
        cells = [' / '.join(f'{v[k]:.3f}' if k == 'MAE' else f'{v[k]:.1f}'
                            for k in ('MAE', 'D1_all', 'density'))
                 if (v := summary['kinds'].get(kind)) else '-' for kind in KINDS]
        m = summary['mean']
        cells.append(f"{m['MAE_noc']:.3f} / {m['D1_all_noc']:.1f} / {m['density_noc']:.1f}")
        lines.append(f'| {row} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def regions(frame, alpha_deg: np.ndarray) -> dict:
    """Masks of the ground-truth pixels (not sky) of one frame, by where matching is hard.

    occluded: cam1 cannot see the point; boundary: within 3 px of a ground-truth disparity
    step of more than 1 px (not occluded); pole: baseline angle beyond 70 degrees, where
    the ERP grid squeezes the whole pole into one line (neither of the above); rest.
    """
    truth = np.isfinite(frame.disparity) & ~(frame.sky if frame.sky is not None else False)
    occluded = truth & (frame.occluded if frame.occluded is not None else False)
    gt = np.nan_to_num(frame.disparity).astype(np.float32)
    step = np.maximum(np.abs(np.diff(gt, axis=0, prepend=gt[:1])),
                      np.abs(np.diff(gt, axis=1, prepend=gt[:, :1])))
    near = cv2.dilate((step > 1.0).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    boundary = truth & near & ~occluded
    pole = truth & (np.abs(alpha_deg) > 70.0) & ~boundary & ~occluded
    return {'occluded': occluded, 'boundary': boundary, 'pole': pole,
            'rest': truth & ~occluded & ~boundary & ~pole}


def region_table(name: str, stats: dict) -> str:
    """stats: row -> region -> [pixels, valid, abs error sum, D1 count] over all frames."""
    lines = [f'#### {name}: by region (share of pixels, density %, MAE px, D1-all %)', '',
             '| row | ' + ' | '.join(REGIONS) + ' |', '|---|' + '---|' * len(REGIONS)]
    total = {row: sum(v[0] for v in per.values()) for row, per in stats.items()}
    for row, per in stats.items():
        cells = []
        for region in REGIONS:
            pixels, valid, error, d1 = per[region]
            cells.append(f'{100 * pixels / total[row]:.1f} % / {100 * valid / max(pixels, 1):.1f}'
                         f' / {error / max(valid, 1):.3f} / {100 * d1 / max(valid, 1):.2f}')
        lines.append(f'| {row} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


REGIONS = ('occluded', 'boundary', 'pole', 'rest')


def inspect_row(name: str, dataset: Path, folder: Path, out: Path | None, frames) -> dict:
    """Region figures of one row; with ``out``, pictures of where its estimate is wrong
    (see the module docstring)."""
    settings, extra = ROWS[name]
    data = Dataset(dataset)
    args = argparse.Namespace(backend=None, weights=None, device=None, iterations=None)
    for flag, value in zip(extra[::2], extra[1::2]):
        setattr(args, flag.lstrip('-'), int(value) if flag == '--iterations' else value)
    params = params_file(settings, folder, name)
    pipeline = pipeline_from_args(_settings(argparse.Namespace(
        params=str(params) if params else None)), args, rig=data.rig)
    alpha, _ = (np.degrees(a) for a in pipeline.rig.erp.angle_maps())
    stats = {region: [0, 0, 0.0, 0] for region in REGIONS}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    for index in range(len(data) if not frames else min(frames, len(data))):
        frame = data.read_frame(index)
        result = pipeline(frame.image0, frame.image1)
        error = np.abs(result.disparity - frame.disparity)
        for region, mask in regions(frame, alpha).items():
            kept = mask & result.valid
            d1 = (error[kept] > 3.0) & (error[kept] > 0.05 * np.abs(frame.disparity[kept]))
            stats[region][0] += int(mask.sum())
            stats[region][1] += int(kept.sum())
            stats[region][2] += float(error[kept].sum())
            stats[region][3] += int(d1.sum())
        if out is not None:
            _error_picture(out / f'{dataset.name}_{frame.name}_{name}.png', result, frame, error)
    return stats


def _error_picture(path: Path, result, frame, error) -> None:
    grey = np.clip(np.nan_to_num(error, nan=0.0) / 3.0 * 255.0, 0, 255).astype(np.uint8)
    picture = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    picture[~result.valid & np.isfinite(frame.disparity)] = (255, 0, 0)
    if frame.occluded is not None:
        picture[result.valid & frame.occluded] = (0, 255, 0)
    if frame.sky is not None:
        picture[frame.sky] = (64, 64, 64)
    erp = cv2.cvtColor(result.erp0, cv2.COLOR_RGB2BGR)
    cv2.imwrite(str(path), np.concatenate([erp, picture], axis=1))


def speed(repeats: int = 10, rows=('default', 'seeded')) -> dict:
    """Wall-clock seconds per frame of the pipeline of each row (settings only, no extra
    arguments), timed in turn on the same frame: {row: {size: (median, fastest)}}."""
    data = Dataset(benchmark_dataset(BENCHMARKS[0]))
    # size -> (frame, its settings, the rig to use instead of the settings' geometry)
    frames = {'512 x 512 (std512_left_right)': (data.read_frame(0), {}, data.rig)}
    config = ROOT / 'config' / 'left_right.yaml'
    rig = load_rig(config)
    with tempfile.TemporaryDirectory() as tmp:
        folder = generate_dataset(Path(tmp) / 'd', orientation=rig.orientation, frames=1,
                                  seed=640, erp_size=(rig.erp.width, rig.erp.height),
                                  fisheye_size=rig.cam0.width, photometric='mild')
        frame = Dataset(folder).read_frame(0)
    # the rig of the config file, with the pipeline settings it names (none: the defaults)
    if (frame.image0.shape[1], frame.image0.shape[0]) == (rig.cam0.width, rig.cam0.height):
        frames[f'{rig.erp.width} x {rig.erp.height} (config/left_right.yaml, fisheye '
               f'{rig.cam0.width} px)'] = (frame, load_params_file(config), None)
    figures = {row: {} for row in rows}
    for size, (frame, params, geometry) in frames.items():
        for row in rows:
            pipeline = StereoPipeline.from_config(pipeline_config({**params, **ROWS[row][0]},
                                                                  rig=geometry))
            figures[row][size] = _time(pipeline, frame.image0, frame.image1, repeats)
    return figures


def _time(pipeline, image0, image1, repeats: int) -> tuple[float, float]:
    pipeline(image0, image1)  # warm-up
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        pipeline(image0, image1)
        seconds.append(time.perf_counter() - start)
    return float(np.median(seconds)), float(np.min(seconds))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rows', default=','.join(ROWS), help='comma-separated rows')
    parser.add_argument('--frames', type=int, help='first N frames of each benchmark')
    parser.add_argument('--json', help='write every summary here')
    parser.add_argument('--regions', action='store_true',
                        help='figures by region (occluded, boundary, pole, rest)')
    parser.add_argument('--error-images', help='folder for error pictures (implies --regions)')
    parser.add_argument('--speed', action='store_true', help='time the default and the seeded pipeline')
    args = parser.parse_args(argv)
    rows = [r for r in args.rows.split(',') if r]
    unknown = sorted(set(rows) - set(ROWS))
    if unknown:
        parser.error(f'unknown rows {unknown}; choose from {list(ROWS)}')
    if 'raft_small' in rows and not WEIGHTS.is_file():
        print(f'skipping raft_small: no weights at {WEIGHTS}', file=sys.stderr)
        rows.remove('raft_small')
    everything = {'date': datetime.date.today().isoformat(), 'benchmarks': {}}
    with tempfile.TemporaryDirectory() as tmp:
        for bench in BENCHMARKS:
            dataset = benchmark_dataset(bench)
            results = {row: run_row(row, dataset, Path(tmp), args.frames) for row in rows}
            everything['benchmarks'][bench] = results
            print(table(bench, results) + '\n', flush=True)
            if args.regions or args.error_images:
                out = Path(args.error_images) if args.error_images else None
                stats = {row: inspect_row(row, dataset, Path(tmp), out, args.frames)
                         for row in rows}
                everything['benchmarks'][bench]['regions'] = stats
                print(region_table(bench, stats) + '\n', flush=True)
    if args.speed:
        everything['speed'] = speed()
        for row, sizes in everything['speed'].items():
            for size, (median, fastest) in sizes.items():
                print(f'{row} pipeline, {size}: {1e3 * median:.0f} ms per frame (median), '
                      f'{1e3 * fastest:.0f} ms fastest')
    if args.json:
        Path(args.json).write_text(json.dumps(everything, indent=1, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
