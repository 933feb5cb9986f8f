"""Choosing the per-frame path: the host pipeline or the device pipeline.

``pipeline.path`` (a parameter beside the rig's, flow and EACS keys):

- ``host``: :class:`~sphstereo_ros.disparity.pipeline.StereoPipeline` (OpenCV remap on the CPU,
  any flow backend, RAFT on its configured device);
- ``device``: :class:`~sphstereo_ros.device.pipeline.DevicePipeline` (upload, remap,
  RAFT, EACS and range all on the RAFT device; RAFT backends only; docs/gpu.md);
- ``auto`` (default): ``device`` when the backend is a RAFT one, a CUDA device is
  present and ``flow.raft.device`` is not ``cpu``; ``host`` otherwise.

The ROS node and the ``sphstereo`` command line both build their pipeline here.
"""
from __future__ import annotations

from typing import Mapping

from .params import flatten
from .disparity.pipeline import DEFAULTS, StereoPipeline
from .geometry.rig import ConfigError

PATHS = ('auto', 'host', 'device')
PATH_DEFAULT = 'auto'
#: ``device.*`` parameters and their defaults (docs/gpu.md, "Parameters"); here, not in
#: device_pipeline, so that reading them imports no torch.
DEVICE_DEFAULTS = {
    'device.corr': 'auto',
    'device.corr_budget_mb': 6144,
    'device.corr_chunk_mb': 256,
    'device.channels_last': False,
    'device.cudnn_benchmark': True,
    'device.compile': False,
    'device.cuda_graphs': False,
    'device.compute_range': True,
    'device.download_extras': False,
}


def _cuda_present() -> bool:
    import torch  # the flow backends need torch anyway; this never initialises CUDA on a
    return bool(torch.cuda.is_available())  # machine without it


def choose_path(params: Mapping) -> str:
    """``'host'`` or ``'device'`` for flat or nested ``params``.

    Raises:
        ConfigError: an unknown ``pipeline.path``, or ``device`` with a non-RAFT backend.
    """
    flat = flatten(params)
    path = flat.get('pipeline.path', PATH_DEFAULT)
    if path not in PATHS:
        raise ConfigError(f"pipeline.path: got {path!r}, expected {' | '.join(PATHS)}")
    raft = str(flat.get('flow.backend', DEFAULTS['flow.backend'])).startswith('raft')
    if path == 'device' and not raft:
        raise ConfigError(f"pipeline.path: 'device' runs RAFT, but flow.backend is "
                          f"{flat.get('flow.backend', DEFAULTS['flow.backend'])!r}; use "
                          "raft_small or raft_large, or pipeline.path host")
    if path == 'auto':
        raft_device = str(flat.get('flow.raft.device') or 'auto')
        on_cuda = raft_device.startswith('cuda') or raft_device == 'auto'
        speckles = bool(flat.get('eacs.speckle_size', 0))  # a filter of the host path only
        return 'device' if raft and on_cuda and not speckles and _cuda_present() else 'host'
    return path


def make_pipeline(params: Mapping, *, with_erp: bool = False, with_range: bool = False,
                  random_weights: bool = False):
    """The pipeline of ``params`` on the path :func:`choose_path` picks.

    A RAFT backend needs ``flow.raft.checkpoint`` or ``flow.raft.weights``
    (``ConfigError`` otherwise) unless ``random_weights`` is True: random weights are
    for shape and timing tests only.

    ``with_erp`` / ``with_range``: the caller needs the rectified pair / the range in
    every result (the device path then computes and downloads them whatever
    ``device.download_extras`` / ``device.compute_range`` say). ``pipeline.path``
    itself is not passed on.
    """
    flat = {k: v for k, v in flatten(params).items() if k != 'pipeline.path'}
    backend = str(flat.get('flow.backend', 'dis'))
    if backend.startswith('raft') and not random_weights and not (
            flat.get('flow.raft.checkpoint') or flat.get('flow.raft.weights')):
        raise ConfigError(
            f'flow.backend {backend!r} needs weights: set flow.raft.checkpoint to a weights '
            f'file (--weights on the command line) or flow.raft.weights to torchvision\'s '
            "named weights (e.g. 'DEFAULT'; downloaded unless flow.raft.download is false); "
            'with random weights its flow is meaningless')
    if choose_path(params) == 'device':
        from .device.pipeline import DevicePipeline
        if with_erp:
            flat['device.download_extras'] = True
        if with_range:
            flat['device.compute_range'] = True
        return DevicePipeline.from_params(flat)
    flat = {k: v for k, v in flat.items() if not k.startswith('device.')}
    return StereoPipeline.from_params(flat)


def rebuilt_pipeline(pipeline, params: Mapping, *, with_erp: bool = False,
                     with_range: bool = False):
    """``pipeline`` for the rig of ``params`` (new intrinsics from CameraInfo): the host
    pipeline keeps its backend (no model reload, ``StereoPipeline.with_rig``); the device
    path, whose buffers and graphs belong to the old maps, is built anew."""
    if isinstance(pipeline, StereoPipeline):
        from .params import rig_from_params
        return pipeline.with_rig(rig_from_params(flatten(params)))
    return make_pipeline(params, with_erp=with_erp, with_range=with_range)
