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

from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

import cv2
import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, PointCloud2
from std_msgs.msg import Header
from stereo_msgs.msg import DisparityImage

from .. import schema
from ..geometry import triangulation
from ..params import ConfigError
from . import conversions

#: The frames an output can lie in: the rect frame (on the ERP grid, ``rect_frame_id``),
#: cam0's (``frame_id``), or cam1's rect frame (cam1's rectified image on the grid: cam1's
#: frame turned by R_rect1, parallel to the rect frame at cam1's centre; cam1's image
#: frame id + ``_rect``).
RECT, CAM0, RECT1 = 'rect', 'cam0', 'rect1'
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
        needs: of :data:`NEEDS`: what every result must hold for it.
        prepare: ``(pipeline) -> object``, once per pipeline (a rig's constant, built at
            start-up and at each rebuild, never per frame); the builder finds it as
            ``frame.prepared(key)``. None: nothing to prepare.
    """

    key: str
    message: type
    switch: str | None
    frame: str
    build: Callable
    what: str
    needs: frozenset = frozenset()
    prepare: Callable | None = None

    def on(self, settings) -> bool:
        """True when ``settings`` (a :class:`~sphstereo_ros.config.NodeConfig`) switch it
        on."""
        return self.switch is None or bool(getattr(settings, self.switch))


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
    rig = frame.rig
    points = triangulation.points_in_cam0(frame.result.range_m, rig.erp, rig.R_rect0,
                                          rays=frame.prepared('points'))
    return conversions.points_to_cloud(points, header=header)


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


def _records(*outputs: Output) -> Mapping:
    return MappingProxyType({o.key: o for o in outputs})


#: Every output, by key, in the order a frame's messages are published.
OUTPUTS = _records(
    Output('disparity', DisparityImage, None, RECT, _disparity,
           'disparity in pixels along the baseline axis, -1 invalid',
           prepare=_disparity_constants),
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
           frozenset({'range'}),
           prepare=lambda pipeline: triangulation.cam0_rays(pipeline.rig.erp,
                                                            pipeline.rig.R_rect0)),
    Output('cam0_erp', Image, 'publish_erp', RECT, _erp(0),
           'rgb8 or mono8, the rectified cam0 image', frozenset({'erp'})),
    Output('cam1_erp', Image, 'publish_erp', RECT1, _erp(1),
           'rgb8 or mono8, the rectified cam1 image', frozenset({'erp'})),
    Output('disparity_colour', Image, 'publish_disparity_colour', RECT, _colour,
           'bgr8 colour view (turbo from 0 to the disparity at `depth.min_range_m`, or at '
           'twice the baseline without one; black invalid)',
           prepare=lambda pipeline: colour_scale(pipeline.rig, pipeline.min_range_m)),
)


# -- what follows from the records -------------------------------------------------------------

def frame_ids(settings, cam0_frame: str) -> tuple[str, str]:
    """``(cam0 frame, rect frame)`` ids for images whose cam0 frame id is
    ``cam0_frame``: ``frame_id`` and ``rect_frame_id`` where set."""
    parent = settings.frame_id or cam0_frame
    return parent, settings.rect_frame_id or parent + schema.RECT_SUFFIX


def frame_messages(state, settings, result, header0, cam1_frame: str = '') -> tuple:
    """``([(key, message)], rect_transform)`` of one result: the message of every output
    ``settings`` switch on, in publishing order, each with the stamp of ``header0`` (cam0's
    image header) and the frame id of its record, and the rect frame's transform
    (``geometry_msgs/TransformStamped``, cam0's frame its parent). The node publishes them;
    ``sphstereo bag`` writes them."""
    cam1_frame = cam1_frame or 'cam1'
    parent, child = frame_ids(settings, header0.frame_id)
    cam0_header = Header(stamp=header0.stamp, frame_id=parent)
    headers = {RECT: Header(stamp=header0.stamp, frame_id=child), CAM0: cam0_header,
               RECT1: Header(stamp=header0.stamp, frame_id=cam1_frame + schema.RECT_SUFFIX)}
    frame = FrameOutputs(state, result, settings)
    messages = [(o.key, o.build(frame, headers[o.frame])) for o in switched_on(settings)]
    transform = conversions.rotation_to_transform(state.rect_quaternion, parent=parent,
                                                  child=child, header=cam0_header)
    return messages, transform


def switched_on(settings) -> tuple[Output, ...]:
    """The outputs ``settings`` switch on, in publishing order."""
    return tuple(o for o in OUTPUTS.values() if o.on(settings))


def pipeline_needs(settings) -> dict:
    """The keywords of ``pipelines.make_pipeline`` (``with_erp``, ``with_range``) for the
    outputs ``settings`` switch on."""
    needs = set().union(*(o.needs for o in switched_on(settings)))
    return {keyword: need in needs for need, keyword in NEEDS.items()}


def prepare(pipeline, settings) -> Mapping:
    """``{key: prepared}`` of the outputs ``settings`` switch on that prepare something."""
    return MappingProxyType({o.key: o.prepare(pipeline) for o in switched_on(settings)
                             if o.prepare is not None})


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
    '| `/diagnostics` | `diagnostic_msgs/DiagnosticArray`, 1 Hz | - | reliable, keep last 10 '
    '| always |',
)


def markdown_table() -> str:
    """The outputs table of docs/node.md, one row per record (then :data:`OTHER_ROWS`)."""
    frames = {RECT: 'rect (`rect_frame_id`)', CAM0: 'cam0 (`frame_id`)',
              RECT1: "cam1's rect (cam1's frame id + `_rect`)"}
    rows = ['| topic | type | frame | QoS | when |', '|---|---|---|---|---|']
    rows += [f'| `{default_topic(o)}` | `{message_type(o.message)}`, {o.what} | '
             f'{frames[o.frame]} | {OUTPUT_QOS_TEXT} | '
             f"{f'`{o.switch}`' if o.switch else 'always'} |" for o in OUTPUTS.values()]
    return '\n'.join(rows + list(OTHER_ROWS))
