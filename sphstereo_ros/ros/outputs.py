"""disparity_node's outputs, one record each: what every list of outputs is derived from.

An :class:`Output` says which message goes out on which topic (``topics.<key>``), which
parameter switches it on, in which frame it lies, what it needs every result of the
pipeline to hold, what it prepares once per pipeline and how one frame's message is
built. From :data:`OUTPUTS` come the node's publishers, lazy work's subscriber check,
what the pipeline computes (:func:`pipeline_needs`), the messages of a frame, the tests'
list of topics and the topics table of docs/node.md (:func:`markdown_table`). Adding an
output is one record and its builder here, and its two rows (``publish_*`` and
``topics.*``) in :mod:`sphstereo_ros.schema` (docs/code.md, "Adding a node output").
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

import cv2
import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, LaserScan, PointCloud2
from std_msgs.msg import Header
from stereo_msgs.msg import DisparityImage

from .. import schema
from ..geometry import triangulation
from ..geometry.rig import quaternion_from_matrix
from ..geometry.views import (ScanSpec, depth_millimetres, scan_maps, scan_ranges, view_depth,
                              view_image, view_maps)
from ..params import ConfigError
from . import conversions

#: The frames an output can lie in: the rect frame (on the ERP grid, ``rect_frame_id``),
#: cam0's (``frame_id``), or cam1's rect frame (cam1's rectified image on the grid: cam1's
#: frame turned by R_rect1, parallel to the rect frame at cam1's centre; cam1's image
#: frame id + ``_rect``).
RECT, CAM0, RECT1 = 'rect', 'cam0', 'rect1'
#: ... the scan's frame (``scan.axes``' frame turned to x forward, y left, z up; that
#: frame's id + ``_scan``), and a view's (``view:<name>``: cam0's frame turned to the
#: view's axes, cam0's frame id + ``_view_<name>``).
SCAN, VIEW = 'scan', 'view:'
#: What an output can need in every result -> the keyword of ``pipelines.make_pipeline``.
NEEDS = {'erp': 'with_erp', 'range': 'with_range'}

OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
OUTPUT_QOS_TEXT = 'reliable, keep last 1, volatile'


@dataclass(frozen=True)
class Output:
    """One output of disparity_node.

    Attributes:
        key: its name: the topic is the parameter ``topics.<key>``.
        message: the ROS message class.
        switch: the bool parameter that switches it on (``publish_range``); None: always.
        frame: :data:`RECT` (the ERP grid, header ``rect_frame_id``), :data:`CAM0` or
            :data:`RECT1`.
        build: ``(frame: FrameOutputs, header) -> message`` for one result; ``header``
            has the result's stamp and the id of ``frame``.
        what: the docs' words after the message type (encoding, units, invalid pixels).
        needs: of :data:`NEEDS`: what every result must hold for it; or
            ``(settings) -> frozenset`` where that depends on other settings.
        prepare: ``(pipeline, settings) -> object``, once per pipeline and configuration
            (a rig's constant, built at start-up, at each rebuild and each change, never
            per frame); the builder finds it as ``frame.prepared(key)``. None: nothing to
            prepare.
        topic: the topic, for an output with no ``topics.<key>`` parameter (a view's).
    """

    key: str
    message: type
    switch: str | None
    frame: str
    build: Callable
    what: str
    needs: frozenset | Callable = frozenset()
    prepare: Callable | None = None
    topic: str | None = None

    def on(self, settings) -> bool:
        """True when ``settings`` (a :class:`~sphstereo_ros.config.NodeConfig`) switch it
        on."""
        return self.switch is None or bool(getattr(settings, self.switch))

    def needs_of(self, settings) -> frozenset:
        return self.needs(settings) if callable(self.needs) else self.needs

    def topic_of(self, settings) -> str:
        return self.topic if self.topic is not None else settings.topics[self.key]


class FrameOutputs:
    """What the builders of one frame's outputs share: the node's state, the pipeline's
    result, the settings, and what more than one builder makes (:meth:`shared`)."""

    def __init__(self, state, result, settings):
        self.state, self.result, self.settings = state, result, settings
        self._shared = {}

    @property
    def rig(self):
        return self.state.pipeline.rig

    def prepared(self, key: str):
        """What output ``key``'s ``prepare`` made for this pipeline."""
        return self.state.prepared[key]

    def shared(self, name: str, make: Callable):
        """``make()``, once per frame for each ``name``."""
        if name not in self._shared:
            self._shared[name] = make()
        return self._shared[name]


# -- the builders ----------------------------------------------------------------------------

def max_disparity(rig, min_range_m: float) -> float:
    """DisparityImage.max_disparity, pixels: the disparity of a point at the minimum range.

    With no minimum range (0) the bound is the length of the ERP grid along the
    disparity axis: EACS refuses a match outside the grid (``eacs.inside_image``), so no
    published disparity is larger.
    """
    if 0.0 < min_range_m <= rig.baseline:
        raise ConfigError(f'parameter depth.min_range_m: got {min_range_m!r}, expected 0 '
                          f'(no limit) or more than the baseline {rig.baseline:.6g} m')
    if min_range_m == 0.0:
        return float(rig.erp.width if rig.erp.disparity_axis == 0 else rig.erp.height)
    return triangulation.max_disparity_px(rig.erp, rig.baseline, min_range_m)


def colour_scale(rig, min_range_m: float) -> float:
    """The disparity shown in the hottest colour of the colour view: that of a point at
    the minimum range, or with none (0) of a point at twice the baseline."""
    return triangulation.max_disparity_px(rig.erp, rig.baseline, min_range_m or 2 * rig.baseline)


def colour_view(disparity: np.ndarray, max_disparity_px: float) -> np.ndarray:
    """(H, W, 3) uint8 BGR turbo colours of 0 .. max_disparity_px; black where invalid."""
    finite = np.isfinite(disparity)
    scaled = np.clip(np.where(finite, disparity, 0.0) * (255.0 / max_disparity_px), 0, 255)
    bgr = cv2.applyColorMap(scaled.astype(np.uint8), cv2.COLORMAP_TURBO)
    bgr[~finite] = 0
    return bgr


def _disparity_constants(pipeline) -> dict:
    rig = pipeline.rig
    return {'max_disparity': max_disparity(rig, pipeline.min_range_m),
            'valid_window': conversions.roi_from_mask(pipeline.maps.valid)}


def _disparity(frame: FrameOutputs, header) -> DisparityImage:
    def make():
        rig, constants = frame.rig, frame.prepared('disparity')
        return conversions.disparity_to_message(
            frame.result.disparity, header=header, f=rig.erp.f_alpha, t=rig.baseline,
            min_disparity=0.0, max_disparity=constants['max_disparity'],
            delta_d=frame.settings.delta_d, valid_window=constants['valid_window'])
    return frame.shared('disparity', make)


def _range(frame: FrameOutputs, header) -> Image:
    return frame.shared('range', lambda: conversions.numpy_to_image(
        frame.result.range_m, '32FC1', header=header))


def _confidence(frame: FrameOutputs, header) -> Image:
    confidence = getattr(frame.result, 'confidence', None)
    if confidence is None:  # a path that does not compute it: no pixel is vouched for
        confidence = np.full(frame.result.disparity.shape, np.nan, np.float32)
    return conversions.numpy_to_image(confidence, '32FC1', header=header)


def _points(frame: FrameOutputs, header) -> PointCloud2:
    """The cloud of ``points.*``: every ``stride``-th pixel of the ERP grid, organised or
    the valid points only, coloured from the cam0 ERP image."""
    options = frame.settings.points
    step = options['stride']
    return conversions.range_to_cloud(
        frame.result.range_m[::step, ::step], frame.prepared('points'), header=header,
        colours=frame.result.erp0[::step, ::step] if options['color'] else None,
        organized=options['organized'])


def _points_needs(settings) -> frozenset:
    return frozenset({'range', 'erp'} if settings.points['color'] else {'range'})


def _points_rays(pipeline, settings):
    """cam0's rays of the strided grid as x, y and z planes (the layout
    conversions.range_to_cloud builds from)."""
    step = settings.points['stride']
    rays = triangulation.cam0_rays(pipeline.rig.erp, pipeline.rig.R_rect0)[::step, ::step]
    return tuple(np.ascontiguousarray(rays[..., i]) for i in range(3))


# -- the scan and the views -------------------------------------------------------------------

def scan_limits(pipeline) -> tuple[float, float]:
    """``(range_min, range_max)`` of the scan: ``depth.min_range_m`` (else the baseline)
    and ``depth.max_range_m`` (else the range of a 1 px disparity across the baseline,
    B f_alpha: beyond it the rig does not tell distances apart)."""
    rig = pipeline.rig
    low = pipeline.min_range_m or rig.baseline
    high = pipeline.max_range_m or rig.baseline * rig.erp.f_alpha
    return float(low), float(high)


def _scan_prepare(pipeline, settings):
    rig, limits = pipeline.rig, scan_limits(pipeline)
    return scan_maps(ScanSpec(**settings.scan), rig.erp, rig.R_rect0, limits[0]), limits


def _scan(frame: FrameOutputs, header) -> LaserScan:
    maps, (low, high) = frame.prepared('scan')
    spec = maps.spec
    ranges = scan_ranges(frame.result.range_m, maps, low, high)
    return LaserScan(header=header, angle_min=math.radians(spec.angle_min_deg),
                     angle_max=math.radians(spec.angle_min_deg
                                            + (spec.count - 1) * spec.angle_increment_deg),
                     angle_increment=math.radians(spec.angle_increment_deg),
                     time_increment=0.0, scan_time=0.0, range_min=low, range_max=high,
                     ranges=ranges.tolist())


def _erp(cam: int) -> Callable:
    def build(frame: FrameOutputs, header) -> Image:
        erp = (frame.result.erp0, frame.result.erp1)[cam]
        return conversions.numpy_to_image(erp, 'rgb8' if erp.ndim == 3 else 'mono8',
                                          header=header)
    return build


def _colour(frame: FrameOutputs, header) -> Image:
    return conversions.numpy_to_image(
        colour_view(frame.result.disparity, frame.prepared('disparity_colour')), 'bgr8',
        header=header)


def _view_prepare(spec):
    def prepare(pipeline, settings):
        rig = pipeline.rig
        maps = view_maps(spec, rig.erp, rig.R_rect0, pipeline.maps.valid)
        if maps.seen == 0.0:
            raise ConfigError(
                f'views.{spec.name}: the view (yaw {spec.yaw_deg:g} deg, pitch '
                f'{spec.pitch_deg:g} deg, {spec.fov_deg:g} deg wide, from {spec.axes}) sees '
                "nothing of the cameras' common field of view; turn it towards it "
                '(docs/node.md, "Depth views")')
        return maps
    return prepare


def _view_depth(key: str):
    def build(frame: FrameOutputs, header) -> Image:
        maps = frame.prepared(key)
        depth = view_depth(frame.result.range_m, maps)
        if maps.spec.encoding == '16UC1':
            return conversions.numpy_to_image(depth_millimetres(depth), '16UC1', header=header)
        return conversions.numpy_to_image(depth, '32FC1', header=header)
    return build


def view_camera_info(spec, header) -> CameraInfo:
    """The CameraInfo of a view: plumb_bob with zero distortion, K and P of the view."""
    K = spec.K
    return CameraInfo(header=header, width=spec.width, height=spec.height,
                      distortion_model='plumb_bob', d=[0.0] * 5, k=K.ravel().tolist(),
                      r=np.eye(3).ravel().tolist(),
                      p=np.hstack([K, np.zeros((3, 1))]).ravel().tolist())


def _view_image(key: str):
    def build(frame: FrameOutputs, header) -> Image:
        image = view_image(frame.result.erp0, frame.prepared(key))
        return conversions.numpy_to_image(image, 'rgb8' if image.ndim == 3 else 'mono8',
                                          header=header)
    return build


def view_topic(name: str, what: str) -> str:
    """``views/<name>/<what>`` (``depth``, ``camera_info``, ``image``, ``transform``)."""
    return f'views/{name}/{what}'


def view_outputs(settings) -> tuple[Output, ...]:
    """The outputs of the views of ``settings`` (``views.names``): per view its depth, its
    CameraInfo and, with ``views.<name>.image``, the cam0 image resampled to it."""
    records = []
    for spec in settings.view_list:
        key, frame = view_topic(spec.name, 'depth'), VIEW + spec.name
        records += [
            Output(key, Image, None, frame, _view_depth(key), spec.encoding,
                   frozenset({'range'}), prepare=_view_prepare(spec), topic=key),
            Output(view_topic(spec.name, 'camera_info'), CameraInfo, None, frame,
                   lambda f, header, s=spec: view_camera_info(s, header), 'plumb_bob',
                   topic=view_topic(spec.name, 'camera_info'))]
        if spec.image:
            records.append(Output(view_topic(spec.name, 'image'), Image, None, frame,
                                  _view_image(key), 'rgb8 or mono8', frozenset({'erp'}),
                                  topic=view_topic(spec.name, 'image')))
    return tuple(records)


def _records(*outputs: Output) -> Mapping:
    return MappingProxyType({o.key: o for o in outputs})


#: Every output, by key, in the order a frame's messages are published.
OUTPUTS = _records(
    Output('disparity', DisparityImage, None, RECT, _disparity,
           'disparity in pixels along the baseline axis, -1 invalid',
           prepare=lambda pipeline, settings: _disparity_constants(pipeline)),
    Output('disparity_image', Image, 'publish_disparity_image', RECT,
           lambda frame, header: _disparity(frame, header).image,
           '32FC1, the disparity as a plain image: the `disparity` message\'s own pixels '
           '(-1 invalid), for tools that take no DisparityImage'),
    Output('range', Image, 'publish_range', RECT, _range,
           '32FC1, metres from cam0 along each ERP ray, NaN invalid', frozenset({'range'})),
    Output('depth', Image, 'publish_depth', RECT, _range,
           'deprecated: the same image as `range` (not a REP-118 depth image)',
           frozenset({'range'})),
    Output('confidence', Image, 'publish_confidence', RECT, _confidence,
           '32FC1, 0 .. 1 per valid pixel (docs/accuracy.md, "Confidence"), NaN invalid; '
           'the header of `disparity`'),
    Output('points', PointCloud2, 'publish_points', CAM0, _points,
           "x y z float32 in cam0's frame, organised H x W, NaN invalid",
           _points_needs, prepare=_points_rays),
    Output('cam0_erp', Image, 'publish_erp', RECT, _erp(0),
           'rgb8 or mono8, the rectified cam0 image', frozenset({'erp'})),
    Output('cam1_erp', Image, 'publish_erp', RECT1, _erp(1),
           'rgb8 or mono8, the rectified cam1 image', frozenset({'erp'})),
    Output('disparity_colour', Image, 'publish_disparity_colour', RECT, _colour,
           'bgr8 colour view (turbo from 0 to the disparity at `depth.min_range_m`, or at '
           'twice the baseline without one; black invalid)',
           prepare=lambda pipeline, settings: colour_scale(pipeline.rig,
                                                           pipeline.min_range_m)),
    Output('scan', LaserScan, 'publish_scan', SCAN, _scan,
           'the nearest valid point per angle in a height band (scan.*); range_min and '
           'range_max from depth.min_range_m and depth.max_range_m (else the baseline, and '
           'the range of a 1 px disparity); -inf / +inf beyond them, NaN no point (REP-117)',
           frozenset({'range'}), prepare=_scan_prepare),
)


# -- what follows from the records -------------------------------------------------------------

def frame_ids(settings, cam0_frame: str) -> tuple[str, str]:
    """``(cam0 frame, rect frame)`` ids for images whose cam0 frame id is
    ``cam0_frame``: ``frame_id`` and ``rect_frame_id`` where set."""
    parent = settings.frame_id or cam0_frame
    return parent, settings.rect_frame_id or parent + schema.RECT_SUFFIX


def frame_names(settings, cam0_frame: str, cam1_frame: str = '') -> dict:
    """The frame id of each frame an output can lie in (:data:`RECT` ..., ``view:<name>``)
    for images whose cam0 frame id is ``cam0_frame``."""
    parent, child = frame_ids(settings, cam0_frame)
    names = {RECT: child, CAM0: parent, RECT1: (cam1_frame or 'cam1') + schema.RECT_SUFFIX,
             SCAN: (child if settings.scan['axes'] == 'rect' else parent) + '_scan'}
    names.update({VIEW + v.name: f'{parent}_view_{v.name}' for v in settings.view_list})
    return names


def frame_messages(state, settings, result, header0, cam1_frame: str = '', *,
                   only=None) -> tuple:
    """``([(output, message)], [(topic, transform)])`` of one result: the message of every
    output ``settings`` switch on (of those whose key is in ``only``, when given: the node
    builds no message nobody takes), in publishing order, each with the stamp of
    ``header0`` (cam0's image header) and the frame id of its record; and the transforms
    of the frames they lie in (``geometry_msgs/TransformStamped``, cam0's frame the
    parent): the rect frame's on ``topics.rect_transform`` first, then the scan's and each
    view's. The node publishes them; ``sphstereo bag`` writes them all."""
    names = frame_names(settings, header0.frame_id, cam1_frame)
    frame = FrameOutputs(state, result, settings)
    messages = [(o, o.build(frame, Header(stamp=header0.stamp, frame_id=names[o.frame])))
                for o in switched_on(settings) if only is None or o.key in only]
    return messages, frame_transforms(state, settings, header0, names)


def frame_transforms(state, settings, header0, names: dict) -> list:
    """``[(topic, TransformStamped)]`` of the frames of :func:`frame_messages`."""
    parent = names[CAM0]
    header = Header(stamp=header0.stamp, frame_id=parent)
    transforms = [(settings.topics['rect_transform'], conversions.rotation_to_transform(
        state.rect_quaternion, parent=parent, child=names[RECT], header=header))]
    if settings.publish_scan:
        maps = state.prepared['scan'][0]
        transforms.append((settings.topics['scan_transform'], conversions.rotation_to_transform(
            quaternion_from_matrix(maps.rotation), parent=parent, child=names[SCAN],
            header=header)))
    for view in settings.view_list:
        maps = state.prepared[view_topic(view.name, 'depth')]
        transforms.append((view_topic(view.name, 'transform'),
                           conversions.rotation_to_transform(
                               quaternion_from_matrix(maps.rotation), parent=parent,
                               child=names[VIEW + view.name], header=header)))
    return transforms


def transform_key(transform) -> tuple:
    """What tells two transforms of one topic apart: frames and rotation (not the stamp)."""
    q = transform.transform.rotation
    return (transform.header.frame_id, transform.child_frame_id, q.x, q.y, q.z, q.w)


def switched_on(settings) -> tuple[Output, ...]:
    """The outputs ``settings`` switch on, in publishing order (the views' last)."""
    return tuple(o for o in OUTPUTS.values() if o.on(settings)) + view_outputs(settings)


def pipeline_needs(settings, only=None) -> dict:
    """The keywords of ``pipelines.make_pipeline`` (``with_erp``, ``with_range``) for the
    outputs ``settings`` switch on (of those whose key is in ``only``, when given)."""
    needs = set().union(*(o.needs_of(settings) for o in switched_on(settings)
                          if only is None or o.key in only))
    return {keyword: need in needs for need, keyword in NEEDS.items()}


def prepare(pipeline, settings) -> Mapping:
    """``{key: prepared}`` of the outputs ``settings`` switch on that prepare something.

    Raises:
        ConfigError: a view that sees nothing of the cameras' fields of view (naming it).
    """
    return MappingProxyType({o.key: o.prepare(pipeline, settings)
                             for o in switched_on(settings) if o.prepare is not None})


def default_topic(output: Output) -> str:
    """The topic of ``output`` unless ``topics.<key>`` says otherwise."""
    return schema.spec(f'topics.{output.key}').default


def message_type(cls: type) -> str:
    """``sensor_msgs/Image`` of a ROS message class."""
    return f"{cls.__module__.split('.')[0]}/{cls.__name__}"


#: Rows of the topics table for what disparity_node publishes besides :data:`OUTPUTS`.
OTHER_ROWS = (
    f"| `{schema.spec('topics.rect_transform').default}` | `geometry_msgs/TransformStamped`: "
    "the rect frame (child) in cam0's frame (parent), a rotation | cam0 (`frame_id`) | "
    'reliable, keep last 1, transient local (as `/tf_static`) | with the first output, and '
    'when the frames change |',
    f"| `{schema.spec('topics.scan_transform').default}` | `geometry_msgs/TransformStamped`: "
    "the scan's frame (child) in cam0's frame (parent), a rotation | cam0 (`frame_id`) | "
    'reliable, keep last 1, transient local | with the first scan, and when the frames '
    'change |',
    f"| `{view_topic('<name>', 'depth')}` | `sensor_msgs/Image`, the view's depth: 32FC1 "
    'metres (NaN invalid) or 16UC1 millimetres (0 invalid), `views.<name>.encoding` | the '
    "view's (cam0's frame id + `_view_<name>`) | " + OUTPUT_QOS_TEXT + ' | per name of '
    '`views.names` |',
    f"| `{view_topic('<name>', 'camera_info')}` | `sensor_msgs/CameraInfo`: plumb_bob, zero "
    "distortion, K and P of the view | the view's | " + OUTPUT_QOS_TEXT + ' | with the depth |',
    f"| `{view_topic('<name>', 'image')}` | `sensor_msgs/Image`, rgb8 or mono8: the cam0 "
    "image resampled to the view | the view's | " + OUTPUT_QOS_TEXT + ' | '
    '`views.<name>.image` |',
    f"| `{view_topic('<name>', 'transform')}` | `geometry_msgs/TransformStamped`: the view's "
    "frame (child) in cam0's frame (parent) | cam0 (`frame_id`) | reliable, keep last 1, "
    'transient local | with the first depth, and when the frames change |',
    '| `/diagnostics` | `diagnostic_msgs/DiagnosticArray`, 1 Hz | - | reliable, keep last 10 '
    '| always |',
)


def markdown_table() -> str:
    """The outputs table of docs/node.md, one row per record (then :data:`OTHER_ROWS`)."""
    frames = {RECT: 'rect (`rect_frame_id`)', CAM0: 'cam0 (`frame_id`)',
              RECT1: "cam1's rect (cam1's frame id + `_rect`)",
              SCAN: "the scan's (`scan.axes`' frame id + `_scan`)"}
    rows = ['| topic | type | frame | QoS | when |', '|---|---|---|---|---|']
    rows += [f'| `{default_topic(o)}` | `{message_type(o.message)}`, {o.what} | '
             f'{frames[o.frame]} | {OUTPUT_QOS_TEXT} | '
             f"{f'`{o.switch}`' if o.switch else 'always'} |" for o in OUTPUTS.values()]
    return '\n'.join(rows + list(OTHER_ROWS))
