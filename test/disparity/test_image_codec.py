"""Decoding JPEG and PNG safely: the header's size before any pixel, strict JPEG, the
same pixels as OpenCV, and no codec line on stderr."""
import struct

import cv2
import numpy as np
import pytest

from sphstereo_ros.disparity import image_codec
from sphstereo_ros.disparity.image_codec import CodecError


def encoded(image, codec, **options):
    flags = [cv2.IMWRITE_JPEG_QUALITY, options.get('quality', 95)] if codec == 'jpeg' else []
    ok, data = cv2.imencode('.jpg' if codec == 'jpeg' else '.png', image, flags)
    assert ok
    return data.tobytes()


def opencv_rgb(data):
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4
                             else cv2.COLOR_BGR2RGB)
    return image


def declaring(data, width, height):
    """JPEG ``data`` whose frame header declares ``width`` x ``height`` (a bomb's header)."""
    at = next(i for i in range(2, len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xC0)
    return data[:at + 5] + struct.pack('>HH', height, width) + data[at + 9:]


RNG = np.random.default_rng(7)
IMAGES = {
    'rgb8': (RNG.random((40, 50, 3)) * 255).astype(np.uint8),
    'mono8': (RNG.random((40, 50)) * 255).astype(np.uint8),
    'mono16': (RNG.random((40, 50)) * 65535).astype(np.uint16),
    'rgb16': (RNG.random((40, 50, 3)) * 65535).astype(np.uint16),
    'rgba8': (RNG.random((40, 50, 4)) * 255).astype(np.uint8),
}


@pytest.mark.parametrize('kind', sorted(IMAGES))
def test_png_pixels_are_opencv_s_and_the_header_gives_the_size(kind):
    data = encoded(IMAGES[kind], 'png')
    assert image_codec.codec_of(data) == 'png'
    assert image_codec.header_size(data, 'png') == (50, 40)
    np.testing.assert_array_equal(image_codec.decode(data, 'png'), opencv_rgb(data))


@pytest.mark.parametrize('kind', ['rgb8', 'mono8'])
def test_jpeg_pixels_are_opencv_s(kind):
    data = encoded(IMAGES[kind], 'jpeg')
    assert image_codec.header_size(data, 'jpeg') == (50, 40)
    decoded = image_codec.decode(data, 'jpeg')
    assert decoded.shape == IMAGES[kind].shape
    assert np.abs(decoded.astype(int) - opencv_rgb(data)).max() <= 1  # the same IDCT


def test_a_declared_size_over_the_limit_is_refused_from_the_header():
    bomb = declaring(encoded(IMAGES['rgb8'], 'jpeg'), 30000, 30000)
    assert len(bomb) < 40000
    with pytest.raises(CodecError, match='declares 30000 x 30000 pixels') as caught:
        image_codec.header_size(bomb, 'jpeg')
    assert caught.value.reason == 'size'
    assert image_codec.header_size(declaring(bomb, 160, 120), 'jpeg') == (160, 120)


def test_a_jpeg_cut_in_the_middle_with_its_end_marker_kept_is_refused(capfd):
    data = encoded(IMAGES['rgb8'], 'jpeg')
    cut = data[:len(data) // 2] + image_codec.JPEG_END
    with pytest.raises(CodecError, match='premature end of data') as caught:
        image_codec.decode(cut, 'jpeg')
    assert caught.value.reason == 'data'
    png = encoded(IMAGES['rgb8'], 'png')
    with pytest.raises(CodecError, match='truncated'):
        image_codec.decode(png[:len(png) // 2] + png[-12:], 'png')
    assert capfd.readouterr().err == ''  # no codec line of its own: the caller logs


def test_headers_that_cannot_be_read():
    for data, codec in ((b'\xff\xd8\xff\xd9', 'jpeg'), (image_codec.PNG_START + bytes(8), 'png'),
                        (b'\xff\xd8\x00\x00\x00\x00', 'jpeg')):
        with pytest.raises(CodecError) as caught:
            image_codec.header_size(data, codec)
        assert caught.value.reason == 'data'
    assert image_codec.codec_of(b'GIF89a') is None


def test_harmless_warnings_still_decode_and_others_refuse():
    """Bytes between the data and the end marker (MJPEG cameras write them) lose no pixel:
    refusing them would drop every frame of such a camera."""
    data = encoded(IMAGES['rgb8'], 'jpeg')
    padded = data[:-2] + b'\x00\x00' + image_codec.JPEG_END
    np.testing.assert_array_equal(image_codec.decode(padded, 'jpeg'),
                                  image_codec.decode(data, 'jpeg'))
