"""Tests of sphstereo_ros.ros.conversions against hand-built messages and OpenCV."""
import array
import re

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image, PointCloud2, PointField, RegionOfInterest
from std_msgs.msg import Header

from sphstereo_ros.geometry.camera_models import CameraParams
from sphstereo_ros.ros import conversions
from sphstereo_ros.ros.conversions import (ImageConversionError, cloud_to_points,
                                           disparity_to_message, image_to_numpy, numpy_to_image,
                                           points_to_cloud, roi_from_mask)

RNG = np.random.default_rng(7)
LAYOUTS = {  # encoding -> (dtype, channels)
    'mono8': (np.uint8, 1), '8UC1': (np.uint8, 1), 'mono16': (np.uint16, 1),
    '16UC1': (np.uint16, 1), '32FC1': (np.float32, 1), 'rgb8': (np.uint8, 3),
    'bgr8': (np.uint8, 3), '8UC3': (np.uint8, 3), 'rgba8': (np.uint8, 4),
    'bgra8': (np.uint8, 4), 'bayer_rggb8': (np.uint8, 1), 'bayer_bggr8': (np.uint8, 1),
    'bayer_gbrg8': (np.uint8, 1), 'bayer_grbg8': (np.uint8, 1),
}


def random_pixels(dtype, channels, height=6, width=10):
    shape = (height, width) if channels == 1 else (height, width, channels)
    if dtype == np.float32:
        return RNG.normal(size=shape).astype(np.float32)
    return RNG.integers(0, np.iinfo(dtype).max, size=shape, endpoint=True).astype(dtype)


def message(pixels, encoding, *, step=None, bigendian=False):
    """An Image built by hand, rows padded with 0xAB bytes up to ``step``."""
    order = '>' if bigendian else '<'
    rows = pixels.astype(pixels.dtype.newbyteorder(order)).reshape(pixels.shape[0], -1)
    raw = rows.view(np.uint8)
    step = raw.shape[1] if step is None else step
    padded = np.full((raw.shape[0], step), 0xAB, np.uint8)
    padded[:, :raw.shape[1]] = raw
    return Image(height=pixels.shape[0], width=pixels.shape[1], encoding=encoding,
                 is_bigendian=int(bigendian), step=step, data=padded.tobytes())


def buffer_of(msg):
    return np.frombuffer(msg.data, np.uint8)


@pytest.mark.parametrize('encoding', sorted(LAYOUTS))
def test_round_trip_and_layout_fields(encoding):
    dtype, channels = LAYOUTS[encoding]
    pixels = random_pixels(dtype, channels)
    msg = numpy_to_image(pixels, encoding)
    assert (msg.height, msg.width, msg.encoding) == (6, 10, encoding)
    assert msg.step == 10 * channels * np.dtype(dtype).itemsize
    assert len(msg.data) == msg.step * msg.height and msg.is_bigendian == 0
    back = image_to_numpy(msg)
    assert back.dtype == dtype and np.array_equal(back, pixels)
    assert np.shares_memory(back, buffer_of(msg))


def test_received_message_data_is_array_and_viewed_without_copy():
    pixels = random_pixels(np.uint8, 3, 32, 48)
    received = deserialize_message(serialize_message(numpy_to_image(pixels, 'rgb8')), Image)
    assert isinstance(received.data, array.array) and received.data.typecode == 'B'
    rgb = image_to_numpy(received, want='rgb')
    assert np.shares_memory(rgb, buffer_of(received)) and np.array_equal(rgb, pixels)


@pytest.mark.parametrize('encoding', ['mono16', '32FC1', 'bgr8', 'rgba8', 'bayer_gbrg8'])
def test_row_padding_is_skipped_and_still_viewed(encoding):
    dtype, channels = LAYOUTS[encoding]
    pixels = random_pixels(dtype, channels)
    row_bytes = 10 * channels * np.dtype(dtype).itemsize
    msg = message(pixels, encoding, step=row_bytes + 7)
    back = image_to_numpy(msg)
    assert np.array_equal(back, pixels) and np.shares_memory(back, buffer_of(msg))
    expected_rgb = image_to_numpy(numpy_to_image(pixels, encoding), want='rgb')
    assert np.array_equal(image_to_numpy(msg, want='rgb'), expected_rgb)


@pytest.mark.parametrize('encoding', ['mono16', '16UC1', '32FC1'])
def test_big_endian_data_is_byte_swapped(encoding):
    pixels = random_pixels(*LAYOUTS[encoding])
    back = image_to_numpy(message(pixels, encoding, bigendian=True, step=45 * 4))
    assert back.dtype.isnative and np.array_equal(back, pixels)


def test_big_endian_array_sets_the_flag():
    pixels = np.array([[1, 258, 65535]], dtype='>u2')
    msg = numpy_to_image(pixels, 'mono16')
    assert msg.is_bigendian == 1 and bytes(msg.data) == b'\x00\x01\x01\x02\xff\xff'
    assert np.array_equal(image_to_numpy(msg), [[1, 258, 65535]])


def test_colour_orders_and_gray():
    rgb = random_pixels(np.uint8, 3)
    alpha = random_pixels(np.uint8, 1)[..., None]
    for encoding, native in (('rgb8', rgb), ('bgr8', rgb[..., ::-1]),
                             ('rgba8', np.concatenate([rgb, alpha], 2)),
                             ('bgra8', np.concatenate([rgb[..., ::-1], alpha], 2))):
        msg = numpy_to_image(native, encoding)
        assert np.array_equal(image_to_numpy(msg, want='rgb'), rgb), encoding
        # ITU-R BT.601 luma, the weights OpenCV documents for RGB -> gray
        luma = rgb.astype(float) @ [0.299, 0.587, 0.114]
        assert np.abs(image_to_numpy(msg, want='gray') - luma).max() <= 1.0, encoding


def test_one_channel_rgb_repeats_and_gray_is_a_view():
    mono = random_pixels(np.uint16, 1)
    msg = numpy_to_image(mono, 'mono16')
    rgb = image_to_numpy(msg, want='rgb')
    assert rgb.shape == (6, 10, 3) and all(np.array_equal(rgb[..., c], mono) for c in range(3))
    assert np.shares_memory(image_to_numpy(msg, want='gray'), buffer_of(msg))


def smooth_rgb(height=48, width=64):
    v, u = np.mgrid[0:height, 0:width].astype(float)
    channels = (40 + 3 * u, 220 - 2 * v, 60 + 1.5 * (u + v))
    return np.clip(np.stack(channels, axis=-1), 0, 255).astype(np.uint8)


def mosaic(rgb, pattern):
    """Sample ``rgb`` through a 2x2 colour filter tile named from its top-left pixel."""
    raw = np.empty(rgb.shape[:2], np.uint8)
    for index, colour in enumerate(pattern):
        dy, dx = divmod(index, 2)
        raw[dy::2, dx::2] = rgb[dy::2, dx::2, 'RGB'.index(colour)]
    return raw


@pytest.mark.parametrize('pattern', ['RGGB', 'BGGR', 'GBRG', 'GRBG'])
def test_bayer_patterns_demosaic_to_the_mosaiced_image(pattern):
    rgb = smooth_rgb()
    msg = numpy_to_image(mosaic(rgb, pattern), f'bayer_{pattern.lower()}8')
    inner = (slice(2, -2), slice(2, -2))  # demosaicing borders are extrapolated
    error = np.abs(image_to_numpy(msg, want='rgb').astype(int) - rgb)[inner]
    assert error.max() <= 3, (pattern, error.max())
    # a wrong pattern gives a visibly wrong image, so the check above can fail
    wrong = numpy_to_image(mosaic(rgb, pattern[::-1]), msg.encoding)
    assert np.abs(image_to_numpy(wrong, want='rgb').astype(int) - rgb)[inner].mean() > 10
    luma = rgb.astype(float) @ [0.299, 0.587, 0.114]
    assert np.abs(image_to_numpy(msg, want='gray') - luma)[inner].max() <= 4


def yuv422(rgb, order):
    """(H, W, 2) bytes of 4:2:2 YUV (BT.601, video range, as V4L2 cameras send it) in
    ``order`` 'UYVY' or 'YUYV': each pixel pair shares the mean chroma."""
    r, g, b = (rgb[..., i].astype(float) for i in range(3))
    y = 16 + 0.257 * r + 0.504 * g + 0.098 * b
    u = 128 - 0.148 * r - 0.291 * g + 0.439 * b
    v = 128 + 0.439 * r - 0.368 * g - 0.071 * b
    u, v = (np.repeat((c[:, 0::2] + c[:, 1::2]) / 2, 2, axis=1) for c in (u, v))
    chroma = np.where(np.arange(rgb.shape[1]) % 2 == 0, u, v)  # U on even, V on odd pixels
    out = np.stack([chroma, y] if order == 'UYVY' else [y, chroma], axis=-1)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


@pytest.mark.parametrize('encoding, order', [('yuv422', 'UYVY'), ('uyvy', 'UYVY'),
                                             ('yuv422_yuy2', 'YUYV'), ('yuyv', 'YUYV')])
def test_yuv422_images_are_converted(encoding, order):
    """The 4:2:2 YUV of usb_cam and v4l2_camera: ROS's yuv422 is UYVY, yuv422_yuy2
    YUYV."""
    rgb = smooth_rgb()
    msg = message(yuv422(rgb, order), encoding)
    assert np.abs(image_to_numpy(msg, want='rgb').astype(int) - rgb).max() <= 4
    luma = rgb.astype(float) @ [0.299, 0.587, 0.114]
    assert np.abs(image_to_numpy(msg, want='gray') - (16 + luma * 219 / 255)).max() <= 2
    other = 'YUYV' if order == 'UYVY' else 'UYVY'  # the other byte order: visibly wrong
    wrong = message(yuv422(rgb, other), encoding)
    assert np.abs(image_to_numpy(wrong, want='rgb').astype(int) - rgb).mean() > 20
    odd = message(yuv422(rgb, order)[:, :-1], encoding)
    with pytest.raises(ImageConversionError, match='odd width 63'):
        image_to_numpy(odd, want='rgb')


def test_frame_id_replaces_header_frame_keeping_stamp():
    header = Header(stamp=Time(sec=12, nanosec=345), frame_id='cam0')
    msg = numpy_to_image(np.zeros((2, 2), np.uint8), 'mono8', header=header, frame_id='erp')
    assert msg.header.frame_id == 'erp' and msg.header.stamp == header.stamp
    assert header.frame_id == 'cam0'


@pytest.mark.parametrize('mutate, words', [
    (dict(encoding='nv12'), 'unsupported encoding'),
    (dict(step=29), 'step 29 is smaller than width * bytes per pixel = 30'),
    (dict(data=bytes(59)), 'shorter than step * height = 60'),
    (dict(height=0), 'zero size'),
    (dict(width=0), 'zero size'),
])
def test_bad_messages_raise_named_errors(mutate, words):
    msg = message(np.zeros((2, 10, 3), np.uint8), 'rgb8')
    for field, value in mutate.items():
        setattr(msg, field, value)
    with pytest.raises(ImageConversionError, match=re.escape(words)):
        image_to_numpy(msg)


@pytest.mark.parametrize('array, encoding, words', [
    (np.zeros((4, 4), np.float64), '32FC1', 'dtype float32, got float64'),
    (np.zeros((4, 4), np.uint8), 'rgb8', r'shape \(H, W, 3\)'),
    (np.zeros((4, 4, 3), np.uint8), 'mono8', r'shape \(H, W\)'),
    (np.zeros((0, 4), np.uint8), 'mono8', 'zero size'),
    (np.zeros((4, 4), np.uint8), 'jpeg', 'unsupported encoding'),
])
def test_bad_arrays_raise_named_errors(array, encoding, words):
    with pytest.raises(ImageConversionError, match=words):
        numpy_to_image(array, encoding)


def test_bad_want_is_refused():
    with pytest.raises(ValueError, match='want must be one of'):
        image_to_numpy(numpy_to_image(np.zeros((2, 2), np.uint8), 'mono8'), want='bgr')


def test_roi_from_mask_matches_argwhere():
    mask = np.zeros((20, 30), bool)
    mask[3:11, 5:9] = True
    mask[15, 22] = True
    (y0, x0), (y1, x1) = np.argwhere(mask).min(0), np.argwhere(mask).max(0)
    roi = roi_from_mask(mask)
    assert (roi.x_offset, roi.y_offset, roi.width, roi.height) == (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
    assert roi_from_mask(np.zeros((4, 4), bool)).width == 0


def test_disparity_message_fields_and_invalid_marker():
    disparity = RNG.uniform(0, 40, size=(8, 12)).astype(np.float32)
    disparity[2, 3], disparity[5, 7] = np.nan, np.inf
    header = Header(stamp=Time(sec=3, nanosec=7), frame_id='cam0')
    roi = RegionOfInterest(x_offset=1, y_offset=2, width=10, height=5)
    msg = disparity_to_message(disparity, header=header, f=152.8, t=0.12, min_disparity=0.0,
                               max_disparity=64.0, delta_d=0.125, valid_window=roi)
    assert msg.header == header and msg.image.header == header
    assert (msg.f, msg.t, msg.min_disparity, msg.max_disparity, msg.delta_d) == pytest.approx(
        (152.8, 0.12, 0.0, 64.0, 0.125))
    assert msg.valid_window == roi and msg.image.encoding == '32FC1'
    image = image_to_numpy(msg.image)
    expected = np.where(np.isfinite(disparity), disparity, -1.0)
    assert np.array_equal(image, expected)
    assert np.isnan(disparity[2, 3])  # the caller's array is left alone


@pytest.mark.parametrize('change, words', [
    (dict(delta_d=0.0), 'delta_d must be > 0'),
    (dict(f=-1.0), 'f must be > 0'),
    (dict(max_disparity=0.0), 'max_disparity must be > min_disparity'),
    (dict(valid_window=RegionOfInterest(x_offset=4, width=9, height=1)), 'exceeds the 12x8'),
])
def test_disparity_message_refuses_bad_fields(change, words):
    fields = dict(header=Header(), f=100.0, t=0.1, min_disparity=0.0, max_disparity=10.0,
                  delta_d=0.25, valid_window=RegionOfInterest()) | change
    with pytest.raises(ImageConversionError, match=words):
        disparity_to_message(np.zeros((8, 12), np.float32), **fields)


@pytest.mark.parametrize('shape', [(17, 3), (4, 5, 3)])
def test_point_cloud_round_trip(shape):
    points = RNG.normal(size=shape).astype(np.float32)
    msg = points_to_cloud(points, header=Header(frame_id='cam0'))
    rows, cols = (1, shape[0]) if len(shape) == 2 else shape[:2]
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (rows, cols, 12, 12 * cols)
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ('x', 0, PointField.FLOAT32, 1), ('y', 4, PointField.FLOAT32, 1),
        ('z', 8, PointField.FLOAT32, 1)]
    assert msg.is_dense and msg.header.frame_id == 'cam0'
    assert np.array_equal(cloud_to_points(msg), points.reshape(-1, 3))
    points.reshape(-1)[4] = np.nan
    assert not points_to_cloud(points, header=Header()).is_dense


def test_cloud_reader_honours_foreign_layout():
    record = np.dtype({'names': ['z', 'i', 'x', 'y'], 'formats': ['>f4'] * 4,
                       'offsets': [0, 4, 8, 12], 'itemsize': 20})
    cloud = np.zeros((2, 3), record)
    xyz = RNG.normal(size=(2, 3, 3)).astype(np.float32)
    cloud['x'], cloud['y'], cloud['z'] = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    rows = np.zeros((2, 64), np.uint8)  # row_step 64 > 3 * 20: padded rows
    rows[:, :60] = cloud.view(np.uint8).reshape(2, 60)
    fields = [PointField(name=n, offset=o, datatype=PointField.FLOAT32, count=1)
              for n, o in (('z', 0), ('i', 4), ('x', 8), ('y', 12))]
    msg = PointCloud2(height=2, width=3, fields=fields, is_bigendian=True, point_step=20,
                      row_step=64, data=rows.tobytes())
    assert np.array_equal(cloud_to_points(msg), xyz.reshape(-1, 3))
    msg.fields = fields[:2]
    with pytest.raises(ImageConversionError, match='fields x, y, z'):
        cloud_to_points(msg)


def test_camera_info_round_trip_and_refusals():
    camera = CameraParams(model='equidistant', width=320, height=240,
                          intrinsics=(101.5, 100.25, 159.5, 119.0),
                          distortion=(0.012, -0.004, 0.0008, -0.0001), fov_deg=190.0)
    info = conversions.camera_to_info(camera, frame_id='cam0_optical_frame')
    assert (info.width, info.height, info.distortion_model) == (320, 240, 'equidistant')
    assert list(info.k) == [101.5, 0.0, 159.5, 0.0, 100.25, 119.0, 0.0, 0.0, 1.0]
    assert list(info.p)[:3] == [101.5, 0.0, 159.5] and list(info.r)[::4] == [1.0, 1.0, 1.0]
    assert info.header.frame_id == 'cam0_optical_frame'
    assert conversions.camera_from_info(info, fov_deg=190.0) == camera
    with pytest.raises(ValueError, match="model 'double_sphere'"):
        conversions.camera_to_info(CameraParams(
            model='double_sphere', width=320, height=240, intrinsics=(90.0, 90.0, 160.0, 120.0),
            distortion=(-0.2, 0.6), fov_deg=190.0))
    info.distortion_model = 'plumb_bob'
    with pytest.raises(ValueError, match="distortion_model 'plumb_bob'"):
        conversions.camera_from_info(info, fov_deg=190.0)


@pytest.mark.parametrize('model, distortion', [
    ('plumb_bob', (-0.28, 0.07, 0.0005, -0.0003, -0.004)),
    ('rational_polynomial', (0.42, -0.05, 0.0004, -0.0002, 0.002, 0.71, 0.01, 0.004))])
def test_a_pinhole_camera_info_reads_as_the_pinhole_model_of_its_name(model, distortion):
    """A driver's plumb_bob or rational_polynomial CameraInfo is that camera model, with
    the YAML camera's field of view (under 180 degrees)."""
    camera = CameraParams(model=model, width=320, height=240,
                          intrinsics=(150.0, 150.5, 160.5, 119.2), distortion=distortion,
                          fov_deg=80.0)
    info = conversions.camera_to_info(camera)
    assert info.distortion_model == model and list(info.d) == list(distortion)
    assert conversions.camera_from_info(info, fov_deg=80.0) == camera
    with pytest.raises(ValueError, match=rf"distortion_model '{model}' is a pinhole lens, under "
                                         r'180 degrees, but the YAML camera.s fov_deg is 195'):
        conversions.camera_from_info(info, fov_deg=195.0)
    info.d = list(distortion)[:3]
    with pytest.raises(ValueError, match=rf"distortion_model '{model}' has "
                                         rf'{len(distortion)} terms .* D has 3'):
        conversions.camera_from_info(info, fov_deg=80.0)
    if model == 'plumb_bob':  # k1 k2 p1 p2 without k3, as OpenCV allows
        info.d = list(distortion)[:4]
        assert conversions.camera_from_info(info, fov_deg=80.0).distortion == \
            (*distortion[:4], 0.0)
