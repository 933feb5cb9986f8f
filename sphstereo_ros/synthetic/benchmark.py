"""The standard benchmark datasets, generated on demand into a cache folder.

Each benchmark is a fixed `generate_dataset` call: a rig with a small,
realistic misalignment, mild photometric differences and 9 frames (three of
each scene kind, seeds derived from the benchmark's seed). Folders are not
part of the repository; `benchmark_dataset` writes them once and rewrites
them when the generator's source (its stamp) has changed.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import yaml

from .dataset import generate_dataset, generator_stamp

_COMMON = {'frames': 9, 'scene': 'mixed', 'photometric': 'mild', 'baseline': 0.25,
           'fov_deg': 195.0, 'misalignment_deg': (0.4, -0.7, 0.3), 'supersampling': 2}

#: name -> keyword arguments of `generate_dataset` (out_dir aside).
BENCHMARKS = {
    'std512_left_right': {**_COMMON, 'orientation': 'left_right', 'seed': 512,
                          'erp_size': (512, 512), 'fisheye_size': 640},
    'std512_top_bottom': {**_COMMON, 'orientation': 'top_bottom', 'seed': 513,
                          'erp_size': (512, 512), 'fisheye_size': 640},
    'std1600_left_right': {**_COMMON, 'orientation': 'left_right', 'seed': 1600,
                           'erp_size': (1600, 1600), 'fisheye_size': 1600},
    'std1600_top_bottom': {**_COMMON, 'orientation': 'top_bottom', 'seed': 1601,
                           'erp_size': (1600, 1600), 'fisheye_size': 1600},
    # The near-range benchmark: a rig of half the baseline, objects 1.2 to 4 baselines
    # away (0.15 to 0.5 m), most of them periodic (scenes.near_scene).
    'near512_left_right': {**_COMMON, 'frames': 6, 'scene': 'near', 'baseline': 0.125,
                           'orientation': 'left_right', 'seed': 1512,
                           'erp_size': (512, 512), 'fisheye_size': 640},
    'near512_top_bottom': {**_COMMON, 'frames': 6, 'scene': 'near', 'baseline': 0.125,
                           'orientation': 'top_bottom', 'seed': 1513,
                           'erp_size': (512, 512), 'fisheye_size': 640},
}


def default_cache_dir() -> Path:
    """$SPHSTEREO_CACHE/bench, else $XDG_CACHE_HOME (or ~/.cache)/sphstereo_ros/bench."""
    if os.environ.get('SPHSTEREO_CACHE'):
        return Path(os.environ['SPHSTEREO_CACHE']) / 'bench'
    base = os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache'
    return Path(base) / 'sphstereo_ros' / 'bench'


def _stamp(name: str) -> str:
    spec = repr(sorted(BENCHMARKS[name].items()))
    return f'{generator_stamp()} {spec}'


def _stamp_of(folder: Path) -> dict | None:
    """The mapping in ``folder/benchmark.yaml``, or None when there is none or it is not
    one (unreadable, not YAML, not a mapping)."""
    try:
        stamp = yaml.safe_load((folder / 'benchmark.yaml').read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    return stamp if isinstance(stamp, dict) else None


def _is_current(folder: Path, name: str) -> bool:
    stamp = _stamp_of(folder)
    return stamp is not None and stamp.get('stamp') == _stamp(name)


def _check_replaceable(folder: Path, name: str) -> None:
    """``ValueError`` unless ``folder`` is absent, empty, or an older copy of benchmark
    ``name`` (its ``benchmark.yaml`` names it): anything else is not ours to delete."""
    if not folder.exists() and not folder.is_symlink():
        return
    if folder.is_dir() and not folder.is_symlink():
        if not any(folder.iterdir()):
            return
        stamp = _stamp_of(folder)
        if stamp is not None and stamp.get('name') == name:
            return
    raise ValueError(f'{folder}: exists and is not a copy of benchmark {name!r} (no '
                     'benchmark.yaml naming it); move it away or choose another --cache')


def benchmark_dataset(name: str, *, cache_dir=None) -> Path:
    """Path of benchmark `name` (a key of BENCHMARKS), generated first if missing or stale.

    cache_dir: folder holding the benchmarks (default `default_cache_dir()`).
    Generation goes to a temporary sibling folder that is renamed when
    complete, so an interrupted run never leaves a half dataset behind.
    """
    if name not in BENCHMARKS:
        raise ValueError(f'name: expected one of {sorted(BENCHMARKS)}, got {name!r}')
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    folder = root / name
    if _is_current(folder, name):
        return folder
    _check_replaceable(folder, name)
    root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f'.{name}-', dir=root))
    try:
        generate_dataset(staging / 'data', **BENCHMARKS[name])
        (staging / 'data' / 'benchmark.yaml').write_text(
            yaml.safe_dump({'name': name, 'stamp': _stamp(name)}))
        if folder.exists():
            shutil.rmtree(folder)
        (staging / 'data').rename(folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return folder
