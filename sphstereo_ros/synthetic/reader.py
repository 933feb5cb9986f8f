"""Reading and validating a dataset folder (docs/synthetic.md, "Dataset folder").

    rig.yaml                 the rig's ROS parameter YAML (params.write_params)
    dataset.yaml             how the frames were made (optional for reading)
    cam0/000000.png ...      fisheye images, RGB colours in the PNG
    cam1/000000.png ...
    gt_disparity/000000.npy  float32 ERP disparity, pixels, NaN where undefined
    gt_range/000000.npy      float32 ERP range from cam0, metres, inf for sky, NaN
                             outside a field of view
    occlusion/000000.png     optional masks, uint8 0 / 255 (255 = True):
    in_fov/000000.png          cam1 cannot see the point; both lenses see it;
    sky/000000.png             the ray meets no surface (inside both fields of view)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from ..config import load_rig
from ..params import ConfigError

IMAGE_FOLDERS = ('cam0', 'cam1')
ARRAY_FOLDERS = ('gt_disparity', 'gt_range')
MASK_FOLDERS = ('occlusion', 'in_fov', 'sky')


class DatasetError(ValueError):
    """A dataset folder that cannot be read; the message names the missing part."""


@dataclass(frozen=True)
class Frame:
    """One frame. image0/image1: (h, w, 3) uint8 RGB fisheye images.

    disparity: (H, W) float32 ERP pixels (NaN undefined); range: (H, W)
    float32 metres (inf sky); occluded, in_fov, sky: (H, W) bool or None
    when the dataset has no such mask.
    """

    index: int
    name: str
    image0: np.ndarray
    image1: np.ndarray
    disparity: np.ndarray
    range: np.ndarray
    occluded: np.ndarray | None
    in_fov: np.ndarray | None
    sky: np.ndarray | None


def _suffix(folder: str) -> str:
    return '.npy' if folder in ARRAY_FOLDERS else '.png'


class Dataset:
    """A validated dataset folder; frames are read on demand with `read_frame`."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_dir():
            raise DatasetError(f'path: {self.path} is not a directory')
        if not (self.path / 'rig.yaml').is_file():
            raise DatasetError(f'{self.path}: missing rig.yaml (the rig parameter file)')
        try:
            self.rig = load_rig(self.path / 'rig.yaml')
        except ConfigError as exc:
            raise DatasetError(str(exc)) from None
        for folder in IMAGE_FOLDERS + ARRAY_FOLDERS:
            if not (self.path / folder).is_dir():
                raise DatasetError(f'{self.path}: missing folder {folder}/')
        self.names = sorted(p.stem for p in (self.path / 'cam0').glob('*.png'))
        if not self.names:
            raise DatasetError(f'{self.path / "cam0"}: no .png frames')
        self.masks = tuple(m for m in MASK_FOLDERS if (self.path / m).is_dir())
        for folder in IMAGE_FOLDERS[1:] + ARRAY_FOLDERS + self.masks:
            missing = [n + _suffix(folder) for n in self.names
                       if not (self.path / folder / (n + _suffix(folder))).is_file()]
            if missing:
                raise DatasetError(f'{self.path / folder}: {len(missing)} of the frames in '
                                   f'cam0/ have no file here, e.g. {", ".join(missing[:3])}')
        names = set(self.names)
        for folder in IMAGE_FOLDERS[1:] + ARRAY_FOLDERS + self.masks:
            orphans = sorted(p.name for p in (self.path / folder).glob('*' + _suffix(folder))
                             if p.stem not in names)
            if orphans:  # a frame cam0 lost (or named differently), not a subset
                raise DatasetError(f'{self.path / folder}: {len(orphans)} frame(s) have no '
                                   f'cam0 image, e.g. {", ".join(orphans[:3])}')
        frames = self.meta.get('frames') or []
        listed = {f.get('name') for f in (frames if isinstance(frames, list) else [])
                  if isinstance(f, dict)}
        unlisted = [n for n in self.names if listed and n not in listed]
        if unlisted:  # a subset of the frames is fine, frames of another run are not
            raise DatasetError(f'{self.path}: cam0/ holds {len(unlisted)} frame(s) that '
                               f'dataset.yaml does not list, e.g. {", ".join(unlisted[:3])} '
                               '(frames of another run mixed in?)')

    def __len__(self) -> int:
        return len(self.names)

    @property
    def meta(self) -> dict:
        """Contents of dataset.yaml ({} when the folder has none)."""
        meta_path = self.path / 'dataset.yaml'
        if not meta_path.is_file():
            return {}
        try:
            meta = yaml.safe_load(meta_path.read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            reason = getattr(exc, 'strerror', None) or str(exc).splitlines()[0]
            raise DatasetError(f'{meta_path}: cannot read it ({reason})') from None
        if meta is None:  # empty: as if there were none
            return {}
        if not isinstance(meta, dict):
            raise DatasetError(f'{meta_path}: expected a mapping, got {type(meta).__name__}')
        return meta

    def _image(self, folder: str, name: str, shape: tuple) -> np.ndarray:
        path = self.path / folder / (name + '.png')
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None or image.shape != shape:
            raise DatasetError(f'{path}: expected a {shape} colour PNG, got '
                               f'{None if image is None else image.shape}')
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def _array(self, folder: str, name: str) -> np.ndarray:
        path = self.path / folder / (name + '.npy')
        grid = self.rig.erp
        expected = (grid.height, grid.width)
        try:
            # The header is checked before the data is read: a file of a few bytes can
            # declare an array of any size.
            with open(path, 'rb') as stream:
                major, _ = np.lib.format.read_magic(stream)
                read_header = (np.lib.format.read_array_header_1_0 if major == 1
                               else np.lib.format.read_array_header_2_0)
                shape, _, dtype = read_header(stream)
        except (OSError, ValueError, EOFError) as exc:
            reason = getattr(exc, 'strerror', None) or str(exc).splitlines()[0]
            raise DatasetError(f'{path}: not a readable .npy array ({reason})') from None
        if shape != expected or dtype != np.float32:
            raise DatasetError(f'{path}: expected float32 {expected}, got {dtype} {shape}')
        try:
            array = np.load(path)  # never pickles (allow_pickle is off)
        except (OSError, ValueError, EOFError) as exc:
            reason = getattr(exc, 'strerror', None) or str(exc).splitlines()[0]
            raise DatasetError(f'{path}: not a readable .npy array ({reason})') from None
        if array.shape != expected or array.dtype != np.float32:
            raise DatasetError(f'{path}: expected float32 {expected}, '
                               f'got {array.dtype} {array.shape}')
        return array

    def _mask(self, folder: str, name: str) -> np.ndarray | None:
        if folder not in self.masks:
            return None
        path = self.path / folder / (name + '.png')
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        grid = self.rig.erp
        if mask is None or mask.shape != (grid.height, grid.width):
            raise DatasetError(f'{path}: expected a {(grid.height, grid.width)} mask PNG, got '
                               f'{None if mask is None else mask.shape}')
        return mask > 127

    def read_frame(self, index: int) -> Frame:
        """Frame `index` (0 <= index < len(self)), checked against the rig's sizes."""
        if not isinstance(index, (int, np.integer)) or not 0 <= index < len(self):
            raise IndexError(f'index: expected 0 <= index < {len(self)}, got {index!r}')
        name = self.names[index]
        cam0, cam1 = self.rig.cam0, self.rig.cam1
        return Frame(index=int(index), name=name,
                     image0=self._image('cam0', name, (cam0.height, cam0.width, 3)),
                     image1=self._image('cam1', name, (cam1.height, cam1.width, 3)),
                     disparity=self._array('gt_disparity', name),
                     range=self._array('gt_range', name),
                     occluded=self._mask('occlusion', name),
                     in_fov=self._mask('in_fov', name), sky=self._mask('sky', name))
