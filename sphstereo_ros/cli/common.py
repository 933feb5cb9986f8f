"""Helpers shared by the ``sphstereo`` subcommands: reading images and rigs."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..params import load_rig


class CliError(Exception):
    """Bad input on the command line; the message says which file and why."""


def read_image(path, what: str) -> np.ndarray:
    """Read an image file unchanged (grey, BGR or BGRA; 8 or 16 bit)."""
    path = Path(path)
    if not path.is_file():
        raise CliError(f'{what} {path}: no such file')
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CliError(f'{what} {path}: not a readable image')
    return image


def check_size(image: np.ndarray, camera, what: str, path) -> None:
    """``CliError`` unless ``image`` is ``camera.width x camera.height``."""
    height, width = image.shape[:2]
    if (width, height) != (camera.width, camera.height):
        raise CliError(f'{what} {path}: image is {width} x {height}, the rig expects '
                       f'{camera.width} x {camera.height}')


def write_image(path, image: np.ndarray) -> Path:
    path = Path(path)
    if not cv2.imwrite(str(path), image):
        raise CliError(f'{path}: could not write the image')
    return path


def rig_from_args(path):
    """The rig of a ``--params`` file (errors name the file and the key)."""
    return load_rig(path)


def out_dir(path) -> Path:
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f'--out {path}: cannot create it ({exc.strerror})') from exc
    return path
