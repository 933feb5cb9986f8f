"""What a robot stack reads from disparity_node, read the way ROS consumers read it:
frames and the rect transform, range and points against the ray-traced ground truth,
the range limits at the baseline's poles, max_disparity and valid_window, compressed
input, and the names that tell two rigs apart."""
import math

import numpy as np
import pytest
from numpy import float32
from rclpy.parameter import Parameter

from sphstereo_ros.geometry.rig import make_rig, static_transform_command
from sphstereo_ros.ros import conversions
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.scenes import make_scene
from test_image_codec import declaring
from test_node_support import (Harness, disparity_pixels, expected_image, pipeline_of,
                               render, small_rig, wait_until, write_small_params)

ANY_NAMESPACE = '/**/disparity_node'


def tilted_rig(orientation='left_right', **kwargs):
    """A small rig whose baseline leaves cam0's x (or y) axis by 6 degrees: the rect frame
    is not cam0's."""
    return make_rig(orientation=orientation, fisheye_size=160, erp_size=(96, 96),
                    baseline_tilt_deg=6.0, **kwargs)


def truth_of(rig, seed=3):
    scene = make_scene('room', seed, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    return compute_ground_truth(scene, rig)


def rotation_of(q) -> np.ndarray:
    """The rotation matrix of a geometry_msgs quaternion (the consumer's side)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.fixture()
def harness_of(tmp_path):
    made = []

    def make(rig, *overrides, outputs=('disparity',), namespace=None, **extra):
        path = write_small_params(tmp_path / f'params{len(made)}.yaml', rig, ANY_NAMESPACE,
                                  **extra)
        made.append(Harness(path, *overrides, outputs=outputs, namespace=namespace))
        return made[-1]
    yield make
    for harness in made:
        harness.close()


def test_range_points_and_the_rect_frame_as_a_consumer_reads_them(harness_of, capfd):
    rig = tilted_rig()
    assert math.degrees(math.acos((np.trace(rig.R_rect0) - 1) / 2)) > 5  # a real turn
    topics = ('disparity', 'range', 'points')
    harness = harness_of(rig, 'publish_range:=true', 'publish_points:=true', outputs=topics)
    stamp = harness.send_pair(*render(rig))
    got = {topic: harness.output(stamp, topic) for topic in topics}
    # the node says how to put the rect frame on /tf_static, once the frame ids are known
    logged = [line for line in capfd.readouterr().err.splitlines()
              if 'static_transform_publisher' in line]
    assert len(logged) == 1 and logged[0].endswith(
        static_transform_command(rig, 'cam0_optical', 'cam0_optical_rect')), logged
    # frames: the ERP outputs in the rect frame, the points in cam0's
    assert got['disparity'].header.frame_id == got['range'].header.frame_id == \
        'cam0_optical_rect'
    assert got['points'].header.frame_id == 'cam0_optical'
    wait_until(lambda: harness.transforms, what='the rect transform')
    transform = harness.transforms[-1]
    assert (transform.header.frame_id, transform.child_frame_id) == ('cam0_optical',
                                                                     'cam0_optical_rect')
    offset = transform.transform.translation
    assert (offset.x, offset.y, offset.z) == (0.0, 0.0, 0.0)
    # the rect frame's rays, turned by the published rotation, are the rays of the points
    range_m = conversions.image_to_numpy(got['range'])
    rays = rig.erp.rays_in_rect() @ rotation_of(transform.transform.rotation).T
    points = conversions.cloud_to_points(got['points']).reshape(96, 96, 3)
    finite = np.isfinite(range_m)
    assert finite.mean() > 0.5
    np.testing.assert_allclose(points[finite], range_m[finite][:, None] * rays[finite],
                               atol=1e-4)
    assert np.isnan(points[~finite]).all()
    # and both against the ray-traced ground truth in cam0's frame
    # (within 60 degrees of the plane orthogonal to the baseline: towards its poles a
    # range is ill-conditioned for any matcher, docs/node.md "Reading the outputs")
    truth = truth_of(rig)
    alpha0, _ = rig.erp.angle_maps()
    good = finite & truth.valid & np.isfinite(truth.range) & (np.abs(alpha0) < math.radians(60))
    assert good.sum() > 0.5 * (truth.valid & (np.abs(alpha0) < math.radians(60))).sum()
    relative = (range_m[good] - truth.range[good]) / truth.range[good]
    assert np.median(np.abs(relative)) < 0.08 and abs(np.median(relative)) < 0.02
    cam0_rays = rig.erp.rays_in_rect() @ rig.R_rect0  # the rig's own cam0 rays
    np.testing.assert_allclose(points[good], range_m[good][:, None] * cam0_rays[good],
                               atol=1e-4)
    truth_points = truth.range[..., None] * cam0_rays
    distance = np.linalg.norm(points[good] - truth_points[good], axis=1)
    assert np.median(distance / truth.range[good]) < 0.08


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_no_published_range_or_point_closer_than_the_minimum_at_the_poles(harness_of,
                                                                          orientation):
    rig = tilted_rig(orientation)
    topics = ('disparity', 'range', 'points')
    harness = harness_of(rig, 'publish_range:=true', 'publish_points:=true', outputs=topics,
                         depth={'min_range_m': 1.0, 'max_range_m': 4.0})
    image0, image1 = render(rig)
    stamp = harness.send_pair(image0, image1)
    got = {topic: harness.output(stamp, topic) for topic in topics}
    range_m = conversions.image_to_numpy(got['range'])
    with np.errstate(invalid='ignore'):
        assert not np.any(range_m < 1.0) and not np.any(range_m > 4.0)
    norms = np.linalg.norm(conversions.cloud_to_points(got['points']), axis=1)
    assert np.nanmin(norms) >= 1.0 - 1e-5 and np.nanmax(norms) <= 4.0 + 1e-5
    # the poles: the columns (rows) at the ends of the baseline axis are where the
    # grid-wide disparity bound let points about one baseline from cam0 through
    axis = rig.erp.disparity_axis
    free = pipeline_of(harness.params_file, **{'depth.min_range_m': 0.0,
                                               'depth.max_range_m': 0.0})(image0, image1)
    ends = np.zeros(range_m.shape, bool)
    if axis == 0:
        ends[:, :8] = ends[:, -8:] = True
    else:
        ends[:8] = ends[-8:] = True
    with np.errstate(invalid='ignore'):
        assert np.sum(ends & (free.range_m < 1.0)) > 20  # what the limit removes there
    # max_disparity: the largest disparity any pixel can have with those limits
    assert got['disparity'].max_disparity == float32(math.asin(0.25 / 1.0) * rig.erp.f_alpha)
    assert disparity_pixels(got['disparity']).max() <= got['disparity'].max_disparity


def test_valid_window_is_the_box_that_both_cameras_see(harness_of):
    rig = make_rig(fisheye_size=160, erp_size=(96, 96), fov_deg=150.0)
    harness = harness_of(rig)
    msg = harness.output(harness.send_pair(*render(rig)))
    valid = pipeline_of(harness.params_file).maps.valid
    assert not valid.all()
    rows, cols = np.nonzero(valid)
    window = msg.valid_window
    assert (window.x_offset, window.y_offset, window.width, window.height) == (
        cols.min(), rows.min(), cols.max() - cols.min() + 1, rows.max() - rows.min() + 1)
    assert window.width * window.height < 96 * 96


def _compressed(harness, image, codec, cam, stamp, quality=95):
    msg = conversions.numpy_to_compressed(image, codec, quality=quality)
    msg.header.stamp, msg.header.frame_id = stamp, f'cam{cam}_optical'
    return msg


def _send_compressed(harness, images, codec, **kwargs):
    stamp = harness.stamp()
    for cam, image in enumerate(images):
        harness.compressed[cam].publish(_compressed(harness, image, codec, cam, stamp,
                                                    **kwargs))
    return harness.output(stamp_ns(stamp))


def stamp_ns(stamp):
    return stamp.sec * 10 ** 9 + stamp.nanosec


def test_compressed_pairs_give_the_raw_pair_s_disparity(harness_of):
    rig = tilted_rig()
    harness = harness_of(rig, 'image_transport:=compressed')
    images = render(rig)
    expected = expected_image(pipeline_of(harness.params_file)(*images))
    png = disparity_pixels(_send_compressed(harness, images, 'png'))
    np.testing.assert_array_equal(png, expected)  # lossless: bit for bit
    jpeg = disparity_pixels(_send_compressed(harness, images, 'jpeg', quality=95))
    both = (jpeg >= 0) & (expected >= 0)
    assert both.sum() > 0.9 * (expected >= 0).sum()
    assert np.median(np.abs(jpeg[both] - expected[both])) < 0.1  # the codec's error
    assert harness.received['disparity']  # and nothing on the raw topics was needed


@pytest.mark.parametrize('spoil, reason', [
    (lambda m: setattr(m, 'data', bytes(m.data)[: len(m.data) // 2]), 'data'),  # cut off
    (lambda m: setattr(m, 'format', 'rgb8; tiff compressed rgb8'), 'format'),
    (lambda m: setattr(m, 'data', bytes(m.data)[:2] + bytes(len(m.data) - 4)
                       + bytes(m.data)[-2:]), 'data'),  # JPEG markers, nothing decodable
    (lambda m: setattr(m, 'data', bytes(m.data)[: len(m.data) // 2] + b'\xff\xd9'),
     'data'),  # cut in the middle, its end marker kept: once decoded as if whole
    (lambda m: setattr(m, 'data', declaring(bytes(m.data), 30000, 30000)), 'size'),  # a bomb
    (lambda m: setattr(m, 'data', declaring(bytes(m.data), 3000, 3000)), 'size'),
])
def test_bad_compressed_data_is_a_counted_drop(harness_of, capfd, spoil, reason):
    """Each a counted drop under its reason, found from the header where the size is
    wrong (a 30000 x 30000 JPEG of a few kB once took 5 GB and 24 s to decode), and no
    codec line on stderr but the node's own throttled log line."""
    rig = tilted_rig()
    harness = harness_of(rig, 'image_transport:=compressed')
    images = render(rig)
    _send_compressed(harness, images, 'jpeg')  # a good pair first
    bad = _compressed(harness, images[0], 'jpeg', 0, harness.stamp())
    spoil(bad)
    harness.compressed[0].publish(bad)
    after = stamp_ns(_send_compressed(harness, images, 'jpeg').header.stamp)
    found = harness.diagnostic_values(after, until=lambda d: int(
        d['disparity_node: input pairs'][2].get(f'Rejected: {reason}', 0)) >= 1)
    assert int(found['disparity_node: input pairs'][2][f'Rejected: {reason}']) == 1
    codec_lines = [line for line in capfd.readouterr().err.splitlines()
                   if 'JPEG' in line or 'libpng' in line]
    assert all('dropped (' in line for line in codec_lines), codec_lines


def test_two_rigs_have_status_names_and_hardware_ids_of_their_own(harness_of):
    rig = tilted_rig()
    harness = harness_of(rig, namespace='/front')
    after = harness.output(harness.send_pair(*render(rig)))
    found = harness.diagnostic_values(stamp_ns(after.header.stamp))
    assert set(found) == {f'front/disparity_node: {n}' for n in ('input pairs',
                                                                 'disparity output', 'cameras')}
    arrays = [a for a in harness.diagnostics if a.status and
              a.status[0].name.startswith('front/')]
    assert {s.hardware_id for s in arrays[-1].status} == {'/front/disparity_node'}


def test_pairs_replaced_is_information_and_a_low_rate_the_warning(harness_of, capfd):
    rig = tilted_rig()
    harness = harness_of(rig, 'expected_rate_hz:=500.0', namespace='/logs')
    images = render(rig)
    capfd.readouterr()
    stamps = [harness.send_pair(*images) for _ in range(30)]  # faster than DIS
    harness.output(stamps[-1], timeout_s=20.0)
    lines = []

    def warned():
        lines.extend(capfd.readouterr().err.splitlines())
        return any('below expected_rate_hz' in line for line in lines)
    wait_until(warned, timeout_s=10.0, what='the rate warning')  # after one 5 s window
    replaced = [line for line in lines if 'newest wins' in line]
    assert replaced and all(line.startswith('[INFO]') for line in replaced), lines
    low = [line for line in lines if 'below expected_rate_hz 500.00 Hz' in line]
    assert len(low) == 1 and low[0].startswith('[WARN]'), lines


def test_publish_depth_is_the_range_image_under_its_old_name_with_a_warning(harness_of,
                                                                            capfd):
    rig = tilted_rig()
    harness = harness_of(rig, 'publish_depth:=true', 'publish_range:=true',
                         outputs=('disparity', 'depth', 'range'))
    warned = [line for line in capfd.readouterr().err.splitlines()
              if 'publish_depth is deprecated' in line]
    assert len(warned) == 1 and warned[0].startswith('[WARN]'), warned
    stamp = harness.send_pair(*render(rig))
    depth, range_ = harness.output(stamp, 'depth'), harness.output(stamp, 'range')
    assert depth.header == range_.header and bytes(depth.data) == bytes(range_.data)


def test_online_calibration_corrects_a_turned_rig_without_losing_a_frame(harness_of):
    """cam1's rotation in the parameter file is 0.9 degrees off: with calibration.online the
    node fits the turn from its own results, swaps in the corrected maps between two
    frames, and the disparity comes close to the ground truth."""
    from sphstereo_ros.calibration.rotation import turn_cam1
    truth = make_rig(fisheye_size=200, erp_size=(128, 128))
    believed = turn_cam1(truth, [0.5, -0.6, 0.4])
    harness = harness_of(believed, 'calibration.online:=true', namespace='/calib')
    images = render(truth)
    gt = truth_of(truth).disparity
    status = 'calib/disparity_node: calibration'

    def error(msg):
        pixels = disparity_pixels(msg)
        both = (pixels >= 0) & np.isfinite(gt)
        return float(np.abs(pixels[both] - gt[both]).mean())
    errors, stamps = [], []
    for _ in range(14):  # one pair at a time: each must come out
        stamps.append(harness.send_pair(*images))
        errors.append(error(harness.output(stamps[-1])))
    found = harness.diagnostic_values(stamps[-1], until=lambda d: int(
        d[status][2]['Corrections applied']) >= 1)
    level, message, values = found[status]
    # WARN: the correction is beyond calibration.warn_deg (0.2 degrees by default)
    assert level == 1 and message.startswith("cam1's rotation corrected by 0.") and \
        'more than calibration.warn_deg 0.2' in message, message
    applied = np.array([float(values[f'Correction {a} (deg)']) for a in 'xyz'])
    np.testing.assert_allclose(applied, [-0.5, 0.6, -0.4], atol=0.1)
    assert all(stamp in harness.received['disparity'] for stamp in stamps)  # none lost
    # against the ground truth: from well off to what the true rig gives
    from sphstereo_ros.disparity.flow.base import make_backend
    from sphstereo_ros.disparity.pipeline import StereoPipeline
    reference = StereoPipeline(rig=truth, backend=make_backend('dis'))(*images)
    pixels = expected_image(reference)
    both = (pixels >= 0) & np.isfinite(gt)
    reference_error = float(np.abs(pixels[both] - gt[both]).mean())
    assert errors[0] > 1.5 * reference_error, (errors, reference_error)
    assert errors[-1] < 1.15 * reference_error, (errors, reference_error)


def test_the_confidence_output_and_a_live_threshold(harness_of):
    """``confidence`` carries the pipeline's confidence bit for bit with the header of
    ``disparity`` (NaN where it is invalid); ``eacs.confidence_threshold`` set live
    changes which pixels ``disparity`` keeps from the next frame on, as the pipeline
    with that threshold does."""
    rig = small_rig()
    harness = harness_of(rig, 'publish_confidence:=true', outputs=('disparity', 'confidence'))
    image0, image1 = render(rig)
    stamp = harness.send_pair(image0, image1)
    disparity, confidence = (harness.output(stamp, topic) for topic in ('disparity',
                                                                         'confidence'))
    assert confidence.header == disparity.header and confidence.encoding == '32FC1'
    result = pipeline_of(harness.params_file)(image0, image1)
    got = conversions.image_to_numpy(confidence)
    np.testing.assert_array_equal(got, result.confidence)
    pixels = disparity_pixels(disparity)
    assert np.array_equal(np.isfinite(got), pixels >= 0) and (pixels >= 0).any()
    assert np.nanmin(got) >= 0.3  # the default threshold
    result = harness.node.set_parameters([Parameter('eacs.confidence_threshold',
                                                    Parameter.Type.DOUBLE, 0.0)])[0]
    assert result.successful, result.reason
    wait_until(lambda: harness.node._state.pipeline.eacs.confidence_threshold == 0.0,
               what='the new threshold in use')
    stamp = harness.send_pair(image0, image1)
    dense = disparity_pixels(harness.output(stamp))
    expected = pipeline_of(harness.params_file, **{'eacs.confidence_threshold': 0.0})(
        image0, image1)
    np.testing.assert_array_equal(dense, expected_image(expected))
    assert (dense >= 0).sum() > (pixels >= 0).sum()
