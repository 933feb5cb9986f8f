"""The whole per-frame path on one torch device: fisheye pair in, disparity out.

upload (pinned host buffers, non-blocking) -> remap (``grid_sample``) -> RAFT
(:mod:`~sphstereo_ros.device.raft`) -> EACS (:mod:`~sphstereo_ros.device.eacs`)
-> range -> one download of a packed output. Maps, model, grids and buffers are
built once (buffers once per input layout); a frame allocates only
activations, and with ``cuda_graphs`` not even those. It computes what
:class:`~sphstereo_ros.disparity.pipeline.StereoPipeline` computes with a RAFT backend
(docs/gpu.md says how close); on the CPU it runs the same code, so the CPU test
suite exercises it. The options and their parameter names are in docs/gpu.md.
"""
from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..config import DepthConfig, DeviceConfig, EacsConfig, PipelineConfig, check_min_range
from ..disparity.flow.base import backend_from_config
from ..disparity.flow.raft import PRECISIONS, RaftFlow, pad_to_multiple, unpad
from ..disparity.pipeline import check_pair
from ..geometry.erp import build_maps, check_overlap
from ..geometry.rig import Rig
from ..geometry.triangulation import max_disparity_map
from ..params import ConfigError
from .buffers import FrameBuffers, StageClock
from .eacs import select_disparity_torch
from .erp import TorchRemapper
from .raft import RaftInference, full_pyramid_bytes
from .triangulation import alpha0_tensor, range_from_disparity_torch


@dataclass(frozen=True)
class DeviceResult:
    """One frame's output, on the host; the fields of ``PipelineResult``.

    ``range_m`` is None unless ``compute_range``; ``erp0``, ``erp1`` (uint8 ERP
    images) and ``occluded`` are None unless ``download_extras``. ``timings`` has
    seconds per stage: ``stage`` (into pinned memory), ``upload``, ``rectify``,
    ``flow``, ``eacs`` (with range and packing) or, with CUDA graphs, ``device``
    for all three; ``download``, and ``total`` (wall time of the call).
    """

    disparity: np.ndarray
    valid: np.ndarray
    range_m: np.ndarray | None
    orthogonal_median: float
    orthogonal_p95: float
    erp0: np.ndarray | None = None
    erp1: np.ndarray | None = None
    occluded: np.ndarray | None = None
    timings: dict = field(default_factory=dict)


class DevicePipeline:
    """Fisheye pair -> disparity with every per-frame step on ``raft.device``.

    Args:
        rig: the calibrated rig (its ``erp`` grid is the output grid).
        raft: a RAFT backend (``make_backend('raft_large' | 'raft_small', ...)``): its
            model, weights, ``iterations``, ``device`` and ``precision`` are used.
        eacs, depth: as for ``StereoPipeline`` (:class:`~sphstereo_ros.config.EacsConfig`,
            :class:`~sphstereo_ros.config.DepthConfig`); the speckle filter is the host
            path's alone.
        device: the device-path options (:class:`~sphstereo_ros.config.DeviceConfig`,
            docs/gpu.md): ``corr`` ``'full'`` (all-pairs pyramid), ``'lowmem'`` (computed
            per lookup) or ``'auto'`` (full if its pyramid fits ``corr_budget_mb``);
            ``corr_chunk_mb``, lowmem's bound on the features gathered at once, MiB;
            ``channels_last`` (NHWC tensors); ``cudnn_benchmark`` (process-wide; CUDA
            only); ``compile`` (``torch.compile`` for the rig's fixed size);
            ``cuda_graphs`` (capture a frame once and replay it; CUDA only);
            ``compute_range``; ``download_extras`` (the ERP pair and the occlusion mask).

    Raises:
        ConfigError: ``depth.min_range_m`` within the baseline.
        ValueError: ``device.cuda_graphs`` without a CUDA device, a non-RAFT backend.
    """

    def __init__(self, *, rig: Rig, raft: RaftFlow, eacs: EacsConfig = EacsConfig(),
                 depth: DepthConfig = DepthConfig(), device: DeviceConfig = DeviceConfig()):
        if not isinstance(raft, RaftFlow):
            raise ValueError(f'raft: expected a RAFT backend, got {type(raft).__name__}')
        self.eacs, self.depth, self.options = eacs, depth, device
        self.consistency_check = eacs.consistency_check
        self.consistency_px = float(eacs.consistency_px)
        self.negative_tolerance_px = float(eacs.negative_tolerance_px)
        self.min_range_m = float(depth.min_range_m)
        for name in ('channels_last', 'cudnn_benchmark', 'compile', 'cuda_graphs',
                     'compute_range', 'download_extras', 'corr_budget_mb'):
            setattr(self, name, getattr(device, name))
        check_min_range(rig, self.min_range_m)
        chunk_bytes = int(device.corr_chunk_mb * 2 ** 20)
        self.device = torch.device(raft.device)
        if self.cuda_graphs and self.device.type != 'cuda':
            raise ValueError(f'device.cuda_graphs needs a CUDA device, but the RAFT device is '
                             f'{raft.device!r}; set cuda_graphs false on the CPU')
        self.rig, self.backend, self.precision = rig, raft, raft.precision
        self.max_range_m = float(depth.max_range_m)
        limit = max_disparity_map(rig.erp, rig.baseline, self.min_range_m)
        self.max_disparity_px = (limit if np.isscalar(limit) else
                                 torch.from_numpy(limit).to(self.device))
        self.maps = build_maps(rig)
        check_overlap(self.maps)
        sizes = [(c.width, c.height) for c in (rig.cam0, rig.cam1)]
        self._remap = TorchRemapper(maps=self.maps, source_sizes=sizes, device=self.device)
        self._in_view = torch.from_numpy(self.maps.valid).to(self.device)
        self._alpha0 = alpha0_tensor(rig.erp, device=self.device)
        self.corr = self._choose_corr(device.corr)
        self._raft = RaftInference(raft.model, iterations=raft.iterations, corr=self.corr,
                                   chunk_bytes=chunk_bytes, compile=self.compile)
        if self.channels_last:
            self._raft.to(memory_format=torch.channels_last)
        if self.cudnn_benchmark and self.device.type == 'cuda':
            torch.backends.cudnn.benchmark = True
        self._buffers: FrameBuffers | None = None

    @classmethod
    def from_config(cls, config: PipelineConfig) -> 'DevicePipeline':
        """RAFT backend and pipeline of ``config`` (``flow.backend`` ``raft_small`` or
        ``raft_large``, ``flow.raft.*``, ``eacs.*``, ``depth.*``, ``device.*``).

        Raises:
            ConfigError: naming the parameter, its value and what is allowed.
        """
        name = config.flow.backend
        if name not in ('raft_small', 'raft_large'):
            raise ConfigError(f"flow.backend: the device path runs RAFT: expected 'raft_small' "
                              f"or 'raft_large', got {name!r}")
        if config.eacs.speckle_size:
            raise ConfigError(f"eacs.speckle_size: the device path has no speckle filter: "
                              f"expected 0, got {config.eacs.speckle_size!r} (set "
                              f"pipeline.path host to use it)")
        raft = backend_from_config(config.flow)
        try:
            return cls(rig=config.rig, raft=raft, eacs=config.eacs, depth=config.depth,
                       device=config.device)
        except ValueError as exc:
            raise ConfigError(f'device path: {exc}') from None

    def _choose_corr(self, corr: str) -> str:
        if corr != 'auto':
            return corr
        return 'full' if self.full_pyramid_bytes() <= self.corr_budget_mb * 2 ** 20 else 'lowmem'

    def full_pyramid_bytes(self) -> int:
        """Bytes the ``'full'`` pyramid needs at the rig's ERP size and precision."""
        grid = self.rig.erp
        shape = (1, 1, grid.height, grid.width)
        padded = pad_to_multiple(torch.empty(shape, device='meta'))[0].shape[-2:]
        itemsize = 4 if PRECISIONS[self.precision] is None else 2
        return full_pyramid_bytes(*padded, itemsize=itemsize,
                                  both_directions=self.consistency_check)

    def check_images(self, image0: np.ndarray, image1: np.ndarray) -> None:
        """``ValueError`` unless both images are uint8 and of their camera's size."""
        check_pair(self.rig, image0, image1)

    def __call__(self, image0: np.ndarray, image1: np.ndarray) -> DeviceResult:
        """Disparity of one fisheye pair: uint8 ``(H, W)`` grey or ``(H, W, 3)`` RGB images.

        Raises:
            ValueError: images of the wrong type or size.
            RuntimeError: the device ran out of memory (the message says what to lower).
        """
        # cuda:N is made the current device for the frame, so that streams, events and
        # a graph capture all belong to it (not to cuda:0).
        device = (torch.cuda.device(self.device) if self.device.type == 'cuda'
                  else contextlib.nullcontext())
        try:
            with device:
                return self._frame(image0, image1)
        except torch.cuda.OutOfMemoryError as exc:
            raise RuntimeError(
                f'{self.device} ran out of memory ({str(exc).splitlines()[0]}); lower the '
                'need: device.corr lowmem (or a smaller device.corr_budget_mb), '
                'flow.raft.precision fp16, or a smaller ERP grid') from None

    def _frame(self, image0: np.ndarray, image1: np.ndarray) -> DeviceResult:
        start = time.perf_counter()
        self.check_images(image0, image1)
        buffers = self._buffers_for(image0.shape, image1.shape)
        clock = StageClock(self.device)
        buffers.stage((image0, image1))
        stage_s = time.perf_counter() - start
        clock.start()
        buffers.upload()
        clock.mark('upload')
        if buffers.graph is not None:
            buffers.graph.replay()
            clock.mark('device')
        else:
            self._device_work(buffers, clock)
        buffers.download()
        clock.mark('download')
        timings = {'stage': stage_s, **clock.finish()}
        return self._unpack(buffers, image0.ndim, timings, start)

    def _buffers_for(self, shape0, shape1) -> FrameBuffers:
        if self._buffers is None or not self._buffers.matches((shape0, shape1)):
            self._buffers = None  # a failed capture must not leave half-built buffers
            buffers = FrameBuffers((shape0, shape1), self._out_numel(len(shape0)),
                                   self.device)
            if self.cuda_graphs:
                self._capture(buffers)
            self._buffers = buffers
        return self._buffers

    def _out_numel(self, ndim: int) -> int:
        pixels = self.rig.erp.width * self.rig.erp.height
        extras = (2 * (3 if ndim == 3 else 1) + 1) * pixels if self.download_extras else 0
        return 2 + pixels * (2 if self.compute_range else 1) + extras

    def _capture(self, buffers: FrameBuffers) -> None:
        """Warm up on a side stream (cudnn autotuning, compilation), then capture a frame."""
        current = torch.cuda.current_stream(self.device)
        side = torch.cuda.Stream(self.device)
        side.wait_stream(current)
        with torch.cuda.stream(side):
            for _ in range(2):
                self._device_work(buffers, None)
        current.wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            self._device_work(buffers, None)
        buffers.graph = graph

    def _autocast(self):
        dtype = PRECISIONS[self.precision]
        # The weight-cast cache must be off while a CUDA graph is captured (PyTorch's
        # CUDA graphs notes): cached casts would outlive the capture.
        return (torch.autocast(self.device.type, dtype=dtype, cache_enabled=not self.cuda_graphs)
                if dtype is not None else contextlib.nullcontext())

    @torch.no_grad()
    def _device_work(self, buffers: FrameBuffers, clock: StageClock | None) -> None:
        """Remap, flow, EACS and range of the uploaded pair into ``buffers.device_out``.

        Fixed shapes and no host synchronisation: CUDA-graph capturable.
        """
        mark = clock.mark if clock is not None else (lambda name: None)
        erps = [self._rectify(image, cam) for cam, image in enumerate(buffers.device_in)]
        mark('rectify')
        flows = self._flow(*erps)
        mark('flow')
        eacs = select_disparity_torch(
            flows[0], axis=self.rig.erp.disparity_axis, in_view=self._in_view,
            negative_tolerance_px=self.negative_tolerance_px,
            backward_flow=flows[1] if self.consistency_check else None,
            consistency_px=self.consistency_px, max_disparity_px=self.max_disparity_px)
        parts = [eacs.orthogonal, eacs.disparity]
        if self.compute_range:
            parts.append(range_from_disparity_torch(eacs.disparity, self._alpha0,
                                                    f_alpha=self.rig.erp.f_alpha,
                                                    baseline=self.rig.baseline,
                                                    min_range=self.min_range_m,
                                                    max_range=self.max_range_m))
        if self.download_extras:
            channels = buffers.device_in[0].dim() == 3
            parts += [erp[0, :3 if channels else 1] for erp in erps] + [eacs.occluded]
        offset = 0
        for part in parts:
            count = part.numel()
            buffers.device_out[offset:offset + count].copy_(part.reshape(-1))
            offset += count
        mark('eacs')

    def _rectify(self, image: torch.Tensor, cam: int) -> torch.Tensor:
        """``(1, 3, H, W)`` float32 ERP image, grey levels rounded as 8-bit remapping does."""
        planar = image.permute(2, 0, 1) if image.dim() == 3 else image[None]
        erp = self._remap(planar[None].float(), cam).round()
        return erp.expand(-1, 3, -1, -1) if erp.shape[1] == 1 else erp

    def _flow(self, erp0: torch.Tensor, erp1: torch.Tensor) -> torch.Tensor:
        """``(1 or 2, 2, H, W)`` float32: forward flow, and backward with the check."""
        padded, pads = pad_to_multiple(torch.cat([erp0, erp1]) * (2.0 / 255.0) - 1.0)
        if self.channels_last:
            padded = padded.contiguous(memory_format=torch.channels_last)
        padded0, padded1 = padded.chunk(2)
        with self._autocast():
            flows = self._raft(padded0, padded1, both_directions=self.consistency_check)
        return unpad(flows, pads).float()

    def _unpack(self, buffers: FrameBuffers, ndim: int, timings: dict,
                start: float) -> DeviceResult:
        grid = self.rig.erp
        shape, pixels = (grid.height, grid.width), grid.width * grid.height
        out = buffers.host_out.numpy()
        median, p95 = float(out[0]), float(out[1])
        disparity = out[2:2 + pixels].reshape(shape).copy()
        offset = 2 + pixels
        range_m = None
        if self.compute_range:
            range_m = out[offset:offset + pixels].reshape(shape).copy()
            offset += pixels
        erps, occluded = [None, None], None
        if self.download_extras:
            channels = 3 if ndim == 3 else 1
            for cam in (0, 1):
                planes = out[offset:offset + channels * pixels].reshape(channels, *shape)
                erps[cam] = np.ascontiguousarray(
                    planes.transpose(1, 2, 0) if ndim == 3 else planes[0]).astype(np.uint8)
                offset += channels * pixels
            occluded = out[offset:offset + pixels].reshape(shape) > 0.5
        timings['total'] = time.perf_counter() - start
        return DeviceResult(disparity=disparity, valid=np.isfinite(disparity), range_m=range_m,
                            orthogonal_median=median, orthogonal_p95=p95, erp0=erps[0],
                            erp1=erps[1], occluded=occluded, timings=timings)
