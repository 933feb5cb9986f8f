"""``sphstereo rectify``: fisheye pair -> baseline-aligned ERP pair; Kalibr import."""
from __future__ import annotations

import numpy as np

from ..config import rig_from_params, write_params
from ..geometry.erp import ORIENTATIONS, build_maps, fixed_point_maps, remap
from ..geometry.kalibr import params_from_camchain, read_camchain
from ..geometry.rig import rect_quaternion, static_transform_command
from ..params import ConfigError, flatten, load_params_file, nest
from ..schema import RECT_SUFFIX
from .common import CliError, check_size, out_dir, read_image, rig_from_args, write_outputs

HELP = 'rectify a fisheye pair to the ERP grid, or import a Kalibr camchain'


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser('rectify', help=HELP, description=HELP + '.')
    parser.add_argument('--params', help='parameter YAML of the rig (config/*.yaml form); '
                        'with --kalibr, the template for everything Kalibr does not hold')
    parser.add_argument('--cam0', help='cam0 (left/top) image file')
    parser.add_argument('--cam1', help='cam1 (right/bottom) image file')
    parser.add_argument('--out', help='output folder for erp0.png, erp1.png, valid.png')
    parser.add_argument('--kalibr', help='Kalibr camchain.yaml to import')
    parser.add_argument('--write-params', help='with --kalibr: write the rig as parameter YAML')
    parser.add_argument('--fov-deg', type=float, help='with --kalibr: lens field of view '
                        '(default: the template\'s camN.fov_deg, else 180)')
    parser.add_argument('--orientation', choices=ORIENTATIONS,
                        help='with --kalibr: rig orientation (default: from the baseline)')
    parser.add_argument('--print-transform', action='store_true',
                        help="print the rect frame's rotation in cam0's frame (the ERP "
                        "outputs' frame) and the static_transform_publisher line for it")
    parser.add_argument('--frame-id', default=None,
                        help="with --print-transform: cam0's frame id (default: the params "
                        "file's frame_id, else cam0_optical_frame)")
    parser.add_argument('--rect-frame-id', default=None,
                        help="with --print-transform: the rect frame's id (default: the "
                        "params file's rect_frame_id, else the cam0 frame id + '_rect')")
    parser.set_defaults(func=run)


def run(args) -> int:
    if args.kalibr:
        rig = _import_kalibr(args)
    elif args.params:
        rig = rig_from_args(args.params)
    else:
        raise CliError('give --params YAML (or --kalibr camchain.yaml --write-params OUT.yaml)')
    if args.print_transform:
        _print_transform(rig, args)
    elif args.frame_id or args.rect_frame_id:
        raise CliError('--frame-id and --rect-frame-id go with --print-transform')
    if args.cam0 or args.cam1 or args.out:
        if not (args.cam0 and args.cam1 and args.out):
            raise CliError('rectifying needs all of --cam0, --cam1 and --out')
        _rectify(rig, args)
    return 0


def _print_transform(rig, args) -> None:
    """The rect frame in cam0's frame: a rotation, no translation (docs/node.md,
    "Reading the outputs")."""
    given = load_params_file(args.params) if args.params and not args.kalibr else {}
    parent = args.frame_id or given.get('frame_id') or 'cam0_optical_frame'
    child = args.rect_frame_id or given.get('rect_frame_id') or parent + RECT_SUFFIX
    x, y, z, w = (round(v, 9) + 0.0 for v in rect_quaternion(rig))
    print(f'parent {parent}, child {child}: translation 0 0 0, quaternion (x y z w) '
          f'{x:.9f} {y:.9f} {z:.9f} {w:.9f}')
    print('R_rect0 (rays_in_rect = R_rect0 @ rays_in_cam0):')
    for row in rig.R_rect0:
        print('  ' + ' '.join(f'{v: .9f}' for v in row))
    print(static_transform_command(rig, parent, child))


def _rectify(rig, args) -> None:
    images = [read_image(args.cam0, '--cam0'), read_image(args.cam1, '--cam1')]
    for image, cam, what, path in zip(images, (rig.cam0, rig.cam1), ('--cam0', '--cam1'),
                                      (args.cam0, args.cam1)):
        check_size(image, cam, what, path)
    folder = out_dir(args.out)
    maps = build_maps(rig)
    outputs = {f'erp{cam}.png': remap(image, maps, cam, fixed_point=fixed_point_maps(maps, cam))
               for cam, image in enumerate(images)}
    outputs['valid.png'] = np.where(maps.valid, 255, 0).astype(np.uint8)
    write_outputs(folder, outputs)  # all or none
    print(f'wrote {folder / "erp0.png"}, {folder / "erp1.png"}, {folder / "valid.png"} '
          f'({rig.erp.width} x {rig.erp.height}, {rig.orientation})')


def _import_kalibr(args):
    if not args.write_params:
        raise CliError('--kalibr needs --write-params OUT.yaml')
    try:
        return _import_kalibr_file(args)
    except ConfigError as exc:
        message = str(exc)
        if not message.startswith(('kalibr file', 'params file', str(args.write_params))):
            message = f'kalibr file {args.kalibr}: {message}'
        raise CliError(message) from None


def _import_kalibr_file(args):
    template = load_params_file(args.params) if args.params else {}
    erp = nest(template).get('erp', {})
    fovs = [template.get(f'cam{i}.fov_deg', 180.0) for i in (0, 1)]
    if args.fov_deg is not None:
        fovs = [args.fov_deg, args.fov_deg]
    geometry = params_from_camchain(
        read_camchain(args.kalibr), fov_deg=fovs, orientation=args.orientation,
        erp_size=(erp.get('width', 640), erp.get('height', 640)),
        alpha_range_deg=erp.get('alpha_range_deg', (-90.0, 90.0)),
        beta_range_deg=erp.get('beta_range_deg', (-90.0, 90.0)))
    rig = rig_from_params(geometry)
    geometry_keys = set(flatten(geometry)) | {'rig.reference_direction'}
    extra = nest({k: v for k, v in template.items() if k not in geometry_keys})
    path = write_params(rig, args.write_params, extra=extra)
    print(f'wrote {path} ({rig.orientation}, baseline {rig.baseline:.4f} m)')
    return rig
