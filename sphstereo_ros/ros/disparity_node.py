"""disparity_node: synchronized fisheye pairs in, stereo_msgs/DisparityImage out.

docs/node.md, "Threading model": subscription callbacks only convert
(numpy views or one OpenCV call, no per-pixel Python) and pair by stamp; a pair
goes into a latest-wins slot; one worker thread owns the pipeline, runs it and
publishes (with ``worker_process`` the pipeline computes in a child process while the
worker thread waits, GIL released). Bad input is logged (throttled per reason) and
counted on /diagnostics; bad parameters stop start-up with a message naming the
parameter. Topics, QoS and parameters: docs/node.md.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.timer import Timer
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Header

from ..config import node_config, pipeline_config
from ..disparity.pipeline import StereoPipeline, measures_orthogonal
from ..geometry.rig import rect_quaternion, static_transform_command, transform_command
from ..params import ConfigError, NODE_NAME
from ..pipeline_process import PipelineProcess
from ..pipelines import make_pipeline, rebuilt_pipeline
from ..schema import RECT_SUFFIX
from . import conversions, node_params, outputs
from .diagnostics import Limits, PipelineMonitor
from .live_parameters import LiveParameters
from .online_calibration import CalibrationTracker
from .outputs import OUTPUT_QOS
from .spin import spin_node
from .sync import StereoSync, stamp_to_ns
from .worker import LatestSlot, Worker

#: Seconds between two log lines of one rejection reason.
LOG_EVERY_S = 5.0
#: Stamps of the two cameras closer than this (s) but not equal: exact sync is the wrong
#: choice, and the log and diagnostics say so.
SYNC_HINT_S = 0.1
#: ... said only after this long without a pair (seconds).
SYNC_HINT_AFTER_S = 1.0
#: Steady seconds without a diagnostics array (the ROS clock stands: simulated time with
#: no /clock) after which one is sent all the same.
DIAGNOSTICS_FALLBACK_S = 1.5
#: Seconds between two looks at the outputs' subscriber counts (``lazy``).
DEMAND_EVERY_S = 0.1
_GREY = ('mono8', '8UC1')
_GREY16 = ('mono16', '16UC1')


def pixel_shares(result) -> dict:
    """The shares of the ERP grid, per cent, that a result marks valid and that each EACS
    rule rejected (``PipelineResult.rejected``; a path that counts none has only
    ``valid``)."""
    size = max(1, result.valid.size)
    shares = {'valid': 100.0 * float(np.count_nonzero(result.valid)) / size}
    for reason, count in (getattr(result, 'rejected', None) or {}).items():
        shares[reason] = 100.0 * count / size
    return shares


class Rejected(ValueError):
    """An input message or pair that is dropped; ``reason`` is its diagnostics key."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


@dataclass(frozen=True)
class Frame:
    """One converted image: uint8 (H, W) grey or (H, W, 3) RGB, its header, seconds spent."""

    image: np.ndarray
    header: Header
    convert_s: float


@dataclass(frozen=True)
class State:
    """What the worker computes with; swapped whole when camera_info changes the rig."""

    pipeline: object  # StereoPipeline, DevicePipeline (pipelines.make_pipeline) or
    # PipelineProcess (either of them in a child process: worker_process)
    prepared: Mapping  # key -> what that output prepared for this pipeline (outputs.prepare)
    rect_quaternion: tuple = (0.0, 0.0, 0.0, 1.0)  # the rect frame in cam0's (x, y, z, w)


def image_for_pipeline(msg: Image, size: tuple[int, int], bit_depth: int = 16) -> np.ndarray:
    """uint8 (H, W) grey or (H, W, 3) RGB pixels of ``msg`` (a view where possible).

    mono16/16UC1 keep the 8 most significant of their ``bit_depth`` significant bits
    (the flow backends take uint8): a 12-bit camera's values 0 .. 4095 become 0 .. 255;
    larger values saturate at 255.

    Raises:
        Rejected: ``encoding`` (unsupported), ``size`` (not ``size = (width, height)``),
            ``data`` (torn: step or data too short, zero size).
    """
    if msg.encoding not in conversions.ENCODINGS or msg.encoding == '32FC1':
        raise Rejected('encoding', f'encoding {msg.encoding!r} not supported; use mono8, '
                       'mono16, rgb8, bgr8, rgba8, bgra8, bayer_*8, yuv422 (uyvy) or '
                       'yuv422_yuy2 (yuyv)')
    if (msg.width, msg.height) != size:
        raise Rejected('size', f'image is {msg.width} x {msg.height}, the rig expects '
                       f'{size[0]} x {size[1]}')
    try:
        if msg.encoding in _GREY:
            return conversions.image_to_numpy(msg)
        if msg.encoding in _GREY16:
            return top_bits(conversions.image_to_numpy(msg), bit_depth)
        return conversions.image_to_numpy(msg, want='rgb')
    except conversions.ImageConversionError as exc:
        raise Rejected('data', str(exc)) from None


def compressed_for_pipeline(msg: CompressedImage, size: tuple[int, int],
                            bit_depth: int = 16) -> np.ndarray:
    """uint8 (H, W) grey or (H, W, 3) RGB pixels of a JPEG or PNG ``msg``; a 16-bit PNG
    keeps the top 8 of its ``bit_depth`` significant bits, as mono16 does. The size its
    header declares is checked before decoding (a decompression bomb costs nothing).

    Raises:
        Rejected: ``format`` (no JPEG or PNG format string), ``data`` (empty, cut off,
            not decodable), ``size`` (not ``size = (width, height)``, from the header).
    """
    try:
        image = conversions.compressed_to_numpy(msg, expected_size=size)
    except conversions.CompressedError as exc:
        raise Rejected(exc.reason, str(exc)) from None
    if (image.shape[1], image.shape[0]) != size:  # the header lied about the size
        raise Rejected('size', f'image is {image.shape[1]} x {image.shape[0]}, the rig '
                       f'expects {size[0]} x {size[1]}')
    return top_bits(image, bit_depth) if image.dtype == np.uint16 else image


def top_bits(image: np.ndarray, bit_depth: int) -> np.ndarray:
    """uint8 of a uint16 image: the top 8 of its ``bit_depth`` significant bits (larger
    values saturate at 255)."""
    shifted = image >> (bit_depth - 8)
    if bit_depth < 16:
        np.minimum(shifted, 255, out=shifted)
    return shifted.astype(np.uint8)


class Throttle:
    """True for a key at most once per ``period_s`` (monotonic clock)."""

    def __init__(self, period_s: float):
        self._period_s, self._last, self._lock = period_s, {}, threading.Lock()

    def allow(self, key: str) -> bool:
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(key, -math.inf) < self._period_s:
                return False
            self._last[key] = now
            return True


def image_qos(reliability: str) -> QoSProfile:
    """Sensor-data QoS (keep last 5, volatile) with the given reliability."""
    sensor = qos_profile_sensor_data
    return QoSProfile(history=sensor.history, depth=sensor.depth, durability=sensor.durability,
                      reliability=ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                      else ReliabilityPolicy.BEST_EFFORT)


class DisparityCore(LiveParameters, node_params.StartupQosErrors):
    """What disparity_node does, shared by the plain node (:class:`DisparityNode`) and the
    managed one (:class:`ManagedDisparityNode`, a lifecycle node): parameters, pipeline,
    subscriptions, worker, outputs, diagnostics."""

    #: The node takes images and publishes (always for the plain node; in the active
    #: state for the managed one).
    _active = True
    #: The pipeline, publishers, subscriptions, timers and worker exist.
    _built = False

    def _declare_parameters(self) -> dict:
        """Check the given parameters and declare every one; their checked values."""
        self._init_live_state()
        node_params.check_given(self)  # a misspelt key is refused, not silently ignored
        values = node_params.declare(
            self, node_params.specs_for(node_params.overrides(self)))  # views' too
        self._start_live_parameters(values)
        return values

    def _build(self, values: dict) -> None:
        """Everything the node computes and talks with, from checked ``values``; the worker
        is started. On an exception nothing is left running."""
        self._entities = []  # timers and subscriptions to destroy at cleanup
        self._settings = node_config(values)
        try:
            # The parameters are parsed once, here; below, everything takes the config.
            self._config = pipeline_config(node_params.pipeline_params(values))
            if self._settings.worker_process:
                pipeline = PipelineProcess(self._config, **self._needs())
            else:
                pipeline = make_pipeline(self._config, **self._needs())
        except ConfigError as exc:
            if 'missing (required parameter)' not in str(exc):
                raise
            raise ConfigError(f"{exc}: the rig's calibration comes from a parameter file, "
                              '--ros-args --params-file config/left_right.yaml (or your '
                              "own rig's file)") from None
        try:
            self._configure_with(pipeline)
        except BaseException:
            if isinstance(pipeline, PipelineProcess):
                pipeline.close()
            self._destroy_built()
            raise
        self._values = dict(values)
        self._built = True
        self._worker.start()

    def _configure_with(self, pipeline) -> None:
        settings = self._settings
        for note in getattr(pipeline, 'notes', ()):
            self.get_logger().warning(note)
        self._generation, self._published_generation, self._pending = 0, 0, None
        self._state = self._state_of(pipeline)
        self._lock, self._publish_lock, self._closed = threading.Lock(), threading.Lock(), False
        self._throttle = Throttle(LOG_EVERY_S)
        self._sizes = [(c.width, c.height) for c in (pipeline.rig.cam0, pipeline.rig.cam1)]
        self._info, self._info_pending, self._rebuilds = [None, None], False, 0
        self._received, self._info_received = [0, 0], [0, 0]
        self._last_seen_s, self._last_stamp_ns, self._jumps = [None, None], [None, None], 0
        self._sync = StereoSync(approximate=settings.approximate_sync,
                                tolerance_s=settings.sync_tolerance_s,
                                queue_size=settings.queue_size)
        self._start_s = self._now_s()  # 0 under simulated time before /clock arrives
        self._last_diagnostics_s = self._start_s
        # The full name tells two rigs apart (-r __ns:=/rig): 'rig/disparity_node: ...'.
        self._full_name = self.get_fully_qualified_name()
        self._hardware_id = settings.hardware_id or self._full_name
        self._seen_from_s = self._start_s
        self._monitor = PipelineMonitor(
            node_name=self._full_name.lstrip('/'), hardware_id=self._hardware_id,
            device=pipeline.backend.device, backend=pipeline.backend.name,
            limits=Limits(expected_rate_hz=settings.expected_rate_hz,
                          max_latency_s=settings.max_latency_s,
                          max_orthogonal_px=settings.max_orthogonal_px,
                          stale_s=settings.stale_s), start_s=self._start_s)
        self._slot = LatestSlot()
        self._worker = Worker(slot=self._slot, process=self._process,
                              on_error=self._on_worker_error, name='disparity_worker')
        self._image_subscriptions, self._taking = [], None
        self._transform_logged = self._transform1_logged = None
        self._tracker = self._tracker_of(settings, self._config.rig, pipeline)
        self._make_publishers()
        self._make_info_subscriptions()
        # Subscribed once at start-up, so that a QoS override the image subscriptions
        # cannot take stops start-up; then dropped again while lazy with nobody listening
        # (or while a managed node is not active).
        self._subscribe_images()
        self._taking = True
        self._check_demand()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if settings.lazy:  # on the steady clock: simulated time may not run yet
            self._entities.append(self.create_timer(DEMAND_EVERY_S, self._check_demand,
                                                    clock=steady))
        self._diagnostics_sent_s = time.monotonic()
        self._entities.append(self.create_timer(1.0, self._publish_diagnostics))
        # With use_sim_time and no /clock (yet), ROS-time timers never fire: a steady
        # timer sends the array when none has gone out for DIAGNOSTICS_FALLBACK_S.
        self._entities.append(self.create_timer(DIAGNOSTICS_FALLBACK_S / 3,
                                                self._diagnostics_fallback, clock=steady))
        rig = pipeline.rig
        self.get_logger().info(
            f'{rig.orientation} rig, baseline {rig.baseline:.4f} m, ERP {rig.erp.width} x '
            f'{rig.erp.height}, backend {pipeline.backend.name} on {pipeline.backend.device}')
        if settings.publish_depth:
            self.get_logger().warning(
                'publish_depth is deprecated: depth holds the range along each ERP ray, not '
                'a REP-118 depth image; use publish_range (topic range), the same image')
        if settings.frame_id:
            self._log_transform(settings.frame_id)

    def _tracker_of(self, settings, original, pipeline):
        """The online calibration of ``settings`` (None when off) for ``pipeline``, whose
        rig may carry a correction learned before; ``original``: the rig of the
        parameters, which the correction is reported against."""
        if not settings.calibration['online']:
            return None
        if not isinstance(pipeline, StereoPipeline):
            raise ConfigError('parameter calibration.online: needs the host pipeline in the '
                              "node's process (pipeline.path host, or auto without CUDA; "
                              'worker_process false)')
        return CalibrationTracker(settings.calibration, original, current=pipeline.rig,
                                  measurable=pipeline.measures_orthogonal,
                                  backend=pipeline.backend.name, needs=self._needs(settings),
                                  log=self.get_logger().info)

    def _needs(self, settings=None) -> dict:
        """What the outputs switched on need in every result (``with_erp``,
        ``with_range``: outputs.pipeline_needs)."""
        return outputs.pipeline_needs(settings or self._settings)

    def _state_of(self, pipeline, settings=None) -> State:
        return State(pipeline=pipeline,
                     prepared=outputs.prepare(pipeline, settings or self._settings),
                     rect_quaternion=rect_quaternion(pipeline.rig))

    def _outputs_for(self, settings, existing=None) -> dict:
        """``{key: publisher}`` of the outputs ``settings`` switch on: those of
        ``existing`` kept, the others created."""
        existing = existing or {}
        return {o.key: existing.get(o.key) or self.create_publisher(
                    o.message, o.topic_of(settings), OUTPUT_QOS,
                    qos_overriding_options=QoSOverridingOptions.with_default_policies())
                for o in outputs.switched_on(settings)}

    def _make_publishers(self) -> None:
        self._outputs = self._outputs_for(self._settings)
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # topic -> latched publisher of a frame's transform (rect, scan, views), made as
        # it is first sent; topic -> what was sent last and logged last
        self._transforms, self._transforms_sent, self._transforms_logged = {}, {}, {}
        self._transform_publisher(self._topics('rect_transform'))

    def _transform_publisher(self, topic: str):
        """The latched publisher of ``topic`` (as /tf_static: a late subscriber gets the
        frame too)."""
        if topic not in self._transforms:
            self._transforms[topic] = self.create_publisher(
                TransformStamped, topic,
                QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL))
        return self._transforms[topic]

    def _check_demand(self) -> None:
        """Take images while an output has a subscriber (always, unless ``lazy``); none
        while nobody listens, as stereo_image_proc does."""
        if not self._active:
            wanted = False
        elif self._settings.lazy:
            # Under the publish lock: no publisher is destroyed while it is asked. A change
            # not yet swapped in counts too: its new outputs' subscribers wake the node.
            pending = self.pending_outputs()
            with self._publish_lock:
                if self._closed:
                    return
                wanted = any(publisher.get_subscription_count() > 0 for publisher in
                             (*self._outputs.values(), *pending.values()))
        else:
            wanted = True
        if wanted == self._taking:
            return
        self._taking = wanted
        if wanted:
            self._subscribe_images()
        else:
            for subscription in self._image_subscriptions:
                self.destroy_subscription(subscription)
            self._image_subscriptions = []
            self._sync.reset()  # a half pair kept from before would pair with nothing
        now_s = self._now_s()
        self._last_seen_s, self._seen_from_s = [None, None], now_s
        why = 'no subscriber on any output' if self._active else \
            'not active (lifecycle), not taking images'
        self._monitor.set_idle(None if wanted else why, now_s)

    def _lifecycle_state(self) -> str | None:
        """The lifecycle state's label (a managed node's); None for the plain node."""
        return None


    def _subscribe_images(self) -> None:
        qos = image_qos(self._settings.image_reliability)
        compressed = self._settings.image_transport == 'compressed'
        for cam in (0, 1):
            topic = self._topics(f'cam{cam}_image')
            if compressed:
                kind, topic = CompressedImage, f'{topic}/compressed'
                callback = (lambda m, c=cam: self._on_image(m, c, compressed_for_pipeline))
            else:
                kind, callback = Image, (lambda m, c=cam: self._on_image(m, c))
            self._image_subscriptions.append(self.create_subscription(
                kind, topic, callback, qos,
                qos_overriding_options=QoSOverridingOptions.with_default_policies()))

    def _make_info_subscriptions(self) -> None:
        qos = image_qos(self._settings.image_reliability)
        for cam in (0, 1):
            if self._settings.use_camera_info:
                self._entities.append(self.create_subscription(
                    CameraInfo, self._topics(f'cam{cam}_info'),
                    lambda m, c=cam: self._on_info(m, c), qos,
                    qos_overriding_options=QoSOverridingOptions.with_default_policies()))

    def _topics(self, key: str) -> str:
        return self._settings.topics[key]

    def _image_topic(self, cam: int) -> str:
        """The resolved topic camera ``cam``'s images are taken from."""
        topic = self.resolve_topic_name(self._topics(f'cam{cam}_image'))
        return topic + '/compressed' if self._settings.image_transport == 'compressed' else topic

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _reject(self, reason: str, text: str, *, error: bool = False) -> None:
        self._monitor.rejected(reason)
        if self._throttle.allow(reason):
            log = self.get_logger().error if error else self.get_logger().warning
            log(f'dropped ({reason}): {text}')

    # -- callbacks (executor thread): convert and pair only -----------------------------

    def _on_image(self, msg, cam: int, convert=image_for_pipeline) -> None:
        self._received[cam] += 1
        self._last_seen_s[cam] = self._now_s()
        start = time.perf_counter()
        try:
            image = convert(msg, self._sizes[cam], self._settings.image_bit_depth)
        except Rejected as exc:
            self._reject(exc.reason, f'cam{cam}: {exc}')
            return
        frame = Frame(image=image, header=msg.header, convert_s=time.perf_counter() - start)
        stamp_ns = stamp_to_ns(msg.header.stamp)
        self._check_clock_jump(cam, stamp_ns)
        before = self._sync.stats
        pairs = self._sync.add(cam, stamp_ns, frame)
        after = self._sync.stats
        self._log_sync(cam, stamp_ns, before, after)
        for pair in pairs:
            self._hand_over(pair)

    def _check_clock_jump(self, cam: int, stamp_ns: int) -> None:
        last, jump_s = self._last_stamp_ns[cam], self._settings.clock_jump_s
        if jump_s > 0 and last is not None and 0 < stamp_ns < last - jump_s * 1e9:
            self._jumps += 1
            self._log_throttled('clock jump', f'cam{cam} stamp jumped back '
                                f'{(last - stamp_ns) * 1e-9:.3f} s: pairing restarted '
                                f'({self._jumps} so far)')
            self._sync.reset()
            self._last_stamp_ns = [None, None]

    def _log_sync(self, cam: int, stamp_ns: int, before, after) -> None:
        if after.zero_stamps[cam] > before.zero_stamps[cam]:
            self._log_throttled('zero stamp', f'cam{cam}: image without a stamp (0) ignored')
        elif after.backwards[cam] > before.backwards[cam]:
            self._log_throttled('stamp backwards', f'cam{cam}: stamp {stamp_ns} ns not later '
                                f'than the previous {self._last_stamp_ns[cam]} ns; ignored')
        else:
            self._last_stamp_ns[cam] = stamp_ns
        if sum(after.dropped) > sum(before.dropped):
            self._log_throttled('unpaired', f'messages without a partner dropped so far: '
                                f'cam0 {after.dropped[0]}, cam1 {after.dropped[1]}')
            hint = self._sync_hint()
            if hint:
                self._log_throttled('sync hint', f'no pair matched{hint}')

    def _sync_hint(self) -> str:
        """With exact sync: ``'; the cameras' stamps differ by 3.0 ms: approximate_sync
        true pairs them'`` when the latest stamps of the two cameras are that close but not
        equal (drivers that do not share a trigger), else ''."""
        last = self._last_stamp_ns
        if self._settings.approximate_sync or None in last or last[0] == last[1] or \
                self._monitor.seconds_since_pair(self._now_s()) < SYNC_HINT_AFTER_S:
            return ''  # pairs form: exact sync works
        apart_s = abs(last[0] - last[1]) * 1e-9
        if apart_s > SYNC_HINT_S:
            return ''
        return (f"; the cameras' stamps differ by {apart_s * 1e3:.1f} ms: approximate_sync "
                f'true (sync_tolerance_s >= {apart_s:.3g}) pairs them')

    def _log_throttled(self, key: str, text: str) -> None:
        if self._throttle.allow(key):
            self.get_logger().warning(text)

    def _hand_over(self, pair) -> None:
        frame0, frame1 = pair.payload0, pair.payload1
        self._monitor.pair_received(now_s=self._now_s(), stamp_s=pair.stamp0_ns * 1e-9)
        if frame0.image.ndim != frame1.image.ndim:
            self._reject('channels', 'one camera sends grey, the other colour images')
        elif self._settings.use_camera_info and None in self._info:
            self._reject('no camera_info', 'waiting for CameraInfo of both cameras')
        elif self._slot.put((frame0, frame1)):
            self._monitor.pair_replaced()
            if self._throttle.allow('replaced'):  # the design, not a fault: INFO
                self.get_logger().info(
                    'pairs arrive faster than they are processed; the newest wins '
                    f'({self._slot.replaced} replaced so far; expected_rate_hz sets when '
                    'the output rate is too low)')

    def _on_info(self, msg: CameraInfo, cam: int) -> None:
        self._info_received[cam] += 1
        yaml_camera = (self._state.pipeline.rig.cam0, self._state.pipeline.rig.cam1)[cam]
        try:
            camera = conversions.camera_from_info(msg, fov_deg=yaml_camera.fov_deg,
                                                  mask=yaml_camera.mask)
        except ValueError as exc:
            self._reject('camera_info', f'cam{cam}/camera_info: {exc}')
            return
        with self._lock:
            # A CameraInfo equal up to numeric noise is no new calibration (drivers that
            # publish K with jitter in the last digits would rebuild the maps every frame).
            if self._info[cam] is None or not camera.close_to(self._info[cam]):
                self._info[cam], self._info_pending = camera, True
                self._sizes[cam] = (camera.width, camera.height)

    # -- worker thread: rebuild, compute, publish ----------------------------------------

    def _current_state(self) -> State:
        self._commit_pending()  # a parameter change, whole, between two frames
        ready = self._tracker.take_ready() if self._tracker is not None else None
        if ready is not None:  # the corrected rig's pipeline, built meanwhile: swap now
            pipeline, self._config = ready
            self._state = self._state_of(pipeline)
        with self._lock:
            cameras = list(self._info) if self._info_pending else None
            self._info_pending = False
        old = self._state
        if cameras is None or None in cameras or (cameras[0].close_to(old.pipeline.rig.cam0) and
                               cameras[1].close_to(old.pipeline.rig.cam1)):
            return old
        try:
            config = self._config.with_cameras(*cameras)
            if isinstance(old.pipeline, PipelineProcess):  # rebuilt inside the child
                pipe = old.pipeline.rebuild(config)
            else:
                pipe = rebuilt_pipeline(old.pipeline, config, **self._needs())
        except Exception as exc:  # a rig the intrinsics make invalid, or out of memory
            # Keep computing with the old rig, and take the images of its size again,
            # unless newer CameraInfo came in meanwhile: its sizes stand, and the next
            # pair tries the rig it gives.
            with self._lock:
                if not self._info_pending:
                    self._sizes = [(c.width, c.height) for c in (old.pipeline.rig.cam0,
                                                                 old.pipeline.rig.cam1)]
            self._reject('camera_info', f'the rig with the CameraInfo intrinsics: {exc}; '
                         'the YAML rig stays in use')
            return old
        self._state, self._rebuilds = self._state_of(pipe), self._rebuilds + 1
        if self._throttle.allow('rebuild'):
            self.get_logger().info(f'maps rebuilt from CameraInfo ({self._rebuilds} so far)')
        return self._state

    def _process(self, job) -> None:
        try:
            with self._frame_lock:
                self._process_frame(job)
        finally:  # a change made during the frame applies as it ends, frames or not
            self.commit_if_free()

    def _process_frame(self, job) -> None:
        frame0, frame1 = job
        state = self._current_state()
        generation = self._generation
        try:
            state.pipeline.check_images(frame0.image, frame1.image)
        except ValueError as exc:
            raise Rejected('size', str(exc)) from None
        listening = self._listening()
        if isinstance(state.pipeline, StereoPipeline) and state.pipeline.compute_range:
            # no range while no output that needs it has a subscriber
            wanted = outputs.pipeline_needs(self._settings, listening)['with_range']
            result = state.pipeline(frame0.image, frame1.image, with_range=wanted)
        else:
            result = state.pipeline(frame0.image, frame1.image)
        start = time.perf_counter()
        if not self._publish(state, frame0.header, result, frame1.header.frame_id,
                             listening):
            return
        self._published_generation = generation
        stages = {'convert': frame0.convert_s + frame1.convert_s,
                  **{k: v for k, v in result.timings.items() if k != 'total'},
                  'publish': time.perf_counter() - start}
        residual = result.orthogonal_median
        fault = getattr(result, 'fault', None)
        if fault is not None:
            self._log_throttled('camera fault', f'{fault}; every pixel published invalid')
        self._monitor.frame_published(
            now_s=self._now_s(), stamp_s=stamp_to_ns(frame0.header.stamp) * 1e-9,
            stage_times_s=stages,
            orthogonal_median_px=residual if math.isfinite(residual) else None, fault=fault,
            pixels=pixel_shares(result))
        if self._tracker is not None:
            self._tracker.observe(state.pipeline, self._config, result)

    def _on_worker_error(self, job, exc: BaseException) -> None:
        if isinstance(exc, Rejected):
            self._reject(exc.reason, str(exc))
        else:
            self._reject('pipeline error', f'{type(exc).__name__}: {exc}', error=True)

    def frames(self, cam0_frame: str) -> tuple[str, str]:
        """``(cam0 frame, rect frame)`` ids for images whose cam0 frame id is
        ``cam0_frame``: ``frame_id`` and ``rect_frame_id`` where set."""
        return outputs.frame_ids(self._settings, cam0_frame)

    def _listening(self) -> frozenset:
        """The keys of the outputs with a subscriber now (the publish lock held: no
        publisher is destroyed meanwhile)."""
        with self._publish_lock:
            if self._closed:
                return frozenset()
            found = frozenset(key for key, publisher in self._outputs.items()
                              if publisher.get_subscription_count() > 0)
        self._monitor.set_listening(sorted(found))
        return found

    def _publish(self, state: State, header0: Header, result, cam1_frame: str = '',
                 listening=None) -> bool:
        built, transforms = outputs.frame_messages(state, self._settings, result, header0,
                                                   cam1_frame, only=listening)
        # the publishers of the outputs switched on (swapped with the settings, between
        # two frames)
        messages = [(self._outputs[o.key], message) for o, message in built
                    if o.key in self._outputs]
        # each frame's transform (rect, scan, views), when it changed
        changed = [(topic, transform) for topic, transform in transforms
                   if outputs.transform_key(transform) != self._transforms_sent.get(topic)]
        cam1_frame = cam1_frame or 'cam1'
        self._log_transform(header0.frame_id, cam1_frame)  # when it changed: launch files
        self._log_other_transforms(transforms[1:])
        # destroy_node takes the same lock: no publish on a destroyed publisher.
        with self._publish_lock:
            if self._closed or not self._active:  # deactivated during the frame: dropped
                return False
            try:
                for publisher, message in messages:
                    publisher.publish(message)
                for topic, transform in changed:  # when it changes; latched
                    self._transform_publisher(topic).publish(transform)
                    self._transforms_sent[topic] = outputs.transform_key(transform)
            except Exception:
                if self.context.ok():
                    raise
                return False  # Ctrl-C shut the context down under this publish
        return True

    def _log_transform(self, cam0_frame: str, cam1_frame: str = '') -> None:
        """Log the static_transform_publisher line of the rect frame, once for each set of
        frames and rotation (at start-up with frame_id, then whenever they change); with
        publish_erp, cam1's rect frame's too (cam1/image_erp lies in it)."""
        parent, child = self.frames(cam0_frame)
        rig = self._state.pipeline.rig
        logged = (parent, child, self._state.rect_quaternion)  # made once per pipeline
        if logged != self._transform_logged:
            self._transform_logged = logged
            command = static_transform_command(rig, parent, child)
            self.get_logger().info(f'the ERP outputs are in {child}, {parent} turned by R_rect0 '
                                   f'(on {self._topics("rect_transform")}); for /tf_static: '
                                   f'{command}')
        logged = (cam1_frame, tuple(rig.R_rect1.ravel())) if cam1_frame and \
            self._settings.publish_erp else None
        if logged is not None and logged != self._transform1_logged:
            self._transform1_logged = logged
            command = static_transform_command(rig, cam1_frame, cam1_frame + RECT_SUFFIX, cam=1)
            self.get_logger().info(f'cam1/image_erp is in {cam1_frame}{RECT_SUFFIX}, '
                                   f'{cam1_frame} turned by R_rect1; for /tf_static: {command}')

    def _log_other_transforms(self, transforms) -> None:
        """Log the static_transform_publisher line of the scan's and each view's frame,
        once for each set of frames and rotation."""
        for topic, transform in transforms:
            key = outputs.transform_key(transform)
            if self._transforms_logged.get(topic) == key:
                continue
            self._transforms_logged[topic] = key
            parent, child = key[0], key[1]
            command = transform_command(key[2:], parent, child)
            self.get_logger().info(f'{child} is {parent} turned (on {topic}); for /tf_static: '
                                   f'{command}')

    # -- diagnostics (timer, 1 Hz) ---------------------------------------------------------

    def _cameras_status(self, now_s: float) -> DiagnosticStatus:
        values, silent = [], []
        for cam in (0, 1):
            since = now_s - (self._last_seen_s[cam] or self._seen_from_s)
            values += [KeyValue(key=f'Received cam{cam}', value=str(self._received[cam])),
                       KeyValue(key=f'Time since last image cam{cam} (s)', value='%f' % since)]
            if self._settings.use_camera_info:
                values.append(KeyValue(key=f'CameraInfo received cam{cam}',
                                       value=str(self._info_received[cam])))
            if self._settings.stale_s > 0 and since > self._settings.stale_s:
                silent.append(f'cam{cam} ({self._image_topic(cam)}) silent for {since:.1f} s')
        values += [KeyValue(key='Map rebuilds', value=str(self._rebuilds)),
                   KeyValue(key='Clock jumps', value=str(self._jumps))]
        idle = self._monitor.idle
        message = f'Idle: {idle}; not subscribed' if idle else \
            '; '.join(silent) or 'Both cameras sending'
        return DiagnosticStatus(
            name=f"{self._full_name.lstrip('/')}: cameras", hardware_id=self._hardware_id,
            level=DiagnosticStatus.WARN if silent and not idle else DiagnosticStatus.OK,
            message=message, values=values)

    def _diagnostics_fallback(self) -> None:
        if time.monotonic() - self._diagnostics_sent_s >= DIAGNOSTICS_FALLBACK_S:
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        self._diagnostics_sent_s = time.monotonic()
        now = self.get_clock().now()
        now_s = now.nanoseconds * 1e-9
        if now_s < self._last_diagnostics_s or self._start_s <= 0.0 < now_s:
            # Simulated time: /clock began after start-up, or went back (a bag played
            # again). Silence and rates count from now, not from another epoch.
            self._start_s, self._last_seen_s, self._seen_from_s = now_s, [None, None], now_s
            self._monitor.restart(now_s)
        self._last_diagnostics_s = now_s
        expected, rate = self._settings.expected_rate_hz, self._monitor.output_rate_hz(now_s)
        if expected > 0 and rate is not None and rate < expected and not self._monitor.idle:
            self._log_throttled('rate', f'output rate {rate:.2f} Hz below expected_rate_hz '
                                f'{expected:.2f} Hz')
        array = self._monitor.to_diagnostics(now_s=now_s, stamp=now.to_msg(),
                                             sync=self._sync.stats)
        hint = self._sync_hint()
        if hint and array.status[0].level != DiagnosticStatus.OK:
            array.status[0].message += hint
        array.status[1].values += [
            KeyValue(key='Configuration generation', value=str(self._published_generation)),
            KeyValue(key='Configuration generation in use', value=str(self._generation))]
        lifecycle = self._lifecycle_state()
        if lifecycle is not None:  # a managed node
            array.status[1].values.append(KeyValue(key='Lifecycle state', value=lifecycle))
        backend = self._state.pipeline.backend
        if not measures_orthogonal(backend):  # no residual: max_orthogonal_px cannot apply
            array.status[1].values.append(KeyValue(
                key='Orthogonal residual', value=f'not measured: flow.backend '
                f'{backend.name!r} has no flow across the baseline (max_orthogonal_px does '
                'not apply)'))
        array.status.append(self._cameras_status(now_s))
        if self._tracker is not None:
            array.status.append(self._tracker.status(
                f"{self._full_name.lstrip('/')}: calibration", self._hardware_id))
        with self._publish_lock:  # destroy_node takes it too: no publish after it
            if not self._closed:
                self._diagnostics.publish(array)

    def _stop_built(self) -> None:
        """Stop the worker (within a second) and close the pipeline; no publish after."""
        if not self._built:
            return
        if not self._worker.stop(timeout_s=1.0):
            message = 'the worker is still computing a frame; not waiting'
            if self.context.ok():
                self.get_logger().warning(message)
            else:  # after a SIGINT the context is gone: /rosout cannot take it
                print(f'[{self.get_name()}] {message}', file=sys.stderr)
        with self._publish_lock:
            self._closed = True
        if isinstance(self._state.pipeline, PipelineProcess):
            self._state.pipeline.close()

    def _destroy_built(self) -> None:
        """Destroy what :meth:`_build` made (after :meth:`_stop_built`): the node is as
        before it (a managed node's cleanup)."""
        for entity in getattr(self, '_entities', ()):
            if isinstance(entity, Timer):
                self.destroy_timer(entity)
            else:
                self.destroy_subscription(entity)
        for subscription in getattr(self, '_image_subscriptions', ()):
            self.destroy_subscription(subscription)
        publishers = [*getattr(self, '_outputs', {}).values(),
                      *getattr(self, '_transforms', {}).values()]
        if getattr(self, '_diagnostics', None) is not None:
            publishers.append(self._diagnostics)
        for publisher in publishers:
            self.destroy_publisher(publisher)
        self._entities, self._image_subscriptions, self._outputs = [], [], {}
        self._transforms, self._diagnostics = {}, None
        self._built = False

    @property
    def worker_busy(self) -> bool:
        """True while the worker thread is still running (inside a flow computation)."""
        return self._built and self._worker.alive


class DisparityNode(DisparityCore, Node):
    """The node; keyword arguments go to ``rclpy.node.Node`` (``context``, overrides ...).

    Raises:
        ConfigError: a parameter value that is not allowed (the node is destroyed).
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._build(self._declare_parameters())
        except BaseException:
            Node.destroy_node(self)
            raise

    def destroy_node(self) -> None:
        """Stop the worker (within a second), then destroy publishers and the node."""
        self._stop_built()
        super().destroy_node()


def main(args=None) -> int:
    """Console script: run the node until Ctrl-C or ROS shutdown.

    Returns 0 after a clean shutdown, 1 for a parameter that is not allowed, 2 when
    ROS itself cannot start (e.g. a params file its parser refuses); no traceback.

    A flow computation cannot be interrupted: when the worker is still inside one a
    second after the shutdown request (RAFT on a CPU takes seconds), the process ends
    at once with the exit code, instead of tearing down the interpreter under a running
    torch thread (which aborts).
    """
    return spin_node(DisparityNode, NODE_NAME, args, still_busy=lambda node: node.worker_busy)
