"""Every parameter of ``disparity_node``, declared in one place.

Each :class:`Spec` names a parameter, its kind, default, description and what is
allowed. :func:`declare` declares them all on a node (read-only: a change needs a
restart, because maps and the flow model are built at start-up), checks every value
and returns them as a flat dict; :func:`pipeline_params` picks out what
:meth:`StereoPipeline.from_params` reads. A ``None`` default means "not set": required
for the rig keys marked so (the rig loader names them when missing), "the backend's
own default" for flow options.

Numbers are declared with dynamic typing, so that ``195`` and ``195.0`` are both
accepted where a float is expected, and an empty YAML list (``intrinsics: []``,
which the ROS YAML parser turns into "not set") reads as an empty list.
"""
from __future__ import annotations

import array
import contextlib
import math
from dataclasses import dataclass
from typing import Any, Mapping

from rcl_interfaces.msg import ParameterDescriptor

from ..geometry.camera_models import MODELS
from ..geometry.erp import ORIENTATIONS
from ..disparity.flow.base import available_backends
from ..disparity.flow.dis import PRESETS as DIS_PRESETS, SEEDS as DIS_SEEDS
from ..disparity.flow.sgbm import MODES as SGBM_MODES
from ..disparity.pipeline import DEFAULTS
from ..pipelines import DEVICE_DEFAULTS, PATH_DEFAULT, PATHS
from ..geometry.rig import ConfigError

KINDS = ('bool', 'int', 'float', 'str', 'floats')
#: Prefixes of the keys that StereoPipeline.from_params reads.
PIPELINE_PREFIXES = ('rig.', 'cam0.', 'cam1.', 'erp.', 'flow.', 'eacs.', 'depth.', 'pipeline.',
                     'device.')


@dataclass(frozen=True)
class Spec:
    """One parameter: kind in :data:`KINDS`; bounds and choices are checked by :func:`check`."""

    name: str
    kind: str
    default: Any
    description: str
    choices: tuple = ()
    low: float | None = None         # inclusive unless low_open
    high: float | None = None        # inclusive
    low_open: bool = False
    length: int | None = None        # for 'floats'
    required: bool = False           # reported missing by the rig loader when unset

    @property
    def allowed(self) -> str:
        """What is allowed, in words (used in errors, descriptors and docs)."""
        if self.choices:
            return ' | '.join(self.choices)
        words = {'bool': 'true | false', 'int': 'integer', 'float': 'number',
                 'str': 'string', 'floats': 'list of numbers'}[self.kind]
        if self.length is not None:
            words = f'{self.length} numbers'
        if self.low is not None:
            words += f" {'>' if self.low_open else '>='} {self.low:g}"
        if self.high is not None:
            words += f' and <= {self.high:g}' if self.low is not None else f' <= {self.high:g}'
        return words


def _s(name, kind, default, description, **limits) -> Spec:
    return Spec(name=name, kind=kind, default=default, description=description, **limits)


def _required(name, kind, description, **limits) -> Spec:
    return _s(name, kind, None, description, required=True, **limits)


def _camera(cam: str) -> list[Spec]:
    return [
        _required(f'{cam}.model', 'str', f'{cam} camera model', choices=MODELS),
        _required(f'{cam}.width', 'int', f'{cam} image width, pixels', low=1),
        _required(f'{cam}.height', 'int', f'{cam} image height, pixels', low=1),
        _s(f'{cam}.intrinsics', 'floats', None,
           f'{cam} [fx, fy, cx, cy] in pixels; empty for equirectangular'),
        _s(f'{cam}.distortion', 'floats', None,
           f'{cam} distortion: k1..k4 (equidistant), [xi, alpha] (double_sphere), '
           '[xi] (unified), [] (equirectangular)'),
        _s(f'{cam}.fov_deg', 'float', 180.0, f'{cam} full field of view of the lens, degrees',
           low=0.0, low_open=True, high=360.0),
    ]


RIG_SPECS = [
    _required('rig.orientation', 'str', 'cam1 right of cam0 (left_right) or below it '
              '(top_bottom)', choices=ORIENTATIONS),
    _required('rig.rotation', 'floats', 'R of T_cam1_cam0, row-major: X1 = R X0 + t',
              length=9),
    _required('rig.translation', 'floats', 't of T_cam1_cam0, metres', length=3),
    _s('rig.reference_direction', 'floats', None, 'direction [x, y, z] in cam0 that the rect '
       'z axis follows; empty: cam0 optical axis'),
    *_camera('cam0'), *_camera('cam1'),
    _required('erp.width', 'int', 'ERP (output) width, pixels', low=1),
    _required('erp.height', 'int', 'ERP (output) height, pixels', low=1),
    _s('erp.alpha_range_deg', 'floats', [-90.0, 90.0], '[min, max] baseline angle, degrees, '
       'within [-90, 90]', length=2),
    _s('erp.beta_range_deg', 'floats', [-90.0, 90.0], '[min, max] epipolar angle, degrees, '
       'within [-180, 180]', length=2),
]

PIPELINE_SPECS = [
    _s('flow.backend', 'str', DEFAULTS['flow.backend'], 'optical-flow backend',
       choices=available_backends()),
    _s('eacs.consistency_check', 'bool', DEFAULTS['eacs.consistency_check'],
       'reject pixels failing the forward-backward flow check (occlusions); costs a second '
       'flow computation'),
    _s('eacs.consistency_px', 'float', DEFAULTS['eacs.consistency_px'],
       'round-trip tolerance of that check, pixels', low=0.0),
    _s('eacs.negative_tolerance_px', 'float', DEFAULTS['eacs.negative_tolerance_px'],
       'disparities down to -tol count as 0 (sky), pixels', low=0.0),
    _s('eacs.speckle_size', 'int', DEFAULTS['eacs.speckle_size'],
       'after the check, mark invalid the valid regions of at most this many pixels whose '
       'disparity steps by at most eacs.speckle_range_px; 0: off (host path only)', low=0),
    _s('eacs.speckle_range_px', 'float', DEFAULTS['eacs.speckle_range_px'],
       'largest disparity step between neighbours inside such a region, pixels', low=0.0),
    _s('depth.min_range_m', 'float', DEFAULTS['depth.min_range_m'],
       'closer points are invalid; sets max_disparity; 0: no limit (max_disparity is '
       'then the ERP length along the disparity axis), else more than the baseline',
       low=0.0),
]

DEVICE_SPECS = [
    _s('pipeline.path', 'str', PATH_DEFAULT, 'per-frame path: host (OpenCV remap, any backend), '
       'device (upload, remap, RAFT, EACS on the RAFT device; docs/gpu.md), auto (device for '
       'a RAFT backend when CUDA is present and flow.raft.device is not cpu, unless '
       'eacs.speckle_size is set)', choices=PATHS),
    _s('device.corr', 'str', DEVICE_DEFAULTS['device.corr'], 'device path: RAFT correlation, '
       'full (all-pairs pyramid), lowmem (per lookup) or auto (full if it fits the budget)',
       choices=('auto', 'full', 'lowmem')),  # CORR_BLOCKS, without importing torch
    _s('device.corr_budget_mb', 'float', float(DEVICE_DEFAULTS['device.corr_budget_mb']),
       'device path: largest full correlation pyramid for corr auto, MiB', low=0.0),
    _s('device.corr_chunk_mb', 'float', float(DEVICE_DEFAULTS['device.corr_chunk_mb']),
       'device path: lowmem features gathered at once, MiB', low=0.0, low_open=True),
    _s('device.channels_last', 'bool', DEVICE_DEFAULTS['device.channels_last'],
       'device path: run RAFT on NHWC tensors'),
    _s('device.cudnn_benchmark', 'bool', DEVICE_DEFAULTS['device.cudnn_benchmark'],
       'device path: let cuDNN pick the fastest kernels (CUDA only)'),
    _s('device.compile', 'bool', DEVICE_DEFAULTS['device.compile'],
       'device path: torch.compile RAFT for the fixed ERP size (slow first frame)'),
    _s('device.cuda_graphs', 'bool', DEVICE_DEFAULTS['device.cuda_graphs'],
       'device path: capture a frame as a CUDA graph and replay it (CUDA only)'),
    _s('device.compute_range', 'bool', DEVICE_DEFAULTS['device.compute_range'],
       'device path: compute and download the range too'),
]

_UNSET = 'unset: the backend default'


def _options(prefix: str, kind: str, items) -> list[Spec]:
    """Backend options ``(name, text, low)`` of one kind, unset by default."""
    return [_s(f'{prefix}{name}', kind, None, f'{text} ({_UNSET})', low=low)
            for name, text, low in items]


FLOW_SPECS = [
    _s('flow.dis.preset', 'str', None, f'DIS preset ({_UNSET})',
       choices=tuple(DIS_PRESETS)),
    *_options('flow.dis.', 'int', (
        ('finest_scale', 'DIS finest pyramid level, 0 = full resolution; at most the '
         'coarsest level DIS builds for the ERP size (4 at 512 or 640 px with 8 px '
         'patches), else refused at start-up', 0),
        ('coarsest_scale', 'DIS coarsest pyramid level, -1 = from the image size', -1),
        ('patch_size', 'DIS patch side, pixels', 1),
        ('patch_stride', 'DIS patch distance, pixels (<= patch_size)', 1),
        ('gradient_descent_iterations', 'DIS inverse-search iterations per patch', 1),
        ('variational_refinement_iterations', 'DIS refinement iterations, 0 = off', 0),
        ('backward_finest_scale', 'DIS finest pyramid level of the backward flow, for the '
         'consistency check only, with the same upper bound; the backend default follows '
         'finest_scale', 0))),
    *_options('flow.dis.variational_refinement_', 'float', (
        ('alpha', 'DIS refinement smoothness weight', 0.0),
        ('gamma', 'DIS refinement gradient-constancy weight', 0.0),
        ('delta', 'DIS refinement colour-constancy weight', 0.0),
        ('epsilon', 'DIS refinement robust-penalty epsilon', 0.0))),
    *_options('flow.dis.', 'bool', (
        ('use_mean_normalization', 'DIS patch mean normalisation', None),
        ('use_spatial_propagation', 'DIS spatial propagation', None),
        ('match_brightness', "DIS: map cam1's grey levels onto cam0's mean and spread first",
         None))),
    *_options('flow.dis.', 'float', (
        ('blur_sigma', 'DIS: Gaussian pre-blur of both grey images, pixels, 0 = off', 0.0),
        ('seed_texture', 'DIS seed: no seed where the mean squared gradient along the '
         'disparity axis (9 x 9 pixels) is at most this', 0.0))),
    _s('flow.dis.seed', 'str', None, f'DIS: start from SGBM where textured ({_UNSET}: none)',
       choices=DIS_SEEDS),
    *_options('flow.dis.', 'int', (
        ('seed_search_px', 'DIS seed: SGBM search range, pixels, a multiple of 16', 16),)),
    *_options('flow.sgbm.', 'int', (
        ('num_disparities', 'SGBM search range, pixels, a multiple of 16', 16),
        ('min_disparity', 'SGBM smallest disparity searched, pixels', None),
        ('block_size', 'SGBM odd block side, 1 .. 255 pixels', 1),
        ('p1', 'SGBM penalty of a 1 px disparity change', 0),
        ('p2', 'SGBM penalty of larger changes (> p1)', 0),
        ('uniqueness_ratio', 'SGBM uniqueness margin, percent', 0),
        ('speckle_window_size', 'SGBM speckle filter region, pixels, 0 = off', 0),
        ('speckle_range', 'SGBM speckle disparity variation, pixels', 0),
        ('disp12_max_diff', 'SGBM left-right check tolerance, pixels, -1 = off', -1),
        ('pre_filter_cap', 'SGBM prefilter clip, 1 .. 63', 1))),
    _s('flow.sgbm.mode', 'str', None, f'SGBM mode ({_UNSET})',
       choices=tuple(SGBM_MODES)),
    *_options('flow.raft.', 'str', (
        ('checkpoint', 'RAFT weights file', None),
        ('weights', "RAFT torchvision weights name, e.g. 'C_T_V2'", None),
        ('device', 'RAFT device: auto | cpu | cuda | cuda:N', None))),
    _s('flow.raft.download', 'bool', None, f'RAFT: may download named weights ({_UNSET})'),
    _s('flow.raft.iterations', 'int', None, f'RAFT refinement iterations ({_UNSET})', low=1),
    _s('flow.raft.precision', 'str', None, f'RAFT precision ({_UNSET})',
       choices=('fp32', 'fp16', 'bf16')),
]

NODE_SPECS = [
    _s('frame_id', 'str', '', 'frame_id of every output; empty: the cam0 image frame_id'),
    _s('hardware_id', 'str', 'fisheye_stereo_rig', 'hardware_id of the diagnostics'),
    _s('use_camera_info', 'bool', False, 'take equidistant intrinsics from camN/camera_info '
       '(replacing the YAML ones); pairs wait until both have arrived'),
    _s('approximate_sync', 'bool', False, 'pair stamps that differ by up to sync_tolerance_s '
       '(false: identical stamps only)'),
    _s('sync_tolerance_s', 'float', 0.01, 'largest stamp difference of a pair, seconds',
       low=0.0),
    _s('queue_size', 'int', 5, 'messages kept per camera while waiting for a partner', low=1),
    _s('clock_jump_s', 'float', 1.0, 'a stamp this much older than its camera previous one '
       'restarts the pairing (bag loop, simulator reset); 0: never', low=0.0),
    _s('image_reliability', 'str', 'best_effort', 'reliability of the image subscriptions',
       choices=('best_effort', 'reliable')),
    _s('image_bit_depth', 'int', 16, 'significant bits of mono16 / 16UC1 images (12 for a '
       '12-bit camera whose values reach 4095); the top 8 of them are used', low=9, high=16),
    _s('worker_process', 'bool', False, 'run the pipeline in a child process fed through '
       'shared memory, so that taking images does not hold up its Python steps (GIL); '
       'false: a worker thread'),
    _s('delta_d', 'float', 0.0625, 'DisparityImage.delta_d: the claimed sub-pixel resolution, '
       'pixels', low=0.0, low_open=True),
    _s('publish_depth', 'bool', False, 'publish the range image on depth (32FC1, metres)'),
    _s('publish_points', 'bool', False, 'publish points (PointCloud2, cam0 frame)'),
    _s('publish_erp', 'bool', False, 'publish the rectified pair on camN/image_erp'),
    _s('publish_disparity_image', 'bool', False, 'publish the disparity as a plain 32FC1 '
       'Image on disparity/image (the DisparityImage pixels, -1 invalid)'),
    _s('publish_disparity_colour', 'bool', False, 'publish a bgr8 colour view on '
       'disparity/colour (turbo up to the disparity at depth.min_range_m, or at twice the '
       'baseline without one; black invalid)'),
    _s('expected_rate_hz', 'float', 0.0, 'WARN below this output rate; 0: off', low=0.0),
    _s('max_latency_s', 'float', 1.0, 'WARN above this p95 stamp-to-publish latency; 0: off',
       low=0.0),
    _s('max_orthogonal_px', 'float', 1.0, 'WARN above this median orthogonal flow '
       '(calibration drift), pixels; 0: off', low=0.0),
    _s('stale_s', 'float', 5.0, 'ERROR after this long without a pair, or with pairs but '
       'no disparity; WARN for a silent camera, seconds; 0: off', low=0.0),
    *(_s(f'topics.{key}', 'str', topic, f'topic name of {what}') for key, topic, what in (
        ('cam0_image', 'cam0/image_raw', 'the cam0 images'),
        ('cam1_image', 'cam1/image_raw', 'the cam1 images'),
        ('cam0_info', 'cam0/camera_info', 'the cam0 CameraInfo'),
        ('cam1_info', 'cam1/camera_info', 'the cam1 CameraInfo'),
        ('disparity', 'disparity', 'the DisparityImage'),
        ('depth', 'depth', 'the range image'),
        ('points', 'points', 'the point cloud'),
        ('cam0_erp', 'cam0/image_erp', 'the rectified cam0 image'),
        ('cam1_erp', 'cam1/image_erp', 'the rectified cam1 image'),
        ('disparity_image', 'disparity/image', 'the disparity as a plain Image'),
        ('disparity_colour', 'disparity/colour', 'the colour disparity view'))),
]

SPECS = [*RIG_SPECS, *PIPELINE_SPECS, *DEVICE_SPECS, *FLOW_SPECS, *NODE_SPECS]


def descriptor(spec: Spec) -> ParameterDescriptor:
    """The read-only, dynamically typed descriptor of ``spec`` (checked by :func:`check`)."""
    return ParameterDescriptor(name=spec.name, description=spec.description,
                               additional_constraints=spec.allowed, read_only=True,
                               dynamic_typing=True)


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check(spec: Spec, value):
    """``value`` checked against ``spec``, ints widened to float where a float is expected.

    ``None`` (not set) passes through; an unset ``floats`` becomes ``[]``.

    Raises:
        ConfigError: naming the parameter, the value and what is allowed.
    """
    if value is None:
        return [] if spec.kind == 'floats' and spec.default is None and spec.length is None \
            else None
    ok = {'bool': lambda v: isinstance(v, bool), 'str': lambda v: isinstance(v, str),
          'int': lambda v: isinstance(v, int) and not isinstance(v, bool),
          'float': lambda v: _number(v) and math.isfinite(v),
          'floats': lambda v: isinstance(v, (list, tuple, array.array)) and all(
              _number(x) and math.isfinite(x) for x in v)}[spec.kind](value)
    if ok and spec.kind == 'floats':
        value = [float(x) for x in value]
        ok = spec.length is None or len(value) == spec.length
    elif ok and spec.kind == 'float':
        value = float(value)
    if ok and spec.choices:
        ok = value in spec.choices
    if ok and spec.low is not None:
        ok = value > spec.low if spec.low_open else value >= spec.low
    if ok and spec.high is not None:
        ok = value <= spec.high
    if not ok:
        raise ConfigError(f'parameter {spec.name}: got {value!r}, expected {spec.allowed}')
    return value


def declare(node, specs=SPECS) -> dict:
    """Declare ``specs`` on ``node``; return ``{name: checked value}`` (None: not set).

    Raises:
        ConfigError: the first value that is not allowed.
    """
    values = {}
    for spec in specs:
        parameter = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        values[spec.name] = check(spec, parameter.value)
        if spec.name.startswith('topics.') and values[spec.name] is not None:
            check_topic_name(node, spec.name, values[spec.name])
    return values


def check_topic_name(node, name: str, topic: str) -> str:
    """The fully qualified name of ``topic`` for ``node`` (its namespace, ``~`` and
    substitutions expanded).

    Raises:
        ConfigError: naming the parameter ``name`` when rclpy would refuse the topic.
    """
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        full = expand_topic_name(topic, node.get_name(), node.get_namespace())
        validate_full_topic_name(full)
    except (InvalidTopicNameException, ValueError) as exc:
        reason = str(exc).splitlines()[0].split(', at /')[0]  # no C source location
        reason = reason.removeprefix('Invalid topic name: ').rstrip(':')
        raise ConfigError(f'parameter {name}: got {topic!r}, expected a valid ROS topic '
                          f'name ({reason})') from None
    return full


class StartupQosErrors:
    """Node mixin: a publisher or subscription that rclpy cannot create with the QoS
    overrides given (``qos_overrides.<topic>.*`` parameters, REP-2003) is a
    ``ConfigError`` naming the topic's overrides, so that start-up ends with one line
    instead of rclpy's traceback."""

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        with self._qos_overrides_of(topic, 'publisher', kwargs):
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        with self._qos_overrides_of(topic, 'subscription', kwargs):
            return super().create_subscription(msg_type, topic, callback, qos_profile,
                                               **kwargs)

    @contextlib.contextmanager
    def _qos_overrides_of(self, topic: str, entity: str, kwargs: dict):
        if kwargs.get('qos_overriding_options') is None:
            yield
            return
        from rclpy.exceptions import ParameterException
        try:
            yield
        except (RuntimeError, ParameterException) as exc:  # RCLError is a RuntimeError
            full = self.resolve_topic_name(topic)
            text = ' '.join(str(exc).split(', at /')[0].split())
            raise ConfigError(f'parameter qos_overrides.{full}.{entity}.*: cannot create the '
                              f'{entity} of {full} with these QoS overrides: {text}') from None


def pipeline_params(values: Mapping) -> dict:
    """The flat parameters of :meth:`StereoPipeline.from_params`: set values only."""
    return {name: value for name, value in values.items()
            if value is not None and name.startswith(PIPELINE_PREFIXES)}


def _format_default(spec: Spec) -> str:
    if spec.default is None:
        return 'required' if spec.required else 'unset'
    if isinstance(spec.default, bool):
        return f'`{str(spec.default).lower()}`'
    return f'`{spec.default!r}`'


def _cell(text: str) -> str:
    """Markdown table cell text: a literal ``|`` must not end the cell."""
    return text.replace('|', '\\|')


_TYPES = {'floats': 'float[]'}


def markdown_table(specs=SPECS) -> str:
    """The parameter table of docs/node.md, one row per spec."""
    rows = ['| parameter | type | default | allowed | description |', '|---|---|---|---|---|']
    rows += [f'| `{s.name}` | {_TYPES.get(s.kind, s.kind)} | {_cell(_format_default(s))} | '
             f'{_cell(s.allowed)} | {_cell(s.description)} |' for s in specs]
    return '\n'.join(rows)
