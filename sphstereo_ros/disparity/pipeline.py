"""The whole path as one object: a fisheye (or 360) pair in, disparity and range out.

fisheye pair -> ERP pair (precomputed maps) -> dense flow -> EACS -> range.
Maps, the flow model and its buffers are built once, in the constructor; a
call does only per-frame work. The ROS node and the ``sphstereo`` command line
both call this object, so they compute the same thing.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Mapping

import cv2
import numpy as np

from .eacs import select_disparity
from ..geometry.erp import build_maps, check_overlap, fixed_point_maps, remap
from .flow.base import FlowBackend, make_backend
from ..params import flatten, rig_from_params
from ..geometry.rig import ConfigError, Rig
from ..geometry.triangulation import max_disparity_px, range_from_disparity

#: Parameter defaults of the pipeline (ROS parameter names, beside the rig's). The EACS
#: values come with the DIS defaults from benchmarks/tune_dis.py (docs/accuracy.md): a
#: 3 px round trip keeps most pixels at the poles and on weak texture and still rejects
#: occlusions and gross mismatches. The speckle filter is off: at equal density it lowers
#: the errors by about 10 %, not enough to be worth the pixels it costs elsewhere
#: (docs/accuracy.md, "Post-processing tried").
DEFAULTS = {
    'flow.backend': 'dis',
    'eacs.consistency_check': True,
    'eacs.consistency_px': 3.0,
    'eacs.negative_tolerance_px': 1.0,
    'eacs.speckle_size': 0,
    'eacs.speckle_range_px': 0.5,
    'depth.min_range_m': 0.0,
}


@dataclass(frozen=True)
class PipelineResult:
    """One frame's output.

    Attributes:
        disparity: ``(H, W)`` float32 ERP pixels along the disparity axis, NaN invalid.
        valid: ``(H, W)`` bool.
        range_m: ``(H, W)`` float32 range from cam0 in metres, NaN invalid (and
            for zero disparity: a point at infinity has no finite range).
        orthogonal_median, orthogonal_p95: ``|flow across the axis|`` figures, pixels.
        erp0, erp1: the rectified pair that was matched (uint8).
        timings: seconds per stage (``rectify``, ``flow``, ``eacs``, ``range``, ``total``).
    """

    disparity: np.ndarray
    valid: np.ndarray
    range_m: np.ndarray
    orthogonal_median: float
    orthogonal_p95: float
    erp0: np.ndarray
    erp1: np.ndarray
    occluded: np.ndarray
    timings: dict = field(default_factory=dict)


#: Constructor arguments of the pipelines -> the parameters that set them.
ARGUMENT_KEYS = {'consistency_check': 'eacs.consistency_check',
                 'consistency_px': 'eacs.consistency_px',
                 'negative_tolerance_px': 'eacs.negative_tolerance_px',
                 'min_range_m': 'depth.min_range_m', 'speckle_size': 'eacs.speckle_size',
                 'speckle_range_px': 'eacs.speckle_range_px'}


def parameter_named(text: str, keys: Mapping[str, str]) -> str:
    """A constructor's error text with its leading argument name (``corr_chunk_mb must
    be ...``, ``consistency_px: ...``) replaced by the parameter that sets it (``keys``:
    argument -> parameter)."""
    for argument in sorted(keys, key=len, reverse=True):  # corr_chunk_mb before corr
        if text.startswith((f'{argument} ', f'{argument}:')):
            return keys[argument] + text[len(argument):]
    return text


class StereoPipeline:
    """Fisheye pair -> disparity on the rig's ERP grid.

    Args:
        rig: the calibrated rig (its ``erp`` grid is the output grid).
        backend: a flow backend (:func:`sphstereo_ros.disparity.flow.make_backend`).
        consistency_check: reject pixels failing the forward-backward check
            (occlusions); costs a second flow computation.
        consistency_px: round-trip tolerance of that check, pixels.
        negative_tolerance_px: disparities down to ``-tol`` count as 0 (sky).
        speckle_size: after the check, valid regions of at most this many pixels whose
            disparity steps by at most ``speckle_range_px`` between neighbours are marked
            invalid (``eacs.remove_speckles``); 0 = off.
        speckle_range_px: the largest step inside such a region, pixels.
        min_range_m: closer points (larger disparities) are invalid; 0 = no limit.
    """

    def __init__(self, *, rig: Rig, backend: FlowBackend,
                 consistency_check: bool = DEFAULTS['eacs.consistency_check'],
                 consistency_px: float = DEFAULTS['eacs.consistency_px'],
                 negative_tolerance_px: float = DEFAULTS['eacs.negative_tolerance_px'],
                 min_range_m: float = DEFAULTS['depth.min_range_m'],
                 speckle_size: int = DEFAULTS['eacs.speckle_size'],
                 speckle_range_px: float = DEFAULTS['eacs.speckle_range_px']):
        if not isinstance(backend, FlowBackend):
            raise ValueError(f'backend: expected a FlowBackend, got {type(backend).__name__}')
        for name, value in (('consistency_px', consistency_px),
                            ('negative_tolerance_px', negative_tolerance_px),
                            ('min_range_m', min_range_m),
                            ('speckle_range_px', speckle_range_px)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f'{name}: expected a finite number >= 0, got {value!r}')
        if isinstance(speckle_size, bool) or not isinstance(speckle_size, (int, np.integer)) \
                or speckle_size < 0:
            raise ValueError(f'speckle_size: expected an integer >= 0, got {speckle_size!r}')
        if not isinstance(consistency_check, (bool, np.bool_)):
            raise ValueError(f'consistency_check: expected true or false, got '
                             f'{consistency_check!r}')
        check_min_range(rig, min_range_m)
        try:
            backend.check_size(rig.erp.height, rig.erp.width)
        except ValueError as exc:
            raise ValueError(f'flow backend {backend.name!r} on the ERP grid: {exc}') from None
        self.rig, self.backend = rig, backend
        self.consistency_check = bool(consistency_check)
        self.consistency_px = float(consistency_px)
        self.negative_tolerance_px = float(negative_tolerance_px)
        self.min_range_m = float(min_range_m)
        self.speckle_size, self.speckle_range_px = int(speckle_size), float(speckle_range_px)
        self.max_disparity_px = (max_disparity_px(rig.erp, rig.baseline, min_range_m)
                                 if min_range_m > rig.baseline else math.inf)
        self.maps = build_maps(rig)
        check_overlap(self.maps)
        self._fixed = [fixed_point_maps(self.maps, cam) for cam in (0, 1)]

    @classmethod
    def from_params(cls, params: Mapping, **backend_overrides) -> 'StereoPipeline':
        """Build rig, backend and pipeline from ROS parameters (flat or nested).

        Backend options are read from ``flow.<family>.<option>``, where the family
        is ``raft`` for ``raft_small``/``raft_large`` and the backend name otherwise.
        """
        flat = {**DEFAULTS, **flatten(params)}
        check_setting_keys(flat)
        rig = rig_from_params(flat)
        name = str(flat['flow.backend'])
        family = 'raft' if name.startswith('raft') else name
        prefix = f'flow.{family}.'
        options = {k[len(prefix):]: v for k, v in flat.items() if k.startswith(prefix)}
        options.update(backend_overrides)
        try:
            backend = make_backend(name, axis=rig.erp.disparity_axis, **options)
        except ValueError as exc:
            raise ConfigError(f'flow.backend {name!r}: {exc}') from None
        try:
            return cls(rig=rig, backend=backend,
                       **{arg: flat[key] for arg, key in ARGUMENT_KEYS.items()})
        except ValueError as exc:  # name the parameter, not the argument
            raise ConfigError(parameter_named(str(exc), ARGUMENT_KEYS)) from None

    def with_rig(self, rig: Rig) -> 'StereoPipeline':
        """The same pipeline for another rig: same backend (no model reload), same
        settings, new maps."""
        return StereoPipeline(rig=rig, backend=self.backend,
                              consistency_check=self.consistency_check,
                              consistency_px=self.consistency_px,
                              negative_tolerance_px=self.negative_tolerance_px,
                              min_range_m=self.min_range_m, speckle_size=self.speckle_size,
                              speckle_range_px=self.speckle_range_px)

    def check_images(self, image0: np.ndarray, image1: np.ndarray) -> None:
        """``ValueError`` unless both images are uint8 and of their camera's size."""
        check_pair(self.rig, image0, image1)

    def rectify(self, image0: np.ndarray, image1: np.ndarray):
        """The ERP pair ``(erp0, erp1)`` of a fisheye pair (same dtype and channels)."""
        self.check_images(image0, image1)
        return tuple(remap(img, self.maps, cam, fixed_point=self._fixed[cam])
                     for cam, img in enumerate((image0, image1)))

    def __call__(self, image0: np.ndarray, image1: np.ndarray) -> PipelineResult:
        """Disparity of one fisheye pair: uint8 ``(H, W)`` grey or ``(H, W, 3)`` RGB images."""
        t0 = time.perf_counter()
        erp0, erp1 = self.rectify(image0, image1)
        t1 = time.perf_counter()
        if self.consistency_check:
            forward, backward = self.backend.forward_backward(erp0, erp1)
        else:
            forward, backward = self.backend(erp0, erp1), None
        t2 = time.perf_counter()
        eacs = select_disparity(forward, axis=self.rig.erp.disparity_axis,
                                in_view=self.maps.valid, backward_flow=backward,
                                consistency_px=self.consistency_px,
                                negative_tolerance_px=self.negative_tolerance_px,
                                max_disparity_px=self.max_disparity_px,
                                speckle_size=self.speckle_size,
                                speckle_range_px=self.speckle_range_px)
        t3 = time.perf_counter()
        rng = range_from_disparity(eacs.disparity, self.rig.erp, self.rig.baseline)
        t4 = time.perf_counter()
        timings = {'rectify': t1 - t0, 'flow': t2 - t1, 'eacs': t3 - t2, 'range': t4 - t3,
                   'total': t4 - t0}
        return PipelineResult(disparity=eacs.disparity, valid=eacs.valid, range_m=rng,
                              orthogonal_median=eacs.orthogonal_median,
                              orthogonal_p95=eacs.orthogonal_p95, erp0=erp0, erp1=erp1,
                              occluded=eacs.occluded, timings=timings)


def bgr_to_rgb(image: np.ndarray) -> np.ndarray:
    """RGB of a cv2 BGR/BGRA image (grey passes through), uint16 scaled to uint8."""
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def check_pair(rig: Rig, image0: np.ndarray, image1: np.ndarray) -> None:
    """``ValueError`` unless both images are uint8 (H, W) grey or (H, W, 3) RGB, each of
    its camera's size, with the same channels (the input contract of both pipelines)."""
    for name, image, cam in (('image0', image0, rig.cam0), ('image1', image1, rig.cam1)):
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or \
                image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
            raise ValueError(f'{name}: expected a uint8 (H, W) or (H, W, 3) RGB array, got '
                             f'{getattr(image, "shape", None)} {getattr(image, "dtype", None)}')
        if image.shape[:2] != (cam.height, cam.width):
            raise ValueError(f'{name}: expected {cam.width} x {cam.height} pixels (the rig), '
                             f'got {image.shape[1]} x {image.shape[0]}')
    if image0.ndim != image1.ndim:
        raise ValueError(f'image1: expected as many channels as image0, got shapes '
                         f'{image0.shape} and {image1.shape}')


def check_setting_keys(flat: Mapping) -> None:
    """``ConfigError`` for an ``eacs.*``, ``depth.*`` or ``flow.*`` key the pipelines do
    not read: a misspelt setting would otherwise be ignored without a word."""
    for section in ('flow', 'eacs', 'depth'):
        if section in flat:
            raise ConfigError(f'{section}: got {flat[section]!r}, expected a mapping of '
                              f'{section}.* settings')
    known = [k for k in DEFAULTS if k.startswith(('eacs.', 'depth.'))]
    unknown = sorted(k for k in flat if k.startswith(('eacs.', 'depth.')) and k not in known)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown parameter; known are {', '.join(known)}")
    check_flow_keys(flat)


#: Backend families of the ``flow.<family>.<option>`` keys (``raft``: both RAFT sizes).
FLOW_FAMILIES = ('dis', 'raft', 'sgbm')


def check_flow_keys(flat: Mapping) -> None:
    """``ConfigError`` for a ``flow.*`` key no backend reads. ``flow.raft.*`` options are
    checked only when the backend is a RAFT one (their list needs torch, which a DIS
    pipeline never imports)."""
    from .flow.base import backend_options
    backend = str(flat.get('flow.backend', DEFAULTS['flow.backend']))
    for key in sorted(k for k in flat if k.startswith('flow.') and k != 'flow.backend'):
        parts = key.split('.')
        if len(parts) != 3 or parts[1] not in FLOW_FAMILIES:
            raise ConfigError(f"{key}: unknown parameter; known are flow.backend and "
                              f"flow.<{' | '.join(FLOW_FAMILIES)}>.<option>")
        family = parts[1]
        if family == 'raft' and not backend.startswith('raft'):
            continue
        options = [o for o in backend_options(backend if family == 'raft' else family)
                   if o != 'axis']  # the rig's, set by the pipeline
        if parts[2] not in options:
            raise ConfigError(f"{key}: unknown parameter; the flow.{family}.* options are "
                              f"{', '.join(options)}")


def check_min_range(rig: Rig, min_range_m: float) -> None:
    """``ValueError`` unless ``min_range_m`` is 0 (no limit) or more than the baseline
    (a closer limit has no disparity: docs/conventions.md's range needs ``r0 > B`` there)."""
    if 0.0 < min_range_m <= rig.baseline:
        raise ValueError(f'min_range_m: got {min_range_m!r}, expected 0 (no limit) or more '
                         f'than the baseline {rig.baseline:.6g} m')
