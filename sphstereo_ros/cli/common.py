"""Helpers shared by the ``sphstereo`` subcommands: reading images and rigs."""
from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import threading
from pathlib import Path

import cv2
import numpy as np

from ..config import load_rig
from ..disparity import image_codec
from ..params import output_target, partial_name, replace_text
from . import CliError


def read_image(path, what: str) -> np.ndarray:
    """Read an image file (grey, BGR or BGRA; 8 or 16 bit). A JPEG or PNG goes through
    ``image_codec`` (its header's size checked before decoding, against
    ``image_codec.MAX_SIDE_PX``; strict decoding: a JPEG cut short is refused; an alpha
    channel dropped); other formats through OpenCV."""
    path = Path(path)
    if not path.is_file():
        raise CliError(f'{what} {path}: no such file')
    try:
        with open(path, 'rb') as file:
            head = file.read(16)
            codec = image_codec.codec_of(head)
            data = head + file.read() if codec is not None else None
    except OSError as exc:
        raise CliError(f'{what} {path}: cannot read it ({_reason(exc)})') from None
    if codec is not None:
        try:
            image_codec.header_size(data, codec)
            rgb = image_codec.decode(data, codec)
        except image_codec.CodecError as exc:
            raise CliError(f'{what} {path}: {exc}') from None
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 else rgb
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


def check_pair(images, rig, paths) -> None:
    """``CliError`` unless the ``(cam0, cam1)`` images read from ``paths`` have their
    camera's size and as many channels as each other."""
    for image, cam, what, path in zip(images, (rig.cam0, rig.cam1), ('--cam0', '--cam1'),
                                      paths):
        check_size(image, cam, what, path)
    if images[0].ndim != images[1].ndim:
        raise CliError(f'--cam1 {paths[1]}: has {_channels(images[1])} channels, --cam0 has '
                       f'{_channels(images[0])}')


def _channels(image) -> int:
    return 1 if image.ndim == 2 else image.shape[2]


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def write_outputs(folder, outputs: dict) -> None:
    """Write ``outputs`` (file name -> array: ``.npy`` with numpy, images with OpenCV)
    into ``folder``, all or none: each goes to a hidden partial file of this writer's own
    first (:func:`~sphstereo_ros.params.partial_name`), and only when every one is
    written are they renamed into place, under a lock on the folder, so that with two
    writers at once the folder ends with one writer's whole set. On an error (a full disk,
    say) the partial files are removed and a ``CliError`` names the file and the reason."""
    folder, written = Path(folder), []
    try:
        for name, array in outputs.items():
            try:  # a link is written through; a device or FIFO in its place is refused
                final = output_target(folder / name)
            except OSError as exc:
                raise CliError(f'{folder / name}: cannot write it ({_reason(exc)})') from None
            partial = partial_name(final)
            written.append((partial, final))
            if final.suffix == '.npy':
                try:
                    with open(partial, 'wb') as stream:
                        np.save(stream, array)
                except OSError as exc:
                    raise CliError(f'{final}: cannot write it ({_reason(exc)})') from None
            else:
                _write_image(partial, final, array)
        _publish(folder, written)
    except BaseException:
        for partial, _ in written:
            try:
                partial.unlink(missing_ok=True)
            except OSError:
                pass
        raise


def _write_image(partial: Path, final: Path, array: np.ndarray) -> None:
    """Encode in memory (so that the image library prints nothing of its own) and write
    the bytes; ``CliError`` naming ``final``."""
    ok, encoded = cv2.imencode(final.suffix, array)
    if not ok:
        raise CliError(f'{final}: could not encode the image')
    try:
        partial.write_bytes(encoded.tobytes())
    except OSError as exc:
        raise CliError(f'{final}: cannot write it ({_reason(exc)})') from None


@contextlib.contextmanager
def uninterrupted():
    """Hold SIGINT and SIGTERM back until the block ends, then deliver them to the
    handlers in place before it (in the main thread; elsewhere a plain block): a
    set of renames that must all happen is not cut in the middle."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.getsignal(signum) for signum in signals}
    for signum in signals:
        signal.signal(signum, lambda number, frame: pending.append(number))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        for signum in dict.fromkeys(pending):
            signal.raise_signal(signum)


def _publish(folder: Path, written: list) -> None:
    """Rename every ``(partial, final)`` pair into place while holding an exclusive lock
    on ``folder``: another writer's renames come wholly before or after these, and a
    signal waits until the last is done (:func:`uninterrupted`)."""
    descriptor = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX)
        with uninterrupted():
            for partial, final in written:
                partial.replace(final)
    finally:
        os.close(descriptor)  # releases the lock


def check_output_file(path, what: str) -> None:
    """``CliError`` before any work when ``path`` cannot become a file: a folder is in its
    place, something that is not a regular file (a device, a FIFO, a link to a missing
    file: :func:`~sphstereo_ros.params.output_target`), or the folder it goes in is
    missing or not writable. A symbolic link to a file is written through."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        raise CliError(f'{what} {path}: cannot write it (a folder is in its place)')
    try:
        path = output_target(path)
    except OSError as exc:
        raise CliError(f'{what} {path}: cannot write it ({_reason(exc)})') from None
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise CliError(f'{what} {path}: cannot write it (no folder {parent})')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CliError(f'{what} {path}: cannot write it (folder {parent} is not writable)')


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
