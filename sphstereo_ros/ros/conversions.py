"""sensor_msgs/Image, sensor_msgs/CompressedImage, stereo_msgs/DisparityImage and
sensor_msgs/PointCloud2 <-> numpy; sensor_msgs/CameraInfo <-> the package's camera
parameters; geometry_msgs/TransformStamped of a rotation.

rclpy stores every ``uint8[]`` message field as an ``array.array('B')``, both in messages
built in Python and in messages it deserialises. Reading goes through ``np.frombuffer``
on that array, so an image without row padding and in native byte order becomes a
numpy *view* of the message's own memory: no copy. While such a view is alive, the
array cannot be resized (``BufferError``); assigning a new ``data`` is still fine.

Writing fills the fresh message's empty array with one ``frombytes`` call: a single
copy. Assigning ``msg.data = ndarray`` instead would convert element by element in
Python (about 70 ns per byte), and ``msg.data = ndarray.tobytes()`` copies twice.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import cv2
import numpy as np
from geometry_msgs.msg import TransformStamped
from sensor_msgs.msg import (CameraInfo, CompressedImage, Image, PointCloud2, PointField,
                             RegionOfInterest)
from std_msgs.msg import Header
from stereo_msgs.msg import DisparityImage

from ..disparity import image_codec
from ..geometry.camera_models import CameraParams

WANTS = ('native', 'rgb', 'gray')


class ImageConversionError(ValueError):
    """A message or array that cannot be converted; the text names the problem."""


@dataclass(frozen=True)
class _Encoding:
    dtype: str          # numpy kind and item size, byte order left out
    channels: int
    to_rgb: int | None  # cv2.cvtColor code from the native layout, None if already RGB
    to_gray: int | None  # None if already single-channel intensity


def _bayer(pattern: str) -> _Encoding:
    # OpenCV's four-letter codes name the 2x2 tile from its top-left pixel, as ROS does;
    # its older two-letter codes read it from the second row (COLOR_BayerRGGB2RGB ==
    # COLOR_BayerBG2RGB). test_bayer_patterns_demosaic_to_the_mosaiced_image checks it.
    return _Encoding('u1', 1, getattr(cv2, f'COLOR_Bayer{pattern}2RGB'),
                     getattr(cv2, f'COLOR_Bayer{pattern}2GRAY'))


_MONO8 = _Encoding('u1', 1, cv2.COLOR_GRAY2RGB, None)
_MONO16 = _Encoding('u2', 1, cv2.COLOR_GRAY2RGB, None)
_BGR8 = _Encoding('u1', 3, cv2.COLOR_BGR2RGB, cv2.COLOR_BGR2GRAY)
ENCODINGS = {
    'mono8': _MONO8, '8UC1': _MONO8,
    'mono16': _MONO16, '16UC1': _MONO16,
    '32FC1': _Encoding('f4', 1, cv2.COLOR_GRAY2RGB, None),
    'rgb8': _Encoding('u1', 3, None, cv2.COLOR_RGB2GRAY),
    'bgr8': _BGR8, '8UC3': _BGR8,  # 8UC3 has no channel order; OpenCV's BGR is assumed
    'rgba8': _Encoding('u1', 4, cv2.COLOR_RGBA2RGB, cv2.COLOR_RGBA2GRAY),
    'bgra8': _Encoding('u1', 4, cv2.COLOR_BGRA2RGB, cv2.COLOR_BGRA2GRAY),
    'bayer_rggb8': _bayer('RGGB'), 'bayer_bggr8': _bayer('BGGR'),
    'bayer_gbrg8': _bayer('GBRG'), 'bayer_grbg8': _bayer('GRBG'),
    # 4:2:2 YUV, two bytes a pixel (usb_cam, v4l2_camera): ROS's yuv422 is UYVY, its
    # yuv422_yuy2 YUYV; Jazzy also names them uyvy and yuyv
    **dict.fromkeys(('yuv422', 'uyvy'), _Encoding('u1', 2, cv2.COLOR_YUV2RGB_UYVY,
                                                  cv2.COLOR_YUV2GRAY_UYVY)),
    **dict.fromkeys(('yuv422_yuy2', 'yuyv'), _Encoding('u1', 2, cv2.COLOR_YUV2RGB_YUYV,
                                                       cv2.COLOR_YUV2GRAY_YUYV)),
}


def _encoding(name: str) -> _Encoding:
    if name not in ENCODINGS:
        raise ImageConversionError(
            f'unsupported encoding {name!r}; supported: {", ".join(sorted(ENCODINGS))}')
    return ENCODINGS[name]


def _bytes_of(data, what: str) -> np.ndarray:
    """The uint8 view of a message's byte buffer (array.array, bytes, memoryview)."""
    try:
        return np.frombuffer(data, dtype=np.uint8)
    except (TypeError, ValueError) as error:
        raise ImageConversionError(f'{what}.data is not a byte buffer: {error}') from None


def _native_view(msg: Image, enc: _Encoding) -> np.ndarray:
    """The pixels in the message's own layout; a view where byte order allows."""
    height, width, step = msg.height, msg.width, msg.step
    if height == 0 or width == 0:
        raise ImageConversionError(f'image has zero size: height={height}, width={width}')
    dtype = np.dtype(enc.dtype).newbyteorder('>' if msg.is_bigendian else '<')
    row_bytes = width * enc.channels * dtype.itemsize
    if step < row_bytes:
        raise ImageConversionError(
            f'step {step} is smaller than width * bytes per pixel = {row_bytes} '
            f'({msg.encoding}, width {width})')
    data = _bytes_of(msg.data, 'Image')
    if data.size < step * height:
        raise ImageConversionError(
            f'data has {data.size} bytes, shorter than step * height = {step * height}')
    # Padding is skipped by slicing, not copying; numpy re-types a uint8 array whose
    # last axis is contiguous without a copy.
    rows = data[:step * height].reshape(height, step)[:, :row_bytes].view(dtype)
    pixels = rows.reshape((height, width, enc.channels) if enc.channels > 1 else (height, width))
    return pixels if pixels.dtype.isnative else pixels.astype(pixels.dtype.newbyteorder('='))


def image_to_numpy(msg: Image, *, want: str = 'native') -> np.ndarray:
    """Pixels of a sensor_msgs/Image as a numpy array.

    Args:
        msg: an Image in one of :data:`ENCODINGS`; ``step`` may include row padding,
            ``is_bigendian`` is honoured for 16- and 32-bit encodings.
        want: ``'native'``: the message's own layout, (H, W) for one channel (Bayer
            mosaics included) or (H, W, C) in the encoding's channel order;
            ``'rgb'``: (H, W, 3) in RGB order (Bayer demosaiced, alpha dropped, one
            channel repeated); ``'gray'``: (H, W) intensity.
    Returns:
        dtype uint8, uint16 or float32 as the encoding says, native byte order.
        ``'native'`` (and ``'rgb'`` of rgb8, ``'gray'`` of one-channel encodings) is a
        view sharing the message's memory when there is no padding and the byte
        order is native; otherwise a new array.
    Raises:
        ImageConversionError: unsupported encoding or ``want``, zero size, step
            smaller than a row, data shorter than ``step * height``.
    """
    if want not in WANTS:
        raise ImageConversionError(f'want must be one of {WANTS}, got {want!r}')
    enc = _encoding(msg.encoding)
    pixels = _native_view(msg, enc)
    if enc.channels == 2 and msg.width % 2:
        raise ImageConversionError(f'{msg.encoding} image of odd width {msg.width}: 4:2:2 YUV '
                                   'holds pixels in pairs')
    code = {'native': None, 'rgb': enc.to_rgb, 'gray': enc.to_gray}[want]
    return pixels if code is None else cv2.cvtColor(pixels, code)


#: The codecs of image_transport's ``compressed`` plugin, with what a whole file of each
#: begins and ends with: a cut-off message is refused before the decoder sees it (which
#: would decode the rows it has and print a warning of its own).
CODECS = {'jpeg': (image_codec.JPEG_START, image_codec.JPEG_END),
          'png': (image_codec.PNG_START, image_codec.PNG_END)}


class CompressedError(ImageConversionError):
    """A CompressedImage that is not decoded; ``reason`` is ``'format'`` (a format
    string of no known codec), ``'data'`` (cut off, or refused by the decoder) or
    ``'size'`` (a header declaring another size than the one expected)."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


def compressed_codec(format_string: str) -> str:
    """``'jpeg'`` or ``'png'`` of a CompressedImage ``format``: image_transport writes
    ``'<encoding>; jpeg compressed <encoding>'`` (or ``png``); a bare ``'jpeg'``, ``'jpg'``
    or ``'png'`` is read too.

    Raises:
        CompressedError: ``'format'``, naming the format string.
    """
    words = str(format_string).lower().replace(';', ' ').split()
    found = {'jpg': 'jpeg'}.get(words[0], words[0]) if len(words) == 1 else None
    for codec in CODECS:
        if f'{codec} compressed' in ' '.join(words):
            found = codec
    if found not in CODECS:
        raise CompressedError('format', f'format {format_string!r}: expected a JPEG or PNG '
                              "image ('jpeg', 'png' or image_transport's '<encoding>; jpeg "
                              "compressed <encoding>')")
    return found


def compressed_to_numpy(msg: CompressedImage, *, expected_size: tuple | None = None
                        ) -> np.ndarray:
    """The pixels of a JPEG or PNG CompressedImage: (H, W, 3) RGB, or (H, W) grey for a
    grey image (uint8, or uint16 from a 16-bit PNG). The size its header declares is
    checked before anything is decoded: against ``expected_size`` ``(width, height)``
    when given, and against :data:`image_codec.MAX_SIDE_PX` always (a few hundred bytes
    can declare gigabytes of pixels). Decoding is strict (``image_codec.decode``).

    Raises:
        CompressedError: ``'format'`` (not JPEG or PNG), ``'data'`` (empty, cut off, or
            not decodable), ``'size'`` (not ``expected_size``, or over the limit).
    """
    codec = compressed_codec(msg.format)
    data = _bytes_of(msg.data, 'CompressedImage')
    head, tail = CODECS[codec]
    if data.size < len(head) + len(tail) or bytes(data[:len(head)]) != head:
        raise CompressedError('data', f'{data.size} bytes that do not begin as {codec} data')
    if bytes(data[-len(tail):]) != tail:
        raise CompressedError('data', f'{codec} data cut off ({data.size} bytes, no end '
                              'marker)')
    try:
        size = image_codec.header_size(data, codec)
        if expected_size is not None and tuple(size) != tuple(expected_size):
            raise CompressedError('size', f'image is {size[0]} x {size[1]} ({codec} header), '
                                  f'the rig expects {expected_size[0]} x {expected_size[1]}')
        return image_codec.decode(data, codec)
    except image_codec.CodecError as exc:
        raise CompressedError(exc.reason, str(exc)) from None


def numpy_to_compressed(image: np.ndarray, codec: str = 'jpeg', *, quality: int = 95,
                        header: Header | None = None) -> CompressedImage:
    """A CompressedImage of uint8 (H, W) grey or (H, W, 3) RGB pixels, with the format
    string image_transport's ``compressed`` plugin writes."""
    if codec not in CODECS:
        raise ImageConversionError(f'codec {codec!r}: expected jpeg or png')
    grey = image.ndim == 2
    encoding = 'mono8' if grey else 'rgb8'
    pixels = image if grey else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    options = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if codec == 'jpeg' else []
    ok, encoded = cv2.imencode('.jpg' if codec == 'jpeg' else '.png', pixels, options)
    if not ok:
        raise ImageConversionError(f'could not encode a {image.shape} image as {codec}')
    msg = CompressedImage(header=_header(header, None),
                          format=f"{encoding}; {codec} compressed {'mono8' if grey else 'bgr8'}")
    _fill(msg.data, encoded.reshape(-1))
    return msg


def rotation_to_transform(quaternion, *, parent: str, child: str,
                          header: Header | None = None) -> TransformStamped:
    """A TransformStamped of a pure rotation, ``quaternion`` ``(x, y, z, w)``: the pose of
    ``child`` in ``parent``."""
    msg = TransformStamped(header=_header(header, parent), child_frame_id=child)
    (msg.transform.rotation.x, msg.transform.rotation.y, msg.transform.rotation.z,
     msg.transform.rotation.w) = (float(q) for q in quaternion)
    return msg


def _header(header: Header | None, frame_id: str | None) -> Header:
    header = Header() if header is None else header
    return header if frame_id is None else Header(stamp=header.stamp, frame_id=frame_id)


def _fill(data, array: np.ndarray) -> None:
    """Append the bytes of a C-contiguous array to an empty message buffer: one copy."""
    data.frombytes(array.reshape(-1).view(np.uint8))


def _is_bigendian(dtype: np.dtype) -> bool:
    return dtype.byteorder == '>' or (dtype.byteorder == '=' and sys.byteorder == 'big')


def numpy_to_image(array: np.ndarray, encoding: str, *, header: Header | None = None,
                   frame_id: str | None = None) -> Image:
    """A sensor_msgs/Image holding a copy of ``array``.

    Args:
        array: (H, W) or (H, W, 1) for one-channel encodings (Bayer: the raw mosaic),
            (H, W, C) otherwise, channels in the encoding's order; its dtype must be
            the encoding's (uint8, uint16 or float32) in either byte order, which
            sets ``is_bigendian``.
        encoding: one of :data:`ENCODINGS`.
        header: copied by reference; an empty Header when None.
        frame_id: replaces the header's frame id when given (the stamp is kept).
    Returns:
        an Image with ``step = W * C * itemsize`` (no padding).
    """
    enc = _encoding(encoding)
    array = np.asarray(array)
    if array.ndim == 3 and enc.channels == 1 and array.shape[2] == 1:
        array = array[:, :, 0]
    expected_ndim = 2 if enc.channels == 1 else 3
    if array.ndim != expected_ndim or (expected_ndim == 3 and array.shape[2] != enc.channels):
        layout = '(H, W)' if enc.channels == 1 else f'(H, W, {enc.channels})'
        raise ImageConversionError(f'array for {encoding} must have shape {layout}, '
                                   f'got {array.shape}')
    if array.dtype.str[1:] != enc.dtype:
        raise ImageConversionError(f'array for {encoding} must have dtype '
                                   f'{np.dtype(enc.dtype)}, got {array.dtype}')
    if array.size == 0:
        raise ImageConversionError(f'array has zero size: shape {array.shape}')
    array = np.ascontiguousarray(array)
    msg = Image(header=_header(header, frame_id), height=array.shape[0],
                width=array.shape[1], encoding=encoding,
                is_bigendian=int(_is_bigendian(array.dtype)),
                step=array.shape[1] * enc.channels * array.dtype.itemsize)
    _fill(msg.data, array)
    return msg


def roi_from_mask(mask: np.ndarray) -> RegionOfInterest:
    """Bounding box of the True pixels of a (H, W) bool mask; all zeros if none is True."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ImageConversionError(f'mask must have shape (H, W), got {mask.shape}')
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return RegionOfInterest()
    return RegionOfInterest(x_offset=int(cols[0]), y_offset=int(rows[0]),
                            width=int(cols[-1] - cols[0] + 1),
                            height=int(rows[-1] - rows[0] + 1))


def disparity_to_message(disparity: np.ndarray, *, header: Header, f: float, t: float,
                         min_disparity: float, max_disparity: float, delta_d: float,
                         valid_window: RegionOfInterest) -> DisparityImage:
    """A stereo_msgs/DisparityImage from a (H, W) float32 disparity in pixels.

    NaN and infinite values are written as ``min(-1, min_disparity - 1)``, below
    ``min_disparity`` as the message definition asks for invalid pixels (-1.0 with
    docs/conventions.md's ``min_disparity = 0``). ``f`` is in pixels per radian (``f_alpha``),
    ``t`` the baseline in metres, ``delta_d`` the sub-pixel resolution in pixels;
    ``valid_window`` must lie inside the image. ``header`` goes on the message and
    on its image.
    """
    disparity = np.asarray(disparity)
    if disparity.ndim != 2 or disparity.dtype != np.float32:
        raise ImageConversionError('disparity must be a (H, W) float32 array, got shape '
                                   f'{disparity.shape} dtype {disparity.dtype}')
    for name, value in (('f', f), ('t', t), ('delta_d', delta_d)):
        if not value > 0:
            raise ImageConversionError(f'{name} must be > 0, got {value}')
    if not max_disparity > min_disparity:
        raise ImageConversionError(f'max_disparity must be > min_disparity = {min_disparity}, '
                                   f'got {max_disparity}')
    height, width = disparity.shape
    roi = valid_window
    if roi.x_offset + roi.width > width or roi.y_offset + roi.height > height:
        raise ImageConversionError(
            f'valid_window (x {roi.x_offset}, y {roi.y_offset}, w {roi.width}, '
            f'h {roi.height}) exceeds the {width}x{height} image')
    finite = np.isfinite(disparity)
    if not finite.all():
        disparity = np.where(finite, disparity, np.float32(min(-1.0, min_disparity - 1.0)))
    return DisparityImage(header=header, image=numpy_to_image(disparity, '32FC1', header=header),
                          f=float(f), t=float(t), valid_window=roi,
                          min_disparity=float(min_disparity),
                          max_disparity=float(max_disparity), delta_d=float(delta_d))


def points_to_cloud(points: np.ndarray, *, header: Header) -> PointCloud2:
    """A sensor_msgs/PointCloud2 with float32 fields x, y, z (metres).

    ``points`` is (N, 3) (an unorganised cloud, height 1) or (H, W, 3) (organised),
    dtype float32; NaN marks a missing point and clears ``is_dense``.
    """
    points = np.asarray(points)
    if points.ndim not in (2, 3) or points.shape[-1] != 3 or points.dtype != np.float32:
        raise ImageConversionError('points must be a (N, 3) or (H, W, 3) float32 array, got '
                                   f'shape {points.shape} dtype {points.dtype}')
    grid = np.ascontiguousarray(points.reshape((1,) * (3 - points.ndim) + points.shape))
    fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
              for i, name in enumerate('xyz')]
    msg = PointCloud2(header=header, height=grid.shape[0], width=grid.shape[1], fields=fields,
                      is_bigendian=_is_bigendian(grid.dtype), point_step=12,
                      row_step=12 * grid.shape[1], is_dense=bool(np.isfinite(grid).all()))
    _fill(msg.data, grid)
    return msg


def range_to_cloud(range_m: np.ndarray, rays, *, header: Header,
                   colours: np.ndarray | None = None, organized: bool = True) -> PointCloud2:
    """The PointCloud2 of the points ``range_m * rays``, built with no intermediate point
    array: without colours the same message as ``points_to_cloud(triangulation.
    points_in_cam0(range_m, ..., rays=rays), ...)``, bit for bit (the same float32
    products); with them a fourth float32 field ``rgb`` whose bits are ``0x00RRGGBB``
    (PCL's layout, as RViz and stereo_image_proc read it).

    ``range_m``: (H, W) float32, NaN invalid; ``rays``: (H, W, 3) float32 unit rays, or
    their x, y and z as three contiguous (H, W) planes (the layout it is built from);
    ``colours``: (H, W, 3) uint8 RGB or (H, W) grey; ``organized`` False: the valid points
    only, in row order (height 1, ``is_dense`` true).
    """
    range_m = np.ascontiguousarray(range_m, np.float32)
    h, w = range_m.shape
    planes = cv2.split(np.asarray(rays, np.float32)) if isinstance(rays, np.ndarray) \
        else [np.asarray(plane, np.float32) for plane in rays]
    # OpenCV's per-element float32 products (numpy's, bit for bit), then one interleave
    channels = [cv2.multiply(range_m, plane) for plane in planes]
    if colours is not None:
        colours = np.asarray(colours)
        if colours.dtype != np.uint8 or colours.shape[:2] != (h, w):
            raise ImageConversionError(f'colours must be uint8 of shape {(h, w)} (x 3), got '
                                       f'shape {colours.shape} dtype {colours.dtype}')
        r, g, b = (colours,) * 3 if colours.ndim == 2 else cv2.split(colours)
        zero = np.zeros((h, w), np.uint8)
        order = [b, g, r, zero] if sys.byteorder == 'little' else [zero, r, g, b]
        channels.append(cv2.merge(order).view(np.float32)[..., 0])  # 0x00RRGGBB bits
    record = cv2.merge(channels)
    if not organized:
        record = record[np.isfinite(record[..., 0])][None]
    names = 'xyz' if colours is None else ('x', 'y', 'z', 'rgb')
    step = 4 * len(names)
    fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
              for i, name in enumerate(names)]
    msg = PointCloud2(header=header, height=record.shape[0], width=record.shape[1],
                      fields=fields, is_bigendian=sys.byteorder == 'big', point_step=step,
                      row_step=step * record.shape[1],
                      is_dense=not organized or bool(np.isfinite(record[..., 0]).all()))
    _fill(msg.data, np.ascontiguousarray(record))
    return msg


def cloud_to_points(msg: PointCloud2) -> np.ndarray:
    """The x, y, z fields (FLOAT32, any offsets and padding) as (height * width, 3) float32."""
    offsets = {f.name: f.offset for f in msg.fields if f.datatype == PointField.FLOAT32}
    if not {'x', 'y', 'z'} <= offsets.keys():
        raise ImageConversionError('cloud needs FLOAT32 fields x, y, z, got '
                                   f'{[(f.name, f.datatype) for f in msg.fields]}')
    if max(offsets[n] for n in 'xyz') + 4 > msg.point_step:
        raise ImageConversionError(f'point_step {msg.point_step} is too small for field '
                                   f'offsets {offsets}')
    order = '>' if msg.is_bigendian else '<'
    record = np.dtype({'names': list('xyz'), 'formats': [order + 'f4'] * 3,
                       'offsets': [offsets[n] for n in 'xyz'], 'itemsize': msg.point_step})
    data = _bytes_of(msg.data, 'PointCloud2')
    row_bytes = msg.width * msg.point_step
    if msg.row_step < row_bytes or data.size < msg.row_step * msg.height:
        raise ImageConversionError(
            f'cloud data of {data.size} bytes does not hold {msg.height} rows of row_step '
            f'{msg.row_step} >= width * point_step = {row_bytes}')
    rows = data[:msg.row_step * msg.height].reshape(msg.height, msg.row_step)[:, :row_bytes]
    xyz = np.stack([rows.view(record)[n] for n in 'xyz'], axis=-1)
    return xyz.reshape(-1, 3).astype(np.float32, copy=False)  # native byte order


#: The CameraInfo distortion models the node reads, each the camera model of that name
#: (docs/conventions.md, "Camera models"): a fisheye (equidistant) or a pinhole lens
#: under 180 degrees (plumb_bob, rational_polynomial).
INFO_MODELS = ('equidistant', 'plumb_bob', 'rational_polynomial')


def camera_from_info(msg: CameraInfo, *, fov_deg: float, mask: str = '') -> CameraParams:
    """The camera of a CameraInfo (K, D, width, height; ``distortion_model`` one of
    :data:`INFO_MODELS`); the field of view and the mask, which CameraInfo does not carry,
    are ``fov_deg`` and ``mask`` (the YAML camera's).

    Raises:
        ValueError: another distortion model, a D of the wrong length, a pinhole model
            with a field of view of 180 degrees or more, or values the model refuses.
    """
    from ..geometry.camera_models import MODELS
    name = msg.distortion_model
    if name not in INFO_MODELS:
        raise ValueError(f"distortion_model {name!r}, expected one of {', '.join(INFO_MODELS)}")
    model = MODELS[name]
    k, d = [float(v) for v in msg.k], [float(v) for v in msg.d]
    if name == 'plumb_bob' and len(d) == 4:  # k1 k2 p1 p2: k3 left out, as OpenCV allows
        d.append(0.0)
    if len(d) != len(model.distortion):
        raise ValueError(f'distortion_model {name!r} has {len(model.distortion)} terms '
                         f"({', '.join(model.distortion)}), D has {len(d)}")
    if not fov_deg < model.max_fov_deg:
        raise ValueError(f'distortion_model {name!r} is a pinhole lens, under '
                         f'{model.max_fov_deg:g} degrees, but the YAML camera\'s fov_deg is '
                         f'{fov_deg:g}: set camN.fov_deg to the lens\'s field of view')
    return CameraParams(model=name, width=int(msg.width), height=int(msg.height),
                        intrinsics=(k[0], k[4], k[2], k[5]), distortion=tuple(d),
                        fov_deg=fov_deg, mask=mask)


def camera_to_info(camera: CameraParams, *, header: Header | None = None,
                   frame_id: str | None = None) -> CameraInfo:
    """The CameraInfo of a camera of :data:`INFO_MODELS`, as a driver of an unrectified
    camera publishes it: K from ``(fx, fy, cx, cy)``, D its distortion terms, R the
    identity, P = [K | 0].

    Raises:
        ValueError: another camera model (CameraInfo has no distortion model for it).
    """
    if camera.model not in INFO_MODELS:
        raise ValueError(f'camera model {camera.model!r} has no CameraInfo distortion model; '
                         f"only {', '.join(INFO_MODELS)} have")
    fx, fy, cx, cy = (float(v) for v in camera.intrinsics)
    return CameraInfo(header=_header(header, frame_id), width=int(camera.width),
                      height=int(camera.height), distortion_model=camera.model,
                      d=[float(v) for v in camera.distortion],
                      k=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                      r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                      p=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
