"""Stage-by-stage benchmark of the pipeline (``sphstereo bench``): frames, timing, memory, report.

Timing a path (:mod:`~sphstereo_ros.benchmarking.paths`) means: ``warmup`` untimed
calls, then ``runs`` timed calls cycling through the frames; every stage's
median and 95th percentile, and frames per second as ``1 / median(total)``.
The whole path is message conversion of the incoming pair, the path itself
and building the outgoing DisparityImage, where message functions are given
(they come from ``sphstereo_ros.ros.conversions``; this module never imports
ROS). Memory: the host's resident high-water mark (``VmHWM``, reset per case
through ``/proc/self/clear_refs`` where Linux allows it) and, on CUDA,
``torch.cuda.max_memory_allocated``.
"""
from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from ..disparity.metrics import disparity_metrics, mean_metrics

#: Stage columns in report order ('transfer': host <-> device copies of the device path).
STAGES = ('to_numpy', 'rectify', 'flow', 'eacs', 'range', 'transfer', 'message', 'total')
SCENES = ('room', 'outdoor', 'lowtex')


@dataclass(frozen=True)
class Frame:
    """A benchmark input: uint8 RGB fisheye pair, ground truth (or None) on the ERP grid.

    ``scored`` marks the ground-truth pixels that accuracy counts (not sky).
    """

    image0: np.ndarray
    image1: np.ndarray
    gt_disparity: np.ndarray | None = None
    scored: np.ndarray | None = None


@dataclass(frozen=True)
class Messages:
    """Message conversion around a path: ``encode`` (untimed, builds the incoming
    Image), ``decode`` (Image -> numpy RGB, timed as ``to_numpy``) and
    ``disparity`` ((H, W) float32 -> DisparityImage, timed as ``message``)."""

    encode: Callable
    decode: Callable
    disparity: Callable


def synthetic_frames(rig, count: int, *, seed: int = 0, ground_truth: bool = True) -> list:
    """``count`` ray-traced frames (room, outdoor, lowtex in turn), 1 sample per pixel.

    One sample per pixel (no supersampling) keeps rendering quick; the images
    are as sharp as a real lens's, which is all timing needs.
    """
    from ..synthetic.groundtruth import compute_ground_truth
    from ..synthetic.render import render_pair
    from ..synthetic.scenes import make_scene

    centres = np.stack([np.zeros(3), rig.cam1_centre])
    frames = []
    for index in range(count):
        scene = make_scene(SCENES[index % len(SCENES)], seed + index, camera_centres=centres)
        image0, image1 = render_pair(scene, rig, supersampling=1, seed=seed + index)
        gt = compute_ground_truth(scene, rig) if ground_truth else None
        if gt is None:
            frames.append(Frame(image0, image1))
        else:
            frames.append(Frame(image0, image1, gt.disparity.astype(np.float32), ~gt.sky))
    return frames


def random_frames(rig, count: int, *, seed: int = 0) -> list:
    """``count`` pairs of smoothed random texture (cam1 = cam0 shifted 4 px); no ground truth."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(count):
        size = (rig.cam0.width, rig.cam0.height)
        small = rng.integers(0, 256, (size[1] // 4, size[0] // 4, 3), dtype=np.uint8)
        image0 = cv2.resize(small, size, interpolation=cv2.INTER_CUBIC)
        frames.append(Frame(image0, np.ascontiguousarray(np.roll(image0, -4, axis=1))))
    return frames


def time_path(path, frames: list, *, warmup: int, runs: int,
              messages: Messages | None = None) -> tuple[list, list]:
    """Time ``path`` over ``frames``: ``(samples, disparities)``.

    ``samples`` holds one dict of seconds per stage for each timed run;
    ``disparities`` the disparity of each frame from its last run (frames that
    fewer runs than frames left out run once more, untimed).
    """
    if warmup < 0 or runs < 1 or not frames:
        raise ValueError(f'need warmup >= 0, runs >= 1 and frames; got {warmup}, {runs}, '
                         f'{len(frames)} frames')
    incoming = [None if messages is None else (messages.encode(f.image0),
                                               messages.encode(f.image1)) for f in frames]
    samples, disparities = [], [None] * len(frames)
    for run in range(warmup + runs):
        index = run % len(frames)
        disparity, stages = _one_run(path, frames[index], incoming[index], messages)
        disparities[index] = disparity
        if run >= warmup:
            samples.append(stages)
    for index in range(warmup + runs, len(frames)):
        disparities[index] = _one_run(path, frames[index], incoming[index], messages)[0]
    return samples, disparities


def _one_run(path, frame: Frame, incoming, messages: Messages | None):
    start = time.perf_counter()
    stages = {}
    if messages is not None:
        image0, image1 = messages.decode(incoming[0]), messages.decode(incoming[1])
        stages['to_numpy'] = time.perf_counter() - start
    else:
        image0, image1 = frame.image0, frame.image1
    disparity, timings = path(image0, image1)
    stages.update({k: v for k, v in timings.items() if k != 'total'})
    if messages is not None:
        before = time.perf_counter()
        messages.disparity(disparity)
        stages['message'] = time.perf_counter() - before
    stages['total'] = time.perf_counter() - start
    return disparity, stages


def summarise(samples: list) -> dict:
    """Per stage ``{'median_ms', 'p95_ms'}`` over timed runs (stages in :data:`STAGES` order)."""
    names = [s for s in STAGES if any(s in sample for sample in samples)]
    names += sorted({k for sample in samples for k in sample} - set(names))
    out = {}
    for name in names:
        values = 1e3 * np.array([sample.get(name, 0.0) for sample in samples])
        out[name] = {'median_ms': float(np.median(values)),
                     'p95_ms': float(np.percentile(values, 95))}
    return out


def accuracy(disparities: list, frames: list) -> dict | None:
    """MAE, D1-all, density (pooled over frames) against the ground truth; None without it."""
    if any(f.gt_disparity is None for f in frames):
        return None
    metrics = mean_metrics([disparity_metrics(d, f.gt_disparity, f.scored)
                            for d, f in zip(disparities, frames)])
    return {k: metrics[k] for k in ('MAE', 'D1_all', 'density')}


def agreement_mae(disparities: list, reference: list) -> float:
    """Mean ``|d - d_ref|`` (pixels) over pixels valid in both, pooled over frames."""
    errors = [np.abs(d - r)[np.isfinite(d) & np.isfinite(r)]
              for d, r in zip(disparities, reference)]
    errors = np.concatenate(errors)
    return float(errors.mean()) if errors.size else float('nan')


def reset_host_peak() -> bool:
    """Reset the resident-memory high-water mark of this process (Linux); False if not allowed."""
    try:
        with open('/proc/self/clear_refs', 'w') as handle:
            handle.write('5')
        return True
    except OSError:
        return False


def host_peak_mb() -> float | None:
    """``VmHWM`` of this process in MiB (None where /proc is not available)."""
    try:
        with open('/proc/self/status') as handle:
            for line in handle:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def machine() -> dict:
    """Processor, core count, Python, and torch / CUDA device where torch is loaded."""
    info = {'cpu': _cpu_name(), 'cores': os.cpu_count(), 'python': platform.python_version(),
            'opencv': cv2.__version__, 'opencv_threads': cv2.getNumThreads(),
            'load_average': [round(v, 2) for v in os.getloadavg()],
            'OMP_WAIT_POLICY': os.environ.get('OMP_WAIT_POLICY')}
    torch = __import__('sys').modules.get('torch')
    if torch is not None:
        info['torch'] = torch.__version__
        info['torch_threads'] = torch.get_num_threads()
        if torch.cuda.is_available():
            info['gpu'] = torch.cuda.get_device_name(0)
    return info


def _cpu_name() -> str:
    try:
        with open('/proc/cpuinfo') as handle:
            for line in handle:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def format_table(rows: list) -> str:
    """Markdown table of benchmark rows (dicts from the CLI), one line per case."""
    columns = [s for s in STAGES if s != 'total' and any(s in r.get('stages', {}) for r in rows)]
    head = (['ERP', 'backend', 'device', 'variant', 'total ms (p95)', 'fps']
            + [f'{c} ms' for c in columns] + ['host MiB', 'device MiB', 'notes'])
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for row in rows:
        stages = row.get('stages', {})
        total = stages.get('total')
        cells = [f"{row['erp']}", row['backend'], row['device'], row['variant'],
                 f"{total['median_ms']:.1f} ({total['p95_ms']:.1f})" if total else '-',
                 f"{row['fps']:.2f}" if row.get('fps') else '-']
        cells += [f"{stages[c]['median_ms']:.1f}" if c in stages else '-' for c in columns]
        cells += [_mib(row.get('host_peak_mb')), _mib(row.get('device_peak_mb')),
                  '; '.join(row.get('notes', []))]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _mib(value) -> str:
    return '-' if value is None else f'{value:.0f}'
