"""``sphstereo bench``: the pipeline timed stage by stage, per ERP size, backend and device."""
from __future__ import annotations

import datetime
import json
import math
import sys

from .. import schema
from ..benchmarking import timing as bench
from ..benchmarking.cases import RANDOM_NOTE, build_path
from ..device import runtime
from ..disparity.flow.base import available_backends
from ..geometry.erp import ORIENTATIONS
from ..geometry.rig import make_rig
from .common import CliError, check_output_file, write_text

HELP = 'time the pipeline stage by stage (table on stdout, optional JSON)'
# Options a --variant may set on the device path, with their parsers.
_BOOL = {'on': True, 'true': True, '1': True, 'off': False, 'false': False, '0': False}
VARIANT_KEYS = {'precision': str, 'iterations': int, 'corr': str, 'channels_last': _BOOL.get,
                'cudnn_benchmark': _BOOL.get, 'compile': _BOOL.get, 'cuda_graphs': _BOOL.get}


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser('bench', help=HELP, description=HELP + '.')
    parser.add_argument('--erp', type=int, nargs='+', default=[640, 1600],
                        help='ERP sizes N (N x N grids; default 640 1600)')
    parser.add_argument('--fisheye', type=int,
                        help='fisheye image size (default: 4/5 of each ERP size)')
    parser.add_argument('--orientation', choices=ORIENTATIONS,
                        default='left_right')
    parser.add_argument('--backend', nargs='+', choices=available_backends(),
                        help='flow backends (default: all)')
    parser.add_argument('--device', nargs='+', choices=('cpu', 'cuda'),
                        help='devices for RAFT (default: cpu, and cuda where present); '
                             'dis and sgbm run on the CPU only')
    parser.add_argument('--weights', help='RAFT checkpoint file; a backend it does not fit '
                        f'gets {RANDOM_NOTE}')
    parser.add_argument('--iterations', type=int, help='RAFT iterations (default 12)')
    parser.add_argument('--variant', action='append', metavar='SPEC',
                        help="RAFT path to time, repeatable: 'device' (default: DevicePipeline), "
                             "'pipeline' (StereoPipeline) or NAME:KEY=VALUE,... for the device "
                             f"path with options {sorted(VARIANT_KEYS)}")
    parser.add_argument('--baseline', action='store_true',
                        help='also time the plain published recipe (fp32 RAFT, 20 iterations, '
                             'CPU remap, no buffer reuse) and print the ratio')
    parser.add_argument('--consistency', choices=('on', 'off'), default='on',
                        help='forward-backward check, for every path alike (default on)')
    parser.add_argument('--warmup', type=int, default=2, help='untimed runs first (default 2)')
    parser.add_argument('--runs', type=int, default=10, help='timed runs (default 10)')
    parser.add_argument('--frames', type=int, default=1, help='distinct input frames (default 1)')
    parser.add_argument('--images', choices=('synthetic', 'random'), default='synthetic',
                        help='ray-traced scenes with ground truth, 1 sample per pixel '
                             '(default), or smoothed random texture')
    parser.add_argument('--no-accuracy', action='store_true',
                        help='skip the ground truth (and accuracy figures)')
    parser.add_argument('--threads', type=int,
                        help='torch CPU threads (default: torch\'s own choice)')
    parser.add_argument('--json', help='also write the results to this JSON file')
    parser.set_defaults(func=run)


def run(args) -> int:
    _check_counts(args)
    if args.json:
        check_output_file(args.json, '--json')  # before the whole benchmark runs
    backends = args.backend or list(available_backends())
    variants = [_parse_variant(v) for v in (args.variant or ['device'])]
    devices = _devices(args.device, backends)
    if args.threads is not None:
        runtime.set_cpu_threads(args.threads)
    load_before = bench.machine()['load_average']
    messages, message_note = _messages()
    rows = []
    for size in args.erp:
        rig = make_rig(orientation=args.orientation, erp_size=(size, size),
                       fisheye_size=args.fisheye or _fisheye_size(size))
        frames = _frames(rig, args)
        for backend in backends:
            for device in _devices_of(backend, devices):
                for variant in _case_variants(backend, variants, args.baseline):
                    rows.append(_case(rig, frames, backend, device, variant, args, messages))
                    print(_progress(rows[-1]), file=sys.stderr, flush=True)
    _compare(rows)
    report = {'command': 'sphstereo bench ' + ' '.join(sys.argv[2:] if sys.argv[1:2] == ['bench']
                                                      else sys.argv[1:]),
              'date': datetime.datetime.now().isoformat(timespec='seconds'),
              'machine': {**bench.machine(), 'load_average_at_start': load_before},
              'images': _image_note(args),
              'message_stages': message_note, 'rows': rows}
    print(_report_text(report))
    if args.json:
        write_text(args.json, json.dumps(report, indent=2, default=_json_value) + '\n',
                   '--json')
        print(f'wrote {args.json}')
    return 1 if any('error' in row for row in rows) else 0


def _check_counts(args) -> None:
    if args.threads is not None and args.threads < 1:
        raise CliError(f'--threads must be >= 1, got {args.threads}')
    for name in ('runs', 'frames'):
        if getattr(args, name) < 1:
            raise CliError(f'--{name} must be >= 1, got {getattr(args, name)}')
    if args.warmup < 0:
        raise CliError(f'--warmup must be >= 0, got {args.warmup}')
    if any(size < 16 for size in args.erp) or (args.fisheye is not None and args.fisheye < 16):
        raise CliError('--erp and --fisheye sizes must be >= 16 pixels')


def _fisheye_size(erp: int) -> int:
    return max(16, int(round(erp * 0.8 / 2)) * 2)


def _parse_variant(spec: str) -> dict:
    """``{'name', 'kind': 'device' | 'pipeline', 'options'}`` of a --variant SPEC."""
    if spec in ('device', 'pipeline'):
        return {'name': spec, 'kind': spec, 'options': {}}
    name, _, body = spec.partition(':')
    if not name or not body:
        raise CliError(f"--variant {spec!r}: expected 'device', 'pipeline' or NAME:KEY=VALUE,...")
    options = {}
    for item in body.split(','):
        key, _, value = item.partition('=')
        parse = VARIANT_KEYS.get(key)
        try:
            parsed = parse(value.lower() if parse is _BOOL.get else value) if parse else None
        except ValueError:
            raise CliError(f'--variant {spec!r}: {item!r}: {value!r} is not a valid '
                           f'value of {key}') from None
        if parsed is None:
            raise CliError(f'--variant {spec!r}: {item!r} is not KEY=VALUE with KEY one of '
                           f'{sorted(VARIANT_KEYS)} (booleans: on/off)')
        options[key] = parsed
    return {'name': name, 'kind': 'device', 'options': options}


def _devices(requested, backends) -> list:
    if not any('cuda' in schema.backend(b).devices for b in backends):
        return ['cpu']
    present = ['cpu'] + (['cuda'] if runtime.cuda_available() else [])
    if requested is None:
        return present
    missing = [d for d in requested if d not in present]
    if missing:
        raise CliError(f'--device {" ".join(missing)}: not present on this machine '
                       '(torch.cuda.is_available() is False)')
    return list(requested)


def _devices_of(backend: str, devices: list) -> list:
    """The devices of ``devices`` the backend computes on (its record's); the CPU for a
    backend that runs on none of them."""
    return [d for d in devices if d in schema.backend(backend).devices] or ['cpu']


def _messages():
    """Message conversion functions, or None and the reason they are unavailable."""
    try:
        from ..ros import bench_messages
    except ImportError as exc:
        return None, f'skipped: ROS messages unavailable ({exc})'
    return bench_messages.messages(), bench_messages.WHAT


def _disparity_messages(messages, rig):
    """``messages`` with the DisparityImage builder of ``rig`` (valid window computed once)."""
    if messages is None:
        return None
    from ..ros import bench_messages
    return bench_messages.with_disparity(messages, rig)


def _frames(rig, args) -> list:
    if args.images == 'random':
        return bench.random_frames(rig, args.frames)
    return bench.synthetic_frames(rig, args.frames, ground_truth=not args.no_accuracy)


def _image_note(args) -> str:
    if args.images == 'random':
        return 'smoothed random texture, cam1 = cam0 shifted by 4 px (no ground truth)'
    return ('ray-traced synthetic scenes (room, outdoor, lowtex in turn), 1 sample per pixel'
            + ('' if args.no_accuracy else ', with ground truth'))


def _case_variants(backend: str, variants: list, baseline: bool) -> list:
    if not schema.backend(backend).is_raft:
        return [{'name': 'pipeline', 'kind': 'pipeline', 'options': {}}]
    first = [{'name': 'baseline', 'kind': 'baseline', 'options': {}}] if baseline else []
    return first + variants


def _case(rig, frames, backend, device, variant, args, messages) -> dict:
    row = {'erp': rig.erp.width, 'fisheye': rig.cam0.width, 'backend': backend, 'device': device,
           'variant': variant['name'], 'options': variant['options'], 'notes': []}
    try:
        _measure(row, rig, frames, backend, device, variant, args, messages)
    except Exception as exc:  # one failing case (an option, memory) must not end the run
        row['error'] = f'{type(exc).__name__}: {exc}'
        row['notes'].append('failed')
    finally:
        runtime.free(device)
    return row


def _measure(row, rig, frames, backend, device, variant, args, messages) -> None:
    bench.reset_host_peak()
    runtime.reset_peak(device)
    path, info = build_path(rig, backend, device, variant, args)
    row.update({**info, 'notes': row['notes'] + info.get('notes', [])})
    samples, disparities = bench.time_path(path, frames, warmup=args.warmup, runs=args.runs,
                                           messages=_disparity_messages(messages, rig))
    row['stages'] = bench.summarise(samples)
    row['fps'] = 1e3 / row['stages']['total']['median_ms']
    row['runs'], row['warmup'], row['frames'] = args.runs, args.warmup, len(frames)
    row['host_peak_mb'] = bench.host_peak_mb()
    row['device_peak_mb'] = runtime.peak_mb(device)
    row['accuracy'] = (None if row.get('weights') == RANDOM_NOTE
                       else bench.accuracy(disparities, frames))
    row['_disparities'] = disparities


def _compare(rows) -> None:
    """Speed-up and disparity agreement of each RAFT row against its baseline row."""
    baselines = {(r['erp'], r['backend'], r['device']): r for r in rows
                 if r['variant'] == 'baseline' and 'stages' in r}
    for row in rows:
        base = baselines.get((row['erp'], row['backend'], row['device']))
        if base is None or row is base or 'stages' not in row:
            continue
        row['speedup_vs_baseline'] = (base['stages']['total']['median_ms']
                                      / row['stages']['total']['median_ms'])
        row['agreement_mae_px'] = bench.agreement_mae(row['_disparities'], base['_disparities'])
    for row in rows:
        row.pop('_disparities', None)


def _progress(row) -> str:
    what = f"{row['erp']} {row['backend']} {row['device']} {row['variant']}"
    if 'error' in row:
        return f'[bench] {what}: {row["error"]}'
    return f"[bench] {what}: {row['stages']['total']['median_ms']:.1f} ms"


def _report_text(report) -> str:
    rows = report['rows']
    lines = [f"machine: {report['machine']}", f"images: {report['images']}",
             f"message stages: {report['message_stages']}", '', bench.format_table(rows)]
    extra = [r for r in rows if r.get('accuracy') or 'speedup_vs_baseline' in r]
    if extra:
        lines += ['', '| ERP | backend | device | variant | MAE px | D1-all % | density % '
                  '| MAE to baseline px | speed-up vs baseline |', '|' + '---|' * 9]
        for r in extra:
            acc = r.get('accuracy') or {}
            cells = [str(r['erp']), r['backend'], r['device'], r['variant'],
                     _num(acc.get('MAE'), 3), _num(acc.get('D1_all'), 2),
                     _num(acc.get('density'), 1), _num(r.get('agreement_mae_px'), 4),
                     _num(r.get('speedup_vs_baseline'), 2, 'x')]
            lines.append('| ' + ' | '.join(cells) + ' |')
    errors = [f"{r['erp']} {r['backend']} {r['device']} {r['variant']}: {r['error']}"
              for r in rows if 'error' in r]
    return '\n'.join(lines + (['', 'failed cases:'] + errors if errors else []))


def _num(value, digits, suffix='') -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return '-'
    return f'{value:.{digits}f}{suffix}'


def _json_value(value):
    if hasattr(value, 'item'):
        return value.item()
    return str(value)
