"""Applying the ERP maps: cv2 float vs fixed-point maps, cv2 vs torch grid_sample,
360 sources across the seam (docs/conventions.md, "ERP grid")."""
import math

import cv2
import numpy as np
import pytest
import torch

from sphstereo_ros.device.erp import TorchRemapper
from sphstereo_ros.geometry.camera_models import CameraParams
from sphstereo_ros.geometry.erp import ErpGrid, build_maps, fixed_point_maps, remap
from sphstereo_ros.geometry.rig import Rig, make_rig


def textured(shape, seed=0):
    """A smooth random RGB texture (blurred noise), uint8."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (shape[0] // 6, shape[1] // 6, 3), dtype=np.uint8)
    return cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


@pytest.fixture(scope='module')
def rig():
    return make_rig(orientation='left_right', fisheye_size=240, erp_size=(160, 150),
                    misalignment_deg=(2.0, -1.0, 3.0))


def test_fixed_point_maps_lose_nothing_that_matters(rig):
    maps = build_maps(rig)
    image = textured((240, 240))
    for cam in (0, 1):
        exact = remap(image, maps, cam).astype(int)
        fast = remap(image, maps, cam, fixed_point=fixed_point_maps(maps, cam)).astype(int)
        assert np.abs(exact - fast).max() <= 1
        assert np.abs(exact - fast).mean() < 0.25  # measured 0.17: rounding, not blur


def test_remap_keeps_channels_and_blanks_invalid_pixels():
    rig = make_rig(orientation='top_bottom', fisheye_size=120, fov_deg=150.0, erp_size=(64, 60))
    maps = build_maps(rig)
    assert 0.3 < maps.valid.mean() < 0.95, 'a 150 deg lens does not see the whole hemisphere'
    for image in (np.full((120, 120), 200, np.uint8), np.full((120, 120, 3), 90, np.uint8),
                  np.full((120, 120), 40000, np.uint16)):
        erp = remap(image, maps, 0)
        assert erp.shape == (60, 64) + image.shape[2:] and erp.dtype == image.dtype
        assert (erp[~maps.valid0] == 0).all()
        inner = cv2.erode(maps.valid0.astype(np.uint8), np.ones((3, 3))) > 0
        assert (erp[inner] == image.flat[0]).all()


def test_torch_grid_sample_agrees_with_cv2_within_one_grey_level(rig):
    maps = build_maps(rig)
    image = textured((240, 240), seed=1)
    remapper = TorchRemapper(maps=maps, source_sizes=[(240, 240), (240, 240)])
    tensor = torch.from_numpy(image).permute(2, 0, 1).float()
    for cam in (0, 1):
        ours = remapper(tensor, cam)[0].permute(1, 2, 0).numpy()
        reference = remap(image, maps, cam).astype(np.float32)
        diff = np.abs(ours - reference)[build_maps(rig).camera(cam)[1]]
        assert diff.mean() < 1.0 and np.percentile(diff, 99) < 2.0


def test_torch_remapper_rejects_bad_input(rig):
    remapper = TorchRemapper(maps=build_maps(rig), source_sizes=[(240, 240), (240, 240)])
    with pytest.raises(ValueError, match='expected a float32 or float64'):
        remapper(torch.zeros(3, 240, 240, dtype=torch.uint8), 0)
    with pytest.raises(ValueError, match=r'expected a float32 or float64 .* torch.float16'):
        remapper(torch.zeros(3, 240, 240, dtype=torch.float16), 0)
    assert remapper(torch.zeros(3, 240, 240, dtype=torch.float64), 0).dtype == torch.float64
    with pytest.raises(ValueError, match='cam: expected 0 or 1'):
        remapper(torch.zeros(3, 240, 240), 2)


def test_360_cameras_cover_the_sphere_and_wrap_at_the_seam():
    pano = CameraParams(model='equirectangular', width=256, height=128)
    grid = ErpGrid(orientation='top_bottom', width=128, height=64,
                   beta_range=(-math.pi, math.pi))
    rig = Rig(orientation='top_bottom', rotation=np.eye(3), translation=[0.0, -0.2, 0.0],
              cam0=pano, cam1=pano, erp=grid)
    maps = build_maps(rig)
    assert maps.valid.all() and maps.wrap0
    # Columns near beta = +-180 deg sample the panorama's seam from both sides.
    image = textured((128, 256), seed=2)
    erp = remap(image, maps, 0).astype(np.float32)
    remapper = TorchRemapper(maps=maps, source_sizes=[(256, 128), (256, 128)])
    ours = remapper(torch.from_numpy(image).permute(2, 0, 1).float(), 0)[0].permute(1, 2, 0).numpy()
    assert np.abs(ours - erp).mean() < 1.0
    seam = np.abs(ours[:, [0, -1]] - erp[:, [0, -1]])
    assert seam.mean() < 1.0
    # An identity pair of 360 cameras rectifies to the panorama itself (resampled).
    expected = cv2.resize(image, (128, 64), interpolation=cv2.INTER_AREA).astype(np.float32)
    assert np.abs(erp - expected).mean() < 12.0
