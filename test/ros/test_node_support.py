"""The harness of the node tests (no tests here): a disparity node and a test node
in one rclpy context, spun by an executor thread, talking over real DDS.

Every wait is bounded; a harness always shuts its context down.
"""
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from geometry_msgs.msg import TransformStamped
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from stereo_msgs.msg import DisparityImage

from sphstereo_ros import config, params
from sphstereo_ros.config import pipeline_config
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.ros import conversions, outputs
from sphstereo_ros.ros.disparity_node import DisparityNode
from sphstereo_ros.ros.sync import stamp_to_ns
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene

TIMEOUT_S = 10.0
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The message type of every output's default topic (the node's records).
OUTPUTS = {outputs.default_topic(o): o.message for o in outputs.OUTPUTS.values()}
#: ... and of a view's topics (views/<name>/<what>).
VIEW_TYPES = {'depth': Image, 'camera_info': CameraInfo, 'image': Image}


def message_type_of(topic: str):
    """The message type of an output topic, a view's included."""
    parts = topic.split('/')
    if len(parts) == 3 and parts[0] == 'views':
        return VIEW_TYPES[parts[2]]
    return OUTPUTS[topic]


def small_rig(orientation='left_right', **kwargs):
    """The test rig: 160 px fisheyes, a 96 x 96 ERP grid."""
    return make_rig(orientation=orientation, fisheye_size=160, erp_size=(96, 96),
                           **kwargs)


def write_small_params(path, rig, node_name=params.NODE_NAME, **extra):
    """A params YAML of ``rig`` with the DIS backend, reliable images and ``extra`` keys
    (``node_name='/**/disparity_node'`` for a node in a namespace)."""
    return config.write_params(rig, path, node_name=node_name, extra={
        'flow': {'backend': 'dis'}, 'image_reliability': 'reliable', **extra})


def render(rig, seed=3, kind='room'):
    """(image0, image1) uint8 RGB of a synthetic scene seen by ``rig``."""
    scene = make_scene(kind, seed, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    return render_pair(scene, rig, supersampling=1)


def expected_image(result) -> np.ndarray:
    """The DisparityImage pixels docs/conventions.md prescribes for a pipeline result."""
    return np.where(np.isfinite(result.disparity), result.disparity, np.float32(-1.0))


def disparity_pixels(msg: DisparityImage) -> np.ndarray:
    assert msg.image.encoding == '32FC1' and msg.image.step == 4 * msg.image.width
    return np.frombuffer(bytes(msg.image.data), np.float32).reshape(msg.image.height,
                                                                   msg.image.width)


def wait_until(predicate, timeout_s=TIMEOUT_S, what='condition'):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        time.sleep(0.005)


class Harness:
    """A DisparityNode started from ``params_file`` (plus ``-p`` overrides) and a test node.

    ``received[topic]`` maps stamps (ns) to the messages of every output topic;
    ``diagnostics`` lists the DiagnosticArrays in arrival order.
    """

    def __init__(self, params_file, *overrides, outputs=('disparity',), namespace=None):
        self.params_file = params_file
        self.context = Context()
        args = ['--ros-args', '--params-file', str(params_file)]
        for item in overrides:
            args += ['-p', item]
        if namespace:  # both nodes, so that other harnesses' nodes see none of their topics
            args += ['-r', f'__ns:={namespace}']
        rclpy.init(context=self.context, args=args,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            self._start(outputs)
        except BaseException:
            self.close()
            raise

    def _start(self, outputs):
        self.node = None
        self.node = DisparityNode(context=self.context)
        self.tester = Node('node_tester', context=self.context)
        self.received, self.diagnostics = {}, []
        self._lock = threading.Lock()
        subscriptions = [self._subscribe(topic) for topic in outputs]
        self.tester.create_subscription(DiagnosticArray, '/diagnostics',
                                        self.diagnostics.append, RELIABLE)
        self.images = [self.tester.create_publisher(Image, f'cam{c}/image_raw', RELIABLE)
                       for c in (0, 1)]
        self.compressed = [self.tester.create_publisher(
            CompressedImage, f'cam{c}/image_raw/compressed', RELIABLE) for c in (0, 1)]
        self.transforms = []
        self.tester.create_subscription(TransformStamped, 'rect_transform',
                                        self.transforms.append, LATCHED)
        self.infos = [self.tester.create_publisher(CameraInfo, f'cam{c}/camera_info', RELIABLE)
                      for c in (0, 1)]
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.tester)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()
        # With no output followed a lazy node takes no images: nothing to discover then.
        wait_until(lambda: not outputs or all(
            raw.get_subscription_count() + packed.get_subscription_count() > 0
            for raw, packed in zip(self.images, self.compressed))
                   and all(s.get_publisher_count() > 0 for s in subscriptions),
                   what='discovery between the node and the test node')

    def _subscribe(self, topic):
        self.received.setdefault(topic, {})
        return self.tester.create_subscription(
            message_type_of(topic), topic, lambda m, t=topic: self._store(t, m), RELIABLE)

    def latched(self, topic):
        """The transforms received on the latched ``topic`` (a list that fills as they
        arrive)."""
        got = []
        self.tester.create_subscription(TransformStamped, topic, got.append, LATCHED)
        return got

    def follow(self, topic, timeout_s=TIMEOUT_S):
        """Subscribe ``topic`` too (an output switched on while the node runs), once the
        node publishes it; its messages then arrive in ``received[topic]``."""
        subscription = self._subscribe(topic)
        wait_until(lambda: subscription.get_publisher_count() > 0, timeout_s,
                   f'the node publishing {topic}')
        return subscription

    def _store(self, topic, msg):
        with self._lock:
            self.received[topic][stamp_to_ns(msg.header.stamp)] = msg

    def stamp(self, offset_s=0.0):
        """A builtin_interfaces/Time of now (the nodes' clock) plus ``offset_s``."""
        return (self.tester.get_clock().now()
                + Duration(nanoseconds=int(offset_s * 1e9))).to_msg()

    def image_message(self, image, encoding='rgb8', stamp=None, frame_id='cam0_optical'):
        msg = conversions.numpy_to_image(image, encoding)
        msg.header.stamp = self.stamp() if stamp is None else stamp
        msg.header.frame_id = frame_id
        return msg

    def send(self, cam, msg):
        self.images[cam].publish(msg)

    def send_pair(self, image0, image1, encoding='rgb8', stamp=None):
        """Publish both images with one stamp; returns that stamp in ns."""
        stamp = self.stamp() if stamp is None else stamp
        self.send(0, self.image_message(image0, encoding, stamp))
        self.send(1, self.image_message(image1, encoding, stamp, frame_id='cam1_optical'))
        return stamp_to_ns(stamp)

    def output(self, stamp_ns, topic='disparity', timeout_s=TIMEOUT_S):
        """The message of ``topic`` stamped ``stamp_ns`` (waits for it)."""
        wait_until(lambda: stamp_ns in self.received[topic], timeout_s,
                   f'{topic} stamped {stamp_ns}')
        with self._lock:
            return self.received[topic][stamp_ns]

    def diagnostic_values(self, after_ns, timeout_s=TIMEOUT_S, until=None):
        """``{status name: (level, message, {key: value})}`` of the first array stamped after
        ``after_ns`` (for which ``until(statuses)`` holds, when given). Arrays of other
        nodes (other harnesses in this process, with another ``hardware_id``) are skipped."""
        mine = self.node._hardware_id

        def latest():
            for array in reversed(list(self.diagnostics)):
                if any(s.hardware_id != mine for s in array.status):
                    continue
                if stamp_to_ns(array.header.stamp) > after_ns:
                    found = {s.name: (ord(s.level),
                                      s.message, {kv.key: kv.value for kv in s.values})
                             for s in array.status}
                    if until is None or until(found):
                        return found
            return None
        wait_until(lambda: latest() is not None, timeout_s, 'a diagnostics array')
        return latest()

    def close(self):
        if getattr(self, 'executor', None) is not None:
            self.executor.shutdown(timeout_sec=2.0)
        if getattr(self, 'node', None) is not None:
            self.node.destroy_node()
        if getattr(self, 'tester', None) is not None:
            self.tester.destroy_node()
        self.context.try_shutdown()


def pipeline_of(params_file, **changes):
    """The pipeline a node builds from ``params_file`` (flat keys in ``changes`` replaced)."""
    flat = params.load_params_file(params_file)
    flat.update(changes)
    return StereoPipeline.from_config(pipeline_config(flat))
