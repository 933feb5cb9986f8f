"""The paths ``sphstereo bench`` times, built from its command line."""
from __future__ import annotations

import functools

from ..bench_paths import BASELINE_ITERATIONS, BaselinePath, DevicePath, PipelinePath
from ..flow.base import make_backend
from ..pipeline import StereoPipeline

RANDOM_NOTE = 'random weights (timing only)'


@functools.cache
def _fits(path: str, variant: str) -> bool:
    from ..flow.raft_weights import WeightsError, read_checkpoint

    try:
        read_checkpoint(path, variant)
    except WeightsError:
        return False
    return True


def raft_weights(backend: str, path: str | None) -> tuple[str | None, str]:
    """``(checkpoint or None, note)`` for a RAFT backend: the file if it fits, else random."""
    variant = backend.removeprefix('raft_')
    if path is None:
        return None, RANDOM_NOTE
    if not _fits(path, variant):
        return None, f'{RANDOM_NOTE}: {path} is not a raft_{variant} checkpoint'
    return path, path


def build_path(rig, backend: str, device: str, variant: dict, args):
    """``(path, info)``: the callable to time and the row fields that describe it."""
    consistency = args.consistency == 'on'
    if not backend.startswith('raft'):
        flow = make_backend(backend, axis=rig.erp.disparity_axis)
        pipeline = StereoPipeline(rig=rig, backend=flow, consistency_check=consistency)
        return PipelinePath(pipeline), {'weights': 'n/a', 'consistency': consistency}
    checkpoint, note = raft_weights(backend, args.weights)
    info = {'weights': RANDOM_NOTE if checkpoint is None else checkpoint,
            'consistency': consistency}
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
        return BaselinePath(rig=rig, model=raft.model, device=raft.device,
                            consistency_check=consistency), info
    raft = make_backend(backend, checkpoint=checkpoint, device=device, iterations=iterations,
                        precision=precision)
    info.update(precision=precision, iterations=iterations)
    if variant['kind'] == 'pipeline':
        pipeline = StereoPipeline(rig=rig, backend=raft, consistency_check=consistency)
        return PipelinePath(pipeline), info
    from ..device_pipeline import DevicePipeline

    pipeline = DevicePipeline(rig=rig, raft=raft, consistency_check=consistency, **options)
    info['corr'] = pipeline.corr
    info.setdefault('notes', []).append(f'corr {pipeline.corr}')
    return DevicePath(pipeline), info
