"""The parameter schema shared by the node, the CLI and dataset folders.

A parameter file is ROS 2 ``ros__parameters`` YAML under the node name
``disparity_node``; nested keys are the dotted ROS parameter names
(``rig.orientation``, ``cam0.model``, ``erp.width`` ...). Geometry keys:

==========================  =====================================================
``rig.orientation``         ``left_right`` | ``top_bottom``
``rig.rotation``            row-major 3 x 3 ``R`` of ``T_cam1_cam0``
``rig.translation``         ``t`` of ``T_cam1_cam0``, metres
``rig.reference_direction`` optional ``[x, y, z]`` in cam0 for the rect z axis
``camN.model``              ``equidistant`` | ``double_sphere`` | ``unified`` | ``equirectangular``
``camN.width``/``height``   image size, pixels
``camN.intrinsics``         ``[fx, fy, cx, cy]`` (empty for ``equirectangular``)
``camN.distortion``         k1..k4 | [xi, alpha] | [xi] | []
``camN.fov_deg``            full field of view of the lens, degrees
``erp.width``/``height``    ERP size, pixels
``erp.alpha_range_deg``     ``[min, max]`` baseline angle, within [-90, 90]
``erp.beta_range_deg``      ``[min, max]`` epipolar angle, within [-180, 180]
==========================  =====================================================

Keys that are not geometry (flow backend, topics) pass through untouched; a key under
``rig.``, ``cam0.``, ``cam1.`` or ``erp.`` that is not in this table is an error.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import numpy as np
import yaml

from .geometry.camera_models import CameraParams
from .geometry.erp import ErpGrid
from .geometry.rig import ConfigError, Rig, rotation_from_euler_deg

NODE_NAME = 'disparity_node'
CAMERA_KEYS = ('model', 'width', 'height', 'intrinsics', 'distortion', 'fov_deg')


def flatten(nested: Mapping, prefix: str = '') -> dict:
    """Nested dicts -> ``{'a.b.c': value}`` (the ROS parameter names)."""
    flat = {}
    for key, value in nested.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def nest(flat: Mapping) -> dict:
    """``{'a.b': v}`` -> ``{'a': {'b': v}}``; the inverse of :func:`flatten`."""
    nested: dict = {}
    for name, value in flat.items():
        node = nested
        *parents, leaf = name.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested


def load_params_file(path, node_name: str = NODE_NAME) -> dict:
    """Read a ``ros__parameters`` YAML file into flat ROS parameter names.

    Accepts the section of ``node_name`` (also with a leading ``/`` or a
    namespace) or the wildcard ``/**``, merged in that order.

    Raises:
        ConfigError: missing or unreadable file, invalid YAML, no such section.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f'params file {path}: cannot read it ({exc.strerror})') from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f'params file {path}: not UTF-8 text ({exc.reason} at byte '
                          f'{exc.start})') from None
    except yaml.YAMLError as exc:
        raise ConfigError(f'params file {path}: {yaml_error(exc)}') from None
    if not isinstance(document, Mapping):
        raise ConfigError(f'params file {path}: expected a mapping of node names, got '
                          f'{type(document).__name__}')
    merged: dict = {}
    found = False
    # '/**' applies to every node; a node's own section ('name', '/name' or
    # '/namespace/name') overrides it.
    names = sorted(document, key=lambda k: k != '/**')
    for key in names:
        section = document[key]
        bare = str(key).lstrip('/')
        if key == '/**' or bare == node_name or bare.endswith('/' + node_name):
            if isinstance(section, Mapping) and 'ros__parameters' in section:
                found = True  # an empty one included: no settings, not a missing section
            if isinstance(section, Mapping):
                parameters = section.get('ros__parameters') or {}
                if not isinstance(parameters, Mapping):
                    raise ConfigError(f'params file {path}: {key}: ros__parameters must be a '
                                      f'mapping of parameter names, got '
                                      f'{type(parameters).__name__}')
                merged.update(flatten(parameters))
    if not merged and not found:
        raise ConfigError(f"params file {path}: no '{node_name}: ros__parameters:' section "
                          f'(found top-level keys {sorted(map(str, document))})')
    return merged


#: Every geometry key :func:`rig_from_params` reads.
GEOMETRY_KEYS = ('rig.orientation', 'rig.rotation', 'rig.translation',
                 'rig.reference_direction',
                 *(f'cam{i}.{k}' for i in (0, 1) for k in CAMERA_KEYS),
                 'erp.width', 'erp.height', 'erp.alpha_range_deg', 'erp.beta_range_deg')


def check_geometry_keys(flat: Mapping) -> None:
    """``ConfigError`` for a ``rig`` / ``cam0`` / ``cam1`` / ``erp`` section that is not
    a mapping, or a key under them that is not read (a misspelt key, or a mapping where a
    list is expected: ``alpha_range_deg: {min: .., max: ..}``), instead of a default."""
    for section in ('rig', 'cam0', 'cam1', 'erp'):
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


def rig_from_params(params: Mapping) -> Rig:
    """Build a :class:`Rig` from flat (``'cam0.model'``) or nested parameters.

    Raises:
        ConfigError: naming the key, the value and what is allowed.
    """
    flat = flatten(params) if any(isinstance(v, Mapping) for v in params.values()) else params
    check_geometry_keys(flat)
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
        return {'model': c.model, 'width': int(c.width), 'height': int(c.height),
                'intrinsics': [float(v) for v in c.intrinsics],
                'distortion': [float(v) for v in c.distortion], 'fov_deg': float(c.fov_deg)}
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


def replace_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a hidden partial file beside it and a rename, so
    that an earlier file is only ever replaced by a complete one. On an ``OSError`` the
    partial file is removed (where the file system lets it) and the error raised."""
    path = Path(path)
    partial = path.with_name(f'.{path.name}.partial')
    try:
        partial.write_text(text)
        partial.replace(path)
    except OSError:
        try:
            partial.unlink(missing_ok=True)
        except OSError:  # a read-only file system: nothing was written either
            pass
        raise


def load_rig(path, node_name: str = NODE_NAME) -> Rig:
    """:func:`rig_from_params` of a parameter file; errors name the file and the key."""
    try:
        return rig_from_params(load_params_file(path, node_name))
    except ConfigError as exc:
        message = str(exc) if str(exc).startswith('params file') else f'params file {path}: {exc}'
        raise ConfigError(message) from None


def make_rig(*, orientation: str = 'left_right', baseline: float = 0.25,
             fisheye_size: int = 640, fov_deg: float = 195.0, erp_size=(512, 512),
             misalignment_deg=(0.0, 0.0, 0.0), baseline_tilt_deg: float = 0.0,
             distortion=(0.0, 0.0, 0.0, 0.0)) -> Rig:
    """A typical rig of two forward-looking equidistant fisheyes.

    The image circle of ``fov_deg`` fills the image width. ``misalignment_deg``
    rotates cam1 (``R`` of ``T_cam1_cam0`` as Euler angles x, y, z);
    ``baseline_tilt_deg`` tilts the baseline out of the ideal axis (towards z).

    Raises:
        ConfigError: a baseline, image size or field of view that is not positive.
    """
    for name, value in (('baseline', baseline), ('fisheye_size', fisheye_size),
                        ('fov_deg', fov_deg)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or value <= 0:
            raise ConfigError(f'{name}: got {value!r}, expected a positive number')
    f = (fisheye_size / 2.0) / math.radians(fov_deg / 2.0)
    c = (fisheye_size - 1) / 2.0
    cam = CameraParams(model='equidistant', width=fisheye_size, height=fisheye_size,
                       intrinsics=(f, f, c, c), distortion=tuple(distortion), fov_deg=fov_deg)
    tilt = math.radians(baseline_tilt_deg)
    axis = np.array([1.0, 0, 0]) if orientation == 'left_right' else np.array([0, 1.0, 0])
    centre = baseline * (math.cos(tilt) * axis + math.sin(tilt) * np.array([0, 0, 1.0]))
    rotation = rotation_from_euler_deg(*misalignment_deg)
    grid = ErpGrid(orientation=orientation, width=int(erp_size[0]), height=int(erp_size[1]))
    return Rig(orientation=orientation, rotation=rotation, translation=-rotation @ centre,
               cam0=cam, cam1=cam, erp=grid)


def _get(flat: Mapping, key: str, kind):
    if key not in flat:
        raise ConfigError(f'{key}: missing (required parameter)')
    value = flat[key]
    if kind is str and not isinstance(value, str):
        raise ConfigError(f'{key}: got {value!r}, expected a string')
    return value


def yaml_error(exc) -> str:
    """One line for a YAML parse error: where and what."""
    mark = getattr(exc, 'problem_mark', None)
    where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
    return f'not valid YAML{where}: {getattr(exc, "problem", None) or exc}'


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
        return CameraParams(
            model=values['model'], width=values['width'], height=values['height'],
            intrinsics=_as_tuple(values['intrinsics']),
            distortion=_as_tuple(values['distortion']),
            fov_deg=180.0 if values['fov_deg'] is None else values['fov_deg'])
    except ValueError as exc:
        raise ConfigError(f'{name}.{exc}') from None


def _as_tuple(value):
    """Lists become tuples; anything else goes on unchanged, for CameraParams to refuse."""
    if value is None:
        return ()
    return tuple(value) if isinstance(value, (list, tuple)) else value


def _grid(flat: Mapping, orientation: str) -> ErpGrid:
    def angle_range(key: str):
        value = flat.get(key, [-90.0, 90.0])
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
