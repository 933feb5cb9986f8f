"""``sphstereo disparity``: the whole pipeline on one fisheye pair of image files."""
from __future__ import annotations

import sys

import numpy as np

from ..config import pipeline_config
from ..disparity.flow.base import available_backends
from ..disparity.pipeline import bgr_to_rgb
from ..disparity.visualize import colour_disparity
from ..geometry.erp import fixed_point_maps, remap
from ..params import ConfigError, load_params_file
from ..pipelines import make_pipeline
from ..schema import backend, spec
from .common import CliError, check_pair, out_dir, read_image, write_outputs

HELP = 'disparity and range of one fisheye pair (writes .npy maps and pictures)'


def add_backend_arguments(parser) -> None:
    """``--backend``, ``--weights``, ``--device``, ``--iterations`` (shared with ``eval``)."""
    parser.add_argument('--backend', choices=available_backends(),
                        help="flow backend (default: the params file's flow.backend, else dis)")
    parser.add_argument('--weights', help='RAFT checkpoint file (original or torchvision format)')
    parser.add_argument('--device', help="RAFT device: auto, cpu or cuda[:N]")
    parser.add_argument('--iterations', type=int, help='RAFT refinement iterations')


def pipeline_from_args(params: dict, args, *, rig=None):
    """The pipeline of a flat params dict with the command line's backend overrides: the
    parameters are parsed here, once (``rig``: the rig to use instead of the geometry
    keys, a dataset's)."""
    params = dict(params)
    if args.backend:
        params['flow.backend'] = args.backend
    name = str(params.get('flow.backend', spec('flow.backend').default))
    record = backend(name)
    raft_only = {'weights': 'checkpoint', 'device': 'device', 'iterations': 'iterations'}
    for arg, option in raft_only.items():
        value = getattr(args, arg)
        if value is None:
            continue
        if record is None or not record.is_raft:
            raise CliError(f'--{arg} applies to the raft backends, not {name!r}')
        params[f'flow.raft.{option}'] = value
    try:
        pipeline = make_pipeline(pipeline_config(params, rig=rig), with_range=True)
    except (ConfigError, ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    for note in getattr(pipeline, 'notes', ()):
        print(f'sphstereo: warning: {note}', file=sys.stderr)
    return pipeline


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser('disparity', help=HELP, description=HELP + '.')
    parser.add_argument('--params', required=True, help='parameter YAML of the rig')
    parser.add_argument('--cam0', required=True, help='cam0 (left/top) image file')
    parser.add_argument('--cam1', required=True, help='cam1 (right/bottom) image file')
    parser.add_argument('--out', required=True, help='output folder')
    add_backend_arguments(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    params = load_params_file(args.params)
    images = [read_image(args.cam0, '--cam0'), read_image(args.cam1, '--cam1')]
    pipeline = pipeline_from_args(params, args)
    check_pair(images, pipeline.rig, (args.cam0, args.cam1))
    result = pipeline(*(bgr_to_rgb(image) for image in images))
    # Everything is computed before the first file is written: an error leaves no
    # half-written output folder behind.
    erps = [remap(image, pipeline.maps, cam, fixed_point=fixed_point_maps(pipeline.maps, cam))
            for cam, image in enumerate(images)]  # as `sphstereo rectify` writes them
    outputs = {'disparity.npy': result.disparity.astype(np.float32),
               'range.npy': result.range_m.astype(np.float32),
               'erp0.png': erps[0], 'erp1.png': erps[1],
               'disparity.png': colour_disparity(result.disparity)}
    confidence = getattr(result, 'confidence', None)
    if confidence is not None:  # the host path's: 0 .. 1, NaN invalid
        outputs['confidence.npy'] = confidence.astype(np.float32)
        outputs['confidence.png'] = colour_disparity(confidence, max_px=1.0)
    folder = out_dir(args.out)
    write_outputs(folder, outputs)  # all or none
    print(f'{pipeline.backend.name}: {100 * result.valid.mean():.1f} % valid, median disparity '
          f'{_median(result.disparity):.2f} px, orthogonal residual median '
          f'{result.orthogonal_median:.3f} px, {1e3 * result.timings["total"]:.0f} ms; '
          f'wrote {folder}')
    return 0


def _median(disparity: np.ndarray) -> float:
    """Median of the valid (finite) disparities; NaN, without a warning, when none is."""
    valid = disparity[np.isfinite(disparity)]
    return float(np.median(valid)) if valid.size else float('nan')

