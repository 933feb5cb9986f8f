"""Helpers shared by the ``sphstereo`` subcommands: reading images and rigs."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..config import load_rig
from ..params import replace_text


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
    if image.dtype not in (np.uint8, np.uint16):  # a float TIFF, say
        raise CliError(f'{what} {path}: {image.dtype} pixels; expected an 8- or 16-bit image')
    return image


def check_size(image: np.ndarray, camera, what: str, path) -> None:
    """``CliError`` unless ``image`` is ``camera.width x camera.height``."""
    height, width = image.shape[:2]
    if (width, height) != (camera.width, camera.height):
        raise CliError(f'{what} {path}: image is {width} x {height}, the rig expects '
                       f'{camera.width} x {camera.height}')


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def write_outputs(folder, outputs: dict) -> None:
    """Write ``outputs`` (file name -> array: ``.npy`` with numpy, images with OpenCV)
    into ``folder``, all or none: each goes to a hidden partial file first, and only when
    every one is written are they renamed into place. On an error (a full disk, say) the
    partial files are removed and a ``CliError`` names the file and the reason."""
    folder, written = Path(folder), []
    try:
        for name, array in outputs.items():
            stem, suffix = name.rsplit('.', 1)
            partial = folder / f'.{stem}.partial.{suffix}'
            written.append((partial, folder / name))
            if suffix == 'npy':
                try:
                    with open(partial, 'wb') as stream:
                        np.save(stream, array)
                except OSError as exc:
                    raise CliError(f'{folder / name}: cannot write it ({_reason(exc)})') from None
            elif not cv2.imwrite(str(partial), array):
                raise CliError(f'{folder / name}: could not write the image')
        for partial, final in written:
            partial.replace(final)
    except BaseException:
        for partial, _ in written:
            try:
                partial.unlink(missing_ok=True)
            except OSError:
                pass
        raise


def write_text(path, text: str, what: str) -> None:
    """``text`` into ``path``, replacing an earlier file only with a complete one
    (:func:`~sphstereo_ros.params.replace_text`); ``CliError`` naming ``what`` and why."""
    try:
        replace_text(path, text)
    except OSError as exc:
        raise CliError(f'{what} {path}: cannot write it ({_reason(exc)})') from None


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
