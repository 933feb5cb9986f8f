"""``sphstereo mask``: draw a camera's mask (``camN.mask``) from its lens circle and, from
a frame, its dark border (the lens rim, the robot's body in black)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..geometry.camera_models import unproject
from .common import CliError, check_output_file, read_image, rig_from_args, write_outputs

HELP = "draw a camera's mask (camN.mask): its lens circle, less a frame's dark pixels"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser('mask', help=HELP, description=HELP + '. Zero marks a '
                                   'pixel not to be used; edit the PNG by hand to add the '
                                   "robot's body or a bracket.")
    parser.add_argument('--params', required=True, help='parameter YAML of the rig')
    parser.add_argument('--cam', type=int, choices=(0, 1), required=True,
                        help='which camera')
    parser.add_argument('--out', required=True, help='the mask PNG to write')
    parser.add_argument('--margin', type=int, default=0,
                        help='pixels taken off the usable area all round (default 0)')
    parser.add_argument('--from', dest='frame', help="an image of the camera: its pixels "
                        'darker than --below are masked too')
    parser.add_argument('--below', type=int, default=10,
                        help='with --from: grey level under which a pixel is masked '
                        '(default 10)')
    parser.set_defaults(func=run)


def lens_circle(camera) -> np.ndarray:
    """bool (height, width): the pixels whose ray lies inside the lens's field of view."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=float),
                       np.arange(camera.height, dtype=float))
    _, valid = unproject(np.stack([u, v], axis=-1), camera)
    return valid


def run(args) -> int:
    if args.margin < 0 or not 0 <= args.below <= 255:
        raise CliError('--margin must be >= 0 and --below within 0 .. 255')
    check_output_file(args.out, '--out')
    rig = rig_from_args(args.params)
    camera = (rig.cam0, rig.cam1)[args.cam]
    usable = lens_circle(camera)
    if args.frame:
        image = read_image(args.frame, '--from')
        if image.shape[:2] != (camera.height, camera.width):
            raise CliError(f'--from {args.frame}: image is {image.shape[1]} x '
                           f'{image.shape[0]}, cam{args.cam} is {camera.width} x '
                           f'{camera.height}')
        grey = image if image.ndim == 2 else cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2GRAY)
        if grey.dtype == np.uint16:
            grey = (grey >> 8).astype(np.uint8)
        usable &= grey >= args.below
    if args.margin:
        usable = cv2.erode(usable.astype(np.uint8), np.ones((3, 3), np.uint8),
                           iterations=args.margin).astype(bool)
    out = Path(args.out)
    write_outputs(out.parent if str(out.parent) else Path('.'),
                  {out.name: usable.astype(np.uint8) * 255})
    print(f'wrote {out}: {usable.mean():.1%} of cam{args.cam} usable; set '
          f'cam{args.cam}.mask: {out}')
    return 0
