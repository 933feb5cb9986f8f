"""Writing synthetic dataset folders (layout in `reader`).

`generate_dataset` builds a typical equidistant rig (params.make_rig) and
`write_dataset` renders any rig. Frame i uses scene kind kinds[i % len(kinds)]
and a scene seed derived from (seed, i), so frames differ and the whole
folder is a pure function of the arguments: same arguments, same bytes.
"""
from __future__ import annotations

import errno
import os
import shutil
import uuid
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import yaml

from ..config import write_params
from ..geometry.rig import make_rig
from .groundtruth import compute_ground_truth
from .reader import ARRAY_FOLDERS, IMAGE_FOLDERS, MASK_FOLDERS
from .render import Photometric, render_pair, sample_offsets
from .scenes import MIXED_KINDS, SCENE_KINDS, make_scene

PHOTOMETRIC_PRESETS = ('none', 'mild', 'strong')
# (gain spread, offset spread in grey levels, noise sigma in grey levels)
_PRESET_SPREAD = {'none': (0.0, 0.0, 0.0), 'mild': (0.08, 6.0, 1.0), 'strong': (0.25, 20.0, 3.0)}
#: The version of what the generator writes: raise it in the commit that changes the
#: rendered images or the ground truth (the scenes, textures, tracer, photometry, the
#: camera models' formulas, the ERP grid), and every cached benchmark is generated anew.
#: A change of anything else (descriptions, parameters, docs) leaves the caches alone.
GENERATOR_VERSION = 2


def generator_stamp() -> str:
    """What a dataset's ``dataset.yaml`` and a cached benchmark record of the generator
    that made them: ``sphstereo_ros synthetic v<GENERATOR_VERSION>``."""
    return f'sphstereo_ros synthetic v{GENERATOR_VERSION}'


def scene_kinds(scene) -> tuple[str, ...]:
    """'mixed' -> the kinds of MIXED_KINDS in turn; a kind -> (kind,); a sequence -> its kinds."""
    kinds = MIXED_KINDS if scene == 'mixed' else (scene,) if isinstance(scene, str) \
        else tuple(scene)
    if not kinds or any(kind not in SCENE_KINDS for kind in kinds):
        raise ValueError(f"scene: expected 'mixed', one of {SCENE_KINDS} or a sequence of "
                         f'them, got {scene!r}')
    return kinds


def frame_seed(seed: int, index: int) -> int:
    """Scene seed of frame `index` of a dataset generated with `seed`."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def photometric_pair(preset, seed: int, index: int) -> tuple[Photometric, Photometric]:
    """Per-camera photometric models of frame `index`; cam0 keeps gain 1, offset 0.

    preset: one of PHOTOMETRIC_PRESETS, or a pair of Photometric used as given.
    """
    if isinstance(preset, (tuple, list)) and len(preset) == 2 and \
            all(isinstance(p, Photometric) for p in preset):
        return tuple(preset)
    if preset not in _PRESET_SPREAD:
        raise ValueError(f'photometric: expected one of {PHOTOMETRIC_PRESETS} or a pair of '
                         f'Photometric, got {preset!r}')
    gain, offset, sigma = _PRESET_SPREAD[preset]
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, 0xF07]))
    draw = rng.uniform(-1.0, 1.0, size=2)
    return (Photometric(noise_sigma=sigma),
            Photometric(gain=1.0 + gain * draw[0], offset=offset * draw[1], noise_sigma=sigma))


def _imwrite(path: Path, image: np.ndarray) -> None:
    """Encode in memory, then write: a full disk is an ``OSError`` with its errno (OpenCV's
    own writer only returns False, after printing a line of its own)."""
    ok, encoded = cv2.imencode(path.suffix, image)
    if not ok:
        raise OSError(errno.EINVAL, 'could not encode an image', str(path))
    _write_bytes(path, encoded.tobytes())


def _write_bytes(path: Path, data: bytes) -> None:
    path.write_bytes(data)


def _write_mask(path: Path, mask: np.ndarray) -> None:
    _imwrite(path, np.where(mask, 255, 0).astype(np.uint8))


def write_frame(out_dir: Path, name: str, images, ground_truth) -> None:
    """Write one frame's images (RGB uint8) and ground truth into `out_dir`."""
    for folder, image in zip(IMAGE_FOLDERS, images):
        _imwrite(out_dir / folder / f'{name}.png', cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    np.save(out_dir / 'gt_disparity' / f'{name}.npy', ground_truth.disparity.astype(np.float32))
    np.save(out_dir / 'gt_range' / f'{name}.npy', ground_truth.range.astype(np.float32))
    for folder, mask in zip(MASK_FOLDERS, (ground_truth.occluded, ground_truth.in_fov,
                                           ground_truth.sky)):
        _write_mask(out_dir / folder / f'{name}.png', mask)


def write_dataset(out_dir, rig, *, frames: int, seed: int, scene='mixed',
                  photometric='none', supersampling: int = 2, progress=None) -> Path:
    """Render `frames` frames of `rig` into the folder `out_dir` (created).

    progress: optional callable(done, total), called after each frame.

    scene: 'mixed' | a kind of SCENE_KINDS | a sequence of kinds (cycled).
    photometric: one of PHOTOMETRIC_PRESETS or a pair of render.Photometric.
    Returns the folder. Raises ValueError for bad arguments or a non-empty folder. The
    frames are written into a hidden folder beside `out_dir` that is renamed to it at
    the end: an error or an interruption leaves no partial dataset behind.
    """
    if not isinstance(frames, (int, np.integer)) or frames < 1:
        raise ValueError(f'frames: expected a positive integer, got {frames!r}')
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f'seed: expected a non-negative integer, got {seed!r}')
    kinds = scene_kinds(scene)
    photometric_pair(photometric, seed, 0)
    sample_offsets(supersampling)
    supersampling = int(supersampling)
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise ValueError(f'out_dir: expected a new or empty folder, got {out_dir} (not empty)')
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = out_dir.parent / f'.{out_dir.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial'
    staging.mkdir()  # the usual permissions (a temporary folder would be private)
    try:
        _write_into(staging, rig, frames=frames, seed=seed, kinds=kinds,
                    photometric=photometric, supersampling=supersampling, progress=progress)
        if out_dir.exists():
            out_dir.rmdir()  # empty, checked above
        staging.rename(out_dir)
    except OSError as exc:  # name the folder asked for, not the hidden staging one
        shutil.rmtree(staging, ignore_errors=True)
        raise OSError(exc.errno, exc.strerror or str(exc), str(out_dir)) from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out_dir


def _write_into(out_dir: Path, rig, *, frames, seed, kinds, photometric, supersampling,
                progress) -> None:
    for folder in IMAGE_FOLDERS + ARRAY_FOLDERS + MASK_FOLDERS:
        (out_dir / folder).mkdir(parents=True, exist_ok=True)
    write_params(rig, out_dir / 'rig.yaml')
    centres = np.stack([np.zeros(3), rig.cam1_centre])
    records = []
    for index in range(frames):
        kind, scene_seed = kinds[index % len(kinds)], frame_seed(seed, index)
        world = make_scene(kind, scene_seed, camera_centres=centres)
        pair = photometric_pair(photometric, seed, index)
        images = render_pair(world, rig, supersampling=supersampling, photometric=pair,
                             seed=scene_seed)
        write_frame(out_dir, f'{index:06d}', images, compute_ground_truth(world, rig))
        records.append({'name': f'{index:06d}', 'scene': kind, 'seed': scene_seed,
                        'photometric': [{key: float(value) for key, value in vars(p).items()}
                                        for p in pair]})
        if progress is not None:
            progress(index + 1, frames)
    meta = {'generator': generator_stamp(), 'seed': int(seed), 'supersampling': supersampling,
            'frames': records}
    (out_dir / 'dataset.yaml').write_text(yaml.safe_dump(meta, sort_keys=False))


def generate_dataset(out_dir, *, orientation: str = 'left_right', frames: int = 8,
                     seed: int = 0, erp_size: Sequence[int] = (512, 512),
                     fisheye_size: int = 640, baseline: float = 0.25, fov_deg: float = 195.0,
                     misalignment_deg: Sequence[float] = (0.0, 0.0, 0.0), scene='mixed',
                     photometric='none', supersampling: int = 2, progress=None) -> Path:
    """A dataset of a typical equidistant rig (params.make_rig), see `write_dataset`.

    erp_size: (W, H) ERP pixels; fisheye_size: square fisheye images, pixels;
    baseline: metres; fov_deg: lens field of view; misalignment_deg: cam1's
    rotation (Euler x, y, z degrees).
    """
    rig = make_rig(orientation=orientation, baseline=baseline, fisheye_size=fisheye_size,
                   fov_deg=fov_deg, erp_size=tuple(erp_size),
                   misalignment_deg=tuple(misalignment_deg))
    return write_dataset(out_dir, rig, frames=frames, seed=seed, scene=scene,
                         photometric=photometric, supersampling=supersampling,
                         progress=progress)
