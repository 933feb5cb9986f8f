"""Choosing the per-frame path: the host pipeline or the device pipeline.

``pipeline.path`` (:attr:`~sphstereo_ros.config.DeviceConfig.path`):

- ``host``: :class:`~sphstereo_ros.disparity.pipeline.StereoPipeline` (OpenCV remap on
  the CPU, any flow backend, RAFT on its configured device);
- ``device``: :class:`~sphstereo_ros.device.pipeline.DevicePipeline` (upload, remap,
  RAFT, EACS and range all on the RAFT device; RAFT backends only; docs/gpu.md);
- ``auto`` (default): ``device`` when the backend is a RAFT one, a CUDA device is
  present and ``flow.raft.device`` is not ``cpu``; ``host`` otherwise.

The ROS node and the ``sphstereo`` command line both build their pipeline here, from
the :class:`~sphstereo_ros.config.PipelineConfig` they parsed their parameters into.
"""
from __future__ import annotations

import dataclasses

from .config import PipelineConfig
from .device import runtime
from .disparity.pipeline import StereoPipeline
from .params import ConfigError


def _cuda_present() -> bool:
    return runtime.cuda_available()  # never initialises CUDA on a machine without it


def choose_path(config: PipelineConfig) -> str:
    """``'host'`` or ``'device'`` for ``config``.

    Raises:
        ConfigError: ``device`` with a non-RAFT backend.
    """
    path, flow = config.device.path, config.flow
    if path == 'device' and not flow.is_raft:
        raise ConfigError(f"pipeline.path: 'device' runs RAFT, but flow.backend is "
                          f"{flow.backend!r}; use raft_small or raft_large, or pipeline.path "
                          "host")
    if path == 'auto':
        raft_device = str(flow.raft.device or 'auto')
        on_cuda = raft_device.startswith('cuda') or raft_device == 'auto'
        speckles = bool(config.eacs.speckle_size)  # a filter of the host path only
        return 'device' if flow.is_raft and on_cuda and not speckles and _cuda_present() \
            else 'host'
    return path


def make_pipeline(config: PipelineConfig, *, with_erp: bool = False,
                  with_range: bool = False, random_weights: bool = False):
    """The pipeline of ``config`` on the path :func:`choose_path` picks.

    A RAFT backend needs ``flow.raft.checkpoint`` or ``flow.raft.weights``
    (``ConfigError`` otherwise) unless ``random_weights`` is True: random weights are
    for shape and timing tests only.

    ``with_erp`` / ``with_range``: the caller needs the rectified pair / the range in
    every result (the device path then computes and downloads them whatever
    ``device.download_extras`` / ``device.compute_range`` say).
    """
    flow = config.flow
    if not random_weights:
        check_weights(flow)
    if choose_path(config) == 'device':
        from .device.pipeline import DevicePipeline
        device = config.device
        device = dataclasses.replace(device, download_extras=device.download_extras or with_erp,
                                     compute_range=device.compute_range or with_range)
        return DevicePipeline.from_config(config.replace(device=device))
    pipeline = StereoPipeline.from_config(config)
    pipeline.compute_range = with_range
    return pipeline


def check_weights(flow) -> None:
    """``ConfigError`` for a RAFT backend without weights (``flow.raft.checkpoint`` or
    ``flow.raft.weights``): random weights are for shape and timing tests only."""
    if flow.is_raft and not (flow.raft.checkpoint or flow.raft.weights):
        raise ConfigError(
            f'flow.backend {flow.backend!r} needs weights: set flow.raft.checkpoint to a '
            f'weights file (--weights on the command line) or flow.raft.weights to '
            "torchvision's named weights (e.g. 'DEFAULT'; downloaded unless "
            'flow.raft.download is false); with random weights its flow is meaningless')


def rebuilt_pipeline(pipeline, config: PipelineConfig, *, with_erp: bool = False,
                     with_range: bool = False):
    """``pipeline`` for the rig of ``config`` (new intrinsics from CameraInfo): the host
    pipeline keeps its backend (no model reload, ``StereoPipeline.with_rig``); the device
    path, whose buffers and graphs belong to the old maps, is built anew."""
    if isinstance(pipeline, StereoPipeline):
        return pipeline.with_rig(config.rig)
    return make_pipeline(config, with_erp=with_erp, with_range=with_range)
