"""``sphstereo generate``: a ray-traced synthetic dataset folder with exact ground truth."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ..geometry.erp import ORIENTATIONS
from ..synthetic.benchmark import BENCHMARKS, benchmark_dataset
from ..synthetic.dataset import PHOTOMETRIC_PRESETS, generate_dataset, write_dataset
from ..synthetic.scenes import SCENE_KINDS
from .common import CliError, rig_from_args

HELP = 'render a synthetic fisheye stereo dataset with ground-truth disparity'


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        'generate', help=HELP, description=HELP + '. Either a typical equidistant rig '
        'built from the options below, any rig of a --params YAML, or one of the '
        'standard benchmark sets (--benchmark).')
    parser.add_argument('--out', help='new (or empty) output folder')
    parser.add_argument('--orientation', choices=ORIENTATIONS,
                        default='left_right', help='rig orientation (default left_right)')
    parser.add_argument('--frames', type=int, default=8, help='number of frames (default 8)')
    parser.add_argument('--seed', type=int, default=0, help='seed; same seed, same bytes '
                        '(default 0)')
    parser.add_argument('--erp', type=int, nargs=2, metavar=('W', 'H'), default=(512, 512),
                        help='ERP grid size (default 512 512)')
    parser.add_argument('--fisheye', type=int, default=640, metavar='SIZE',
                        help='square fisheye image size, pixels (default 640)')
    parser.add_argument('--baseline', type=float, default=0.25, help='metres (default 0.25)')
    parser.add_argument('--fov-deg', type=float, default=195.0,
                        help='lens field of view, degrees (default 195)')
    parser.add_argument('--misalignment-deg', type=float, nargs=3, metavar=('X', 'Y', 'Z'),
                        default=(0.0, 0.0, 0.0),
                        help="cam1's calibrated rotation, Euler degrees (default 0 0 0)")
    parser.add_argument('--scene', choices=('mixed',) + SCENE_KINDS, default='mixed',
                        help='scene kind; mixed cycles through all of them (default mixed)')
    parser.add_argument('--photometric', choices=PHOTOMETRIC_PRESETS, default='none',
                        help='per-camera gain, offset and noise (default none)')
    parser.add_argument('--supersampling', type=int, default=2,
                        help='samples per pixel along each axis (default 2: 2 x 2)')
    parser.add_argument('--params', help='render this rig (parameter YAML) instead of the '
                        'typical one; the rig options above are then ignored')
    parser.add_argument('--benchmark', choices=sorted(BENCHMARKS),
                        help='generate (if missing or stale) a standard benchmark set into '
                        'the cache and print its folder')
    parser.add_argument('--cache', help='with --benchmark: the cache folder (default '
                        '$SPHSTEREO_CACHE/bench, else $XDG_CACHE_HOME or ~/.cache, then '
                        'sphstereo_ros/bench)')
    parser.add_argument('--bag', metavar='OUT', help='write the frames as a rosbag2 folder '
                        'instead: cam0/cam1 image_raw (rgb8) and camera_info, and the ground '
                        'truth on gt/disparity (docs/node.md, "Recordings")')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                        help="with --bag: the bag's storage format (default mcap)")
    parser.add_argument('--quiet', action='store_true', help='no progress lines')
    parser.set_defaults(func=run)


def _progress(quiet: bool):
    start = time.perf_counter()

    terminal = sys.stderr.isatty()

    def report(done: int, total: int) -> None:
        if not quiet:  # one updated line on a terminal, a line per frame in a log
            elapsed = time.perf_counter() - start
            print(f'\rframe {done}/{total}, {elapsed:.1f} s' if terminal else
                  f'frame {done}/{total}, {elapsed:.1f} s',
                  end='\n' if done == total or not terminal else '', file=sys.stderr,
                  flush=True)
    return report


def run(args) -> int:
    if args.benchmark:
        if not args.quiet:
            print(f'benchmark {args.benchmark}: generating if not cached ...', file=sys.stderr)
        print(benchmark_dataset(args.benchmark, cache_dir=args.cache))
        return 0
    if args.bag:
        if args.out:
            raise CliError('give --out FOLDER or --bag OUT, not both')
        return _bag(args)
    if not args.out:
        raise CliError('give --out FOLDER (or --benchmark NAME, or --bag OUT)')
    out = Path(args.out)
    if out.is_symlink():  # the final rename would replace the link, or fail on it
        raise CliError(f'--out {out}: is a symbolic link; give the folder it should be')
    if out.exists() and not out.is_dir():
        raise CliError(f'--out {out}: exists and is not a folder')
    if out.is_dir() and any(out.iterdir()):
        raise CliError(f'--out {out}: not empty; give a new or empty folder')
    common = {'frames': args.frames, 'seed': args.seed, 'scene': args.scene,
              'photometric': args.photometric, 'supersampling': args.supersampling,
              'progress': _progress(args.quiet)}
    if args.params:
        folder = write_dataset(out, rig_from_args(args.params), **common)
    else:
        folder = generate_dataset(out, orientation=args.orientation, erp_size=tuple(args.erp),
                                  fisheye_size=args.fisheye, baseline=args.baseline,
                                  fov_deg=args.fov_deg,
                                  misalignment_deg=tuple(args.misalignment_deg), **common)
    print(f'wrote {args.frames} frame(s) to {folder}')
    return 0


def _folder(args, out: Path) -> Path:
    """The dataset of ``args`` rendered into the folder ``out``."""
    common = {'frames': args.frames, 'seed': args.seed, 'scene': args.scene,
              'photometric': args.photometric, 'supersampling': args.supersampling,
              'progress': _progress(args.quiet)}
    if args.params:
        return write_dataset(out, rig_from_args(args.params), **common)
    return generate_dataset(out, orientation=args.orientation, erp_size=tuple(args.erp),
                            fisheye_size=args.fisheye, baseline=args.baseline,
                            fov_deg=args.fov_deg,
                            misalignment_deg=tuple(args.misalignment_deg), **common)


def _bag(args) -> int:
    """``--bag OUT``: render into a temporary folder, then write the bag."""
    import tempfile
    from ..ros.recording import BagError, write_dataset_bag
    from ..synthetic.reader import Dataset
    out = Path(args.bag)
    if out.exists() or out.is_symlink():
        raise CliError(f'--bag {out}: exists; give a new folder')
    with tempfile.TemporaryDirectory(prefix='sphstereo-generate-') as scratch:
        folder = _folder(args, Path(scratch) / 'data')
        try:
            bag = write_dataset_bag(Dataset(folder), out, storage=args.storage)
        except BagError as exc:
            raise CliError(str(exc)) from None
    print(f'wrote {args.frames} frame(s) to the rosbag2 {bag} ({args.storage})')
    return 0
