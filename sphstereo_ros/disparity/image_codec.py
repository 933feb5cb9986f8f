"""Decoding JPEG and PNG camera images safely: the size from the header first, then a
strict decode.

A compressed image declares its size in a few header bytes; a 631-byte JPEG can declare
30000 x 30000 pixels and take gigabytes to decode. :func:`header_size` reads that size
without decoding, so that a caller refuses an image of the wrong size (or over
:data:`MAX_SIDE_PX`) before any pixel is made. :func:`decode` then decodes strictly: a
JPEG whose data ends early (cut in the middle, its end marker kept) is refused instead of
being filled in, and no codec writes lines of its own to stderr (every problem is a
:class:`CodecError` for the caller's throttled log). JPEG goes through libjpeg-turbo's
strict mode (simplejpeg), PNG through Pillow; where either is missing, OpenCV decodes
(after the same header check, without the strict JPEG check).

Nothing here imports ROS; the node (compressed input) and the command line (JPEG and
PNG files) use it alike.
"""
from __future__ import annotations

import io
import struct

import cv2
import numpy as np

try:  # strict JPEG decoding (libjpeg-turbo)
    import simplejpeg
except ImportError:  # pragma: no cover - the pinned set-up has it
    simplejpeg = None
try:
    from PIL import Image as _pil
except ImportError:  # pragma: no cover - the pinned set-up has it
    _pil = None

#: The largest image side taken, pixels: the schema's largest camera image.
MAX_SIDE_PX = 16384
if _pil is not None:  # Pillow's own bomb check would refuse (or warn on stderr about)
    _pil.MAX_IMAGE_PIXELS = MAX_SIDE_PX * MAX_SIDE_PX  # what the header check allows

JPEG_START, JPEG_END = b'\xff\xd8', b'\xff\xd9'
PNG_START, PNG_END = b'\x89PNG\r\n\x1a\n', b'IEND\xaeB`\x82'
#: JPEG start-of-frame markers (SOF0 .. SOF15 but DHT, JPG and DAC): they hold the size.
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
#: Markers that stand alone, without a length (TEM, RSTn, SOI, EOI).
_ALONE = {0x01, *range(0xD0, 0xDA)}


class CodecError(ValueError):
    """An image that is not decoded; ``reason`` is ``'data'`` (not JPEG or PNG data, cut
    off, refused by the decoder) or ``'size'`` (a declared size over the limit)."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


def codec_of(data: bytes) -> str | None:
    """``'jpeg'`` or ``'png'`` from the first bytes, None for anything else."""
    if data[:2] == JPEG_START:
        return 'jpeg'
    if data[:8] == PNG_START:
        return 'png'
    return None


def header_size(data: bytes, codec: str) -> tuple[int, int]:
    """``(width, height)`` the header of JPEG or PNG ``data`` declares, read without
    decoding.

    Raises:
        CodecError: ``'data'``, a header that cannot be read; ``'size'``, a side of 0 or
            over :data:`MAX_SIDE_PX`.
    """
    width, height = (_png_size if codec == 'png' else _jpeg_size)(bytes(data[:1 << 20]))
    if not (0 < width <= MAX_SIDE_PX and 0 < height <= MAX_SIDE_PX):
        raise CodecError('size', f'{codec} header declares {width} x {height} pixels; at most '
                         f'{MAX_SIDE_PX} x {MAX_SIDE_PX} are taken')
    return width, height


def _png_size(data: bytes) -> tuple[int, int]:
    if len(data) < 24 or data[:8] != PNG_START or data[12:16] != b'IHDR':
        raise CodecError('data', 'png data without an IHDR header')
    return struct.unpack('>II', data[16:24])


def _png_depth(data: bytes) -> tuple[int, int]:
    """(bit depth, colour type) of a PNG whose header :func:`_png_size` read."""
    return data[24], data[25]


def _jpeg_size(data: bytes) -> tuple[int, int]:
    at = 2
    while at + 4 <= len(data):
        if data[at] != 0xFF:
            raise CodecError('data', f'jpeg data without a frame header (byte {at})')
        marker = data[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker in _ALONE:
            at += 2
            continue
        (length,) = struct.unpack('>H', data[at + 2:at + 4])
        if marker in _SOF:
            if at + 9 > len(data):
                break
            height, width = struct.unpack('>HH', data[at + 5:at + 9])
            return width, height
        if marker == 0xDA:  # start of scan before any frame header
            break
        at += 2 + length
    raise CodecError('data', 'jpeg data without a frame header')


def decode(data: bytes, codec: str) -> np.ndarray:
    """The pixels of JPEG or PNG ``data`` whose header size has been checked: uint8
    (H, W, 3) RGB or (H, W) grey, uint16 from a 16-bit PNG.

    Raises:
        CodecError: ``'data'``: cut off (a JPEG whose data ends before its last pixel
            row), or refused by the decoder, with the decoder's words.
    """
    data = bytes(data)
    try:
        if codec == 'jpeg' and simplejpeg is not None:
            space = simplejpeg.decode_jpeg_header(data)[2]
            if space in ('YCbCr', 'Gray', 'RGB'):  # the others (CMYK, YCCK): OpenCV
                return _strict_jpeg(data, 'GRAY' if space == 'Gray' else 'RGB')
        if codec == 'png' and _pil is not None and _png_depth(data) in _PIL_PNG:
            with _pil.open(io.BytesIO(data)) as picture:
                picture.load()
                return _pil_array(picture)
    except CodecError:
        raise
    except Exception as exc:  # the decoders' own errors: ValueError, OSError ...
        raise CodecError('data', f'{codec} data the decoder refuses: '
                         f"{' '.join(str(exc).split()) or type(exc).__name__}") from None
    return _opencv(data, codec)


#: libjpeg warnings that leave every pixel decoded (bytes between the data and a marker,
#: as MJPEG cameras write them): those JPEGs are decoded all the same. Any other warning
#: (data ending early, a bad Huffman code) refuses the image.
_HARMLESS = ('extraneous bytes',)


def _strict_jpeg(data: bytes, colorspace: str) -> np.ndarray:
    try:
        image = simplejpeg.decode_jpeg(data, colorspace=colorspace, strict=True)
    except ValueError as exc:
        if not any(words in str(exc).lower() for words in _HARMLESS):
            raise
        image = simplejpeg.decode_jpeg(data, colorspace=colorspace, strict=False)
    return image[..., 0] if colorspace == 'GRAY' else image


#: PNG (bit depth, colour type) that Pillow decodes as OpenCV would: 8-bit grey, RGB,
#: palette and RGBA, 16-bit grey. The others (16-bit colour, grey with alpha, fewer bits)
#: go through OpenCV.
_PIL_PNG = {(8, 0), (8, 2), (8, 3), (8, 6), (16, 0)}


def _pil_array(picture) -> np.ndarray:
    if picture.mode.startswith('I'):  # 16-bit grey
        return np.asarray(picture).astype(np.uint16, copy=False)
    if picture.mode == 'L':
        return np.asarray(picture)
    return np.asarray(picture.convert('RGB'))  # RGB, RGBA (alpha dropped), palette


def _opencv(data: bytes, codec: str) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CodecError('data', f'{codec} data the decoder refuses ({len(data)} bytes)')
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image
