"""The paths ``sphstereo bench`` times, built from its command line."""
from __future__ import annotations

import dataclasses
import functools

from .. import schema
from ..config import DeviceConfig, EacsConfig
from ..disparity.flow.base import make_backend
from ..disparity.pipeline import StereoPipeline
from .paths import BASELINE_ITERATIONS, BaselinePath, DevicePath, PipelinePath

RANDOM_NOTE = 'random weights (timing only)'


@functools.cache
def _fits(path: str, variant: str) -> bool:
    from ..disparity.flow.raft_weights import WeightsError, read_checkpoint

    try:
        read_checkpoint(path, variant)
    except WeightsError:
        return False
    return True


def raft_weights(backend: str, path: str | None) -> tuple[str | None, str]:
    """``(checkpoint or None, note)`` for a RAFT backend: the file if it fits, else random."""
    variant = schema.backend(backend).raft
    if path is None:
        return None, RANDOM_NOTE
    if not _fits(path, variant):
        return None, f'{RANDOM_NOTE}: {path} is not a raft_{variant} checkpoint'
    return path, path


def build_path(rig, backend: str, device: str, variant: dict, args):
    """``(path, info)``: the callable to time and the row fields that describe it."""
    # Every path gets the same EACS settings: the pipeline's defaults, check on or off.
    settings = EacsConfig(consistency_check=args.consistency == 'on')
    eacs = {key: getattr(settings, key) for key in
            ('consistency_check', 'consistency_px', 'negative_tolerance_px')}
    if not schema.backend(backend).is_raft:
        flow = make_backend(backend, axis=rig.erp.disparity_axis)
        return PipelinePath(StereoPipeline(rig=rig, backend=flow, eacs=settings)), {
            'weights': 'n/a', 'eacs': eacs}
    checkpoint, note = raft_weights(backend, args.weights)
    info = {'weights': RANDOM_NOTE if checkpoint is None else checkpoint, 'eacs': eacs}
    if checkpoint is None:
        info['notes'] = [note]
    options = dict(variant['options'])
    iterations = options.pop('iterations', args.iterations or 12)
    precision = options.pop('precision', 'fp32')
    if variant['kind'] == 'baseline':
        raft = make_backend(backend, checkpoint=checkpoint, device=device,
                            iterations=BASELINE_ITERATIONS)
        info.update(precision='fp32', iterations=BASELINE_ITERATIONS)
        info.setdefault('notes', []).append('published recipe: fp32, 20 iterations, cv2 float '
                                            'maps, no buffer reuse')
        return BaselinePath(rig=rig, model=raft.model, device=raft.device, eacs=settings), info
    raft = make_backend(backend, checkpoint=checkpoint, device=device, iterations=iterations,
                        precision=precision)
    info.update(precision=precision, iterations=iterations)
    if variant['kind'] == 'pipeline':
        pipeline = StereoPipeline(rig=rig, backend=raft, eacs=settings)
        return PipelinePath(pipeline), info
    from ..device.pipeline import DevicePipeline

    pipeline = DevicePipeline(rig=rig, raft=raft, eacs=settings,
                              device=dataclasses.replace(DeviceConfig(), **options))
    info['corr'] = pipeline.corr
    info.setdefault('notes', []).append(f'corr {pipeline.corr}')
    return DevicePath(pipeline), info
