"""What pinhole-only and 2-D consumers read from disparity_node, read the way they read it:
the depth views reprojected as depth_image_proc does, the scan against the node's own
points, and the lighter, coloured cloud against the full one (docs/node.md, "Depth
views", "Laser scan", "Point cloud")."""
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter

from sphstereo_ros.params import ConfigError
from sphstereo_ros.ros import conversions
from test_node_outputs import ANY_NAMESPACE, rotation_of, tilted_rig
from test_node_support import Harness, render, wait_until, write_small_params

VIEWS = {'names': ['front', 'side'],
         'front': {'yaw_deg': 20.0, 'pitch_deg': -10.0, 'fov_deg': 90.0, 'width': 48,
                   'height': 40},
         'side': {'yaw_deg': -35.0, 'axes': 'rect', 'fov_deg': 70.0, 'width': 40,
                  'height': 40, 'encoding': '16UC1', 'image': True}}


@pytest.fixture()
def harness_of(tmp_path):
    made = []

    def make(rig, *overrides, outputs=('disparity',), **extra):
        path = write_small_params(tmp_path / f'params{len(made)}.yaml', rig, ANY_NAMESPACE,
                                  **extra)
        made.append(Harness(path, *overrides, outputs=outputs))
        return made[-1]
    yield make
    for harness in made:
        harness.close()


def depth_of(msg) -> np.ndarray:
    """A depth image in metres as depth_image_proc reads it: 32FC1 as is, 16UC1 in mm with
    0 for no reading."""
    pixels = conversions.image_to_numpy(msg).astype(np.float64)
    if msg.encoding == '16UC1':
        return np.where(pixels == 0, np.nan, pixels / 1000.0)
    assert msg.encoding == '32FC1'
    return pixels


def reprojected(depth: np.ndarray, info) -> np.ndarray:
    """depth_image_proc's point_cloud_xyz: X = (u - cx) Z / fx, Y = (v - cy) Z / fy."""
    k = np.asarray(info.k).reshape(3, 3)
    v, u = np.mgrid[0:depth.shape[0], 0:depth.shape[1]]
    return np.stack([(u - k[0, 2]) * depth / k[0, 0], (v - k[1, 2]) * depth / k[1, 1], depth],
                    axis=-1)


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_views_reprojected_as_depth_image_proc_does_land_on_the_nodes_points(
        harness_of, orientation, capfd):
    rig = tilted_rig(orientation)
    topics = ('points', *(f'views/{n}/{w}' for n in VIEWS['names']
                          for w in ('depth', 'camera_info')), 'views/side/image')
    harness = harness_of(rig, 'publish_points:=true', outputs=topics, views=VIEWS)
    transforms = {n: harness.latched(f'views/{n}/transform') for n in VIEWS['names']}
    stamp = harness.send_pair(*render(rig))
    cloud = conversions.cloud_to_points(harness.output(stamp, 'points'))
    cloud = cloud[np.isfinite(cloud[:, 0])]
    directions = cloud / np.linalg.norm(cloud, axis=1, keepdims=True)
    # a view's depth is the range of an ERP pixel whose centre lies within half a pixel
    # diagonal of the view pixel's ray (nearest sampling: no depth is interpolated)
    pitch = math.pi / rig.erp.width
    bound = 0.5 * math.hypot(pitch, math.pi / rig.erp.height) + 1e-6
    for name in VIEWS['names']:
        depth_msg = harness.output(stamp, f'views/{name}/depth')
        info = harness.output(stamp, f'views/{name}/camera_info')
        spec = VIEWS[name]
        assert (depth_msg.width, depth_msg.height) == (info.width, info.height) == \
            (spec['width'], spec['height'])
        assert depth_msg.encoding == spec.get('encoding', '32FC1')
        assert info.distortion_model == 'plumb_bob' and not any(info.d)
        assert info.header.frame_id == depth_msg.header.frame_id == f'cam0_optical_view_{name}'
        assert np.allclose(np.asarray(info.p).reshape(3, 4)[:, :3], np.asarray(info.k).reshape(3, 3))
        wait_until(lambda: transforms[name], what=f'views/{name}/transform')
        transform = transforms[name][-1]
        assert transform.header.frame_id == 'cam0_optical'
        assert transform.child_frame_id == depth_msg.header.frame_id
        depth = depth_of(depth_msg)
        valid = np.isfinite(depth)
        assert valid.mean() > 0.3, name
        points = reprojected(depth, info)[valid] @ rotation_of(transform.transform.rotation).T
        lengths = np.linalg.norm(points, axis=1)
        for point, length in zip(points, lengths):
            near = directions @ (point / length) >= math.cos(bound)
            assert near.any()
            assert np.abs(np.linalg.norm(cloud[near], axis=1) - length).min() < 1e-3
    image = harness.output(stamp, 'views/side/image')
    assert (image.width, image.height, image.encoding) == (40, 40, 'rgb8')
    # each view's static_transform_publisher line, with the rotation it publishes
    logged = [line for line in capfd.readouterr().err.splitlines()
              if 'static_transform_publisher' in line and '_view_' in line]
    assert len(logged) == 2, logged
    q = transforms['front'][-1].transform.rotation
    assert f'--qy {q.y:.9f} ' in logged[0] and \
        logged[0].endswith('--frame-id cam0_optical --child-frame-id cam0_optical_view_front')


def test_a_view_half_outside_the_lenses_publishes_no_number_there(harness_of):
    rig = tilted_rig()
    views = {'names': ['edge', 'mm'],
             'edge': {'yaw_deg': 75.0, 'fov_deg': 90.0, 'width': 40, 'height': 32},
             'mm': {'yaw_deg': 75.0, 'fov_deg': 90.0, 'width': 40, 'height': 32,
                    'encoding': '16UC1'}}
    topics = ('views/edge/depth', 'views/edge/camera_info', 'views/mm/depth')
    harness = harness_of(rig, outputs=topics, views=views)
    transform = harness.latched('views/edge/transform')
    stamp = harness.send_pair(*render(rig))
    depth = conversions.image_to_numpy(harness.output(stamp, 'views/edge/depth'))
    millimetres = conversions.image_to_numpy(harness.output(stamp, 'views/mm/depth'))
    info = harness.output(stamp, 'views/edge/camera_info')
    wait_until(lambda: transform, what='views/edge/transform')
    rays = reprojected(np.ones(depth.shape), info) @ \
        rotation_of(transform[-1].transform.rotation).T
    # behind the rect frame's x-y plane: outside the ERP grid (the front half of the
    # rect frame), so outside what the rig measures (a margin for the pixels at its rim)
    behind = (rays @ rig.R_rect0.T)[..., 2] < -0.05
    assert behind.mean() > 0.1 and (~behind).mean() > 0.1
    assert np.isnan(depth[behind]).all() and (millimetres[behind] == 0).all()
    assert not np.isinf(depth).any() and np.isfinite(depth[~behind]).any()
    # the millimetres are the metres, rounded; 0 exactly where the metres are NaN
    assert ((millimetres == 0) == np.isnan(depth)).all()
    finite = np.isfinite(depth)
    assert np.abs(millimetres[finite] / 1000.0 - depth[finite]).max() <= 0.0005 + 1e-6


def test_a_view_that_sees_nothing_stops_start_up_naming_it(tmp_path):
    rig = tilted_rig()
    path = write_small_params(tmp_path / 'p.yaml', rig, ANY_NAMESPACE, views={
        'names': ['front', 'back'], 'back': {'yaw_deg': 180.0, 'fov_deg': 60.0}})
    with pytest.raises(ConfigError, match=r"^views\.back: the view .* sees nothing"):
        Harness(path, outputs=())
    path = write_small_params(tmp_path / 'q.yaml', rig, ANY_NAMESPACE, views={
        'names': ['front'], 'frnt': {'yaw_deg': 10.0}})
    with pytest.raises(ConfigError, match=r"^views\.frnt\.yaw_deg: the view 'frnt' is not one "
                                          r"of views\.names \['front'\]"):
        Harness(path, outputs=())
    path = write_small_params(tmp_path / 'r.yaml', rig, ANY_NAMESPACE, views={
        'names': ['Front']})
    with pytest.raises(ConfigError, match=r'^parameter views\.names: got .*Front'):
        Harness(path, outputs=())


def scan_of_points(points, rotation, spec, range_min, range_max):
    """The readings of a scan, computed from a cloud in cam0's frame and the scan frame's
    rotation as pointcloud_to_laserscan does."""
    local = points[np.isfinite(points[:, 0])] @ rotation  # cam0 -> scan frame
    angle = np.degrees(np.arctan2(local[:, 1], local[:, 0]))
    bins = np.floor((angle - spec['angle_min_deg']) / spec['angle_increment_deg'] + 0.5)
    count = int(round((spec['angle_max_deg'] - spec['angle_min_deg'])
                      / spec['angle_increment_deg'])) + 1
    band = (local[:, 2] >= spec['min_height_m']) & (local[:, 2] <= spec['max_height_m'])
    distance = np.hypot(local[:, 0], local[:, 1])
    readings = np.full(count, np.nan)
    for index in range(count):
        here = band & (bins == index)
        if here.any():
            nearest = distance[here].min()
            readings[index] = -np.inf if nearest < range_min else \
                np.inf if nearest > range_max else nearest
    return readings


@pytest.mark.parametrize('axes', ['cam0', 'rect'])
def test_each_scan_reading_is_the_nearest_point_of_its_angle_and_band(harness_of, axes):
    rig = tilted_rig()
    spec = {'axes': axes, 'angle_min_deg': -80.0, 'angle_max_deg': 80.0,
            'angle_increment_deg': 2.0, 'min_height_m': -0.4, 'max_height_m': 0.3}
    harness = harness_of(rig, 'publish_scan:=true', 'publish_points:=true',
                         outputs=('scan', 'points'), scan=spec, depth={'min_range_m': 0.3})
    transform = harness.latched('scan/transform')
    stamp = harness.send_pair(*render(rig))
    scan, cloud = harness.output(stamp, 'scan'), harness.output(stamp, 'points')
    wait_until(lambda: transform, what='scan/transform')
    suffix = '_rect_scan' if axes == 'rect' else '_scan'
    assert scan.header.frame_id == transform[-1].child_frame_id == 'cam0_optical' + suffix
    assert scan.range_min == pytest.approx(0.3)
    assert scan.range_max == pytest.approx(rig.baseline * rig.erp.f_alpha, rel=1e-6)
    assert scan.angle_min == pytest.approx(math.radians(-80)) and \
        scan.angle_max == pytest.approx(math.radians(80))
    assert scan.angle_increment == pytest.approx(math.radians(2))
    rotation = rotation_of(transform[-1].transform.rotation)
    # the scan frame is REP-103: x forward (cam0's z, or the rect frame's), z up (-y)
    forward = np.array([0.0, 0.0, 1.0]) if axes == 'cam0' else rig.R_rect0[2]
    np.testing.assert_allclose(rotation[:, 0], forward, atol=1e-6)
    expected = scan_of_points(conversions.cloud_to_points(cloud), rotation, spec,
                              scan.range_min, scan.range_max)
    got = np.asarray(scan.ranges)
    assert np.isfinite(expected).sum() > 20
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    np.testing.assert_allclose(got[~np.isnan(got)], expected[~np.isnan(expected)], rtol=1e-5,
                               atol=1e-5)


def unpack_rgb(cloud) -> np.ndarray:
    """(N, 3) uint8 of a cloud's packed float32 rgb field, as RViz reads it."""
    field = {f.name: f for f in cloud.fields}['rgb']
    data = np.frombuffer(bytes(cloud.data), np.uint8).reshape(-1, cloud.point_step)
    packed = data[:, field.offset:field.offset + 4].copy().view('<u4').ravel()
    return np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=1) \
        .astype(np.uint8)


def test_a_strided_coloured_and_unorganised_cloud_set_live(harness_of):
    rig = tilted_rig()
    harness = harness_of(rig, 'publish_points:=true', 'publish_erp:=true',
                         outputs=('points', 'cam0/image_erp'))
    images = render(rig)
    full = harness.output(harness.send_pair(*images), 'points')
    assert (full.height, full.width) == (96, 96)
    full_points = conversions.cloud_to_points(full).reshape(96, 96, 3)
    node = harness.node
    assert all(r.successful for r in node.set_parameters([
        Parameter('points.stride', value=4), Parameter('points.color', value=True)]))
    stamp = harness.send_pair(*images)
    strided, erp = harness.output(stamp, 'points'), harness.output(stamp, 'cam0/image_erp')
    assert (strided.height, strided.width) == (24, 24)  # 1/16 of the points, organised
    assert [f.name for f in strided.fields] == ['x', 'y', 'z', 'rgb']
    np.testing.assert_array_equal(conversions.cloud_to_points(strided).reshape(24, 24, 3),
                                  full_points[::4, ::4])
    colours = conversions.image_to_numpy(erp, want='rgb')[::4, ::4].reshape(-1, 3)
    np.testing.assert_array_equal(unpack_rgb(strided), colours)
    assert all(r.successful for r in node.set_parameters([
        Parameter('points.stride', value=1), Parameter('points.organized', value=False)]))
    dense = harness.output(harness.send_pair(*images), 'points')
    kept = np.isfinite(full_points[..., 0])
    assert dense.height == 1 and dense.width == kept.sum() and dense.is_dense
    np.testing.assert_array_equal(conversions.cloud_to_points(dense), full_points[kept])
    np.testing.assert_array_equal(unpack_rgb(dense), conversions.image_to_numpy(
        harness.output(max(harness.received['cam0/image_erp']), 'cam0/image_erp'), want='rgb')[kept])
    result = node.set_parameters([Parameter('points.stride', value=0)])[0]
    assert not result.successful and 'points.stride' in result.reason


def test_a_yuv422_camera_is_taken_not_refused(harness_of):
    """usb_cam's and v4l2_camera's default, 4:2:2 YUV: converted, and the disparity is the
    pipeline's of the converted images."""
    from sphstereo_ros.ros.sync import stamp_to_ns
    from test_node_support import disparity_pixels, expected_image, pipeline_of
    from test_ros_conversions import yuv422
    rig = tilted_rig()
    harness = harness_of(rig)
    images = render(rig)
    raw = [yuv422(image, 'YUYV') for image in images]
    stamp = harness.stamp()
    for cam in (0, 1):
        msg = conversions.numpy_to_image(raw[cam], 'yuv422_yuy2')
        msg.header.stamp, msg.header.frame_id = stamp, f'cam{cam}_optical'
        harness.send(cam, msg)
    got = disparity_pixels(harness.output(stamp_to_ns(stamp)))
    rgb = [conversions.image_to_numpy(conversions.numpy_to_image(r, 'yuv422_yuy2'), want='rgb')
           for r in raw]
    np.testing.assert_array_equal(got, expected_image(pipeline_of(harness.params_file)(*rgb)))
    assert np.isfinite(got).all() and (got >= 0).mean() > 0.3


def test_only_the_outputs_with_a_subscriber_are_built(harness_of, monkeypatch):
    """With range and points switched on and a subscriber on the disparity alone, the
    node builds no range, no cloud, no range image; a subscriber on `range` brings them
    (the range computed again, the right one), and /diagnostics says which outputs it
    builds."""
    from sphstereo_ros.disparity.pipeline import StereoPipeline
    from test_node_support import pipeline_of
    asked = []
    real = StereoPipeline.__call__

    def spy(self, image0, image1, **kwargs):  # the real pipeline, its keyword recorded
        asked.append(kwargs.get('with_range'))
        return real(self, image0, image1, **kwargs)
    monkeypatch.setattr(StereoPipeline, '__call__', spy)
    rig = tilted_rig()
    harness = harness_of(rig, 'publish_range:=true', 'publish_points:=true')
    images = render(rig)
    stamp = harness.send_pair(*images)
    harness.output(stamp)
    assert asked[-1] is False
    status = harness.diagnostic_values(stamp, until=lambda d: d[
        'disparity_node: disparity output'][2].get('Outputs with subscribers') == 'disparity')
    assert status['disparity_node: disparity output'][2]['Outputs with subscribers'] == \
        'disparity'
    harness.follow('range')
    stamp = harness.send_pair(*images)
    got = conversions.image_to_numpy(harness.output(stamp, 'range'))
    assert asked[-1] is True
    np.testing.assert_array_equal(got, pipeline_of(harness.params_file)(*images).range_m)
    harness.diagnostic_values(stamp, until=lambda d: d[
        'disparity_node: disparity output'][2].get('Outputs with subscribers') ==
        'disparity, range')
