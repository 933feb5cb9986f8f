"""Typed configuration: parameters parsed once, at the boundary, into frozen objects.

The node (its declared values), the command line (``--params`` files) and dataset
folders (``rig.yaml``) each call :func:`pipeline_config` once; below that, the
pipelines and the flow backends take these objects and never see a parameter mapping.

=====================  ==================================================  ===============
object                 what it holds                                       parameters
=====================  ==================================================  ===============
:class:`Rig`           cameras, extrinsics, ERP grid (``geometry.rig``)    ``rig.*``,
                                                                           ``camN.*``,
                                                                           ``erp.*``
``FAMILY_CONFIGS``     one class per flow backend family, generated from   ``flow.<family>.*``
(``DisConfig`` ...)    the schema's rows
:class:`FlowConfig`    the backend and every family's options              ``flow.*``
:class:`EacsConfig`    channel selection, the consistency and ambiguity    ``eacs.*``
                       checks
:class:`SearchConfig`  the full-range search on a reduced grid             ``search.*``
:class:`DepthConfig`   range limits                                        ``depth.*``
:class:`DeviceConfig`  the per-frame path and the device-path options      ``pipeline.path``,
                                                                           ``device.*``
:class:`PipelineConfig` all of the above
:class:`NodeConfig`    disparity_node's own keys (topics, sync, outputs)   the rest
=====================  ==================================================  ===============

Defaults, names and allowed values come from :mod:`sphstereo_ros.schema`; a test
checks that every field here is a parameter there, with its default.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import numpy as np
import yaml

from . import schema
from .geometry.camera_models import CameraParams
from .geometry.erp import ErpGrid, load_mask
from .geometry.rig import Rig
from .geometry.views import ViewSpec
from .params import NODE_NAME, ConfigError, flatten, load_params_file, nest, replace_text

CAMERA_KEYS = schema.keys('cam0')
#: Every geometry key :func:`rig_from_params` reads.
GEOMETRY_KEYS = tuple(s.name for s in schema.RIG_SPECS)


def _d(name: str):
    """The schema's default of ``name``."""
    return schema.spec(name).default


def check_option(name: str, value, kind: type, minimum):
    """value converted to kind (int, float or bool), checked to be >= minimum and finite.

    Raises ValueError naming the option if value has the wrong type or range.
    """
    if kind is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f'{name} must be a bool, got {value!r}')
        return bool(value)
    numeric = (int, np.integer) if kind is int else (int, float, np.integer, np.floating)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numeric):
        raise ValueError(f'{name} must be {kind.__name__}, got {value!r}')
    if not (value >= minimum and np.isfinite(value)):
        raise ValueError(f'{name} must be finite and >= {minimum}, got {value!r}')
    return kind(value)


# -- flow backends ---------------------------------------------------------------------------

class _Options:
    """Base of the family configs: the keyword options of the backend constructor."""

    def options(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _family_config(family: str) -> type:
    """The frozen configuration class of ``flow.<family>.*``: one field per row of the
    schema, with its default (None: the backend's own choice, as the row says)."""
    section = f'flow.{family}'
    cls = dataclasses.make_dataclass(
        f'{family.title()}Config',
        [(s.key, object, field(default=s.default)) for s in schema.specs_in(section)],
        bases=(_Options,), frozen=True)
    cls.__doc__ = (f'``{section}.*``: the options of the backends of family {family!r} '
                   f"({', '.join(b.name for b in schema.BACKENDS.values() if b.family == family)})"
                   ', generated from the schema.')
    cls.__module__ = __name__
    return cls


#: family -> its configuration class, one per family of :data:`schema.BACKENDS`, made from
#: the schema's ``flow.<family>.*`` rows: an option without a field cannot exist.
FAMILY_CONFIGS = MappingProxyType({f: _family_config(f) for f in schema.FLOW_FAMILIES})
DisConfig, SgbmConfig, RaftConfig = (FAMILY_CONFIGS[f] for f in ('dis', 'sgbm', 'raft'))


class _Flow:
    """Base of :class:`FlowConfig`: what follows from the chosen backend's record."""

    @property
    def record(self) -> 'schema.Backend | None':
        """The chosen backend's :class:`~sphstereo_ros.schema.Backend`; None for a name
        the package has not (refused when the backend is built)."""
        return schema.backend(self.backend)

    @property
    def family(self) -> str | None:
        """The family of the chosen backend (``raft`` for both RAFT sizes)."""
        return None if self.record is None else self.record.family

    @property
    def is_raft(self) -> bool:
        return self.record is not None and self.record.is_raft

    def options(self) -> dict:
        """The keyword options of the chosen backend's constructor ({} for an unknown
        backend)."""
        return {} if self.family is None else getattr(self, self.family).options()


#: ``flow.*``: ``backend`` and one attribute per family (``flow.dis`` a
#: :class:`DisConfig` ...), generated from :data:`FAMILY_CONFIGS`.
FlowConfig = dataclasses.make_dataclass(
    'FlowConfig', [('backend', str, field(default=_d('flow.backend'))),
                   *((f, cls, field(default_factory=cls)) for f, cls in FAMILY_CONFIGS.items())],
    bases=(_Flow,), frozen=True)
FlowConfig.__doc__ = ("``flow.*``: which backend (``backend``), and one attribute per "
                      'family with its options (``dis``, ``raft``, ``sgbm`` ...).')
FlowConfig.__module__ = __name__


# -- EACS, depth, device ---------------------------------------------------------------------

@dataclass(frozen=True)
class EacsConfig:
    """``eacs.*``: epipolar-aligned channel selection and its checks.

    Attributes:
        consistency_check: reject pixels failing the forward-backward check
            (occlusions); costs a second flow computation.
        consistency_px: round-trip tolerance of that check, pixels.
        negative_tolerance_px: disparities down to ``-tol`` count as 0 (sky).
        speckle_size: after the check, valid regions of at most this many pixels whose
            disparity steps by at most ``speckle_range_px`` between neighbours are marked
            invalid (``eacs.remove_speckles``); 0 = off (host path only).
        speckle_range_px: the largest step inside such a region, pixels.
        ambiguity_check: invalidate pixels with texture where the full-range search found
            no unique match (``ambiguous``) and pixels whose disparity differs from the
            search's by more than ``search_agreement_px`` and 5 % (``disagrees``); needs
            the search (:class:`SearchConfig`).
        search_agreement_px: that tolerance, pixels.
        confidence_threshold: pixels of a lower confidence
            (:mod:`sphstereo_ros.disparity.confidence`) are invalid; 0 = off.

    Raises:
        ConfigError: a value that is not allowed, naming its ``eacs.*`` parameter.
    """

    consistency_check: bool = _d('eacs.consistency_check')
    consistency_px: float = _d('eacs.consistency_px')
    negative_tolerance_px: float = _d('eacs.negative_tolerance_px')
    speckle_size: int = _d('eacs.speckle_size')
    speckle_range_px: float = _d('eacs.speckle_range_px')
    ambiguity_check: bool = _d('eacs.ambiguity_check')
    search_agreement_px: float = _d('eacs.search_agreement_px')
    confidence_threshold: float = _d('eacs.confidence_threshold')

    def __post_init__(self):
        for name in ('consistency_px', 'negative_tolerance_px', 'speckle_range_px',
                     'search_agreement_px'):
            _non_negative(f'eacs.{name}', getattr(self, name))
        _non_negative('eacs.confidence_threshold', self.confidence_threshold)
        if self.confidence_threshold > 1:
            raise ConfigError(f'eacs.confidence_threshold: expected 0 .. 1, got '
                              f'{self.confidence_threshold!r}')
        if not isinstance(self.ambiguity_check, (bool, np.bool_)):
            raise ConfigError(f'eacs.ambiguity_check: expected true or false, got '
                              f'{self.ambiguity_check!r}')
        if isinstance(self.speckle_size, (bool, np.bool_)) or \
                not isinstance(self.speckle_size, (int, np.integer)) or self.speckle_size < 0:
            raise ConfigError(f'eacs.speckle_size: expected an integer >= 0, got '
                              f'{self.speckle_size!r}')
        if not isinstance(self.consistency_check, (bool, np.bool_)):
            raise ConfigError(f'eacs.consistency_check: expected true or false, got '
                              f'{self.consistency_check!r}')


def _check_search(self) -> None:
    """Every ``search.*`` value against its schema row, and ``search.scale`` in 1, 2, 4."""
    for spec in schema.specs_in('search'):
        value = getattr(self, spec.key)
        if isinstance(value, np.generic):
            value = value.item()
        if value is None or (spec.kind == 'int' and isinstance(value, bool)):
            raise ConfigError(f'parameter {spec.name}: got {value!r}, expected {spec.allowed}')
        spec.check(value)
    if self.scale not in (1, 2, 4):
        raise ConfigError(f'parameter search.scale: got {self.scale!r}, expected 1, 2 or 4')


#: ``search.*``: the full-range search on a reduced grid
#: (:mod:`sphstereo_ros.disparity.search`), one field per schema row (``enabled``,
#: ``scale``, ``default_min_range_baselines``, ``uniqueness_ratio``, ``texture``), each
#: checked against its row (``ConfigError`` naming the parameter).
SearchConfig = dataclasses.make_dataclass(
    'SearchConfig', [(spec.key, object, field(default=spec.default))
                     for spec in schema.specs_in('search')],
    frozen=True, namespace={'__post_init__': _check_search})
SearchConfig.__module__ = __name__
SearchConfig.__doc__ = ("``search.*``: the full-range search on a reduced grid "
                        '(sphstereo_ros.disparity.search); generated from the schema\'s rows.')


@dataclass(frozen=True)
class DepthConfig:
    """``depth.*``: the range limits, metres from cam0, applied pixel by pixel.
    ``min_range_m``: closer pixels are invalid, disparity and range (0: no limit, else
    more than the baseline, checked by :class:`PipelineConfig`); ``max_range_m``: farther
    pixels have no range (and no point), their disparity stays (0: no limit, else more
    than ``min_range_m``)."""

    min_range_m: float = _d('depth.min_range_m')
    max_range_m: float = _d('depth.max_range_m')

    def __post_init__(self):
        _non_negative('depth.min_range_m', self.min_range_m)
        _non_negative('depth.max_range_m', self.max_range_m)
        if 0 < self.max_range_m <= self.min_range_m:
            raise ConfigError(f'depth.max_range_m: got {self.max_range_m!r}, expected 0 (no '
                              f'limit) or more than depth.min_range_m {self.min_range_m!r}')


def _non_negative(name: str, value) -> None:
    if isinstance(value, (bool, np.bool_)) or not (
            isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)
            and value >= 0):
        raise ConfigError(f'{name}: expected a finite number >= 0, got {value!r}')


@dataclass(frozen=True)
class DeviceConfig:
    """``pipeline.path`` and ``device.*``: the per-frame path and the device-path options
    (docs/gpu.md, "Parameters").

    Raises:
        ConfigError: a value that is not allowed, naming its parameter.
    """

    path: str = _d('pipeline.path')
    corr: str = _d('device.corr')
    corr_budget_mb: float = _d('device.corr_budget_mb')
    corr_chunk_mb: float = _d('device.corr_chunk_mb')
    channels_last: bool = _d('device.channels_last')
    cudnn_benchmark: bool = _d('device.cudnn_benchmark')
    compile: bool = _d('device.compile')
    cuda_graphs: bool = _d('device.cuda_graphs')
    compute_range: bool = _d('device.compute_range')
    download_extras: bool = _d('device.download_extras')

    def __post_init__(self):
        if self.path not in schema.PATHS:
            raise ConfigError(f"pipeline.path: got {self.path!r}, expected "
                              f"{' | '.join(schema.PATHS)}")
        corr = schema.spec('device.corr').choices
        try:
            if self.corr not in corr:
                raise ValueError(f'device.corr must be one of {corr}, got {self.corr!r}')
            for name in ('channels_last', 'cudnn_benchmark', 'compile', 'cuda_graphs',
                         'compute_range', 'download_extras'):
                check_option(f'device.{name}', getattr(self, name), bool, False)
            check_option('device.corr_budget_mb', self.corr_budget_mb, float, 0.0)
            check_option('device.corr_chunk_mb', self.corr_chunk_mb, float, 1e-3)
        except ValueError as exc:
            raise ConfigError(f'device path: {exc}') from None


@dataclass(frozen=True)
class PipelineConfig:
    """Everything a pipeline is built from.

    Raises:
        ConfigError: ``depth.min_range_m`` not 0 and within the baseline (such a range has
            no disparity: docs/conventions.md's range needs ``r0 > B`` there).
    """

    rig: Rig
    flow: FlowConfig = field(default_factory=FlowConfig)
    eacs: EacsConfig = field(default_factory=EacsConfig)
    depth: DepthConfig = field(default_factory=DepthConfig)
    device: DeviceConfig = field(default_factory=DeviceConfig)
    search: SearchConfig = field(default_factory=SearchConfig)

    def __post_init__(self):
        check_min_range(self.rig, self.depth.min_range_m)

    def with_cameras(self, cam0: CameraParams, cam1: CameraParams) -> 'PipelineConfig':
        """The same configuration for new intrinsics (CameraInfo): the rig is built and
        checked anew."""
        return dataclasses.replace(self, rig=dataclasses.replace(self.rig, cam0=cam0,
                                                                 cam1=cam1))

    def replace(self, **sections) -> 'PipelineConfig':
        """A copy with some sections replaced (``flow=``, ``eacs=`` ...)."""
        return dataclasses.replace(self, **sections)


def check_min_range(rig: Rig, min_range_m: float) -> None:
    """``ConfigError`` unless ``min_range_m`` is 0 (no limit) or more than the baseline."""
    if 0.0 < min_range_m <= rig.baseline:
        raise ConfigError(f'depth.min_range_m: got {min_range_m!r}, expected 0 (no limit) or '
                          f'more than the baseline {rig.baseline:.6g} m')


# -- the node's own keys ---------------------------------------------------------------------

#: The sections of disparity_node's own keys: each a mapping attribute of NodeConfig.
NODE_SECTIONS = ('topics', 'calibration', 'points', 'scan', 'views')


def _node_fields():
    fields = [(s.key, object, field(default=s.default)) for s in schema.specs_in('')]
    for section in NODE_SECTIONS:
        defaults = schema.defaults(section)
        fields.append((section, Mapping, field(
            default_factory=lambda d=defaults: MappingProxyType(d))))
    fields.append(('view_list', tuple, field(default=())))
    return fields


#: ``disparity_node``'s own parameters (:data:`schema.NODE_SPECS`) as attributes, with
#: ``topics`` the mapping ``topics.<key>`` -> name. Built from the schema's table.
NodeConfig = dataclasses.make_dataclass('NodeConfig', _node_fields(), frozen=True)
NodeConfig.__doc__ = ("disparity_node's own parameters (schema.NODE_SPECS): one attribute "
                      'per key, a mapping per section of NODE_SECTIONS (``topics``: '
                      '``topics.<key>`` -> topic name, ``points``, ``scan`` ...), and '
                      '``view_list``: a ViewSpec per name of ``views.names``.')


def node_config(values: Mapping) -> 'NodeConfig':
    """The :class:`NodeConfig` of checked flat values (the schema's defaults for the
    others)."""
    own = {s.key: values[s.name] for s in schema.specs_in('') if s.name in values}
    sections = {section: MappingProxyType({s.key: values.get(s.name, s.default)
                                           for s in schema.specs_in(section)})
                for section in NODE_SECTIONS}
    return NodeConfig(**own, **sections, view_list=view_list(values))


def view_list(values: Mapping) -> tuple:
    """A :class:`~sphstereo_ros.geometry.views.ViewSpec` per name of ``views.names`` in
    the checked flat ``values``, from its ``views.<name>.*`` values (each checked)."""
    names = schema.spec('views.names').check(values.get('views.names')) or []
    return tuple(ViewSpec(name, **{s.key: s.check(values.get(s.name, s.default))
                                   for s in schema.view_specs(name)}) for name in names)


# -- parsing: flat parameters -> configuration -----------------------------------------------

def pipeline_config(params: Mapping, *, rig: Rig | None = None) -> PipelineConfig:
    """Parse flat (``'cam0.model'``) or nested parameters into a :class:`PipelineConfig`.

    Keys outside the pipeline's sections (the node's own, ``topics.*``) are left alone.
    ``rig``: use this rig instead of the geometry keys (a dataset folder's).

    Raises:
        ConfigError: one line naming the key, the value and what is allowed: an unknown
            key under a pipeline section, a section that is not a mapping, a value the
            rig, EACS, depth or device settings refuse. Flow option values are checked
            when the backend is built (they need its library).
    """
    flat = flatten(params)  # the one flattening; everything below reads ``flat``
    check_setting_keys(flat)
    check_values(flat)
    if rig is None:
        rig = _rig_of(flat)
    flow = FlowConfig(backend=str(flat.get('flow.backend', _d('flow.backend'))),
                      **{family: cls(**_section(flat, f'flow.{family}', cls))
                         for family, cls in FAMILY_CONFIGS.items()})
    device = {'path': flat.get('pipeline.path', _d('pipeline.path')),
              **_section(flat, 'device', DeviceConfig)}
    return PipelineConfig(rig=rig, flow=flow, eacs=EacsConfig(**_section(flat, 'eacs',
                                                                         EacsConfig)),
                          depth=DepthConfig(**_section(flat, 'depth', DepthConfig)),
                          device=DeviceConfig(**device),
                          search=SearchConfig(**_section(flat, 'search', SearchConfig)))


def _section(flat: Mapping, section: str, cls) -> dict:
    """The values of ``section.*`` that are fields of ``cls`` (a YAML null included: it is
    refused where a value is required, and means "unset" where the field allows None)."""
    names = {f.name for f in dataclasses.fields(cls)}
    prefix = section + '.'
    return {k[len(prefix):]: v for k, v in flat.items()
            if str(k).startswith(prefix) and k[len(prefix):] in names}


def check_setting_keys(flat: Mapping) -> None:
    """``ConfigError`` for a key under a pipeline section that nothing reads (a misspelt
    setting would otherwise be ignored without a word), or a section that is not a
    mapping."""
    check_geometry_keys(flat)
    for section in ('flow', 'eacs', 'search', 'depth', 'device', 'pipeline'):
        if section in flat:
            raise ConfigError(f'{section}: got {flat[section]!r}, expected a mapping of '
                              f'{section}.* settings')
    known = [s.name for s in schema.PIPELINE_SPECS if s.section in ('eacs', 'search', 'depth')]
    unknown = sorted(k for k in flat if str(k).startswith(('eacs.', 'search.', 'depth.'))
                     and k not in known)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown parameter; known are {', '.join(known)}")
    check_flow_keys(flat)
    device = [s.name for s in schema.DEVICE_SPECS if s.section == 'device']
    unknown = sorted(k for k in flat if str(k).startswith('device.') and k not in device)
    if unknown:
        raise ConfigError(f'{unknown[0]}: unknown parameter; the device path reads '
                          f'{sorted(device)}')
    unknown = sorted(k for k in flat if str(k).startswith('pipeline.') and
                     k != 'pipeline.path')
    if unknown:
        raise ConfigError(f'{unknown[0]}: unknown parameter; the pipeline.* key is '
                          'pipeline.path')


def check_values(flat: Mapping) -> None:
    """``ConfigError`` for a number the schema bounds that lies outside its range, or a
    value of the wrong type, under every key of the schema (the node's own included, so
    that one file is refused by the command line as by the node). The rig's lists and
    strings are checked where the rig is built, with messages of their own."""
    for name, value in flat.items():
        spec = schema.BY_NAME.get(name)
        if spec is None or value is None:
            continue
        if spec.section in schema.GEOMETRY_SECTIONS and spec.kind in ('floats', 'str'):
            continue
        spec.check(value)


def check_flow_keys(flat: Mapping) -> None:
    """``ConfigError`` for a ``flow.*`` key no backend reads (whatever the backend: the
    schema knows every family's options without importing any backend)."""
    for key in sorted(k for k in flat if str(k).startswith('flow.') and k != 'flow.backend'):
        parts = key.split('.')
        if len(parts) != 3 or parts[1] not in schema.FLOW_FAMILIES:
            raise ConfigError(f"{key}: unknown parameter; known are flow.backend and "
                              f"flow.<{' | '.join(schema.FLOW_FAMILIES)}>.<option>")
        family = parts[1]
        options = schema.keys(f'flow.{family}')
        if parts[2] not in options:
            raise ConfigError(f"{key}: unknown parameter; the flow.{family}.* options are "
                              f"{', '.join(options)}")


def check_geometry_keys(flat: Mapping) -> None:
    """``ConfigError`` for a ``rig`` / ``cam0`` / ``cam1`` / ``erp`` section that is not
    a mapping, or a key under them that is not read (a misspelt key, or a mapping where a
    list is expected: ``alpha_range_deg: {min: .., max: ..}``), instead of a default."""
    for section in schema.GEOMETRY_SECTIONS:
        if section in flat:
            raise ConfigError(f'{section}: got {flat[section]!r}, expected a mapping of '
                              f'{section}.* keys')
    unknown = sorted(str(k) for k in flat if str(k).startswith(('rig.', 'cam0.', 'cam1.', 'erp.'))
                     and k not in GEOMETRY_KEYS)
    if unknown:
        section = unknown[0].split('.')[0]
        known = [k.split('.', 1)[1] for k in GEOMETRY_KEYS if k.startswith(section + '.')]
        raise ConfigError(f"{unknown[0]}: unknown parameter; the {section}.* keys are "
                          f"{', '.join(known)}")


# -- the rig ---------------------------------------------------------------------------------

def rig_from_params(params: Mapping) -> Rig:
    """Build a :class:`Rig` from flat (``'cam0.model'``) or nested parameters.

    Raises:
        ConfigError: naming the key, the value and what is allowed.
    """
    flat = flatten(params)
    check_geometry_keys(flat)
    check_values(flat)
    return _rig_of(flat)


def _rig_of(flat: Mapping) -> Rig:
    """The :class:`Rig` of flat parameters whose geometry keys have been checked."""
    orientation = _get(flat, 'rig.orientation', str)
    cams = [_camera(flat, f'cam{i}') for i in (0, 1)]
    reference = flat.get('rig.reference_direction')
    if reference is not None and not (isinstance(reference, (list, tuple)) and not reference):
        reference = _floats(flat, 'rig.reference_direction', 3)
    else:
        reference = None
    return Rig(orientation=orientation,
               rotation=_floats(flat, 'rig.rotation', 9),
               translation=_floats(flat, 'rig.translation', 3),
               cam0=cams[0], cam1=cams[1], erp=_grid(flat, orientation),
               reference_direction=None if reference is None else np.asarray(reference, float))


def rig_to_params(rig: Rig) -> dict:
    """The nested geometry parameters of ``rig`` (plain Python types)."""
    def cam(c: CameraParams) -> dict:
        out = {'model': c.model, 'width': int(c.width), 'height': int(c.height),
               'intrinsics': [float(v) for v in c.intrinsics],
               'distortion': [float(v) for v in c.distortion], 'fov_deg': float(c.fov_deg)}
        return {**out, 'mask': c.mask} if c.mask else out
    rig_section = {'orientation': rig.orientation,
                   'rotation': [float(v) for v in rig.rotation.ravel()],
                   'translation': [float(v) for v in rig.translation]}
    if rig.reference_direction is not None:
        rig_section['reference_direction'] = [float(v) for v in rig.reference_direction]
    grid = rig.erp
    return {'rig': rig_section, 'cam0': cam(rig.cam0), 'cam1': cam(rig.cam1),
            'erp': {'width': int(grid.width), 'height': int(grid.height),
                    'alpha_range_deg': [math.degrees(v) for v in grid.alpha_range],
                    'beta_range_deg': [math.degrees(v) for v in grid.beta_range]}}


def write_params(rig: Rig, path, extra: Mapping = None, node_name: str = NODE_NAME) -> Path:
    """Write ``rig`` (and optional extra nested parameters) as a ROS params YAML file.

    The rig's own keys win over ``extra``: the file always describes ``rig``.
    """
    section = nest({**flatten(extra or {}), **flatten(rig_to_params(rig))})
    path = Path(path)
    text = yaml.safe_dump({node_name: {'ros__parameters': section}}, sort_keys=False)
    try:
        replace_text(path, text)  # never a half-written params file
    except OSError as exc:
        raise ConfigError(f'{path}: cannot write the params file ({exc.strerror})') from None
    return path


def load_rig(path, node_name: str = NODE_NAME) -> Rig:
    """:func:`rig_from_params` of a parameter file; errors name the file and the key."""
    try:
        return rig_from_params(load_params_file(path, node_name))
    except ConfigError as exc:
        message = str(exc) if str(exc).startswith('params file') else f'params file {path}: {exc}'
        raise ConfigError(message) from None


def _get(flat: Mapping, key: str, kind):
    if key not in flat:
        raise ConfigError(f'{key}: missing (required parameter)')
    value = flat[key]
    if kind is str and not isinstance(value, str):
        raise ConfigError(f'{key}: got {value!r}, expected a string')
    return value


def _floats(flat: Mapping, key: str, count: int) -> list:
    value = _get(flat, key, list)
    if not isinstance(value, (list, tuple)) or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ConfigError(f'{key}: got {value!r}, expected {count} numbers')
    values = [float(v) for v in value]
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ConfigError(f'{key}: got {value!r}, expected {count} finite numbers')
    return values


def _camera(flat: Mapping, name: str) -> CameraParams:
    values = {k: flat.get(f'{name}.{k}') for k in CAMERA_KEYS}
    if values['model'] is None:
        raise ConfigError(f'{name}.model: missing (required parameter)')
    for key in ('width', 'height'):
        if values[key] is None:
            raise ConfigError(f'{name}.{key}: missing (required parameter)')
    try:
        camera = CameraParams(
            model=values['model'], width=values['width'], height=values['height'],
            intrinsics=_as_tuple(values['intrinsics']),
            distortion=_as_tuple(values['distortion']),
            fov_deg=_d('cam0.fov_deg') if values['fov_deg'] is None else values['fov_deg'],
            mask=values['mask'] or '')
        if camera.mask:
            load_mask(camera)  # a missing or wrong-sized file stops here, named
    except ValueError as exc:
        raise ConfigError(f'{name}.{exc}') from None
    return camera


def _as_tuple(value):
    """Lists become tuples; anything else goes on unchanged, for CameraParams to refuse."""
    if value is None:
        return ()
    return tuple(value) if isinstance(value, (list, tuple)) else value


def _grid(flat: Mapping, orientation: str) -> ErpGrid:
    def angle_range(key: str):
        value = flat.get(key, _d(key))
        try:
            if not isinstance(value, (list, tuple)) or any(isinstance(v, (bool, str))
                                                           for v in value):
                raise TypeError  # a string is a sequence of characters, not of numbers
            lo, hi = (math.radians(float(v)) for v in value)
        except (TypeError, ValueError):
            raise ConfigError(f'{key}: got {value!r}, expected [min, max] in degrees') from None
        return (lo, hi)
    return ErpGrid(orientation=orientation, width=_get(flat, 'erp.width', int),
                   height=_get(flat, 'erp.height', int),
                   alpha_range=angle_range('erp.alpha_range_deg'),
                   beta_range=angle_range('erp.beta_range_deg'))
