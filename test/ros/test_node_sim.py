"""sim_node in-process over real DDS: what it publishes is the rendered scene in the
asked encoding, both cameras with one stamp, and the ground truth with -1 for invalid."""
import threading

import cv2
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from sphstereo_ros.geometry.camera_models import CameraParams
from sphstereo_ros.geometry.rig import ConfigError, Rig
from sphstereo_ros.ros import conversions
from sphstereo_ros.ros.sim_node import GT_INVALID, SimNode, gt_image
from sphstereo_ros.ros.sync import stamp_to_ns
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.scenes import make_scene
from test_node_support import RELIABLE, render, small_rig, wait_until, write_small_params

TOPICS = ('cam0/image_raw', 'cam1/image_raw', 'gt/disparity')
COMPRESSED_TOPICS = ('cam0/image_raw/compressed', 'cam1/image_raw/compressed')
INFO_TOPICS = ('cam0/camera_info', 'cam1/camera_info')


class SimHarness:
    """A SimNode from ``-p`` overrides and a subscriber of its topics, one context."""

    def __init__(self, *overrides):
        self.context = Context()
        args = ['--ros-args'] + [word for item in overrides for word in ('-p', item)]
        rclpy.init(context=self.context, args=args,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = self.tester = self.executor = None
        try:
            self.node = SimNode(context=self.context)
            self.tester = rclpy.create_node('sim_tester', context=self.context)
            self.received = {t: [] for t in TOPICS + INFO_TOPICS + COMPRESSED_TOPICS}
            self._lock = threading.Lock()
            for topic in TOPICS + INFO_TOPICS + COMPRESSED_TOPICS:
                kind = CameraInfo if topic in INFO_TOPICS else \
                    CompressedImage if topic in COMPRESSED_TOPICS else Image
                self.tester.create_subscription(kind, topic,
                                                lambda m, t=topic: self._store(t, m), RELIABLE)
            self.diagnostics = []
            self.tester.create_subscription(DiagnosticArray, '/diagnostics',
                                            self.diagnostics.append, RELIABLE)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self.executor.add_node(self.tester)
            threading.Thread(target=self.executor.spin, daemon=True).start()
        except BaseException:
            self.close()
            raise

    def _store(self, topic, msg):
        with self._lock:
            self.received[topic].append(msg)

    def first(self, topic, count=1):
        wait_until(lambda: len(self.received[topic]) >= count, what=f'{count} on {topic}')
        with self._lock:
            return self.received[topic][:count]

    def close(self):
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=2.0)
        for node in (self.node, self.tester):
            if node is not None:
                node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def sim_of(tmp_path):
    made = []

    def make(rig, *overrides):
        path = write_small_params(tmp_path / f'rig{len(made)}.yaml', rig)
        made.append(SimHarness(f'rig_params_file:={path}', 'rate_hz:=20.0', *overrides))
        return made[-1]
    yield make
    for harness in made:
        harness.close()


@pytest.mark.parametrize('encoding, convert', [
    ('rgb8', lambda rgb: rgb), ('bgr8', lambda rgb: cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)),
    ('mono8', lambda rgb: cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))])
def test_images_are_the_rendered_scene_with_one_stamp_per_pair(sim_of, encoding, convert):
    rig = small_rig('top_bottom')
    sim = sim_of(rig, f'encoding:={encoding}', 'seed:=2', 'scene:=outdoor')
    cam0 = sim.first('cam0/image_raw', 3)
    cam1 = sim.first('cam1/image_raw', 3)
    expected = render(rig, seed=2, kind='outdoor')
    for cam, msgs in enumerate((cam0, cam1)):
        assert {m.encoding for m in msgs} == {encoding}
        assert {m.header.frame_id for m in msgs} == {f'cam{cam}_optical_frame'}
        np.testing.assert_array_equal(conversions.image_to_numpy(msgs[0]),
                                      convert(expected[cam]))
        assert bytes(msgs[0].data) == bytes(msgs[-1].data)
    stamps0 = [stamp_to_ns(m.header.stamp) for m in cam0]
    assert stamps0 == sorted(set(stamps0)) and stamps0[0] > 0
    assert stamps0 == [stamp_to_ns(m.header.stamp) for m in cam1]
    assert sim.received['gt/disparity'] == []  # publish_gt is off by default


def test_ground_truth_on_the_erp_grid_with_minus_one_invalid(sim_of):
    rig = small_rig()
    sim = sim_of(rig, 'publish_gt:=true', 'seed:=6')
    msg = sim.first('gt/disparity')[0]
    image = sim.first('cam0/image_raw')[0]
    assert (msg.encoding, msg.width, msg.height) == ('32FC1', rig.erp.width, rig.erp.height)
    # on the ERP grid: the rect frame's id, as disparity_node's disparity carries it
    assert msg.header.frame_id == image.header.frame_id + '_rect'
    assert stamp_to_ns(msg.header.stamp) in {stamp_to_ns(m.header.stamp) for m in
                                             sim.first('cam0/image_raw', 2)}
    scene = make_scene('room', 6, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    truth = compute_ground_truth(scene, rig)
    pixels = conversions.image_to_numpy(msg)
    np.testing.assert_array_equal(pixels, gt_image(truth))
    assert np.all(pixels[~truth.valid] == GT_INVALID) and np.all(pixels[truth.valid] >= 0)
    np.testing.assert_allclose(pixels[truth.valid], truth.disparity[truth.valid], atol=1e-4)
    assert 0.5 < truth.valid.mean() < 1.0


def test_camera_info_is_the_rigs_intrinsics_with_the_image_stamps(sim_of):
    """What disparity_node with use_camera_info reads back into the YAML's cameras (so it
    rebuilds nothing), stamped like the images of the same pair."""
    rig = small_rig('top_bottom', distortion=(0.01, -0.003, 0.0005, -0.0001))
    sim = sim_of(rig)
    stamps = {stamp_to_ns(m.header.stamp) for m in sim.first('cam0/image_raw', 3)}
    for cam, camera in enumerate((rig.cam0, rig.cam1)):
        info = sim.first(f'cam{cam}/camera_info', 3)
        assert conversions.camera_from_info(info[0], fov_deg=camera.fov_deg) == camera
        assert info[0].header.frame_id == f'cam{cam}_optical_frame'
        assert stamps & {stamp_to_ns(m.header.stamp) for m in info}


def test_camera_info_off_and_for_a_model_it_cannot_describe(sim_of):
    sim = sim_of(small_rig(), 'publish_camera_info:=false')
    sim.first('cam0/image_raw', 2)
    assert [sim.tester.count_publishers(t) for t in INFO_TOPICS] == [0, 0]
    rig = small_rig()
    double_sphere = CameraParams(model='double_sphere', width=160, height=160,
                                 intrinsics=(40.0, 40.0, 79.5, 79.5), distortion=(-0.2, 0.6),
                                 fov_deg=195.0)
    mixed = Rig(orientation=rig.orientation, rotation=rig.rotation,
                translation=rig.translation, cam0=rig.cam0, cam1=double_sphere, erp=rig.erp)
    sim = sim_of(mixed)
    sim.first('cam0/camera_info')
    sim.first('cam1/image_raw')
    assert [sim.tester.count_publishers(t) for t in INFO_TOPICS] == [1, 0]


@pytest.mark.parametrize('override, named', [
    ('encoding:=yuv422', 'encoding'), ('rate_hz:=0.0', 'rate_hz'), ('scene:=forest', 'scene'),
    ('rig_params_file:=/nonexistent/rig.yaml', 'rig_params_file')])
def test_bad_parameters_stop_start_up_naming_the_parameter(tmp_path, override, named):
    path = write_small_params(tmp_path / 'rig.yaml', small_rig())
    with pytest.raises(ConfigError, match=f'parameter {named}'):
        SimHarness(f'rig_params_file:={path}', override)


def test_diagnostics_count_the_pairs_published(sim_of):
    """Pairs published, against which a subscriber's received count shows the loss."""
    sim = sim_of(small_rig(), 'hardware_id:=test_rig')

    def published():
        counts = [int(kv.value) for array in list(sim.diagnostics) for status in array.status
                  if status.name == 'sim_node: images' and status.hardware_id == 'test_rig'
                  for kv in status.values if kv.key == 'Pairs published']
        return counts
    wait_until(lambda: len(published()) >= 2, what='two diagnostics arrays of sim_node')
    first, second = published()[:2]
    # 20 Hz, one array per second: about 20 pairs between two reports.
    assert 10 <= second - first <= 30, (first, second)
    with sim._lock:
        received = len(sim.received['cam0/image_raw'])
    assert 0 < received <= sim.node.published


@pytest.mark.parametrize('codec', ['png', 'jpeg'])
def test_compressed_images_as_image_transport_publishes_them(sim_of, codec):
    rig = small_rig()
    sim = sim_of(rig, 'image_transport:=compressed', f'compressed_format:={codec}')
    cam0 = sim.first('cam0/image_raw/compressed', 2)
    cam1 = sim.first('cam1/image_raw/compressed', 2)
    expected = render(rig, seed=0)  # sim_node's default seed
    for cam, msgs in enumerate((cam0, cam1)):
        assert msgs[0].format == f'rgb8; {codec} compressed bgr8'
        assert msgs[0].header.frame_id == f'cam{cam}_optical_frame'
        decoded = conversions.compressed_to_numpy(msgs[0])
        if codec == 'png':
            np.testing.assert_array_equal(decoded, expected[cam])
        else:
            assert np.abs(decoded.astype(int) - expected[cam]).mean() < 3.0
    assert [stamp_to_ns(m.header.stamp) for m in cam0] == \
        [stamp_to_ns(m.header.stamp) for m in cam1]
    assert sim.received['cam0/image_raw'] == []  # raw or compressed, not both
