"""``sphstereo calibrate``: refine cam1's rotation from image pairs, through the orthogonal
flow channel (docs/calibration.md); writes a complete parameter file."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..calibration.refine import calibrate, check_measures_orthogonal
from ..calibration.rotation import TooFewMatches
from ..config import pipeline_config, write_params
from ..disparity.flow.base import available_backends, backend_from_config
from ..disparity.pipeline import bgr_to_rgb
from ..params import ConfigError, flatten, load_params_file, nest
from ..pipelines import check_weights
from .common import CliError, check_output_file, check_pair, read_image

HELP = "refine cam1's rotation from image pairs (no ground truth needed)"
ANY_NAMESPACE = '/**'  # any node name and namespace, as the shipped rig files


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser('calibrate', help=HELP, description=HELP + '.')
    parser.add_argument('--dataset', help='a dataset folder (rig.yaml, cam0/, cam1/); its '
                        'ground truth, if any, is not used')
    parser.add_argument('--params', help='parameter YAML of the rig (with --cam0/--cam1)')
    parser.add_argument('--cam0', nargs='+', help='cam0 image files')
    parser.add_argument('--cam1', nargs='+', help='cam1 image files, in the same order')
    parser.add_argument('--frames', type=int, default=3,
                        help='with --dataset: how many of its frames (default 3)')
    parser.add_argument('--write-params', required=True,
                        help="the refined parameter file: the input's keys with rig.rotation "
                        'and rig.translation refined (cam1\'s centre unchanged)')
    parser.add_argument('--backend', choices=available_backends(),
                        help="flow backend (default: the params file's flow.backend, else dis)")
    parser.add_argument('--weights', help='RAFT checkpoint file (a RAFT backend needs '
                        'weights: flow.raft.checkpoint or flow.raft.weights, or this)')
    parser.set_defaults(func=run)


def run(args) -> int:
    check_output_file(args.write_params, '--write-params')
    if args.dataset:
        if args.params or args.cam0 or args.cam1:
            raise CliError('give --dataset, or --params with --cam0 and --cam1, not both')
        params_path, pairs = _dataset(Path(args.dataset), args.frames)
    elif args.params and args.cam0 and args.cam1:
        if len(args.cam0) != len(args.cam1):
            raise CliError(f'--cam0 has {len(args.cam0)} files, --cam1 {len(args.cam1)}: '
                           'give one cam1 image per cam0 image')
        params_path = Path(args.params)
        pairs = list(zip(args.cam0, args.cam1))
    else:
        raise CliError('give --dataset DIR, or --params P.yaml --cam0 A.png [...] --cam1 '
                       'A1.png [...]')
    if Path(args.write_params).exists() and os.path.samefile(args.write_params, params_path):
        raise CliError(f'--write-params {args.write_params}: is the input params file; write '
                       'a new file (its other node sections and its comments would be lost)')
    params = load_params_file(params_path)
    if args.backend:
        params['flow.backend'] = args.backend
    if args.weights:
        params['flow.raft.checkpoint'] = args.weights
    try:
        config = pipeline_config(params)
        if args.weights and not config.flow.is_raft:
            raise CliError(f'--weights applies to the raft backends, not '
                           f'{config.flow.backend!r}')
        check_weights(config.flow)
        backend = backend_from_config(config.flow, axis=config.rig.erp.disparity_axis)
        check_measures_orthogonal(backend)
    except (ConfigError, ValueError) as exc:
        raise CliError(str(exc)) from None
    images = [_pair(config.rig, cam0, cam1) for cam0, cam1 in pairs]
    try:
        found = calibrate(config.rig, images, backend=backend, eacs=config.eacs)
    except TooFewMatches as exc:
        raise CliError(f'cannot calibrate: {exc}') from None
    except ValueError as exc:  # e.g. cameras that share no ERP pixel
        raise CliError(str(exc)) from None
    write_params(found.rig, args.write_params, extra=nest(flatten(params)),
                 node_name=ANY_NAMESPACE)
    print(_report(found, len(images)))
    print(f'wrote {args.write_params}')
    return 0


def _dataset(folder: Path, frames: int):
    """(rig.yaml, the first ``frames`` pairs of cam0/ and cam1/) of a dataset folder."""
    if frames < 1:
        raise CliError(f'--frames: expected a positive number of frames, got {frames}')
    if not folder.is_dir():
        raise CliError(f'--dataset {folder}: not a folder')
    rig_file = folder / 'rig.yaml'
    if not rig_file.is_file():
        raise CliError(f'--dataset {folder}: missing rig.yaml (the rig parameter file)')
    names = sorted(p.name for p in (folder / 'cam0').glob('*.png'))
    if not names:
        raise CliError(f'--dataset {folder}: no .png frames in cam0/')
    missing = [n for n in names if not (folder / 'cam1' / n).is_file()]
    if missing:
        raise CliError(f'--dataset {folder}: cam1/ lacks {len(missing)} of the frames of '
                       f'cam0/ (first: {missing[0]})')
    return rig_file, [(folder / 'cam0' / n, folder / 'cam1' / n) for n in names[:frames]]


def _pair(rig, path0, path1):
    images = [read_image(path0, '--cam0'), read_image(path1, '--cam1')]
    check_pair(images, rig, (path0, path1))
    return tuple(bgr_to_rgb(image) for image in images)


def _report(found, pairs: int) -> str:
    axes = ', '.join(f'{name} {value:+.4f} +- {sigma:.4f}' for name, value, sigma in
                     zip('xyz', found.correction_deg, found.sigma_deg))
    return (f"cam1's rotation corrected by (degrees about cam1's axes) {axes}; "
            f'{np.linalg.norm(found.correction_deg):.4f} degrees in all\n'
            f'orthogonal residual (median |flow across the baseline axis|): '
            f'{found.residual_before_px:.3f} px before, {found.residual_after_px:.3f} px '
            f'after ({found.matches} matched pixels of {pairs - len(found.left_out)} '
            f'pair(s), {found.iterations} fit(s))' + ''.join(
                f'\npair {index + 1} left out: {text}' for index, text in found.left_out))
