"""Recordings: the pipeline over a rosbag2, and the node's outputs into one
(``sphstereo bag``; docs/node.md, "Recordings").

The storage is read and written by ``rosbags`` (pure Python, both of rosbag2's storage
formats, MCAP and sqlite3); the messages are turned to and from CDR by
``rclpy.serialization`` with the real message classes the node publishes. The pairing
(:class:`~sphstereo_ros.ros.sync.StereoSync`), the image conversions, the pipeline and
every output message are the node's own code, so a bag gives what the node fed by a
player publishes. Unlike the live node, nothing is dropped for being late: every pair
is computed, at the pipeline's own rate.

Messages are streamed one at a time in the bag's time order; memory does not grow with
the length of the recording. The output is written into a hidden folder beside OUT and
renamed to OUT when complete: an error or an interruption leaves no partial OUT.
"""
from __future__ import annotations

import os
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from ..config import node_config, pipeline_config
from ..geometry.rig import rect_quaternion
from ..pipelines import make_pipeline
from . import outputs
from .disparity_node import (Rejected, State, compressed_for_pipeline, image_for_pipeline,
                             pixel_shares)
from .sync import StereoSync, stamp_to_ns

#: The storage formats OUT can have (``--storage``), rosbag2's names.
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
#: The camera message types a bag may hold, rosbag2's type names.
CAMERA_TYPES = {'sensor_msgs/msg/Image': Image,
                'sensor_msgs/msg/CompressedImage': CompressedImage}
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class BagError(ValueError):
    """A recording that cannot be read, or an OUT that cannot be written: one line."""


def type_name(cls: type) -> str:
    """rosbag2's name of a ROS message class: ``sensor_msgs/msg/Image``."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def bag_topic(name: str) -> str:
    """The absolute topic name a node in the root namespace has for ``name``."""
    return '/' + name.lstrip('/')


def open_reader(path) -> Reader:
    """The opened rosbag2 at ``path``.

    Raises:
        BagError: not a folder, no rosbag2 metadata, a storage that cannot be read.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: not a rosbag2 folder (a folder with metadata.yaml)')
    if not (path / 'metadata.yaml').is_file():
        raise BagError(f'{path}: not a rosbag2 folder (no metadata.yaml)')
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags' own errors, and what a corrupt file raises
        raise BagError(f'{path}: cannot read it ({type(exc).__name__}: {_first_line(exc)})'
                       ) from None
    return reader


def _first_line(exc: BaseException) -> str:
    """The first line of an exception's text (a YAML error's next lines draw a caret)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


def topic_table(reader: Reader) -> str:
    """``'/a' (type), '/b' (type)``: what a bag holds, for an error message."""
    topics = sorted({(c.topic, c.msgtype) for c in reader.connections})
    return ', '.join(f'{topic} ({kind})' for topic, kind in topics) or 'no topics'


def camera_connection(reader: Reader, topic: str, what: str):
    """The connection of camera topic ``topic`` (``what``: its option, for the error).

    Raises:
        BagError: the topic is missing or not an Image or CompressedImage topic.
    """
    found = [c for c in reader.connections if c.topic == topic]
    if not found:
        raise BagError(f'{what} {topic}: not in the bag; it has {topic_table(reader)}')
    wrong = [c.msgtype for c in found if c.msgtype not in CAMERA_TYPES]
    if wrong:
        raise BagError(f'{what} {topic}: a {wrong[0]} topic; expected '
                       f"{' or '.join(CAMERA_TYPES)}")
    return found


class BagOut:
    """A rosbag2 written into a hidden folder beside ``out`` and renamed to it by
    :meth:`commit`; :meth:`abort` removes it.

    Raises:
        BagError: ``out`` exists, or its folder cannot be written.
    """

    def __init__(self, out, storage: str = 'mcap'):
        self.out = Path(out)
        if storage not in STORAGES:
            raise BagError(f'--storage {storage}: expected one of {", ".join(STORAGES)}')
        if self.out.exists() or self.out.is_symlink():
            raise BagError(f'--out {self.out}: exists; give a new folder')
        # the bag is made as a folder of OUT's name (rosbag2 names its storage file after
        # it) inside a hidden folder beside OUT
        self._staging = self.out.parent / f'.{self.out.name}.{os.getpid()}.' \
                                          f'{uuid.uuid4().hex[:8]}.partial'
        try:
            self._staging.mkdir(parents=True)
            self._writer = Writer(self._staging / self.out.name, version=9,
                                  storage_plugin=STORAGES[storage])
            self._writer.open()
        except Exception as exc:  # OSError, and rosbags' own
            shutil.rmtree(self._staging, ignore_errors=True)
            raise BagError(f'--out {self.out}: cannot write it ({exc})') from None
        self._connections = {}
        self.written = 0

    def write(self, topic: str, message, stamp_ns: int) -> None:
        """Write ``message`` on ``topic`` at bag time ``stamp_ns``."""
        self.write_raw(topic, type_name(type(message)), serialize_message(message), stamp_ns)

    def write_raw(self, topic: str, msgtype: str, data: bytes, stamp_ns: int) -> None:
        """Write CDR ``data`` of type ``msgtype`` on ``topic`` (a copied input)."""
        key = (topic, msgtype)
        if key not in self._connections:
            self._connections[key] = self._writer.add_connection(topic, msgtype,
                                                                 typestore=_TYPESTORE)
        self._writer.write(self._connections[key], int(stamp_ns), data)
        self.written += 1

    def commit(self) -> Path:
        """Close the bag and rename it to ``out``."""
        self._writer.close()
        os.rename(self._staging / self.out.name, self.out)
        os.rmdir(self._staging)
        return self.out

    def abort(self) -> None:
        """Close and remove what was written."""
        try:
            self._writer.close()
        except Exception:  # a half-written bag: it goes anyway
            pass
        shutil.rmtree(self._staging, ignore_errors=True)


@dataclass
class BagSummary:
    """What :func:`process_bag` did."""

    pairs: int = 0
    dropped: dict = field(default_factory=dict)  # reason -> messages or pairs dropped
    outputs_written: int = 0
    seconds: float = 0.0  # streaming: from the first message read to OUT complete
    setup_seconds: float = 0.0  # before: the bag opened, the pipeline built
    out: Path | None = None


def settings_of(params: dict):
    """``(pipeline config, node settings)`` of flat parameters, as the node reads them
    (a key the node does not have is refused as the node refuses it)."""
    from .node_params import check_known
    check_known(params, 'disparity_node')
    return pipeline_config(params), node_config(params)


def process_bag(inp, out, params: dict, *, storage: str = 'mcap', copy_inputs: bool = False,
                cam_topics=(None, None), progress=None,
                summary: BagSummary | None = None) -> BagSummary:
    """Run the pipeline of ``params`` (flat parameters, a params file's) over the camera
    topics of the rosbag2 ``inp`` and write the node's outputs into the rosbag2 ``out``.

    Args:
        cam_topics: the camera topics, overriding ``topics.cam0_image`` /
            ``topics.cam1_image`` (None: theirs).
        progress: optional ``callable(done_ns, total_ns, pairs)``, after each pair.
        summary: a :class:`BagSummary` to fill as it goes (how far it got, if it is
            interrupted); a new one by default.

    Raises:
        BagError: a recording that cannot be read, a camera topic that is missing or of
            the wrong type, no pair within the tolerance, an OUT that cannot be written.
        ConfigError: parameters the node would refuse (sphstereo_ros.params).
    """
    config, settings = settings_of(params)
    topics = [bag_topic(given or settings.topics[f'cam{cam}_image'])
              for cam, given in enumerate(cam_topics)]
    reader = open_reader(inp)
    summary = BagSummary() if summary is None else summary
    start = time.perf_counter()
    try:
        connections = [camera_connection(reader, topic, f'--cam{cam}-topic')
                       for cam, topic in enumerate(topics)]
        by_id = {c.id: cam for cam, found in enumerate(connections) for c in found}
        info_ids = _info_connections(reader, settings) if settings.use_camera_info else {}
        replay = _Replay(config, settings, make_pipeline(config,
                                                         **outputs.pipeline_needs(settings)))
        sync = StereoSync(approximate=settings.approximate_sync,
                          tolerance_s=settings.sync_tolerance_s, queue_size=settings.queue_size)
        writer = BagOut(out, storage)
        summary.setup_seconds = time.perf_counter() - start
        start = time.perf_counter()
        try:
            _stream(reader, connections, by_id, info_ids, sync, replay, writer, summary,
                    copy_inputs, progress)
            stats = sync.stats
            for cam in (0, 1):
                if stats.dropped[cam]:
                    summary.dropped[f'unpaired cam{cam}'] = stats.dropped[cam] + \
                        stats.queued[cam]
            if summary.pairs == 0:
                raise BagError(f'{inp}: no pair found on {topics[0]} and {topics[1]} '
                               f'{_tolerance_text(settings)}{_gap_text(reader, by_id)}')
            if replay.monitor is not None:  # the state at the end of the recording
                replay.next_diagnostics_ns = replay.last_ns
                _diagnostics_due(replay, sync, writer, replay.last_ns)
            summary.outputs_written = writer.written
            summary.out = writer.commit()
        except BaseException:
            writer.abort()
            raise
    finally:
        reader.close()
        summary.seconds = time.perf_counter() - start
    return summary


def _info_connections(reader, settings) -> dict:
    """``{connection id: cam}`` of the CameraInfo topics (``topics.camN_info``), which
    ``use_camera_info`` needs.

    Raises:
        BagError: one of them is missing.
    """
    found = {}
    for cam in (0, 1):
        topic = bag_topic(settings.topics[f'cam{cam}_info'])
        mine = [c for c in reader.connections if c.topic == topic and
                c.msgtype == 'sensor_msgs/msg/CameraInfo']
        if not mine:
            raise BagError(f'use_camera_info is true but {topic} (sensor_msgs/msg/CameraInfo)'
                           f' is not in the bag; it has {topic_table(reader)}')
        found.update({c.id: cam for c in mine})
    return found


class _Replay:
    """The node's worker state over a recording: the pipeline in use, and CameraInfo's
    intrinsics taken as the node takes them (``use_camera_info``)."""

    def __init__(self, config, settings, pipeline):
        self.config, self.settings = config, settings
        self.infos = [None, None]
        self._use(pipeline)
        self.monitor = None  # made at the first camera message: its stamp starts the clock
        self.next_diagnostics_ns = self.last_ns = None

    def start_monitor(self, stamp_ns: int) -> None:
        """The node's diagnostics on the bag's clock (the input stamps), from ``stamp_ns``."""
        from .diagnostics import Limits, PipelineMonitor
        settings, backend = self.settings, self.state.pipeline.backend
        name = 'disparity_node'
        self.monitor = PipelineMonitor(
            node_name=name, hardware_id=settings.hardware_id or '/' + name,
            device=backend.device, backend=backend.name,
            limits=Limits(expected_rate_hz=settings.expected_rate_hz,
                          max_latency_s=settings.max_latency_s,
                          max_orthogonal_px=settings.max_orthogonal_px,
                          stale_s=settings.stale_s), start_s=stamp_ns * 1e-9)
        self.next_diagnostics_ns = stamp_ns + DIAGNOSTICS_EVERY_NS

    def _use(self, pipeline) -> None:
        self.state = State(pipeline=pipeline, prepared=outputs.prepare(pipeline, self.settings),
                           rect_quaternion=rect_quaternion(pipeline.rig))
        self.sizes = [(c.width, c.height) for c in (pipeline.rig.cam0, pipeline.rig.cam1)]

    def camera_info(self, message, cam: int) -> str | None:
        """Take cam's CameraInfo; the maps are rebuilt when both cameras have one that
        differs from the rig in use. Returns the reason of a refusal, or None."""
        from ..pipelines import rebuilt_pipeline
        from . import conversions
        rig = self.state.pipeline.rig
        yaml_camera = (rig.cam0, rig.cam1)[cam]
        try:
            camera = conversions.camera_from_info(message, fov_deg=yaml_camera.fov_deg,
                                                  mask=yaml_camera.mask)
        except ValueError:
            return 'camera_info'
        if self.infos[cam] is not None and camera.close_to(self.infos[cam]):
            return None
        self.infos[cam] = camera
        if None in self.infos or (self.infos[0].close_to(rig.cam0) and
                                  self.infos[1].close_to(rig.cam1)):
            return None
        try:
            config = self.config.with_cameras(*self.infos)
            pipeline = rebuilt_pipeline(self.state.pipeline, config,
                                        **outputs.pipeline_needs(self.settings))
        except Exception:  # a rig the intrinsics make invalid: the YAML rig stays
            return 'camera_info'
        self._use(pipeline)
        return None

    @property
    def waiting(self) -> bool:
        """True while ``use_camera_info`` waits for a camera's CameraInfo."""
        return self.settings.use_camera_info and None in self.infos


#: Bag time between two /diagnostics arrays, as the node's 1 Hz.
DIAGNOSTICS_EVERY_NS = 1_000_000_000


def _diagnostics_due(replay, sync, writer, stamp_ns: int) -> None:
    """Write /diagnostics for every second of bag time up to ``stamp_ns``."""
    while stamp_ns >= replay.next_diagnostics_ns:
        at = replay.next_diagnostics_ns
        stamp = Header().stamp
        stamp.sec, stamp.nanosec = at // 10**9, at % 10**9
        writer.write('/diagnostics', replay.monitor.to_diagnostics(
            now_s=at * 1e-9, stamp=stamp, sync=sync.stats), at)
        replay.next_diagnostics_ns = at + DIAGNOSTICS_EVERY_NS


def _count(summary, reason: str) -> None:
    summary.dropped[reason] = summary.dropped.get(reason, 0) + 1


def _stream(reader, connections, by_id, info_ids, sync, replay, writer, summary,
            copy_inputs, progress) -> None:
    """Feed every camera message to ``sync`` (and CameraInfo to ``replay``); compute and
    write each pair's outputs (with ``copy_inputs``, every message of the bag is copied
    too, as it is)."""
    from sensor_msgs.msg import CameraInfo
    settings = replay.settings
    wanted = [c for found in connections for c in found] + \
        [c for c in reader.connections if c.id in info_ids]
    if copy_inputs:
        wanted = list(reader.connections)
    first, total = reader.start_time, max(1, reader.duration)
    transforms_sent = {}
    for connection, timestamp, data in _messages(reader, wanted):
        if copy_inputs:
            writer.write_raw(connection.topic, connection.msgtype, data, timestamp)
        if connection.id in info_ids:
            refused = replay.camera_info(deserialize_message(data, CameraInfo),
                                         info_ids[connection.id])
            if refused:
                _count(summary, refused)
            continue
        cam = by_id.get(connection.id)
        if cam is None:
            continue
        message = deserialize_message(data, CAMERA_TYPES[connection.msgtype])
        if replay.monitor is None:
            replay.start_monitor(timestamp)
        _diagnostics_due(replay, sync, writer, timestamp)
        replay.last_ns = timestamp
        for pair in sync.add(cam, stamp_to_ns(message.header.stamp), message):
            replay.monitor.pair_received(now_s=timestamp * 1e-9, stamp_s=pair.stamp0_ns * 1e-9)
            if replay.waiting:  # as the node: pairs wait for both CameraInfo
                _count(summary, 'no camera_info')
                continue
            images = []
            try:
                for index, msg in enumerate((pair.payload0, pair.payload1)):
                    convert = compressed_for_pipeline if isinstance(msg, CompressedImage) \
                        else image_for_pipeline
                    images.append(convert(msg, replay.sizes[index], settings.image_bit_depth))
            except Rejected as exc:
                _count(summary, f'bad image ({exc.reason})')
                replay.monitor.rejected(exc.reason)
                continue
            state = replay.state
            result = state.pipeline(*images)
            header0 = pair.payload0.header
            built, transforms = outputs.frame_messages(state, settings, result, header0,
                                                       pair.payload1.header.frame_id)
            stamp_ns = stamp_to_ns(header0.stamp)
            for output, message_out in built:
                writer.write(bag_topic(output.topic_of(settings)), message_out, stamp_ns)
            for topic, transform in transforms:  # as the node: when a frame changes
                sent = outputs.transform_key(transform)
                if transforms_sent.get(topic) != sent:
                    writer.write(bag_topic(topic), transform, stamp_ns)
                    transforms_sent[topic] = sent
            residual = result.orthogonal_median
            replay.monitor.frame_published(
                now_s=timestamp * 1e-9, stamp_s=stamp_ns * 1e-9,
                stage_times_s={k: v for k, v in result.timings.items() if k != 'total'},
                orthogonal_median_px=residual if np.isfinite(residual) else None,
                fault=getattr(result, 'fault', None), pixels=pixel_shares(result))
            summary.pairs += 1
            if progress is not None:
                progress(timestamp - first, total, summary.pairs)


def _messages(reader, connections):
    """``reader.messages(connections=...)``, a storage that fails on the way a
    :class:`BagError`."""
    messages = reader.messages(connections=connections)
    count = 0
    while True:
        try:
            item = next(messages)
        except StopIteration:
            return
        except Exception as exc:  # rosbags' errors and what a corrupt file raises
            raise BagError(f'{reader.path}: cannot read it after {count} messages '
                           f'({type(exc).__name__}: {_first_line(exc)})') from None
        count += 1
        yield item


def bag_disparities(path) -> list:
    """``[(stamp ns, disparity, truth)]`` of a bag's ``/disparity`` messages that have a
    ``/gt/disparity`` of the same header stamp, in stamp order: float32 ``(H, W)``, NaN
    where invalid or undefined.

    Raises:
        BagError: the bag cannot be read, either topic is missing, or no stamp has both.
    """
    from stereo_msgs.msg import DisparityImage
    from . import conversions
    reader = open_reader(path)
    try:
        topics = {c.topic for c in reader.connections}
        for topic in ('/disparity', '/gt/disparity'):
            if topic not in topics:
                raise BagError(f'{path}: no {topic} topic; it has {topic_table(reader)}')
        wanted = [c for c in reader.connections if c.topic in ('/disparity', '/gt/disparity')]
        estimates, truths = {}, {}
        for connection, _, data in _messages(reader, wanted):
            if connection.topic == '/disparity':
                message = deserialize_message(data, DisparityImage)
                pixels = conversions.image_to_numpy(message.image).astype(np.float32)
                estimates[stamp_to_ns(message.header.stamp)] = np.where(
                    pixels >= 0, pixels, np.float32(np.nan))  # -1: invalid
            else:
                message = deserialize_message(data, Image)
                truths[stamp_to_ns(message.header.stamp)] = \
                    conversions.image_to_numpy(message).astype(np.float32)
    finally:
        reader.close()
    both = sorted(set(estimates) & set(truths))
    if not both:
        raise BagError(f'{path}: no /disparity has a /gt/disparity of its stamp')
    return [(stamp, estimates[stamp], truths[stamp]) for stamp in both]


#: The frame ids and rate of a synthetic recording (sim_node's defaults).
SYNTHETIC_FRAMES = ('cam0_optical_frame', 'cam1_optical_frame')
SYNTHETIC_RATE_HZ = 10.0
SYNTHETIC_START_NS = 1_000_000_000_000


def write_dataset_bag(dataset, out, *, storage: str = 'mcap') -> Path:
    """A rosbag2 of a dataset folder (:class:`~sphstereo_ros.synthetic.reader.Dataset`):
    ``/cam0/image_raw`` and ``/cam1/image_raw`` (rgb8), ``/cam0/camera_info`` and
    ``/cam1/camera_info`` where CameraInfo can describe the cameras, and the ground truth
    on ``/gt/disparity`` (32FC1 on the ERP grid, NaN where undefined or sky: what
    ``sphstereo eval`` does not score; cam0's rect frame), one pair every 0.1 s from
    1000 s on, with sim_node's frame ids."""
    from ..schema import RECT_SUFFIX
    from . import conversions
    writer = BagOut(out, storage)
    try:
        rig = dataset.rig
        infos = []
        for camera, frame in zip((rig.cam0, rig.cam1), SYNTHETIC_FRAMES):
            try:
                infos.append(conversions.camera_to_info(camera, frame_id=frame))
            except ValueError:  # a model CameraInfo cannot describe
                infos.append(None)
        for index in range(len(dataset)):
            item = dataset.read_frame(index)
            stamp_ns = SYNTHETIC_START_NS + round(index * 1e9 / SYNTHETIC_RATE_HZ)
            stamp = Header().stamp  # a builtin_interfaces/Time
            stamp.sec, stamp.nanosec = stamp_ns // 10**9, stamp_ns % 10**9
            for cam, frame in enumerate(SYNTHETIC_FRAMES):  # as a driver: info first
                if infos[cam] is not None:
                    infos[cam].header = Header(stamp=stamp, frame_id=frame)
                    writer.write(f'/cam{cam}/camera_info', infos[cam], stamp_ns)
            for cam, (image, frame) in enumerate(zip((item.image0, item.image1),
                                                     SYNTHETIC_FRAMES)):
                writer.write(f'/cam{cam}/image_raw', conversions.numpy_to_image(
                    image, 'rgb8', header=Header(stamp=stamp, frame_id=frame)), stamp_ns)
            truth = np.asarray(item.disparity, np.float32)
            if item.sky is not None:  # not scored (docs/conventions.md, "Metrics")
                truth = np.where(item.sky, np.float32(np.nan), truth)
            writer.write('/gt/disparity', conversions.numpy_to_image(
                truth, '32FC1',
                header=Header(stamp=stamp, frame_id=SYNTHETIC_FRAMES[0] + RECT_SUFFIX)),
                stamp_ns)
        return writer.commit()
    except BaseException:
        writer.abort()
        raise


def _tolerance_text(settings) -> str:
    if settings.approximate_sync:
        return f'within sync_tolerance_s {settings.sync_tolerance_s:g} s'
    return 'with equal stamps (approximate_sync is false)'


def _gap_text(reader, by_id) -> str:
    """``'; the nearest stamps of the two cameras are 66.7 ms apart'`` (a second pass
    over the camera stamps, only for the error)."""
    stamps = ([], [])
    wanted = [c for c in reader.connections if c.id in by_id]
    for connection, _, data in _messages(reader, wanted):
        message = deserialize_message(data, CAMERA_TYPES[connection.msgtype])
        stamps[by_id[connection.id]].append(stamp_to_ns(message.header.stamp))
    if not stamps[0] or not stamps[1]:
        missing = 0 if not stamps[0] else 1
        return f'; cam{missing} has no message'
    one, other = np.sort(np.array(stamps[0])), np.sort(np.array(stamps[1]))
    at = np.clip(np.searchsorted(other, one), 1, len(other) - 1) if len(other) > 1 else \
        np.zeros(len(one), int)
    gaps = np.abs(one - other[at])
    if len(other) > 1:
        gaps = np.minimum(gaps, np.abs(one - other[at - 1]))
    return f'; the nearest stamps of the two cameras are {gaps.min() / 1e6:.1f} ms apart'


__all__ = ['BagError', 'BagOut', 'BagSummary', 'CAMERA_TYPES', 'STORAGES',
           'bag_disparities', 'bag_topic', 'camera_connection', 'open_reader', 'process_bag', 'topic_table',
           'type_name']
