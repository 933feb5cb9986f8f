"""The whole path as one object: a fisheye (or 360) pair in, disparity and range out.

fisheye pair -> ERP pair (precomputed maps) -> dense flow -> EACS -> range.
Maps, the flow model and its buffers are built once, in the constructor; a
call does only per-frame work. The ROS node and the ``sphstereo`` command line
both call this object, so they compute the same thing.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from .. import schema
from ..config import DepthConfig, EacsConfig, PipelineConfig, SearchConfig, check_min_range
from ..geometry.erp import build_maps, check_overlap, fixed_point_maps, remap
from ..geometry.rig import Rig
from ..geometry.triangulation import max_disparity_map, range_from_disparity
from .camera_faults import camera_fault
from .confidence import confidence_map
from .eacs import select_disparity
from .flow.base import FlowBackend, backend_from_config
from .search import EpipolarSearch, SearchResult, search_bound, search_min_range


@dataclass(frozen=True)
class PipelineResult:
    """One frame's output.

    Attributes:
        disparity: ``(H, W)`` float32 ERP pixels along the disparity axis, NaN invalid.
        valid: ``(H, W)`` bool.
        range_m: ``(H, W)`` float32 range from cam0 in metres, NaN invalid (and
            for zero disparity: a point at infinity has no finite range); None when the
            pipeline was told nobody needs it (``compute_range`` False).
        orthogonal_median, orthogonal_p95: ``|flow across the axis|`` figures, pixels.
        erp0, erp1: the rectified pair that was matched (uint8).
        timings: seconds per stage (``rectify``, ``flow``, ``eacs``, ``range``, ``total``).
        orthogonal: ``(H, W)`` float32 flow across the disparity axis, NaN where
            invalid (None from a path that does not keep it).
        fault: why the frame could not be matched (a blinded or duplicated camera,
            :func:`~sphstereo_ros.disparity.camera_faults.camera_fault`): every pixel is
            then invalid; None for a frame matched as usual.
        rejected: pixels each EACS rule rejected (``occluded``, ``ambiguous``,
            ``disagrees``, ``speckles``, then ``low_confidence``), counted.
        confidence: ``(H, W)`` float32 0 .. 1 of every valid pixel, NaN elsewhere
            (:func:`~sphstereo_ros.disparity.confidence.confidence_map`); None from a
            path that does not compute it.
        search: the full-range search's answer (None without the search).
        matched_disparity: EACS's disparity before the confidence threshold (``disparity``
            itself when the threshold is off): the matches the rig's calibration reads,
            whose evidence is the flow across the axis, not how sure a range is.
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
    orthogonal: np.ndarray = None
    fault: str | None = None
    rejected: dict = field(default_factory=dict)
    search: SearchResult | None = None
    confidence: np.ndarray = None
    matched_disparity: np.ndarray = None


class StereoPipeline:
    """Fisheye pair -> disparity on the rig's ERP grid.

    Args:
        rig: the calibrated rig (its ``erp`` grid is the output grid).
        backend: a flow backend (:func:`sphstereo_ros.disparity.flow.make_backend`).
        eacs: channel selection and its checks (``eacs.*``,
            :class:`~sphstereo_ros.config.EacsConfig`).
        depth: range limits (``depth.*``, :class:`~sphstereo_ros.config.DepthConfig`),
            pixel by pixel: a pixel closer than ``min_range_m`` is invalid (its disparity
            is above the limit at its baseline angle), one farther than ``max_range_m``
            has no range; 0 = no limit.
        search: the full-range search (``search.*``,
            :class:`~sphstereo_ros.config.SearchConfig`): it covers every disparity of a
            range down to ``depth.min_range_m`` (``search.default_min_range_baselines``
            baselines where that is 0), starts a backend that takes a start, and feeds
            ``eacs.ambiguity_check``.

    Raises:
        ConfigError: ``depth.min_range_m`` within the baseline.
        ValueError: a backend that is not a FlowBackend or cannot work at the ERP size.
    """

    def __init__(self, *, rig: Rig, backend: FlowBackend, eacs: EacsConfig = EacsConfig(),
                 depth: DepthConfig = DepthConfig(), search: SearchConfig = SearchConfig()):
        if not isinstance(backend, FlowBackend):
            raise ValueError(f'backend: expected a FlowBackend, got {type(backend).__name__}')
        if not isinstance(eacs, EacsConfig) or not isinstance(depth, DepthConfig) or \
                not isinstance(search, SearchConfig):
            raise ValueError(f'eacs, depth, search: expected an EacsConfig, a DepthConfig and '
                             f'a SearchConfig, got {type(eacs).__name__}, '
                             f'{type(depth).__name__} and {type(search).__name__}')
        check_min_range(rig, depth.min_range_m)
        #: Warnings for the log (an explicit SGBM range short of the nearest range).
        self.notes = []
        # the disparity every backend must reach, pixel by pixel (docs/node.md, "The
        # search covers the range")
        bound = search_bound(rig.erp, rig.baseline, float(depth.min_range_m),
                             search.default_min_range_baselines)
        if hasattr(backend, 'cover_search'):  # SGBM: num_disparities 0 (auto) or a check
            note = backend.cover_search(float(np.max(bound)))
            if note:
                self.notes.append(note)
        try:
            backend.check_size(rig.erp.height, rig.erp.width)
        except ValueError as exc:
            raise ValueError(f'erp.width x erp.height: {rig.erp.width} x {rig.erp.height} is '
                             f'too small for flow backend {backend.name!r} as set ({exc})'
                             ) from None
        self.rig, self.backend, self.eacs, self.depth = rig, backend, eacs, depth
        self.search_config = search
        self.min_range_m = float(depth.min_range_m)
        self.max_range_m = float(depth.max_range_m)
        # Pixel by pixel: the range of a disparity depends on the baseline angle.
        self.max_disparity_px = max_disparity_map(rig.erp, rig.baseline, self.min_range_m)
        #: The nearest range the search covers, metres, and the search itself (None when
        #: ``search.enabled`` is false).
        self.search_min_range_m = search_min_range(rig.baseline, self.min_range_m,
                                                   search.default_min_range_baselines)
        self.search = None
        if search.enabled:
            try:
                self.search = EpipolarSearch(
                    axis=rig.erp.disparity_axis, shape=(rig.erp.height, rig.erp.width),
                    max_disparity_px=bound,
                    scale=search.scale, uniqueness_ratio=search.uniqueness_ratio,
                    texture=search.texture)
            except ValueError as exc:
                raise ValueError(f'search: erp.width x erp.height {rig.erp.width} x '
                                 f'{rig.erp.height}: {exc}; set search.enabled false or '
                                 'choose a larger grid') from None
        self.maps = build_maps(rig)
        check_overlap(self.maps)
        self._fixed = [fixed_point_maps(self.maps, cam) for cam in (0, 1)]
        #: False when no caller reads ``range_m`` (the node without range outputs):
        #: the range stage is then skipped (about a tenth of a real-time frame).
        self.compute_range = True
        #: False for a backend with no flow across the baseline (its record's
        #: ``orthogonal``, SGBM): results then carry no orthogonal flow and NaN figures.
        self.measures_orthogonal = measures_orthogonal(backend)

    @classmethod
    def from_config(cls, config: PipelineConfig, **backend_overrides) -> 'StereoPipeline':
        """Backend and pipeline of ``config`` (:func:`sphstereo_ros.config.pipeline_config`);
        ``backend_overrides`` are backend options that win over ``config.flow``.

        Raises:
            ConfigError: ``flow.backend 'NAME': `` and what the backend refused.
        """
        backend = backend_from_config(config.flow, axis=config.rig.erp.disparity_axis,
                                      **backend_overrides)
        return cls(rig=config.rig, backend=backend, eacs=config.eacs, depth=config.depth,
                   search=config.search)

    def with_rig(self, rig: Rig) -> 'StereoPipeline':
        """The same pipeline for another rig: same backend (no model reload), same
        settings, new maps."""
        pipeline = StereoPipeline(rig=rig, backend=self.backend, eacs=self.eacs,
                                  depth=self.depth, search=self.search_config)
        pipeline.compute_range = self.compute_range
        return pipeline

    def check_images(self, image0: np.ndarray, image1: np.ndarray) -> None:
        """``ValueError`` unless both images are uint8 and of their camera's size."""
        check_pair(self.rig, image0, image1)

    def _faulted(self, erp0, erp1, fault: str, t0: float) -> PipelineResult:
        """The result of a pair :func:`camera_fault` refuses: every pixel invalid."""
        shape = self.maps.valid.shape
        elapsed = time.perf_counter() - t0
        return PipelineResult(
            disparity=_nan_like(shape), valid=np.zeros(shape, bool),
            range_m=_nan_like(shape) if self.compute_range else None,
            orthogonal_median=NAN, orthogonal_p95=NAN, erp0=erp0, erp1=erp1,
            occluded=np.zeros(shape, bool), orthogonal=None, fault=fault,
            confidence=_nan_like(shape),
            timings={'rectify': elapsed, 'search': 0.0, 'flow': 0.0, 'eacs': 0.0,
                     'confidence': 0.0, 'range': 0.0, 'total': elapsed})

    def rectify(self, image0: np.ndarray, image1: np.ndarray):
        """The ERP pair ``(erp0, erp1)`` of a fisheye pair (same dtype and channels)."""
        self.check_images(image0, image1)
        return tuple(remap(img, self.maps, cam, fixed_point=self._fixed[cam])
                     for cam, img in enumerate((image0, image1)))

    def __call__(self, image0: np.ndarray, image1: np.ndarray, *,
                 with_range: bool | None = None) -> PipelineResult:
        """Disparity of one fisheye pair: uint8 ``(H, W)`` grey or ``(H, W, 3)`` RGB images.

        ``with_range``: compute the range for this pair (None: as constructed,
        ``compute_range``); False leaves ``range_m`` None (the node, when no output that
        needs it has a subscriber)."""
        t0 = time.perf_counter()
        erp0, erp1 = self.rectify(image0, image1)
        fault = camera_fault(erp0, erp1, self.maps.valid)
        if fault is not None:  # holes, not zero-disparity free space
            return self._faulted(erp0, erp1, fault, t0)
        t1 = time.perf_counter()
        settings = self.eacs
        axis = self.rig.erp.disparity_axis
        found = self.search(erp0, erp1) if self.search is not None else None
        ts = time.perf_counter()
        start = None
        if found is not None and self.backend.takes_start:
            start = (found.flow(axis=axis), found.flow(axis=axis, backward=True))
        if settings.consistency_check:
            forward, backward = self.backend.forward_backward(erp0, erp1, start=start)
        elif start is not None:
            forward, backward = self.backend.forward_backward(erp0, erp1, start=start)[0], None
        else:
            forward, backward = self.backend(erp0, erp1), None
        t2 = time.perf_counter()
        eacs = select_disparity(forward, axis=self.rig.erp.disparity_axis,
                                in_view=self.maps.valid, backward_flow=backward,
                                consistency_px=settings.consistency_px,
                                negative_tolerance_px=settings.negative_tolerance_px,
                                max_disparity_px=self.max_disparity_px,
                                speckle_size=settings.speckle_size,
                                speckle_range_px=settings.speckle_range_px,
                                search=found if settings.ambiguity_check else None,
                                agreement_px=settings.search_agreement_px)
        measured = self.measures_orthogonal  # SGBM's 0 across the axis is no measurement
        tc = time.perf_counter()
        confidence = confidence_map(disparity=eacs.disparity, valid=eacs.valid, erp0=erp0,
                                    axis=axis, round_trip=eacs.round_trip, search=found,
                                    orthogonal=eacs.orthogonal if measured else None)
        disparity, valid, rejected = eacs.disparity, eacs.valid, eacs.rejected()
        if settings.confidence_threshold > 0:
            with np.errstate(invalid='ignore'):
                low = valid & (confidence < np.float32(settings.confidence_threshold))
            valid = valid & ~low
            disparity = np.where(low, np.float32(np.nan), disparity)
            confidence = np.where(low, np.float32(np.nan), confidence)
            rejected['low_confidence'] = int(np.count_nonzero(low))
        t3 = time.perf_counter()
        rng = None
        if self.compute_range if with_range is None else with_range:
            rng = range_from_disparity(disparity, self.rig.erp, self.rig.baseline,
                                       min_range=self.min_range_m, max_range=self.max_range_m)
        t4 = time.perf_counter()
        timings = {'rectify': t1 - t0, 'search': ts - t1, 'flow': t2 - ts, 'eacs': tc - t2,
                   'confidence': t3 - tc, 'range': t4 - t3, 'total': t4 - t0}
        return PipelineResult(disparity=disparity, valid=valid, range_m=rng,
                              orthogonal_median=eacs.orthogonal_median if measured else NAN,
                              orthogonal_p95=eacs.orthogonal_p95 if measured else NAN,
                              erp0=erp0, erp1=erp1, occluded=eacs.occluded, timings=timings,
                              orthogonal=eacs.orthogonal if measured else None,
                              rejected=rejected, search=found, confidence=confidence,
                              matched_disparity=eacs.disparity)


NAN = float('nan')


def measures_orthogonal(backend: FlowBackend) -> bool:
    """True when ``backend`` measures the flow across the baseline axis (its record's
    ``orthogonal``; a backend of no record is taken at its word: True)."""
    record = schema.backend(backend.name)
    return record is None or record.orthogonal


def _nan_like(shape) -> np.ndarray:
    return np.full(shape, np.nan, np.float32)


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
