"""Bad input never stops disparity_node: each kind is counted on /diagnostics, and the
good pair that follows still gives the pipeline's output, bit for bit."""
import array
import time

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from sensor_msgs.msg import Image

from sphstereo_ros.ros.disparity_node import Rejected, image_for_pipeline
from test_node_support import (Harness, disparity_pixels, expected_image, pipeline_of, render,
                               small_rig, write_small_params)

ANY_NAMESPACE = '/**/disparity_node'
INPUT, OUTPUT, CAMERAS = (f'disparity_node: {n}' for n in ('input pairs', 'disparity output',
                                                          'cameras'))


@pytest.fixture(scope='module')
def rig():
    return small_rig()


@pytest.fixture(scope='module')
def images(rig):
    return render(rig, seed=11)


@pytest.fixture(scope='module')
def harness(rig, tmp_path_factory):
    path = write_small_params(tmp_path_factory.mktemp('bad_input') / 'params.yaml', rig)
    harness = Harness(path, 'stale_s:=0.5')
    yield harness
    harness.close()


def good_pair_is_correct(harness, images):
    """A good pair after the bad input: its disparity is the pipeline's."""
    stamp = harness.send_pair(*images)
    np.testing.assert_array_equal(disparity_pixels(harness.output(stamp)),
                                  expected_image(pipeline_of(harness.params_file)(*images)))
    return stamp


def counter(harness, status, key, at_least, after_ns):
    """Wait for ``key`` of ``status`` to reach ``at_least``; return the diagnostics."""
    return harness.diagnostic_values(after_ns, until=lambda d: int(
        d[status][2].get(key, 0)) >= at_least)


def count_now(harness, status, key):
    found = harness.diagnostic_values(0)
    return int(found[status][2].get(key, 0))


def _torn(msg: Image) -> Image:
    msg.data = array.array('B', bytes(msg.data)[: len(msg.data) // 2])
    return msg


def _image(encoding, width=160, height=160, step=None, size=None):
    msg = Image(width=width, height=height, encoding=encoding, step=step or width * 2)
    msg.data = array.array('B', bytes(size if size is not None else msg.step * height))
    return msg


@pytest.mark.parametrize('reason, make_bad', [
    ('encoding', lambda h, im: h.image_message(im[0].astype(np.float32)[..., 0], '32FC1')),
    ('encoding', lambda h, im: _image('nv12')),
    ('size', lambda h, im: h.image_message(im[0][:120, :120].copy())),
    ('size', lambda h, im: _image('rgb8', width=0, height=0, step=0)),  # zero size
    ('data', lambda h, im: _torn(h.image_message(im[0]))),
    ('data', lambda h, im: _image('rgb8', step=100)),  # step shorter than a row
])
def test_refused_image_is_counted_and_later_pairs_are_right(harness, images, reason, make_bad):
    before = count_now(harness, INPUT, f'Rejected: {reason}')
    bad = make_bad(harness, images)
    bad.header.stamp = harness.stamp()
    harness.send(0, bad)
    harness.send(1, harness.image_message(images[1], stamp=bad.header.stamp))
    stamp = good_pair_is_correct(harness, images)
    counter(harness, INPUT, f'Rejected: {reason}', before + 1, stamp)


def test_cameras_with_different_sizes_or_channels(harness, images):
    grey1 = cv2.cvtColor(images[1], cv2.COLOR_RGB2GRAY)
    sizes, channels = (count_now(harness, INPUT, f'Rejected: {r}') for r in ('size', 'channels'))
    stamp = harness.stamp()
    harness.send(0, harness.image_message(images[0], stamp=stamp))
    harness.send(1, harness.image_message(images[1][:, :150].copy(), stamp=stamp))
    stamp = harness.stamp()
    harness.send(0, harness.image_message(images[0], stamp=stamp))
    harness.send(1, harness.image_message(grey1, 'mono8', stamp=stamp))
    after = good_pair_is_correct(harness, images)
    counter(harness, INPUT, 'Rejected: size', sizes + 1, after)
    counter(harness, INPUT, 'Rejected: channels', channels + 1, after)


def test_stamps_backwards_and_zero(harness, images):
    keys = [f'{kind} cam{c}' for kind in ('Stamps backwards', 'Zero stamps') for c in (0, 1)]
    before = {key: count_now(harness, INPUT, key) for key in keys}
    good_pair_is_correct(harness, images)
    older = harness.send_pair(*images, stamp=harness.stamp(-0.2))
    harness.send_pair(*images, stamp=Time(sec=0, nanosec=0))
    after = good_pair_is_correct(harness, images)
    for key in keys:
        counter(harness, INPUT, key, before[key] + 1, after)
    assert older not in harness.received['disparity']


def test_clock_jump_restarts_pairing(harness, images):
    jumps = count_now(harness, CAMERAS, 'Clock jumps')
    good_pair_is_correct(harness, images)
    back = harness.send_pair(*images, stamp=harness.stamp(-5.0))
    np.testing.assert_array_equal(disparity_pixels(harness.output(back)),
                                  expected_image(pipeline_of(harness.params_file)(*images)))
    counter(harness, CAMERAS, 'Clock jumps', jumps + 1, back)  # one restart for both
    good_pair_is_correct(harness, images)


def test_one_camera_silent(harness, images):
    unpaired = count_now(harness, INPUT, 'Dropped unpaired cam0')
    start = good_pair_is_correct(harness, images)
    for k in range(8):  # more than queue_size = 5, over more than stale_s = 0.5 s
        harness.send(0, harness.image_message(images[0]))
        time.sleep(0.1)
    found = counter(harness, INPUT, 'Dropped unpaired cam0', unpaired + 3, start)
    warn = harness.diagnostic_values(start, until=lambda d: d[CAMERAS][0] == 1)
    assert 'cam1 (/' in warn[CAMERAS][1] and '/cam1/image_raw) silent' in warn[CAMERAS][1]
    assert 'cam0' not in warn[CAMERAS][1]
    assert int(found[CAMERAS][2]['Received cam0']) > int(found[CAMERAS][2]['Received cam1'])
    after = good_pair_is_correct(harness, images)
    for _ in range(30):  # both cameras sending at 10 Hz: OK again
        harness.send_pair(*images)
        time.sleep(0.1)
        latest = harness.diagnostic_values(after)
        if latest[CAMERAS][0] == 0:
            break
    assert latest[CAMERAS][:2] == (0, 'Both cameras sending')


def test_burst_of_200_pairs_latest_wins(harness, images):
    replaced = count_now(harness, OUTPUT, 'Pairs replaced unprocessed')
    received = count_now(harness, CAMERAS, 'Received cam0')
    messages = []
    for k in range(200):
        stamp = harness.stamp()
        messages.append((harness.image_message(images[0], stamp=stamp),
                         harness.image_message(images[1], stamp=stamp)))
    for msg0, msg1 in messages:
        harness.send(0, msg0)
        harness.send(1, msg1)
    last = messages[-1][0].header.stamp
    last_ns = last.sec * 10**9 + last.nanosec
    np.testing.assert_array_equal(disparity_pixels(harness.output(last_ns, timeout_s=20.0)),
                                  expected_image(pipeline_of(harness.params_file)(*images)))
    found = counter(harness, OUTPUT, 'Pairs replaced unprocessed', replaced + 1, last_ns)
    published = sum(stamp in harness.received['disparity'] for stamp in
                    (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m, _ in messages))
    assert published < 200  # the worker skipped to the newest pair
    assert received < int(found[CAMERAS][2]['Received cam0']) <= received + 200
    good_pair_is_correct(harness, images)


@pytest.mark.parametrize('encoding', ['mono16', 'bgr8', 'bayer_rggb8'])
def test_other_encodings_convert_to_what_the_pipeline_takes(harness, images, encoding):
    grey = [cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) for im in images]
    if encoding == 'mono16':  # a 16-bit camera: the top 8 bits are kept
        raw = [(g.astype(np.uint16) << 8) | 0xAB for g in grey]
        expect = grey
    elif encoding == 'bgr8':
        raw = [im[..., ::-1].copy() for im in images]
        expect = images
    else:  # a mosaic: demosaiced to RGB by OpenCV
        raw = grey
        expect = [cv2.cvtColor(g, cv2.COLOR_BayerRGGB2RGB) for g in grey]
    msg = harness.output(harness.send_pair(*raw, encoding=encoding))
    np.testing.assert_array_equal(disparity_pixels(msg),
                                  expected_image(pipeline_of(harness.params_file)(*expect)))


def test_sixteen_bit_images_of_fewer_significant_bits():
    """A 12-bit camera in mono16 (values 0 .. 4095): with image_bit_depth 12 the top 8
    of its 12 bits are used; with the default 16 the same image is almost black."""
    values = np.array([[0, 15, 16, 4095, 4096, 65535]], np.uint16)
    msg = Image(width=6, height=1, encoding='mono16', step=12)
    msg.data = array.array('B', values.tobytes())
    np.testing.assert_array_equal(image_for_pipeline(msg, (6, 1), 12),
                                  np.array([[0, 0, 1, 255, 255, 255]], np.uint8))
    np.testing.assert_array_equal(image_for_pipeline(msg, (6, 1), 10),
                                  np.array([[0, 3, 4, 255, 255, 255]], np.uint8))
    np.testing.assert_array_equal(image_for_pipeline(msg, (6, 1)),
                                  np.array([[0, 0, 0, 15, 16, 255]], np.uint8))


def test_refusals_name_the_problem():
    msg = _image('mono16', width=10, height=4, step=20)
    assert image_for_pipeline(msg, (10, 4)).dtype == np.uint8
    with pytest.raises(Rejected, match='10 x 4, the rig expects 12 x 4') as caught:
        image_for_pipeline(msg, (12, 4))
    assert caught.value.reason == 'size'
    with pytest.raises(Rejected, match="'nv12' not supported") as caught:
        image_for_pipeline(_image('nv12', width=10, height=4), (10, 4))
    assert caught.value.reason == 'encoding'
    with pytest.raises(Rejected, match='shorter than step') as caught:
        image_for_pipeline(_image('mono16', width=10, height=4, size=79), (10, 4))
    assert caught.value.reason == 'data'


def test_repeated_clock_jumps_are_counted_each_and_logged_once_per_period(rig, images,
                                                                          tmp_path, capfd):
    """A second publisher 100 s behind on cam1: every one of its images restarts the
    pairing and is counted, but the warning comes once per 5 s, as for every reason."""
    harness = Harness(write_small_params(tmp_path / 'params.yaml', rig, ANY_NAMESPACE), namespace='/jumps')
    try:
        good_pair_is_correct(harness, images)
        capfd.readouterr()
        for _ in range(6):
            harness.send(1, harness.image_message(images[1], stamp=harness.stamp(-100.0)))
            harness.send(1, harness.image_message(images[1]))
            time.sleep(0.05)
        after = good_pair_is_correct(harness, images)
        counter(harness, 'jumps/disparity_node: cameras', 'Clock jumps', 6, after)
        logged = [line for line in capfd.readouterr().err.splitlines()
                  if 'stamp jumped back' in line]
        assert len(logged) == 1, logged
    finally:
        harness.close()


def test_every_repeated_warning_is_logged_once_per_period(rig, images, tmp_path, capfd):
    """Four of each kind of bad input within a second: each kind counted four times on
    /diagnostics, logged once (docs/node.md, "Promises")."""
    harness = Harness(write_small_params(tmp_path / 'params.yaml', rig, ANY_NAMESPACE), namespace='/once')
    try:
        good_ns = good_pair_is_correct(harness, images)
        capfd.readouterr()
        for index in range(4):
            harness.send(0, harness.image_message(images[0][:120, :120].copy()))  # size
            harness.send(0, _image('nv12'))  # encoding
            harness.send(0, _torn(harness.image_message(images[0])))  # data
            harness.send(1, harness.image_message(images[1], stamp=Time()))  # zero stamp
            earlier = good_ns - 300_000_000 + index * 1_000_000  # before the good pair's
            harness.send(1, harness.image_message(images[1], stamp=Time(
                sec=earlier // 10**9, nanosec=earlier % 10**9)))
            time.sleep(0.02)
        after = good_pair_is_correct(harness, images)
        status = 'once/disparity_node: input pairs'  # the node's full name, without the /
        found = counter(harness, status, 'Zero stamps cam1', 4, after)
        for key in ('Rejected: size', 'Rejected: encoding', 'Rejected: data'):
            assert int(found[status][2][key]) == 4, (key, found[status][2])
        assert int(found[status][2]['Stamps backwards cam1']) == 4
        lines = capfd.readouterr().err.splitlines()
        for text in ('dropped (size)', 'dropped (encoding)', 'dropped (data)',
                     'image without a stamp (0) ignored', 'not later than the previous'):
            assert len([line for line in lines if text in line]) == 1, (text, lines)
    finally:
        harness.close()
