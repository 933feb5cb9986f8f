"""disparity_node over real DDS: its outputs equal the pipeline's, field by field.

Each test starts a node from a small params YAML (160 px fisheyes, 96 x 96 ERP, DIS)
in its own rclpy context and compares what arrives with StereoPipeline.from_params
on the same file and the same images.
"""
import math
import os
import signal
import time

import cv2
import numpy as np
import pytest

from sphstereo_ros import params
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.geometry.triangulation import points_in_cam0
from sphstereo_ros.ros import conversions, outputs
from sphstereo_ros.ros.sync import stamp_to_ns
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.scenes import make_scene
from test_node_sim import SimHarness
from test_node_support import (Harness, disparity_pixels, expected_image, pipeline_of, render,
                               small_rig, wait_until, write_small_params)

ORIENTATIONS = ('left_right', 'top_bottom')


def float32(value):
    return float(np.float32(value))


@pytest.fixture
def harness_of(tmp_path):
    """harness_of(rig, *overrides, outputs=...) -> a Harness closed after the test."""
    made = []

    def make(rig, *overrides, outputs=('disparity',), **extra):
        path = write_small_params(tmp_path / f'params{len(made)}.yaml', rig, **extra)
        made.append(Harness(path, *overrides, outputs=outputs))
        return made[-1]
    yield make
    for harness in made:
        harness.close()


@pytest.mark.parametrize('orientation', ORIENTATIONS)
def test_disparity_is_the_pipeline_output_bit_for_bit(harness_of, orientation):
    rig = small_rig(orientation)
    harness = harness_of(rig)
    image0, image1 = render(rig)
    msg = harness.output(harness.send_pair(image0, image1))
    result = pipeline_of(harness.params_file)(image0, image1)
    np.testing.assert_array_equal(disparity_pixels(msg), expected_image(result))
    # on the ERP grid, so in the rect frame: cam0's frame id + '_rect' by default
    assert msg.header.frame_id == msg.image.header.frame_id == 'cam0_optical_rect'
    assert msg.image.header.stamp == msg.header.stamp
    f_alpha = 96 / math.pi  # 96 pixels over 180 degrees
    # The message's numbers are float32.
    assert (msg.f, msg.t) == (float32(f_alpha), 0.25)
    assert (msg.min_disparity, msg.delta_d) == (0.0, 0.0625)
    # No minimum range: the bound is the grid's length along the axis (no match leaves
    # the grid), and it holds.
    assert msg.max_disparity == 96.0
    assert disparity_pixels(msg).max() <= msg.max_disparity
    rows, cols = np.nonzero(pipeline_of(harness.params_file).maps.valid)
    window = msg.valid_window
    assert (window.x_offset, window.y_offset) == (cols.min(), rows.min())
    assert (window.width, window.height) == (cols.max() - cols.min() + 1,
                                             rows.max() - rows.min() + 1)
    # The values mean something: close to the ray-traced ground truth.
    scene = make_scene('room', 3, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    truth = compute_ground_truth(scene, rig)
    pixels = disparity_pixels(msg)
    valid = (pixels >= 0) & truth.valid
    assert valid.mean() > 0.5
    assert np.abs(pixels[valid] - truth.disparity[valid]).mean() < 1.0
    assert np.all(pixels[~result.valid] == -1.0)


def test_grey_pairs_and_configured_frame_and_min_range(harness_of):
    rig = small_rig()
    harness = harness_of(rig, 'frame_id:=rig_frame', depth={'min_range_m': 1.0})
    image0, image1 = (cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) for image in render(rig, seed=5))
    msg = harness.output(harness.send_pair(image0, image1, encoding='mono8'))
    result = pipeline_of(harness.params_file)(image0, image1)
    np.testing.assert_array_equal(disparity_pixels(msg), expected_image(result))
    assert msg.header.frame_id == 'rig_frame_rect'
    bound = math.asin(0.25 / 1.0) * 96 / math.pi
    assert msg.max_disparity == float32(bound)
    assert disparity_pixels(msg).max() <= bound


def test_optional_outputs(harness_of):
    """Every output of the node's records at once, each in the frame its record names."""
    rig = small_rig('top_bottom')
    topics = {outputs.default_topic(o): o for o in outputs.OUTPUTS.values()}
    switches = sorted({f'{o.switch}:=true' for o in topics.values() if o.switch})
    harness = harness_of(rig, *switches, 'rect_frame_id:=rig_rect', outputs=tuple(topics))
    image0, image1 = render(rig)
    stamp = harness.send_pair(image0, image1)
    got = {topic: harness.output(stamp, topic) for topic in topics}
    result = pipeline_of(harness.params_file)(image0, image1)
    frames = {outputs.RECT: 'rig_rect', outputs.CAM0: 'cam0_optical',
              outputs.RECT1: 'cam1_optical_rect',  # cam1's rectified image: its own
              outputs.SCAN: 'cam0_optical_scan'}  # the scan's, turned to REP-103 axes
    assert {t: m.header.frame_id for t, m in got.items()} == {
        t: frames[o.frame] for t, o in topics.items()}
    assert {t: type(m) for t, m in got.items()} == {t: o.message for t, o in topics.items()}
    assert {o.frame for o in topics.values()} == set(frames)  # points: cam0's frame
    depth = conversions.image_to_numpy(got['depth'])
    assert got['depth'].encoding == '32FC1'
    np.testing.assert_array_equal(depth, result.range_m)  # NaN where invalid, both
    assert np.isnan(depth).sum() > 0 and np.isfinite(depth).mean() > 0.5
    points = conversions.cloud_to_points(got['points']).reshape(96, 96, 3)
    assert (got['points'].height, got['points'].width) == (96, 96)
    np.testing.assert_array_equal(points, points_in_cam0(result.range_m, rig.erp, rig.R_rect0))
    # A point's distance from cam0 is its range.
    finite = np.isfinite(depth)
    np.testing.assert_allclose(np.linalg.norm(points[finite], axis=1), depth[finite], rtol=1e-5)
    for cam, erp in enumerate((result.erp0, result.erp1)):
        msg = got[f'cam{cam}/image_erp']
        assert msg.encoding == 'rgb8'
        np.testing.assert_array_equal(conversions.image_to_numpy(msg), erp)
    plain = got['disparity/image']
    assert (plain.encoding, plain.height, plain.width) == ('32FC1', 96, 96)
    np.testing.assert_array_equal(conversions.image_to_numpy(plain), expected_image(result))
    assert plain.header == got['disparity'].header
    view = conversions.image_to_numpy(got['disparity/colour'])
    assert got['disparity/colour'].encoding == 'bgr8' and view.shape == (96, 96, 3)
    assert np.all(view[~result.valid] == 0)
    # hottest colour at the disparity of a point at twice the baseline (no minimum range)
    hottest = math.asin(0.5) * rig.erp.f_alpha
    scale = np.clip(np.nan_to_num(result.disparity) * 255 / hottest, 0, 255).astype(np.uint8)
    colours = cv2.applyColorMap(scale, cv2.COLORMAP_TURBO)
    np.testing.assert_array_equal(view[result.valid], colours[result.valid])


def test_outputs_switched_on_while_the_node_runs_are_followed(harness_of):
    """Every switchable output, set on through live parameters: the harness follows the
    topics that appear, and the first pair after the change reaches each of them in its
    record's frame, with the pipeline's disparity."""
    from rclpy.parameter import Parameter
    rig = small_rig()
    harness = harness_of(rig)
    switchable = [o for o in outputs.OUTPUTS.values() if o.switch]
    assert switchable and not any(getattr(harness.node._settings, o.switch)
                                  for o in switchable)  # all off at start-up
    results = harness.node.set_parameters_atomically(
        [Parameter(switch, value=True) for switch in sorted({o.switch for o in switchable})])
    assert results.successful, results.reason
    for o in switchable:
        harness.follow(outputs.default_topic(o))
    image0, image1 = render(rig)
    stamp = harness.send_pair(image0, image1)
    result = pipeline_of(harness.params_file)(image0, image1)
    for o in switchable:
        msg = harness.output(stamp, outputs.default_topic(o))
        assert isinstance(msg, o.message)
        assert msg.header.frame_id == {outputs.RECT: 'cam0_optical_rect',
                                       outputs.CAM0: 'cam0_optical',
                                       outputs.RECT1: 'cam1_optical_rect',
                                       outputs.SCAN: 'cam0_optical_scan'}[o.frame], o.key
    plain = harness.output(stamp, 'disparity/image')
    np.testing.assert_array_equal(conversions.image_to_numpy(plain), expected_image(result))


def _camera_info(camera, model='equidistant'):
    info = conversions.camera_to_info(camera)
    info.distortion_model = model
    return info


def _infos_then_pair(harness, true_rig, image0, image1, *, wait):
    """Both cameras' CameraInfo of ``true_rig`` (waiting until the node has counted one
    of each, if ``wait``), then a pair; its disparity."""
    info = _camera_info(true_rig.cam0)
    for cam in (0, 1):
        info.header.stamp = harness.stamp()
        harness.infos[cam].publish(info)
    sent = harness.stamp()
    if wait:  # pairs wait for both CameraInfos
        harness.diagnostic_values(
            stamp_to_ns(sent), until=lambda d: d['disparity_node: cameras'][2].get(
                'CameraInfo received cam1') == '1' and d['disparity_node: cameras'][2].get(
                'CameraInfo received cam0') == '1')
    return harness.output(harness.send_pair(image0, image1))


def _assert_intrinsics_used(harness, msg, true_rig, image0, image1):
    intrinsics = {f'cam{c}.{k}': list(getattr(true_rig.cam0, k)) for c in (0, 1)
                  for k in ('intrinsics', 'distortion')}
    expected = pipeline_of(harness.params_file, **intrinsics)(image0, image1)
    np.testing.assert_array_equal(disparity_pixels(msg), expected_image(expected))


def test_camera_info_replaces_intrinsics_and_rebuilds_only_on_change(harness_of):
    yaml_rig = small_rig()
    true_rig = small_rig(fov_deg=185.0, distortion=(0.01, -0.002, 0.0, 0.0))
    harness = harness_of(yaml_rig, 'use_camera_info:=true')
    image0, image1 = render(true_rig)
    waiting = harness.send_pair(image0, image1)
    harness.diagnostic_values(waiting, until=lambda d: d['disparity_node: input pairs'][2].get(
        'Rejected: no camera_info') == '1')
    for repeat in range(1, 4):  # the same CameraInfo again and again: one rebuild
        msg = _infos_then_pair(harness, true_rig, image0, image1, wait=repeat == 1)
    _assert_intrinsics_used(harness, msg, true_rig, image0, image1)
    assert waiting not in harness.received['disparity']
    harness.infos[1].publish(_camera_info(true_rig.cam0, model='no_such_model'))
    stamp = harness.send_pair(image0, image1)
    harness.output(stamp)
    status = harness.diagnostic_values(stamp, until=lambda d: 'Rejected: camera_info' in
                                       d['disparity_node: input pairs'][2])
    assert status['disparity_node: cameras'][2]['Map rebuilds'] == '1'
    assert status['disparity_node: cameras'][2]['CameraInfo received cam1'] == '4'
    assert status['disparity_node: input pairs'][2]['Rejected: camera_info'] == '1'


def test_camera_info_jittering_in_the_last_digits_rebuilds_nothing(harness_of):
    """A driver that publishes K with noise of 1e-6 px: one rebuild (YAML -> CameraInfo
    intrinsics), not one per message; a real change (0.01 px) rebuilds again."""
    yaml_rig = small_rig()
    true_rig = small_rig(fov_deg=185.0, distortion=(0.01, -0.002, 0.0, 0.0))
    harness = harness_of(yaml_rig, 'use_camera_info:=true')
    image0, image1 = render(true_rig)
    msg = _infos_then_pair(harness, true_rig, image0, image1, wait=True)
    for repeat in range(1, 8):
        info = _camera_info(true_rig.cam0)
        info.k[0] += 1e-6 * repeat
        info.k[2] -= 1e-6 * repeat
        for cam in (0, 1):
            info.header.stamp = harness.stamp()
            harness.infos[cam].publish(info)
        msg = harness.output(harness.send_pair(image0, image1))
    _assert_intrinsics_used(harness, msg, true_rig, image0, image1)
    stamp = stamp_to_ns(msg.header.stamp)
    status = harness.diagnostic_values(stamp, until=lambda d: int(
        d['disparity_node: cameras'][2].get('CameraInfo received cam1', '0')) >= 8)
    assert status['disparity_node: cameras'][2]['Map rebuilds'] == '1'
    moved = _camera_info(true_rig.cam0)
    moved.k[2] += 0.01  # cx by 0.01 px: another calibration
    for cam in (0, 1):
        moved.header.stamp = harness.stamp()
        harness.infos[cam].publish(moved)
    time.sleep(0.3)
    stamp = harness.send_pair(image0, image1)
    harness.output(stamp)
    status = harness.diagnostic_values(stamp, until=lambda d: d['disparity_node: cameras'][2]
                                       ['Map rebuilds'] == '2')
    assert status['disparity_node: cameras'][2]['Map rebuilds'] == '2'


@pytest.mark.parametrize('garble, reason', [
    (lambda info: info.k.__setitem__(0, 1e12), 'fx = 1e+12 px is no focal length'),
    (lambda info: info.k.__setitem__(2, -1e9), 'principal point'),
    (lambda info: info.d.__setitem__(0, 1e6), 'no pixel of the ERP grid is seen by both'),
])
def test_camera_info_no_lens_can_have_is_refused_and_the_yaml_rig_stays(harness_of, capfd,
                                                                        garble, reason):
    rig = small_rig()
    harness = harness_of(rig, 'use_camera_info:=true')
    image0, image1 = render(rig)
    msg = _infos_then_pair(harness, rig, image0, image1, wait=True)  # the YAML's own values
    bad = _camera_info(rig.cam0)
    garble(bad)
    bad.header.stamp = harness.stamp()
    harness.infos[0].publish(bad)
    stamp = harness.send_pair(image0, image1)
    msg = harness.output(stamp)
    _assert_intrinsics_used(harness, msg, rig, image0, image1)
    status = harness.diagnostic_values(stamp, until=lambda d: 'Rejected: camera_info' in
                                       d['disparity_node: input pairs'][2])
    assert status['disparity_node: cameras'][2]['Map rebuilds'] == '0'
    logged = capfd.readouterr().err  # the node's log lines (rcutils writes to stderr)
    assert reason in logged, logged


def test_camera_info_from_sim_node_drives_the_node_without_a_rebuild(harness_of):
    """sim_node's CameraInfo holds the YAML's intrinsics: the node takes it, pairs flow,
    and no map is rebuilt."""
    harness = harness_of(small_rig('top_bottom'), 'use_camera_info:=true')
    sim = SimHarness(f'rig_params_file:={harness.params_file}', 'rate_hz:=10.0')
    try:
        wait_until(lambda: len(harness.received['disparity']) >= 2, what='2 disparities')
        # /diagnostics also carries sim_node's own arrays: wait for the node's
        status = harness.diagnostic_values(0, until=lambda d: 'disparity_node: cameras' in d
                                           and int(d['disparity_node: cameras'][2].get(
                                               'CameraInfo received cam1', '0')) >= 2)
    finally:
        sim.close()
    cameras = status['disparity_node: cameras'][2]
    assert cameras['Map rebuilds'] == '0' and int(cameras['CameraInfo received cam0']) >= 2
    assert 'Rejected: camera_info' not in status['disparity_node: input pairs'][2]


def test_image_bit_depth_reaches_the_conversion(harness_of):
    """A 12-bit camera in mono16 with image_bit_depth 12: the top 8 of its 12 bits."""
    rig = small_rig()
    harness = harness_of(rig, 'image_bit_depth:=12')
    grey = [cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) for im in render(rig)]
    raw = [(g.astype(np.uint16) << 4) | 0x7 for g in grey]
    msg = harness.output(harness.send_pair(*raw, encoding='mono16'))
    np.testing.assert_array_equal(disparity_pixels(msg),
                                  expected_image(pipeline_of(harness.params_file)(*grey)))


def test_approximate_sync_pairs_close_stamps(harness_of):
    rig = small_rig()
    harness = harness_of(rig, 'approximate_sync:=true', 'sync_tolerance_s:=0.02')
    image0, image1 = render(rig)
    expected = expected_image(pipeline_of(harness.params_file)(image0, image1))
    stamps = []
    for k in range(3):
        stamp0 = harness.stamp(0.1 * k)
        harness.send(0, harness.image_message(image0, stamp=stamp0))
        harness.send(1, harness.image_message(image1, stamp=harness.stamp(0.1 * k + 0.005)))
        stamps.append(stamp_to_ns(stamp0))
        # A pair leaves the sync when the earlier camera's next message shows that no
        # closer partner can come: after group k, pair k - 1 (waited for one by one, so
        # that the latest-wins slot never replaces one).
        if k:
            np.testing.assert_array_equal(disparity_pixels(harness.output(stamps[k - 1])),
                                          expected)
    assert stamps[2] not in harness.received['disparity']


def _output_status(harness, after):
    return harness.diagnostic_values(after, until=lambda d: d['disparity_node: disparity output']
                                     [2]['Events since startup'] == '6')


@pytest.mark.parametrize('misalignment, level', [((0.0, 0.0, 0.0), 0), ((2.0, 0.0, 0.0), 1)])
def test_diagnostics_and_warn_on_a_rotated_camera(harness_of, misalignment, level):
    """cam1 turned 2 degrees about the baseline from its calibration: WARN (level 1)."""
    calibrated = small_rig()
    harness = harness_of(calibrated, 'max_orthogonal_px:=0.5', 'hardware_id:=test_rig')
    image0, image1 = render(small_rig(misalignment_deg=misalignment))
    for _ in range(6):
        stamp = harness.send_pair(image0, image1)
        harness.output(stamp)
    status = _output_status(harness, stamp)
    pairs, output, cameras = (status[f'disparity_node: {name}']
                              for name in ('input pairs', 'disparity output', 'cameras'))
    assert output[0] == level and ('Orthogonal residual' in output[1]) == bool(level)
    values = output[2]
    residual = float(values['Orthogonal residual p50 (px)'])
    assert residual > 0.8 if level else residual < 0.3
    for stage in ('convert', 'rectify', 'search', 'flow', 'eacs', 'confidence', 'range',
                  'publish'):
        assert 0.0 <= float(values[f'Stage {stage} mean (s)']) < 1.0
    # the last frame's pixels: valid, and what each rule rejected, shares of the grid
    shares = {k: float(v) for k, v in values.items() if k.startswith('Pixels')}
    assert 0 < shares['Pixels valid (%)'] < 100
    for rule in ('occluded', 'ambiguous', 'disagrees', 'speckles', 'low_confidence'):
        assert 0 <= shares[f'Pixels rejected: {rule} (%)'] < 100
    assert shares['Pixels rejected: occluded (%)'] > 0
    assert sum(shares.values()) <= 100 + 1e-6
    assert 0.0 < float(values['Latency p95 (s)']) < 2.0
    assert float(values['Actual frequency (Hz)']) > 0.5
    assert (values['Device'], values['Backend'], values['Pairs replaced unprocessed']) == \
        ('cpu', 'dis', '0')
    assert pairs[0] == 0 and pairs[2]['Pairs matched'] == '6'
    assert 0.0 <= float(pairs[2]['Latest timestamp delay:']) < 2.0
    assert cameras[2]['Received cam0'] == cameras[2]['Received cam1'] == '6'
    assert {s for s in status} == {f'disparity_node: {n}' for n in
                                   ('input pairs', 'disparity output', 'cameras')}
    array = harness.diagnostics[-1]
    assert {s.hardware_id for s in array.status} == {'test_rig'}


def test_a_search_range_longer_than_the_erp_rows_stops_start_up(tmp_path):
    path = write_small_params(tmp_path / 'params.yaml', small_rig(),
                              flow={'backend': 'sgbm', 'sgbm': {'num_disparities': 112}})
    with pytest.raises(ValueError, match=r"erp.width x erp.height: .* is too small for flow "
                                         r"backend 'sgbm' as set \(sgbm along "
                                         'axis 0 needs images of at least 115 pixels'):
        Harness(path)


class FailingPipeline:
    """The node's own pipeline, except that every frame fails as an exhausted device
    would: what the node must count and report, and survive."""

    def __init__(self, pipeline):
        self._pipeline = pipeline

    def __getattr__(self, name):
        return getattr(self._pipeline, name)

    def __call__(self, image0, image1):
        raise RuntimeError('out of memory')


def test_a_failing_pipeline_is_counted_not_fatal(harness_of):
    import dataclasses
    harness = harness_of(small_rig(), 'stale_s:=1.0')
    working = harness.node._state
    harness.node._state = dataclasses.replace(working, pipeline=FailingPipeline(working.pipeline))
    images = render(small_rig())
    for count in ('1', '2', '3'):  # one at a time: none is replaced in the slot
        stamp = harness.send_pair(*images)
        found = harness.diagnostic_values(stamp, until=lambda d: d['disparity_node: input pairs'][
            2].get('Rejected: pipeline error') == count)
    assert found['disparity_node: disparity output'][2]['Events since startup'] == '0'
    assert not harness.received['disparity']
    # pairs keep coming, nothing goes out: the output status turns ERROR after stale_s
    def output_status():
        for array in reversed(list(harness.diagnostics)):
            for status in array.status:
                if status.name == 'disparity_node: disparity output':
                    return ord(status.level), status.message
        return None, ''
    deadline = time.monotonic() + 10.0
    while output_status()[0] != 2 and time.monotonic() < deadline:
        harness.send_pair(*images)
        time.sleep(0.2)
    level, message = output_status()
    assert level == 2, message
    assert message.startswith('Pairs arrive but no disparity for ')
    assert 'most rejected: pipeline error' in message
    harness.node._state = working  # and the node goes on with a working pipeline
    msg = harness.output(harness.send_pair(*images))
    expected = pipeline_of(harness.params_file)(*images)
    np.testing.assert_array_equal(disparity_pixels(msg), expected_image(expected))


def test_worker_process_gives_the_same_outputs_and_survives_bad_input(harness_of):
    """worker_process: the pipeline in a child process; every output as the pipeline's,
    a failing frame counted, a camera_info rebuild done in the child."""
    rig = small_rig('top_bottom')
    topics = ('disparity', 'depth', 'cam0/image_erp', 'cam1/image_erp')
    harness = harness_of(rig, 'worker_process:=true', 'publish_depth:=true',
                         'publish_erp:=true', outputs=topics)
    child = harness.node._state.pipeline
    assert child.pid not in (None, os.getpid())
    image0, image1 = render(rig)
    stamp = harness.send_pair(image0, image1)
    got = {topic: harness.output(stamp, topic) for topic in topics}
    result = pipeline_of(harness.params_file)(image0, image1)
    np.testing.assert_array_equal(disparity_pixels(got['disparity']), expected_image(result))
    np.testing.assert_array_equal(conversions.image_to_numpy(got['depth']), result.range_m)
    for cam, erp in enumerate((result.erp0, result.erp1)):
        np.testing.assert_array_equal(conversions.image_to_numpy(got[f'cam{cam}/image_erp']),
                                      erp)
    # The child dies under a frame: that frame is a counted pipeline error, the next one
    # is computed by a new child.
    os.kill(child.pid, signal.SIGKILL)
    lost = harness.send_pair(image0, image1)
    harness.diagnostic_values(lost, until=lambda d: d['disparity_node: input pairs'][2].get(
        'Rejected: pipeline error') == '1')
    again = harness.output(harness.send_pair(image0, image1))
    np.testing.assert_array_equal(disparity_pixels(again), expected_image(result))
    assert lost not in harness.received['disparity']


def test_worker_process_rebuilds_from_camera_info_in_the_child(harness_of):
    yaml_rig = small_rig()
    true_rig = small_rig(fov_deg=185.0, distortion=(0.01, -0.002, 0.0, 0.0))
    harness = harness_of(yaml_rig, 'use_camera_info:=true', 'worker_process:=true')
    image0, image1 = render(true_rig)
    msg = _infos_then_pair(harness, true_rig, image0, image1, wait=True)
    _assert_intrinsics_used(harness, msg, true_rig, image0, image1)
    status = harness.diagnostic_values(stamp_to_ns(msg.header.stamp))
    assert status['disparity_node: cameras'][2]['Map rebuilds'] == '1'



def test_camera_info_arriving_during_a_failed_rebuild_is_not_lost(harness_of, monkeypatch):
    """The worker's rebuild for CameraInfo A fails; meanwhile CameraInfo B (another image
    size) arrives. The node must keep taking B's images and build B's rig next, not fall
    back to the YAML sizes and refuse B's images forever."""
    from sphstereo_ros.ros import disparity_node
    harness = harness_of(small_rig(), 'use_camera_info:=true')
    node = harness.node
    rig_a = small_rig(fov_deg=185.0)
    rig_b = make_rig(fisheye_size=176, erp_size=(96, 96))
    real_rebuild = disparity_node.rebuilt_pipeline

    def rebuild_while_b_arrives(*args, **kwargs):
        for cam in (0, 1):  # the executor delivers B while the worker rebuilds for A
            node._on_info(_camera_info(rig_b.cam0), cam)
        raise ValueError('the rig of CameraInfo A is refused')
    monkeypatch.setattr(disparity_node, 'rebuilt_pipeline', rebuild_while_b_arrives)
    for cam in (0, 1):
        node._on_info(_camera_info(rig_a.cam0), cam)
    state = node._current_state()  # what the worker does before its next pair
    assert state.pipeline.rig.cam0.width == 160  # the YAML rig stays in use
    assert node._sizes == [(176, 176), (176, 176)]
    monkeypatch.setattr(disparity_node, 'rebuilt_pipeline', real_rebuild)
    image0, image1 = render(rig_b)
    msg = harness.output(harness.send_pair(image0, image1))
    intrinsics = {f'cam{c}.{k}': getattr(rig_b.cam0, k) for c in (0, 1)
                  for k in ('width', 'height', 'intrinsics', 'distortion')}
    expected = pipeline_of(harness.params_file, **intrinsics)(image0, image1)
    np.testing.assert_array_equal(disparity_pixels(msg), expected_image(expected))


def test_simulated_time_starting_late_and_going_back(harness_of):
    """use_sim_time: /clock starts after the node (at a bag's epoch) and later jumps
    back (the bag played again). Silence is counted from when the clock ran, never
    from time 0 and never negative."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    rig = small_rig()
    harness = harness_of(rig, 'use_sim_time:=true', 'stale_s:=2.0')
    clock = harness.tester.create_publisher(Clock, '/clock', 10)
    images = render(rig)
    epoch = 1_700_000_000.0

    def play(start_s, seconds, pairs):
        """Clock ticks of 0.1 s from start_s (and a pair every 0.2 s if ``pairs``)."""
        for k in range(int(round(seconds * 10))):
            t = start_s + 0.1 * k
            stamp = Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)) % 10**9)
            clock.publish(Clock(clock=stamp))
            if pairs and k % 2 == 0:
                harness.send_pair(*images, stamp=stamp)
            time.sleep(0.03)

    def statuses_between(low_s, high_s):
        """{name: (level, message, values)} of the last array stamped in [low, high)."""
        for array in reversed(list(harness.diagnostics)):
            t = array.header.stamp.sec + array.header.stamp.nanosec * 1e-9
            if low_s <= t < high_s:
                return {st.name: (ord(st.level), st.message,
                                  {kv.key: kv.value for kv in st.values})
                        for st in array.status}
        raise AssertionError(f'no diagnostics stamped in [{low_s}, {high_s})')

    play(epoch, 1.6, pairs=False)  # the clock runs, no camera yet
    first = statuses_between(epoch, epoch + 1.6)
    level, message, values = first['disparity_node: input pairs']
    assert level == 0 and float(values['Time since last pair (s)']) < 2.0, message
    assert first['disparity_node: cameras'][0] == 0, first['disparity_node: cameras'][1]
    play(epoch + 1.6, 2.4, pairs=True)
    play(epoch - 100.0, 1.6, pairs=False)  # the bag again, its cameras a moment later
    level, message, values = statuses_between(epoch - 100.0, epoch - 98.0)[
        'disparity_node: input pairs']
    assert level == 0 and 0.0 <= float(values['Time since last pair (s)']) < 2.0, values
    play(epoch - 98.4, 1.0, pairs=True)
    before = stamp_to_ns(Time(sec=int(epoch) - 50))
    wait_until(lambda: any(stamp < before for stamp in list(harness.received['disparity'])),
               15.0, 'a disparity of the bag played again')
