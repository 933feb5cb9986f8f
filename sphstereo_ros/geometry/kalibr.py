"""Import a Kalibr ``camchain.yaml`` into the package's parameter schema.

Kalibr writes, per camera ``camN``: ``camera_model`` (``pinhole`` | ``omni`` |
``ds`` ...), ``intrinsics`` (``[fu, fv, pu, pv]``; ``omni`` prepends ``xi``,
``ds`` prepends ``xi, alpha``), ``distortion_model`` (``equidistant`` |
``radtan`` | ``none`` ...), ``distortion_coeffs``, ``resolution`` ``[w, h]`` and,
from the second camera on, ``T_cn_cnm1``: the 4 x 4 transform from the previous
camera to this one, which for ``cam1`` is exactly ``T_cam1_cam0`` (docs/conventions.md).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import numpy as np
import yaml

from ..params import yaml_error
from .rig import MAX_ORIENTATION_ERROR_DEG, ConfigError

#: (camera_model, distortion_model) -> (our model, number of leading model terms).
SUPPORTED = {
    ('pinhole', 'equidistant'): ('equidistant', 0),
    ('ds', 'none'): ('double_sphere', 2),
    ('omni', 'none'): ('unified', 1),
}


def read_camchain(path) -> dict:
    """Load a camchain file; ``ConfigError`` for a missing file or bad YAML."""
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f'kalibr file {path}: cannot read it ({exc.strerror})') from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f'kalibr file {path}: {yaml_error(exc)}') from None
    if not isinstance(document, Mapping) or 'cam0' not in document or 'cam1' not in document:
        raise ConfigError(f'kalibr file {path}: expected top-level keys cam0 and cam1')
    return document


def params_from_camchain(camchain: Mapping, *, fov_deg: float = 180.0, orientation=None,
                         erp_size=(640, 640), alpha_range_deg=(-90.0, 90.0),
                         beta_range_deg=(-90.0, 90.0)) -> dict:
    """The nested geometry parameters (``rig``, ``cam0``, ``cam1``, ``erp``) of a camchain.

    Args:
        camchain: the parsed ``camchain.yaml``.
        fov_deg: lens field of view in degrees (Kalibr does not record it); a
            number for both cameras or a pair.
        orientation: ``left_right`` / ``top_bottom``, or ``None`` to take the
            one whose axis is closest to the calibrated baseline.
        erp_size: ``(width, height)`` of the ERP grid.

    Raises:
        ConfigError: unsupported model, wrong term counts, a bad transform.
    """
    for name in ('cam0', 'cam1'):
        if not isinstance(camchain.get(name) if isinstance(camchain, Mapping) else None, Mapping):
            raise ConfigError(f'{name}: missing from the camchain or not a mapping of Kalibr keys')
    fovs = (fov_deg, fov_deg) if np.isscalar(fov_deg) else tuple(fov_deg)
    cams = [_camera(camchain[f'cam{i}'], f'cam{i}', fovs[i]) for i in (0, 1)]
    transform = _transform(camchain['cam1'])
    rotation, translation = transform[:3, :3], transform[:3, 3]
    if orientation is None:
        orientation = guess_orientation(-rotation.T @ translation)
    return {'rig': {'orientation': orientation,
                    'rotation': [float(v) for v in rotation.ravel()],
                    'translation': [float(v) for v in translation]},
            'cam0': cams[0], 'cam1': cams[1],
            'erp': {'width': int(erp_size[0]), 'height': int(erp_size[1]),
                    'alpha_range_deg': [float(v) for v in alpha_range_deg],
                    'beta_range_deg': [float(v) for v in beta_range_deg]}}


def guess_orientation(cam1_centre: np.ndarray) -> str:
    """``left_right`` when cam1 sits mostly along +x of cam0, ``top_bottom`` along +y."""
    e_b = np.asarray(cam1_centre, float) / np.linalg.norm(cam1_centre)
    if e_b[0] >= abs(e_b[1]):
        return 'left_right'
    if e_b[1] > abs(e_b[0]):
        return 'top_bottom'
    angle = math.degrees(math.acos(np.clip(max(e_b[0], e_b[1]), -1, 1)))
    raise ConfigError(f'cam1.T_cn_cnm1: cam1 sits at {np.round(e_b, 3).tolist()} from cam0, '
                      f'{angle:.0f} deg from both +x (left_right) and +y (top_bottom), more '
                      f'than {MAX_ORIENTATION_ERROR_DEG:.0f}; swap cam0 and cam1 in the camchain')


def _camera(cam: Mapping, name: str, fov_deg: float) -> dict:
    model = str(cam.get('camera_model', '')).lower()
    distortion_model = str(cam.get('distortion_model', 'none')).lower()
    key = (model, distortion_model)
    coeffs = [float(v) for v in cam.get('distortion_coeffs') or []]
    if key not in SUPPORTED and distortion_model == 'radtan' and not any(coeffs):
        key, coeffs = (model, 'none'), []  # radtan with all-zero terms is no distortion
    if distortion_model == 'none' and any(coeffs):
        raise ConfigError(f'{name}.distortion_coeffs: got {coeffs} with distortion_model none; '
                          'expected none or all zero')
    if key not in SUPPORTED:
        allowed = ', '.join(f'{m}/{d}' for m, d in SUPPORTED)
        raise ConfigError(f'{name}.camera_model/distortion_model: got {model}/{distortion_model}, '
                          f'supported: {allowed}')
    ours, leading = SUPPORTED[key]
    intrinsics = [float(v) for v in cam.get('intrinsics') or []]
    if len(intrinsics) != leading + 4:
        raise ConfigError(f'{name}.intrinsics: got {len(intrinsics)} values {intrinsics}, '
                          f'Kalibr {model} has {leading + 4}')
    resolution = list(cam.get('resolution') or [])
    if len(resolution) != 2:
        raise ConfigError(f'{name}.resolution: got {resolution!r}, expected [width, height]')
    distortion = coeffs if ours == 'equidistant' else intrinsics[:leading]
    return {'model': ours, 'width': int(resolution[0]), 'height': int(resolution[1]),
            'intrinsics': intrinsics[leading:], 'distortion': distortion,
            'fov_deg': float(fov_deg)}


def _transform(cam1: Mapping) -> np.ndarray:
    try:
        transform = np.asarray(cam1['T_cn_cnm1'], float)
    except KeyError:
        raise ConfigError('cam1.T_cn_cnm1: missing (the transform from cam0 to cam1)') from None
    except (TypeError, ValueError):
        raise ConfigError(f'cam1.T_cn_cnm1: got {cam1["T_cn_cnm1"]!r}, expected a 4 x 4 matrix '
                          'of numbers') from None
    if transform.shape != (4, 4) or not np.allclose(transform[3], [0, 0, 0, 1]):
        raise ConfigError(f'cam1.T_cn_cnm1: expected a 4 x 4 homogeneous transform, got '
                          f'{transform.tolist()}')
    return transform
