"""Masks (camN.mask): drawn by ``sphstereo mask``, refused when they do not fit, and a
masked pixel is never matched nor published (disparity, range, points)."""
import cv2
import numpy as np
import pytest

from sphstereo_ros.cli import main
from sphstereo_ros.config import pipeline_config, rig_to_params, write_params
from sphstereo_ros.disparity.flow.base import make_backend
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry import triangulation
from sphstereo_ros.geometry.erp import build_maps
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.params import ConfigError, flatten
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene

RIG = make_rig(fisheye_size=160, erp_size=(96, 96))


def half_mask(path, size=160):
    """A mask of the left half of the image: the robot's body, say."""
    mask = np.full((size, size), 255, np.uint8)
    mask[:, : size // 2] = 0
    cv2.imwrite(str(path), mask)
    return str(path)


def with_masks(tmp_path, cam0=None, cam1=None):
    flat = flatten(rig_to_params(RIG))
    if cam0:
        flat['cam0.mask'] = cam0
    if cam1:
        flat['cam1.mask'] = cam1
    return flat


def test_a_masked_pixel_is_never_matched_nor_published(tmp_path):
    flat = with_masks(tmp_path, cam0=half_mask(tmp_path / 'm0.png'))
    config = pipeline_config(flat)
    plain, masked = StereoPipeline(rig=RIG, backend=make_backend('dis')), \
        StereoPipeline.from_config(config)
    # the ERP pixels whose cam0 pixel lies in the masked half
    maps = build_maps(RIG)
    hidden = maps.valid & (maps.map0[..., 0] < 79.5)
    assert 0.2 < hidden.mean() < 0.8
    assert not masked.maps.valid[hidden].any()
    assert (masked.maps.valid == (maps.valid & ~hidden)).mean() > 0.995  # nearest pixel
    scene = make_scene('room', 3, camera_centres=np.stack([np.zeros(3), RIG.cam1_centre]))
    result = masked(*render_pair(scene, RIG, supersampling=1))
    assert not result.valid[~masked.maps.valid].any()
    assert np.isnan(result.disparity[hidden]).all() and np.isnan(result.range_m[hidden]).all()
    points = triangulation.points_in_cam0(result.range_m, RIG.erp, RIG.R_rect0)
    assert np.isnan(points[hidden]).all()
    assert (result.erp0[hidden] == 0).all()  # never sampled: nothing to match there
    assert result.valid[masked.maps.valid].mean() > 0.5  # the rest is matched as before
    assert plain.maps.valid.sum() > masked.maps.valid.sum()


def test_a_mask_that_does_not_fit_is_a_start_up_error(tmp_path):
    small = half_mask(tmp_path / 'small.png', size=120)
    with pytest.raises(ConfigError, match=r'cam1.mask: .*small.png: 120 x 120 pixels, the '
                                          'camera is 160 x 160'):
        pipeline_config(with_masks(tmp_path, cam1=small))
    with pytest.raises(ConfigError, match='cam0.mask: .*none.png: no such file'):
        pipeline_config(with_masks(tmp_path, cam0=str(tmp_path / 'none.png')))


def test_the_mask_goes_into_written_params_files(tmp_path):
    mask = half_mask(tmp_path / 'm.png')
    config = pipeline_config(with_masks(tmp_path, cam1=mask))
    path = write_params(config.rig, tmp_path / 'rig.yaml')
    assert f'mask: {mask}' in path.read_text()
    assert 'mask' not in write_params(RIG, tmp_path / 'plain.yaml').read_text()


def test_sphstereo_mask_draws_the_lens_circle_less_a_frame_s_dark_pixels(tmp_path, capsys):
    params = write_params(RIG, tmp_path / 'rig.yaml')
    out = tmp_path / 'mask0.png'
    assert main(['mask', '--params', str(params), '--cam', '0', '--out', str(out)]) == 0
    circle = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert circle.shape == (160, 160) and circle[80, 80] == 255 and circle[0, 0] == 0
    assert f'set cam0.mask: {out}' in capsys.readouterr().out
    frame = np.full((160, 160, 3), 128, np.uint8)
    frame[:, 120:] = 0  # a black bracket on the right
    cv2.imwrite(str(tmp_path / 'frame.png'), frame)
    assert main(['mask', '--params', str(params), '--cam', '0', '--out', str(out),
                 '--from', str(tmp_path / 'frame.png'), '--margin', '2']) == 0
    drawn = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert (drawn[:, 119:] == 0).all() and drawn[80, 80] == 255
    assert (drawn > 0).sum() < (circle > 0).sum()
    pipeline_config({**flatten(rig_to_params(RIG)), 'cam0.mask': str(out)})  # it fits
    assert main(['mask', '--params', str(params), '--cam', '1', '--out', str(out),
                 '--from', str(tmp_path / 'none.png')]) == 2
