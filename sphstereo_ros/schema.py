"""Every parameter of the package, declared once.

A :class:`Spec` gives one parameter's dotted name (the ROS parameter name, and the
nested key of a params file), its type, default, what is allowed, a one-line
description, its unit, and its **change class**: what it costs to change it.

- ``frame``: takes effect from the next frame (EACS thresholds, depth limits, publish
  switches, most flow options);
- ``rebuild``: the maps or the flow model are built anew (rig, cameras, ERP grid,
  backend, RAFT weights and device, device-path options);
- ``fixed``: part of the node's interface (topics, QoS, queues), set at start-up.

Everything reads this one table: ``disparity_node`` declares its parameters from it
(:mod:`sphstereo_ros.ros.node_params`), :mod:`sphstereo_ros.config` parses params files
and node values into typed configuration objects with it, the flow backends and the
pipelines take their defaults from it, and the parameter tables of docs/node.md are
generated from it (:func:`markdown_table`). A ``None`` default means "not set": required
for the rig keys marked so, and for a flow option "the preset's value" or "follows
another option", as its description says.

This module imports no torch, no OpenCV and no ROS.
"""
from __future__ import annotations

import array
import dataclasses
import math
import re
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from .geometry.camera_models import MODELS, terms_text
from .geometry.erp import ORIENTATIONS
from .params import ConfigError

KINDS = ('bool', 'int', 'float', 'str', 'floats', 'strs')
FRAME, REBUILD, FIXED = 'frame', 'rebuild', 'fixed'
CHANGE_CLASSES = (FRAME, REBUILD, FIXED)
#: What each change class means, in the words of the docs.
CHANGE_MEANING = {FRAME: 'takes effect from the next frame',
                  REBUILD: 'the maps or the flow model are built anew',
                  FIXED: "part of the node's interface, set at start-up"}



@dataclass(frozen=True)
class Backend:
    """One optical-flow backend (a ``flow.backend`` value): the one record every list of
    backends, families and "is this RAFT" decision is derived from (docs/code.md, "Adding
    a flow backend"). Importing it imports no backend library.

    Attributes:
        name: the ``flow.backend`` value.
        family: the section of its options, ``flow.<family>.*`` (both RAFT sizes share
            ``raft``); its rows below are the keyword options of the backend's constructor,
            and :mod:`sphstereo_ros.config` makes one frozen configuration class of them.
        target: ``'module:Class'`` relative to ``sphstereo_ros.disparity.flow``, imported
            only when the backend is built (a DIS pipeline never imports torch).
        devices: where it can compute (``cpu``, ``cuda``).
        raft: the RAFT architecture (``small``, ``large``) of a backend that runs through
            the RAFT machinery (a torch model that needs weights, ``flow.raft.*``, the
            device path); ``None`` for the others.
        orthogonal: it measures the flow across the baseline axis too (dense 2-D flow);
            False for a 1-D matcher (SGBM): then there is no orthogonal residual, no
            drift warning and no self-calibration.
        summary: one line for the docs.
    """

    name: str
    family: str
    target: str
    summary: str
    devices: tuple = ('cpu',)
    raft: str | None = None
    orthogonal: bool = True

    @property
    def is_raft(self) -> bool:
        return self.raft is not None


def _backends(*records: Backend) -> MappingProxyType:
    return MappingProxyType({b.name: b for b in sorted(records, key=lambda b: b.name)})


#: Every flow backend, by name (``flow.backend``'s choices, in this order).
BACKENDS = _backends(
    Backend('dis', 'dis', '.dis:DisFlow', 'OpenCV dense inverse search (CPU)'),
    Backend('sgbm', 'sgbm', '.sgbm:SgbmFlow',
            'OpenCV semi-global matching along the epipolar lines (CPU)', orthogonal=False),
    Backend('raft_large', 'raft', '.raft:RaftLargeFlow', 'torchvision RAFT, large',
            devices=('cpu', 'cuda'), raft='large'),
    Backend('raft_small', 'raft', '.raft:RaftSmallFlow', 'torchvision RAFT, small',
            devices=('cpu', 'cuda'), raft='small'),
)
#: Families of the ``flow.<family>.<option>`` keys (``raft``: both RAFT sizes), from
#: :data:`BACKENDS`.
FLOW_FAMILIES = tuple(sorted({b.family for b in BACKENDS.values()}))


def backend(name: str) -> Backend | None:
    """The record of the backend ``name``; None for a name the package has not."""
    return BACKENDS.get(name)


#: Per-frame paths (``pipeline.path``).
PATHS = ('auto', 'host', 'device')


@dataclass(frozen=True)
class Spec:
    """One parameter. Bounds and choices are checked by :meth:`check`."""

    name: str
    kind: str                        # one of KINDS
    default: Any
    description: str
    change: str                      # one of CHANGE_CLASSES
    unit: str = ''
    choices: tuple = ()
    low: float | None = None         # inclusive unless low_open
    high: float | None = None        # inclusive
    low_open: bool = False
    length: int | None = None        # for 'floats'
    required: bool = False           # reported missing by the rig loader when unset

    def __post_init__(self):
        if self.kind not in KINDS or self.change not in CHANGE_CLASSES:
            raise ValueError(f'{self.name}: kind {self.kind!r} / change {self.change!r}')

    @property
    def section(self) -> str:
        """The part of the name before the last dot (``flow.dis``); '' for a node key."""
        return self.name.rpartition('.')[0]

    @property
    def key(self) -> str:
        """The part of the name after the last dot (``finest_scale``)."""
        return self.name.rpartition('.')[2]

    @property
    def allowed(self) -> str:
        """What is allowed, in words (used in errors, descriptors and docs)."""
        if self.choices:
            return ' | '.join(self.choices)
        words = {'bool': 'true | false', 'int': 'integer', 'float': 'number',
                 'str': 'string', 'floats': 'list of numbers',
                 'strs': 'list of distinct names (lower case letters, digits, _)'}[self.kind]
        if self.length is not None:
            words = f'{self.length} numbers'
        if self.low is not None:
            words += f" {'>' if self.low_open else '>='} {self.low:g}"
        if self.high is not None:
            words += f' and <= {self.high:g}' if self.low is not None else f' <= {self.high:g}'
        return words

    def check(self, value):
        """``value`` checked against this spec, ints widened to float where a float is
        expected. ``None`` (not set) passes through; an unset list becomes ``[]``.

        Raises:
            ConfigError: naming the parameter, the value and what is allowed.
        """
        if value is None:
            return [] if self.kind in ('floats', 'strs') and self.default is None and \
                self.length is None else None
        given = value
        ok = {'bool': lambda v: isinstance(v, bool), 'str': lambda v: isinstance(v, str),
              'int': lambda v: isinstance(v, int) and not isinstance(v, bool),
              'float': lambda v: _number(v) and math.isfinite(v),
              'floats': lambda v: isinstance(v, (list, tuple, array.array)) and all(
                  _number(x) and math.isfinite(x) for x in v),
              'strs': lambda v: isinstance(v, (list, tuple)) and all(
                  isinstance(x, str) and _NAME.fullmatch(x) for x in v)
              and len(set(v)) == len(v)}[self.kind](value)
        if ok and self.kind == 'floats':
            value = [float(x) for x in value]
            ok = self.length is None or len(value) == self.length
        elif ok and self.kind == 'float':
            value = float(value)
        elif ok and self.kind == 'strs':
            value = list(value)
        if ok and self.choices:
            ok = value in self.choices
        if ok and self.low is not None:
            ok = value > self.low if self.low_open else value >= self.low
        if ok and self.high is not None:
            ok = value <= self.high
        if not ok:
            raise ConfigError(f'parameter {self.name}: got {given!r}, expected {self.allowed}')
        if self.kind == 'str' and '\x00' in value:  # ROS would cut the string there
            raise ConfigError(f'parameter {self.name}: got {given!r}, a string with a NUL '
                              'character (ROS strings end at the first NUL)')
        return value


#: A name in a ``strs`` list (a view's name: part of parameter and topic names).
_NAME = re.compile(r'[a-z][a-z0-9_]{0,62}')


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _s(name, kind, default, description, change, unit='', **limits) -> Spec:
    return Spec(name=name, kind=kind, default=default, description=description,
                change=change, unit=unit, **limits)


def _required(name, kind, description, change, unit='', **limits) -> Spec:
    return _s(name, kind, None, description, change, unit, required=True, **limits)


# -- the rig: cameras, extrinsics, ERP grid --------------------------------------------

def _terms(kind: str) -> str:
    """The ``intrinsics`` or ``distortion`` terms of every camera model, from its record
    (``[xi] (unified), [] (equirectangular)``)."""
    groups: dict = {}
    for m in MODELS.values():  # models with the same terms share one entry
        groups.setdefault(getattr(m, kind), []).append(m.name)
    return ', '.join(f"{terms_text(t)} ({', '.join(names)})" for t, names in groups.items())


def _camera(cam: str) -> list[Spec]:
    return [
        _required(f'{cam}.model', 'str', f'{cam} camera model', REBUILD,
                  choices=tuple(MODELS)),
        _required(f'{cam}.width', 'int', f'{cam} image width', REBUILD, 'px', low=1,
                  high=16384),
        _required(f'{cam}.height', 'int', f'{cam} image height', REBUILD, 'px', low=1,
                  high=16384),
        _s(f'{cam}.intrinsics', 'floats', None, f"{cam} intrinsics: {_terms('intrinsics')}",
           REBUILD, 'px'),
        _s(f'{cam}.distortion', 'floats', None, f"{cam} distortion: {_terms('distortion')}",
           REBUILD),
        _s(f'{cam}.fov_deg', 'float', 180.0, f'{cam} full field of view of the lens',
           REBUILD, 'deg', low=0.0, low_open=True, high=360.0),
        _s(f'{cam}.mask', 'str', '', f'{cam} mask: a PNG of the image size, zero where a '
           "pixel is not usable (the robot's body, the lens rim); masked pixels are never "
           'matched nor published; empty: none', REBUILD),
    ]


RIG_SPECS = (
    _required('rig.orientation', 'str', 'cam1 right of cam0 (left_right) or below it '
              '(top_bottom)', REBUILD, choices=ORIENTATIONS),
    _required('rig.rotation', 'floats', 'R of T_cam1_cam0, row-major: X1 = R X0 + t',
              REBUILD, length=9),
    _required('rig.translation', 'floats', 't of T_cam1_cam0', REBUILD, 'm', length=3),
    _s('rig.reference_direction', 'floats', None, 'direction [x, y, z] in cam0 that the rect '
       'z axis follows; empty: cam0 optical axis', REBUILD),
    *_camera('cam0'), *_camera('cam1'),
    _required('erp.width', 'int', 'ERP (output) width', REBUILD, 'px', low=8, high=16384),
    _required('erp.height', 'int', 'ERP (output) height', REBUILD, 'px', low=8, high=16384),
    _s('erp.alpha_range_deg', 'floats', [-90.0, 90.0], '[min, max] baseline angle, '
       'within [-90, 90]', REBUILD, 'deg', length=2),
    _s('erp.beta_range_deg', 'floats', [-90.0, 90.0], '[min, max] epipolar angle, '
       'within [-180, 180]', REBUILD, 'deg', length=2),
)

# -- the disparity path: backend, EACS, depth --------------------------------------------

PIPELINE_SPECS = (
    _s('flow.backend', 'str', 'dis', 'optical-flow backend', REBUILD, choices=tuple(BACKENDS)),
    # The EACS values come with the DIS defaults from benchmarks/experiments/tune_dis.py
    # (docs/accuracy.md): a 3 px round trip keeps most pixels at the poles and on weak
    # texture and still rejects occlusions and gross mismatches. The speckle filter is
    # off: at equal density it lowers the errors by about 10 %, not enough to be worth the
    # pixels it costs elsewhere (docs/accuracy.md, "Post-processing tried").
    _s('eacs.consistency_check', 'bool', True,
       'reject pixels failing the forward-backward flow check (occlusions); costs a second '
       'flow computation', FRAME),
    _s('eacs.consistency_px', 'float', 3.0, 'round-trip tolerance of that check', FRAME,
       'px', low=0.0, high=1000.0),
    _s('eacs.negative_tolerance_px', 'float', 1.0, 'disparities down to -tol count as 0 '
       '(sky)', FRAME, 'px', low=0.0, high=1000.0),
    _s('eacs.speckle_size', 'int', 0,
       'after the check, mark invalid the valid regions of at most this many pixels whose '
       'disparity steps by at most eacs.speckle_range_px; 0: off (host path only)', FRAME,
       'px', low=0, high=10000000),
    _s('eacs.speckle_range_px', 'float', 0.5,
       'largest disparity step between neighbours inside such a region', FRAME, 'px',
       low=0.0, high=1000.0),
    _s('eacs.ambiguity_check', 'bool', True,
       'reject pixels with texture along the epipolar line where the full-range search '
       'found no unique match (ambiguous: a periodic texture), and pixels whose disparity '
       'differs from the search\'s by more than eacs.search_agreement_px and 5 % '
       '(disagrees); needs search.enabled', FRAME),
    _s('eacs.search_agreement_px', 'float', 4.0,
       'largest difference kept between the final disparity and the search\'s', FRAME,
       'px', low=0.0, high=100000.0),
    _s('eacs.confidence_threshold', 'float', 0.3,
       'invalidate pixels whose confidence (the confidence output, 0 .. 1) is below this, '
       'in disparity, range and points; 0: off (host path only)', FRAME, low=0.0, high=1.0),
    _s('search.enabled', 'bool', True,
       'the full-range search on a reduced grid: seeds the flow (flow.dis.seed search) and '
       'feeds eacs.ambiguity_check (host path only)', FRAME),
    _s('search.scale', 'int', 4, 'largest reduction of the ERP grid for the search (a '
       'smaller one where the grid is too short along the disparity axis): 1, 2 or 4',
       FRAME, low=1, high=4),
    _s('search.default_min_range_baselines', 'float', 1.5,
       'with depth.min_range_m 0, the nearest range the search reaches, in baselines', FRAME,
       low=1.0, low_open=True, high=1000.0),
    _s('search.uniqueness_ratio', 'int', 20, 'percent by which the search\'s best match '
       'must beat every other candidate (its neighbours aside)', FRAME, '%', low=0,
       high=100),
    _s('search.texture', 'float', 50.0, 'least mean squared grey-level gradient along the '
       'disparity axis (reduced grid, 9 x 9 pixels) for the search to speak', FRAME,
       low=0.0, high=1000000.0),
    _s('depth.min_range_m', 'float', 0.0,
       'range from cam0 below which a pixel is invalid (its disparity too), pixel by pixel; '
       'sets max_disparity; 0: no limit (max_disparity is then the ERP length along the '
       'disparity axis), else more than the baseline', FRAME, 'm', low=0.0, high=10000.0),
    _s('depth.max_range_m', 'float', 0.0,
       'range from cam0 above which range and points are invalid (the disparity stays); '
       '0: no limit, else more than depth.min_range_m', FRAME, 'm', low=0.0, high=100000.0),
)

DEVICE_SPECS = (
    _s('pipeline.path', 'str', 'auto', 'per-frame path: host (OpenCV remap, any backend), '
       'device (upload, remap, RAFT, EACS on the RAFT device; docs/gpu.md), auto (device for '
       'a RAFT backend when CUDA is present and flow.raft.device is not cpu, unless '
       'eacs.speckle_size is set)', REBUILD, choices=PATHS),
    _s('device.corr', 'str', 'auto', 'device path: RAFT correlation, full (all-pairs '
       'pyramid), lowmem (per lookup) or auto (full if it fits the budget)', REBUILD,
       choices=('auto', 'full', 'lowmem')),
    _s('device.corr_budget_mb', 'float', 6144.0,
       'device path: largest full correlation pyramid for corr auto', REBUILD, 'MiB',
       low=0.0, high=1048576.0),
    _s('device.corr_chunk_mb', 'float', 256.0,
       'device path: lowmem features gathered at once', REBUILD, 'MiB', low=0.0,
       low_open=True, high=65536.0),
    _s('device.channels_last', 'bool', False, 'device path: run RAFT on NHWC tensors',
       REBUILD),
    _s('device.cudnn_benchmark', 'bool', True,
       'device path: let cuDNN pick the fastest kernels (CUDA only)', REBUILD),
    _s('device.compile', 'bool', False,
       'device path: torch.compile RAFT for the fixed ERP size (slow first frame)', REBUILD),
    _s('device.cuda_graphs', 'bool', False,
       'device path: capture a frame as a CUDA graph and replay it (CUDA only)', REBUILD),
    _s('device.compute_range', 'bool', True, 'device path: compute and download the range '
       'too', REBUILD),
    _s('device.download_extras', 'bool', False, 'device path: also download the ERP pair and '
       'the occlusion mask (pictures, tests; the node sets it when publish_erp is true)',
       REBUILD),
)

# -- flow backend options ------------------------------------------------------------------

_PRESET = "the preset's value when unset"

FLOW_SPECS = (
    # DIS: the defaults are the result of benchmarks/experiments/tune_dis.py on the
    # standard synthetic benchmark (docs/accuracy.md): the ultrafast preset at full
    # resolution (finest_scale 0) with patches every 3 pixels and matched brightness.
    _s('flow.dis.preset', 'str', 'ultrafast', 'DIS preset; the options below that are '
       'unset keep its values', FRAME, choices=('ultrafast', 'fast', 'medium')),
    _s('flow.dis.finest_scale', 'int', 0, 'DIS finest pyramid level, 0 = full resolution; '
       'at most the coarsest level DIS builds for the ERP size (4 at 512 or 640 px with 8 px '
       'patches), else refused at start-up', FRAME, low=0, high=10),
    _s('flow.dis.coarsest_scale', 'int', None, 'DIS coarsest pyramid level, -1 = from the '
       'image size; unset: from the image size (needs OpenCV 4.13 or newer when set)', FRAME,
       low=-1, high=10),
    _s('flow.dis.patch_size', 'int', None, f'DIS patch side ({_PRESET})', FRAME, 'px',
       low=1, high=64),
    _s('flow.dis.patch_stride', 'int', 3, 'DIS patch distance (<= patch_size)', FRAME, 'px',
       low=1, high=64),
    _s('flow.dis.gradient_descent_iterations', 'int', None,
       f'DIS inverse-search iterations per patch ({_PRESET})', FRAME, low=1, high=1000),
    _s('flow.dis.variational_refinement_iterations', 'int', None,
       f'DIS refinement iterations, 0 = off ({_PRESET})', FRAME, low=0, high=100),
    _s('flow.dis.backward_finest_scale', 'int', None, 'DIS finest pyramid level of the '
       'backward flow, for the consistency check only, with the same upper bound; unset: '
       'follows finest_scale', FRAME, low=0, high=10),
    _s('flow.dis.variational_refinement_alpha', 'float', None,
       f'DIS refinement smoothness weight ({_PRESET})', FRAME, low=0.0, high=1000.0),
    _s('flow.dis.variational_refinement_gamma', 'float', None,
       f'DIS refinement gradient-constancy weight ({_PRESET})', FRAME, low=0.0, high=1000.0),
    _s('flow.dis.variational_refinement_delta', 'float', None,
       f'DIS refinement colour-constancy weight ({_PRESET})', FRAME, low=0.0, high=1000.0),
    _s('flow.dis.variational_refinement_epsilon', 'float', None,
       f'DIS refinement robust-penalty epsilon ({_PRESET})', FRAME, low=0.0, high=10.0),
    _s('flow.dis.use_mean_normalization', 'bool', None,
       f'DIS patch mean normalisation ({_PRESET})', FRAME),
    _s('flow.dis.use_spatial_propagation', 'bool', None,
       f'DIS spatial propagation ({_PRESET})', FRAME),
    _s('flow.dis.match_brightness', 'bool', True,
       "DIS: map cam1's grey levels onto cam0's mean and spread first", FRAME),
    _s('flow.dis.blur_sigma', 'float', 0.0,
       'DIS: Gaussian pre-blur of both grey images, 0 = off', FRAME, 'px', low=0.0, high=5.0),
    _s('flow.dis.seed', 'str', 'search', 'DIS: start from the full-range search (search), '
       'from full-resolution SGBM where textured (sgbm), or from zero (none)', FRAME,
       choices=('search', 'none', 'sgbm')),
    _s('flow.dis.seed_search_px', 'int', 96,
       'DIS seed: SGBM search range, a multiple of 16', FRAME, 'px', low=16, high=1024),
    _s('flow.dis.seed_texture', 'float', 50.0, 'DIS seed: no seed where the mean squared '
       'gradient along the disparity axis (9 x 9 pixels) is at most this', FRAME,
       low=0.0, high=1000000.0),
    _s('flow.sgbm.num_disparities', 'int', 0, 'SGBM search range, a multiple of 16; 0: '
       'auto, covering the nearest range the pipeline covers (depth.min_range_m, else '
       'search.default_min_range_baselines)', FRAME, 'px', low=0, high=1024),
    _s('flow.sgbm.min_disparity', 'int', 0, 'SGBM smallest disparity searched', FRAME, 'px',
       low=-1024, high=1024),
    _s('flow.sgbm.block_size', 'int', 5, 'SGBM odd block side, 1 .. 255', FRAME, 'px',
       low=1, high=255),
    _s('flow.sgbm.p1', 'int', None, 'SGBM penalty of a 1 px disparity change; unset: '
       '8 block_size^2', FRAME, low=0, high=10000000),
    _s('flow.sgbm.p2', 'int', None, 'SGBM penalty of larger changes (> p1); unset: '
       '32 block_size^2', FRAME, low=0, high=10000000),
    _s('flow.sgbm.uniqueness_ratio', 'int', 10, 'SGBM uniqueness margin', FRAME, '%',
       low=0, high=100),
    _s('flow.sgbm.speckle_window_size', 'int', 100, 'SGBM speckle filter region, 0 = off',
       FRAME, 'px', low=0, high=1000000),
    _s('flow.sgbm.speckle_range', 'int', 2, 'SGBM speckle disparity variation', FRAME, 'px',
       low=0, high=1024),
    _s('flow.sgbm.disp12_max_diff', 'int', 1, 'SGBM left-right check tolerance, -1 = off',
       FRAME, 'px', low=-1, high=1024),
    _s('flow.sgbm.pre_filter_cap', 'int', 63, 'SGBM prefilter clip, 1 .. 63', FRAME,
       low=1, high=63),
    _s('flow.sgbm.mode', 'str', 'sgbm', 'SGBM mode', FRAME,
       choices=('sgbm', 'hh', 'sgbm_3way', 'hh4')),
    _s('flow.raft.checkpoint', 'str', None, 'RAFT weights file (original or torchvision '
       'layout)', REBUILD),
    _s('flow.raft.weights', 'str', None, "RAFT torchvision weights name, e.g. 'C_T_V2'",
       REBUILD),
    _s('flow.raft.device', 'str', 'auto', 'RAFT device: auto | cpu | cuda | cuda:N',
       REBUILD),
    _s('flow.raft.download', 'bool', True, 'RAFT: may download named weights missing from '
       'the torch cache', REBUILD),
    _s('flow.raft.iterations', 'int', 12, 'RAFT refinement iterations', FRAME, low=1, high=100),
    _s('flow.raft.precision', 'str', 'fp32', 'RAFT precision (fp16, bf16: CUDA only)',
       REBUILD, choices=('fp32', 'fp16', 'bf16')),
)



def _check_families(specs) -> None:
    """Every ``flow.<family>.<option>`` row belongs to a family of :data:`BACKENDS`: an
    option of no backend is a mistake in this table, found at import."""
    for s in specs:
        parts = s.name.split('.')
        if len(parts) != 3 or parts[1] not in FLOW_FAMILIES:
            raise ValueError(f'{s.name}: not flow.<family>.<option> with a family of '
                             f"BACKENDS ({', '.join(FLOW_FAMILIES)})")


_check_families(FLOW_SPECS)

#: The suffix of the rect frame's default id (rect_frame_id): cam0's frame id + this.
RECT_SUFFIX = '_rect'

# -- disparity_node itself -----------------------------------------------------------------

NODE_SPECS = (
    _s('frame_id', 'str', '', "cam0's frame: frame_id of points, parent of the rect frame; "
       'empty: the cam0 image frame_id', FRAME),
    _s('rect_frame_id', 'str', '', 'frame_id of the outputs on the ERP grid (frame rect in '
       "docs/node.md's outputs table): the rect frame, cam0's frame turned by R_rect0; "
       "empty: frame_id + '" + RECT_SUFFIX + "'", FRAME),
    _s('hardware_id', 'str', '', "hardware_id of the diagnostics; empty: the node's full "
       'name (with its namespace), so that two rigs differ', FRAME),
    _s('lazy', 'bool', True, 'take and compute nothing while no output has a subscriber '
       '(diagnostics say idle); false: always compute', FIXED),
    _s('image_transport', 'str', 'raw', 'input images: raw (sensor_msgs/Image on '
       'topics.camN_image) or compressed (sensor_msgs/CompressedImage, JPEG or PNG, on '
       'topics.camN_image + /compressed)', FIXED, choices=('raw', 'compressed')),
    _s('use_camera_info', 'bool', False, 'take the intrinsics from camN/camera_info '
       '(equidistant, plumb_bob or rational_polynomial, replacing the YAML ones); pairs wait '
       'until both have arrived', FIXED),
    _s('approximate_sync', 'bool', False, 'pair stamps that differ by up to sync_tolerance_s '
       '(false: identical stamps only)', FIXED),
    _s('sync_tolerance_s', 'float', 0.01, 'largest stamp difference of a pair', FIXED, 's',
       low=0.0, high=10.0),
    _s('queue_size', 'int', 5, 'messages kept per camera while waiting for a partner', FIXED,
       low=1, high=100),
    _s('clock_jump_s', 'float', 1.0, 'a stamp this much older than its camera previous one '
       'restarts the pairing (bag loop, simulator reset); 0: never', FRAME, 's',
       low=0.0, high=3600.0),
    _s('image_reliability', 'str', 'best_effort', 'reliability of the image subscriptions',
       FIXED, choices=('best_effort', 'reliable')),
    _s('image_bit_depth', 'int', 16, 'significant bits of mono16 / 16UC1 images (12 for a '
       '12-bit camera whose values reach 4095); the top 8 of them are used', FRAME,
       low=9, high=16),
    _s('worker_process', 'bool', False, 'run the pipeline in a child process fed through '
       'shared memory, so that taking images does not hold up its Python steps (GIL); '
       'false: a worker thread', FIXED),
    _s('delta_d', 'float', 0.0625, 'DisparityImage.delta_d: the claimed sub-pixel '
       'resolution', FRAME, 'px', low=0.0, low_open=True, high=1.0),
    _s('publish_range', 'bool', False, 'publish the range image on range (32FC1, metres '
       'from cam0 along each ERP ray, NaN invalid; rect frame)', FRAME),
    _s('publish_depth', 'bool', False, 'deprecated: publish the range image on depth too '
       '(not a REP-118 depth image: use publish_range)', FRAME),
    _s('publish_points', 'bool', False, 'publish points (PointCloud2, cam0 frame)', FRAME),
    _s('publish_confidence', 'bool', False, 'publish the confidence on confidence (32FC1, '
       '0 .. 1 per valid pixel, NaN invalid; rect frame, the header of disparity)', FRAME),
    _s('publish_erp', 'bool', False, 'publish the rectified pair on camN/image_erp', FRAME),
    _s('publish_disparity_image', 'bool', False, 'publish the disparity as a plain 32FC1 '
       'Image on disparity/image (the DisparityImage pixels, -1 invalid)', FRAME),
    _s('publish_disparity_colour', 'bool', False, 'publish a bgr8 colour view on '
       'disparity/colour (turbo up to the disparity at depth.min_range_m, or at twice the '
       'baseline without one; black invalid)', FRAME),
    _s('publish_scan', 'bool', False, 'publish a sensor_msgs/LaserScan on scan: the nearest '
       'valid point per angle within a height band (scan.*)', FRAME),
    _s('points.stride', 'int', 1, 'points: every Nth ERP pixel in both axes (the cloud stays '
       'organised, H/N x W/N; each point the full cloud\'s at that pixel)', FRAME, low=1,
       high=64),
    _s('points.color', 'bool', False, 'points: add a packed float32 rgb field from the cam0 '
       'ERP image (grey: r = g = b), as stereo_image_proc\'s use_color', FRAME),
    _s('points.organized', 'bool', True, 'points: true: H x W with NaN invalid; false: the '
       'valid points only (height 1, is_dense true)', FRAME),
    _s('scan.axes', 'str', 'cam0', "scan: the frame whose horizontal plane (the optical "
       "frame's x-z plane) it lies in, cam0's or the rect frame; the scan's frame is that "
       "frame turned to x forward, y left, z up (REP-103), its id that frame's + '_scan'",
       FRAME, choices=('cam0', 'rect')),
    _s('scan.angle_min_deg', 'float', -90.0, 'scan: first angle, counter-clockwise from '
       'forward (negative: to the right)', FRAME, 'deg', low=-180.0, high=180.0),
    _s('scan.angle_max_deg', 'float', 90.0, 'scan: last angle (above scan.angle_min_deg)',
       FRAME, 'deg', low=-180.0, high=180.0),
    _s('scan.angle_increment_deg', 'float', 0.5, 'scan: angle between two readings', FRAME,
       'deg', low=0.01, high=45.0),
    _s('scan.min_height_m', 'float', -0.1, 'scan: lowest point that counts, above the '
       "frame's centre (negative: below)", FRAME, 'm', low=-1000.0, high=1000.0),
    _s('scan.max_height_m', 'float', 0.1, 'scan: highest point that counts (above '
       'scan.min_height_m)', FRAME, 'm', low=-1000.0, high=1000.0),
    _s('views.names', 'strs', None, 'names of the virtual pinhole depth views, each set by '
       'its views.<name>.* parameters and published on views/<name>/depth and '
       'views/<name>/camera_info (docs/node.md, "Depth views"); empty: none', FIXED),
    _s('expected_rate_hz', 'float', 0.0, 'WARN below this output rate; 0: off', FRAME, 'Hz',
       low=0.0, high=1000.0),
    _s('max_latency_s', 'float', 1.0, 'WARN above this p95 stamp-to-publish latency; 0: off',
       FRAME, 's', low=0.0, high=3600.0),
    _s('max_orthogonal_px', 'float', 1.0, 'WARN above this median orthogonal flow '
       '(calibration drift); 0: off', FRAME, 'px', low=0.0, high=1000.0),
    _s('stale_s', 'float', 5.0, 'ERROR after this long without a pair, or with pairs but '
       'no disparity; WARN for a silent camera; 0: off', FRAME, 's', low=0.0, high=3600.0),
    _s('calibration.online', 'bool', False, "refine cam1's rotation from the orthogonal "
       'flow while running (host path; docs/calibration.md): the estimate accumulates over '
       'frames, and a confident correction is applied between two frames', FRAME),
    _s('calibration.frames', 'int', 6, 'frames the online estimate holds', FRAME,
       low=2, high=100),
    _s('calibration.min_deg', 'float', 0.005, 'after each window of calibration.frames '
       'frames a correction is applied if it is larger than this and than three times the '
       "fit's uncertainty (smaller ones are noise)", FRAME, 'deg', low=0.0001, high=1.0),
    _s('calibration.warn_deg', 'float', 0.2, "WARN while the applied correction of cam1's "
       'rotation exceeds this (the rig moved, or its calibration file is off); 0: never',
       FRAME, 'deg', low=0.0, high=10.0),
    *(_s(f'topics.{key}', 'str', topic, f'topic name of {what}', FIXED)
      for key, topic, what in (
          ('cam0_image', 'cam0/image_raw', 'the cam0 images'),
          ('cam1_image', 'cam1/image_raw', 'the cam1 images'),
          ('cam0_info', 'cam0/camera_info', 'the cam0 CameraInfo'),
          ('cam1_info', 'cam1/camera_info', 'the cam1 CameraInfo'),
          ('disparity', 'disparity', 'the DisparityImage'),
          ('range', 'range', 'the range image'),
          ('confidence', 'confidence', 'the confidence image'),
          ('depth', 'depth', 'the range image under its deprecated name'),
          ('rect_transform', 'rect_transform', 'the rect frame in the cam0 frame '
           '(geometry_msgs/TransformStamped, transient local)'),
          ('points', 'points', 'the point cloud'),
          ('cam0_erp', 'cam0/image_erp', 'the rectified cam0 image'),
          ('cam1_erp', 'cam1/image_erp', 'the rectified cam1 image'),
          ('disparity_image', 'disparity/image', 'the disparity as a plain Image'),
          ('disparity_colour', 'disparity/colour', 'the colour disparity view'),
          ('scan', 'scan', 'the laser scan'),
          ('scan_transform', 'scan/transform', "the scan's frame in the cam0 frame "
           '(geometry_msgs/TransformStamped, transient local)'))),
)

# -- the virtual pinhole views: views.<name>.* for each name of views.names -------------------

#: The placeholder of a view's name in :data:`VIEW_SPECS` (and in the docs' table).
VIEW_NAME = '<name>'

VIEW_SPECS = (
    _s(f'views.{VIEW_NAME}.yaw_deg', 'float', 0.0, 'view direction: turned to the left '
       '(counter-clockwise seen from above) from the forward axis of views.<name>.axes',
       FIXED, 'deg', low=-180.0, high=180.0),
    _s(f'views.{VIEW_NAME}.pitch_deg', 'float', 0.0, 'view direction: turned up after the '
       'yaw', FIXED, 'deg', low=-90.0, high=90.0),
    _s(f'views.{VIEW_NAME}.axes', 'str', 'cam0', "the frame the view is turned from: cam0's "
       'optical frame or the rect frame', FIXED, choices=('cam0', 'rect')),
    _s(f'views.{VIEW_NAME}.fov_deg', 'float', 90.0, 'horizontal field of view (square '
       'pixels)', FIXED, 'deg', low=1.0, high=170.0),
    _s(f'views.{VIEW_NAME}.width', 'int', 320, 'image width', FIXED, 'px', low=8, high=4096),
    _s(f'views.{VIEW_NAME}.height', 'int', 320, 'image height', FIXED, 'px', low=8,
       high=4096),
    _s(f'views.{VIEW_NAME}.encoding', 'str', '32FC1', 'depth encoding: 32FC1 metres (NaN '
       'invalid) or 16UC1 millimetres (0 invalid), REP-118', FIXED,
       choices=('32FC1', '16UC1')),
    _s(f'views.{VIEW_NAME}.image', 'bool', False, 'also publish the cam0 image resampled '
       'to the view on views/<name>/image (RGB-D consumers)', FIXED),
)


def view_specs(name: str) -> tuple[Spec, ...]:
    """The specs of the view ``name`` (:data:`VIEW_SPECS` with the placeholder
    replaced)."""
    return tuple(dataclasses.replace(s, name=s.name.replace(VIEW_NAME, name))
                 for s in VIEW_SPECS)

#: Every parameter of disparity_node, in the order of docs/node.md.
SPECS = (*RIG_SPECS, *PIPELINE_SPECS, *DEVICE_SPECS, *FLOW_SPECS, *NODE_SPECS)
BY_NAME = {spec.name: spec for spec in SPECS}
#: The sections whose keys the pipelines read (a params file's other keys are the node's).
PIPELINE_SECTIONS = ('rig', 'cam0', 'cam1', 'erp', 'flow', 'eacs', 'search', 'depth',
                     'pipeline', 'device')
GEOMETRY_SECTIONS = ('rig', 'cam0', 'cam1', 'erp')


def spec(name: str) -> Spec:
    """The spec of the parameter ``name``; ``KeyError`` for one the package has not."""
    return BY_NAME[name]


def specs_in(section: str) -> tuple[Spec, ...]:
    """The specs directly under ``section`` (``'flow.dis'``, ``'eacs'``, ``''`` for the
    node's own keys), in table order."""
    return tuple(s for s in SPECS if s.section == section)


def defaults(section: str) -> dict:
    """``{key: default}`` of the specs directly under ``section`` (``'flow.dis'`` ->
    ``{'preset': 'ultrafast', 'finest_scale': 0, ...}``)."""
    return {s.key: s.default for s in specs_in(section)}


def keys(section: str) -> tuple[str, ...]:
    """The keys directly under ``section``, in table order."""
    return tuple(s.key for s in specs_in(section))


def _format_default(s: Spec) -> str:
    if s.default is None:
        return 'required' if s.required else 'unset'
    if isinstance(s.default, bool):
        return f'`{str(s.default).lower()}`'
    return f'`{s.default!r}`'


def _cell(text: str) -> str:
    """Markdown table cell text: a literal ``|`` must not end the cell."""
    return text.replace('|', '\\|')


_TYPES = {'floats': 'float[]'}


def markdown_table(specs=SPECS) -> str:
    """The parameter table of docs/node.md, one row per spec."""
    rows = ['| parameter | type | default | unit | allowed | change | description |',
            '|---|---|---|---|---|---|---|']
    rows += [f'| `{s.name}` | {_TYPES.get(s.kind, s.kind)} | {_cell(_format_default(s))} | '
             f'{s.unit} | {_cell(s.allowed)} | {s.change} | '
             f'{_cell(s.description)} |' for s in specs]
    return '\n'.join(rows)
