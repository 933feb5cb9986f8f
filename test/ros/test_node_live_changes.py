"""The one rule of live changes (docs/node.md, "Live tuning"), defect by defect: a change
never destroys what the worker uses, a value that is not set or holds a NUL is refused,
any failure while preparing leaves the running configuration, a new camera size is taken
from the swap on, lazy work sees a change's new outputs, and a change applies at once
with no frames flowing. The node runs in this process (``set_parameters`` goes through
the same callbacks as the SetParameters service)."""
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter

from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.ros import live_parameters
from test_node_support import (disparity_pixels, expected_image, pipeline_of, render, small_rig,
                               wait_until)
from test_node_topics import harness_of  # noqa: F401 (a fixture)


class Stream:
    """Sends the pair ``images`` at about ``rate_hz`` from a thread until stopped."""

    def __init__(self, harness, images, rate_hz=30.0):
        self.harness, self.images, self.period = harness, images, 1.0 / rate_hz
        self._stop = threading.Event()
        self.sent = []
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            self.sent.append(self.harness.send_pair(*self.images))
            time.sleep(self.period)

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)


def rejected(harness, after_ns):
    """The ``Rejected: *`` counts of the first diagnostics array after ``after_ns``."""
    pairs = harness.diagnostic_values(after_ns)['disparity_node: input pairs'][2]
    return {k: v for k, v in pairs.items() if k.startswith('Rejected')}


def test_switching_outputs_while_frames_flow_destroys_nothing_in_use(harness_of):
    """Defect 1: with range and the ERP pair on and only cam1/image_erp subscribed, the
    request [publish_points on, publish_range off] and its reverse, again and again while
    frames flow, once killed the node (a publisher destroyed under lazy work's count) and
    lost frames as pipeline errors."""
    rig = small_rig()
    harness = harness_of(rig, 'publish_range:=true', 'publish_erp:=true',
                         outputs=('cam1/image_erp',))
    stream = Stream(harness, render(rig))
    try:
        wait_until(lambda: harness.received['cam1/image_erp'], what='the first ERP image')
        for repeat in range(12):
            on = repeat % 2 == 0
            for _ in range(2):  # the same request twice, as reported
                result = harness.node.set_parameters_atomically(
                    [Parameter('publish_points', value=on),
                     Parameter('publish_range', value=not on)])
                assert result.successful, result.reason
            time.sleep(0.05)
        count = len(harness.received['cam1/image_erp'])
        wait_until(lambda: len(harness.received['cam1/image_erp']) > count + 3,
                   what='ERP images after the changes')
    finally:
        stream.stop()
    assert harness._thread.is_alive()  # the executor never raised
    last = stream.sent[-1]
    assert not any(k.startswith('Rejected: pipeline error') for k in rejected(harness, last))


@pytest.mark.parametrize('name', ['stale_s', 'delta_d', 'eacs.consistency_px',
                                  'depth.min_range_m', 'publish_range', 'calibration.online',
                                  'frame_id', 'flow.dis.patch_size'])
def test_a_value_that_is_not_set_is_refused_and_the_parameter_stays(harness_of, name):
    """Defect 2: NOT_SET was accepted: rclpy deleted the parameter (never to be read or
    set again), or the node died of it (stale_s) or failed every frame (delta_d)."""
    rig = small_rig()
    harness = harness_of(rig)
    before = harness.node.get_parameter(name).value
    result = harness.node.set_parameters([Parameter(name, Parameter.Type.NOT_SET)])[0]
    assert not result.successful
    assert result.reason.startswith(f'parameter {name}: got no value (not set), expected ')
    assert harness.node.get_parameter(name).value == before  # still there, unchanged
    image0, image1 = render(rig)
    stamp = harness.send_pair(image0, image1)
    expected = expected_image(pipeline_of(harness.params_file)(image0, image1))
    np.testing.assert_array_equal(disparity_pixels(harness.output(stamp)), expected)
    harness.diagnostic_values(stamp)  # the diagnostics timer still runs


def test_a_nul_in_a_string_is_refused_not_cut(harness_of):
    harness = harness_of(small_rig())
    result = harness.node.set_parameters([Parameter('frame_id', value='a\x00b')])[0]
    assert not result.successful and 'NUL' in result.reason
    assert harness.node.get_parameter('frame_id').value == ''


def test_any_failure_while_preparing_a_change_refuses_it_and_keeps_the_running_one(
        harness_of, monkeypatch):
    """Defect 3: no memory for the maps of a larger grid (numpy's MemoryError, injected
    here where the pipeline is built) escaped the callback and ended the node."""
    rig = small_rig()
    harness = harness_of(rig)

    def no_memory(*args, **kwargs):
        raise MemoryError('Unable to allocate 412. MiB for an array with shape (3000, 3000, 2)')
    monkeypatch.setattr(live_parameters, 'make_pipeline', no_memory)
    result = harness.node.set_parameters_atomically(
        [Parameter('erp.width', value=3000), Parameter('erp.height', value=3000)])
    assert not result.successful
    assert result.reason == ('MemoryError: Unable to allocate 412. MiB for an array with '
                             'shape (3000, 3000, 2)')
    assert harness.node.get_parameter('erp.width').value == 96
    image0, image1 = render(rig)
    stamp = harness.send_pair(image0, image1)
    assert disparity_pixels(harness.output(stamp)).shape == (96, 96)
    assert harness._thread.is_alive()


def test_a_live_change_of_camera_size_takes_the_new_images(harness_of):
    """Defect 4: after cam0/cam1 went from 160 to 200 px, every 200 px image was refused
    as the wrong size, for good (the sizes were never updated at the swap)."""
    harness = harness_of(small_rig())
    bigger = make_rig(fisheye_size=200, erp_size=(96, 96))
    changes = {f'cam{c}.{key}': value for c in (0, 1) for key, value in (
        ('width', 200), ('height', 200), ('intrinsics', list(bigger.cam0.intrinsics)))}
    result = harness.node.set_parameters_atomically(
        [Parameter(name, value=value) for name, value in changes.items()])
    assert result.successful, result.reason
    image0, image1 = render(bigger)
    stamp = harness.send_pair(image0, image1)
    expected = pipeline_of(harness.params_file, **changes)(image0, image1)
    np.testing.assert_array_equal(disparity_pixels(harness.output(stamp)),
                                  expected_image(expected))
    assert 'Rejected: size' not in rejected(harness, stamp)


def test_an_output_switched_on_while_idle_wakes_the_lazy_node(harness_of):
    """Defect 5: with nobody subscribed (idle), publish_range set on and then only range
    subscribed: nothing came, the new publisher waiting in a change never swapped in."""
    rig = small_rig()
    harness = harness_of(rig, outputs=())
    wait_until(lambda: harness.node._taking is False, what='the node idle')
    result = harness.node.set_parameters([Parameter('publish_range', value=True)])[0]
    assert result.successful, result.reason
    harness.follow('range')
    images = render(rig)
    deadline = time.monotonic() + 10.0
    while not harness.received['range'] and time.monotonic() < deadline:
        harness.send_pair(*images)
        time.sleep(0.1)
    assert harness.received['range'], 'no range image after subscribing'


def test_a_change_applies_at_once_with_no_pairs_arriving(harness_of):
    """Defect 6: with the cameras down, stale_s 0 and hardware_id robotA were accepted
    but never shown: the change waited for a frame to be swapped in."""
    harness = harness_of(small_rig())
    now = harness.node.get_clock().now().nanoseconds
    result = harness.node.set_parameters_atomically(
        [Parameter('stale_s', value=0.0), Parameter('hardware_id', value='robotA')])
    assert result.successful, result.reason
    assert harness.node._generation == 1  # swapped in during the call: no frame is running

    def shown():
        for array in reversed(list(harness.diagnostics)):
            if array.status and all(s.hardware_id == 'robotA' for s in array.status) and \
                    array.header.stamp.sec * 10 ** 9 + array.header.stamp.nanosec > now:
                return {s.name: s for s in array.status}
        return None
    wait_until(lambda: shown() is not None, what='diagnostics under robotA')
    statuses = shown()
    output = {kv.key: kv.value for kv in statuses['disparity_node: disparity output'].values}
    assert output['Configuration generation in use'] == '1'
    assert output['Configuration generation'] == '0'  # no disparity published since
    assert all(ord(s.level) == 0 for s in statuses.values()), \
        {n: (ord(s.level), s.message) for n, s in statuses.items()}  # stale_s 0: no ERROR


def test_calibration_changes_keep_reporting_against_the_parameter_file(harness_of):
    """Defect 11: after a correction was learned, calibration.warn_deg 0.2 -> 0.1 showed
    'corrected by 0.0000 deg' at OK (the new tracker measured from the corrected rig), and
    calibration.online false kept the correction with no status at all."""
    from sphstereo_ros.calibration.rotation import rotation_error_deg, turn_cam1
    truth = make_rig(fisheye_size=200, erp_size=(128, 128))
    believed = turn_cam1(truth, [0.5, -0.6, 0.4])
    harness = harness_of(believed, 'calibration.online:=true')
    images = render(truth)
    status = 'disparity_node: calibration'
    deadline = time.monotonic() + 30.0
    while harness.node._tracker._applied == 0 and time.monotonic() < deadline:
        harness.output(harness.send_pair(*images))
    assert harness.node._tracker._applied >= 1
    corrected = harness.node._state.pipeline.rig
    assert rotation_error_deg(corrected, believed) > 0.5
    result = harness.node.set_parameters([Parameter('calibration.warn_deg', value=0.1)])[0]
    assert result.successful, result.reason
    assert harness.node._state.pipeline.rig is corrected  # the correction stays in use
    stamp = harness.output(harness.send_pair(*images)).header.stamp
    found = harness.diagnostic_values(stamp.sec * 10 ** 9 + stamp.nanosec, until=lambda d:
                                      'calibration.warn_deg 0.1' in d[status][1])
    level, message, values = found[status]
    assert level == 1 and message.startswith("cam1's rotation corrected by 0.")
    assert float(message.split('corrected by ')[1].split(' deg')[0]) > 0.5
    result = harness.node.set_parameters([Parameter('calibration.online', value=False)])[0]
    assert result.successful, result.reason
    # off: the rig of the parameters again, no calibration status
    assert rotation_error_deg(harness.node._state.pipeline.rig, believed) == 0.0
    stamp = harness.output(harness.send_pair(*images)).header.stamp
    after = harness.diagnostic_values(stamp.sec * 10 ** 9 + stamp.nanosec)
    assert status not in after


def test_a_new_rect_frame_is_logged_again_with_its_transform(harness_of, capfd):
    """Defect 13: a rect frame changed at run time was published on rect_transform, but
    the static_transform_publisher line a launch file is built from was not logged again."""
    rig = small_rig()
    harness = harness_of(rig)
    images = render(rig)
    harness.output(harness.send_pair(*images))
    result = harness.node.set_parameters([Parameter('rect_frame_id', value='rig_rect')])[0]
    assert result.successful, result.reason
    harness.output(harness.send_pair(*images))
    harness.output(harness.send_pair(*images))
    lines = [line for line in capfd.readouterr().err.splitlines()
             if 'static_transform_publisher' in line]
    assert len(lines) == 2, lines
    assert lines[0].endswith('--child-frame-id cam0_optical_rect')
    assert lines[1].endswith('--child-frame-id rig_rect')
    wait_until(lambda: harness.transforms and harness.transforms[-1].child_frame_id ==
               'rig_rect', what='the new rect transform')


# -- diagnostics name the real reason (defect 14) ------------------------------------------

def status_of(harness, name, until, after_ns=-1, timeout_s=10.0):
    found = harness.diagnostic_values(after_ns, timeout_s=timeout_s,
                                      until=lambda d: name in d and until(d[name]))
    return found[name]


def test_every_image_refused_names_the_reason_not_just_the_silence(harness_of):
    """Every image in an unsupported encoding: the input status said only 'No stereo pair
    for 9 s since start-up', the output 'no input'."""
    rig = small_rig()
    harness = harness_of(rig, 'stale_s:=0.5')
    image0, image1 = render(rig)
    for _ in range(5):
        harness.send_pair(image0[..., 0].astype(np.float32), image1[..., 0].astype(np.float32),
                          encoding='32FC1')  # a float image: not one the node takes
        time.sleep(0.05)
    level, message, _ = status_of(harness, 'disparity_node: input pairs',
                                  lambda s: 'images refused' in s[1])
    assert level == 2 and message.startswith('No stereo pair for ')
    assert 'images refused: encoding (' in message and 'since the last pair' in message
    level, message, _ = status_of(harness, 'disparity_node: disparity output',
                                  lambda s: 'refused' in s[1])
    assert 'no input; images refused: encoding' in message


def test_stamps_a_few_ms_apart_with_exact_sync_say_approximate_sync(harness_of, capfd):
    rig = small_rig()
    harness = harness_of(rig, 'stale_s:=0.5')
    image0, image1 = render(rig)
    for _ in range(30):  # 1.5 s: the hint waits for a second without a pair
        stamp = harness.stamp()
        later = Time(sec=stamp.sec + (stamp.nanosec + 3_000_000) // 10**9,
                     nanosec=(stamp.nanosec + 3_000_000) % 10**9)  # exactly 3 ms apart
        harness.send(0, harness.image_message(image0, stamp=stamp))
        harness.send(1, harness.image_message(image1, stamp=later, frame_id='cam1_optical'))
        time.sleep(0.05)
    level, message, _ = status_of(harness, 'disparity_node: input pairs',
                                  lambda s: 'approximate_sync' in s[1])
    assert level == 2 and "the cameras' stamps differ by 3." in message
    assert 'approximate_sync true' in message
    assert any('approximate_sync true' in line for line in capfd.readouterr().err.splitlines())


def test_a_silent_camera_is_named_with_its_topic(harness_of):
    rig = small_rig()
    harness = harness_of(rig, 'stale_s:=0.5')
    image0, _ = render(rig)
    for _ in range(15):
        harness.send(0, harness.image_message(image0))
        time.sleep(0.05)
    level, message, _ = status_of(harness, 'disparity_node: cameras',
                                  lambda s: 'silent' in s[1])
    assert level == 1 and 'cam1 (/cam1/image_raw) silent for ' in message
    assert 'cam0' not in message


def test_diagnostics_go_out_under_simulated_time_before_any_clock(harness_of):
    """With use_sim_time and no /clock, outputs flowed but /diagnostics was silent."""
    rig = small_rig()
    harness = harness_of(rig, 'use_sim_time:=true')
    found = harness.diagnostic_values(-1, timeout_s=5.0)
    assert 'disparity_node: input pairs' in found


def test_events_since_start_up_are_kept_when_the_node_wakes_from_idle(harness_of):
    rig = small_rig()
    harness = harness_of(rig)
    images = render(rig)
    for _ in range(3):
        harness.output(harness.send_pair(*images))
    harness.tester.destroy_subscription(
        next(s for s in harness.tester.subscriptions if s.topic_name == '/disparity'))
    wait_until(lambda: harness.node._taking is False, what='the node idle')
    harness.follow('disparity')
    wait_until(lambda: harness.node._taking, what='the node awake')
    stamp = harness.send_pair(*images)
    harness.output(stamp)
    values = harness.diagnostic_values(stamp, until=lambda d: int(
        d['disparity_node: disparity output'][2]['Events since startup']) >= 4)
    assert int(values['disparity_node: disparity output'][2]['Events since startup']) == 4


def test_a_blinded_camera_is_an_error_and_no_free_space(harness_of):
    """A black camera gave 100 % valid zero disparity: free space to a costmap."""
    rig = small_rig()
    harness = harness_of(rig)
    image0, image1 = render(rig)
    stamp = harness.send_pair(np.zeros_like(image0), image1)
    assert (disparity_pixels(harness.output(stamp)) == -1.0).all()
    level, message, _ = status_of(harness, 'disparity_node: disparity output',
                                  lambda s: 'blinded' in s[1], after_ns=stamp)
    assert level == 2 and message.startswith('cam0 blinded: ')
    assert 'every pixel published invalid' in message
    stamp = harness.send_pair(image0, image1)  # the lens uncovered: back to work
    assert (disparity_pixels(harness.output(stamp)) >= 0).mean() > 0.3
    level, message, _ = status_of(harness, 'disparity_node: disparity output',
                                  lambda s: 'blinded' not in s[1], after_ns=stamp)
    assert level == 0, message


def test_cam1_s_rect_frame_gets_its_transform_line_with_the_erp_pair(harness_of, capfd):
    """cam1/image_erp lies in cam1's rect frame, which rect_transform does not carry: the
    node logs its static_transform_publisher line too, once."""
    from sphstereo_ros.geometry.rig import static_transform_command
    rig = small_rig(misalignment_deg=(0.5, -0.3, 0.2))
    harness = harness_of(rig, 'publish_erp:=true')
    images = render(rig)
    for _ in range(2):
        harness.output(harness.send_pair(*images))
    lines = [line for line in capfd.readouterr().err.splitlines()
             if 'static_transform_publisher' in line]
    assert len(lines) == 2, lines
    assert lines[1].endswith(static_transform_command(rig, 'cam1_optical', 'cam1_optical_rect',
                                                      cam=1))
    assert static_transform_command(rig, 'a', 'b', cam=1) != \
        static_transform_command(rig, 'a', 'b')  # cam1 turned against cam0


def test_masks_reach_the_node_and_a_wrong_one_stops_start_up(tmp_path, harness_of):
    import cv2
    from sphstereo_ros.params import ConfigError
    from test_node_support import Harness
    rig = small_rig()
    mask = np.full((160, 160), 255, np.uint8)
    mask[:, :80] = 0
    cv2.imwrite(str(tmp_path / 'm.png'), mask)
    harness = harness_of(rig, f'cam0.mask:={tmp_path / "m.png"}')
    image0, image1 = render(rig)
    msg = harness.output(harness.send_pair(image0, image1))
    masked = pipeline_of(harness.params_file, **{'cam0.mask': str(tmp_path / 'm.png')})
    np.testing.assert_array_equal(disparity_pixels(msg),
                                  expected_image(masked(image0, image1)))
    assert msg.valid_window.width < 96  # the bounding box of what is left
    cv2.imwrite(str(tmp_path / 'small.png'), mask[:100, :100])
    with pytest.raises(ConfigError, match=r'cam0\.mask: .*small\.png: 100 x 100 pixels'):
        Harness(harness.params_file, f'cam0.mask:={tmp_path / "small.png"}')
