"""``sphstereo rectify``: fisheye pair -> ERP files, bad input, Kalibr import (cli/)."""
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from sphstereo_ros.cli import main
from sphstereo_ros.config import load_rig, write_params
from sphstereo_ros.geometry import erp
from sphstereo_ros.geometry.camera_models import CameraParams
from sphstereo_ros.geometry.erp import ErpGrid
from sphstereo_ros.geometry.rig import Rig, make_rig
from sphstereo_ros.params import load_params_file

FISHEYE = 96
ERP_SIZE = (64, 56)
SCRIPT = Path(sys.executable).parent / 'sphstereo'
ERROR_PREFIX = 'sphstereo rectify: error: '
#: A camchain.yaml in Kalibr's layout: cam1 0.12 m right of cam0, cameras parallel.
CAMCHAIN = """\
cam0:
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [0.01, -0.003, 0.0005, -0.0001]
  distortion_model: equidistant
  intrinsics: [28.0, 28.1, 47.5, 47.4]
  resolution: [96, 96]
  rostopic: /cam0/image_raw
cam1:
  T_cn_cnm1:
  - [1.0, 0.0, 0.0, -0.12]
  - [0.0, 1.0, 0.0, 0.001]
  - [0.0, 0.0, 1.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: pinhole
  distortion_coeffs: [0.01, -0.003, 0.0005, -0.0001]
  distortion_model: equidistant
  intrinsics: [28.0, 28.1, 47.5, 47.4]
  resolution: [96, 96]
  rostopic: /cam1/image_raw
"""


@pytest.fixture
def rig_file(tmp_path):
    """A 150 deg fisheye rig (so the ERP grid has invalid pixels) and its params file."""
    rig = make_rig(fisheye_size=FISHEYE, fov_deg=150.0, erp_size=ERP_SIZE,
                   misalignment_deg=(0.5, -0.8, 1.0), distortion=(0.01, -0.003, 0.0005, 0.0))
    return rig, write_params(rig, tmp_path / 'rig.yaml')


def pattern(channels, dtype, phase=0.0, size=(FISHEYE, FISHEYE)):
    """A smooth test image ``(h, w[, channels])``: sines plus a filled circle, blurred."""
    v, u = np.mgrid[0:size[1], 0:size[0]].astype(np.float64)
    planes = [0.5 + 0.35 * np.sin(u / 7.0 + phase + k) * np.cos(v / 9.0 - k)
              for k in range(channels)]
    image = np.dstack(planes).astype(np.float32)
    cv2.circle(image, (size[0] // 3, size[1] // 2), size[0] // 6, (0.9,) * channels, -1)
    # GaussianBlur drops a single channel's axis; keep (h, w, channels) throughout.
    image = cv2.GaussianBlur(image, (0, 0), 2.0).reshape(size[1], size[0], channels)
    full = np.iinfo(dtype).max
    image = np.round(np.clip(image, 0.0, 1.0) * full).astype(dtype)
    return image[..., 0] if channels == 1 else image


def _write(path, image):
    assert cv2.imwrite(str(path), image)
    return path


def _rectify_args(params, cam0, cam1, out):
    return ['rectify', '--params', str(params), '--cam0', str(cam0), '--cam1', str(cam1),
            '--out', str(out)]


def _max_step(image):
    """Largest difference between neighbouring pixels (any channel)."""
    image = image.astype(np.int64)
    return max(np.abs(np.diff(image, axis=0)).max(), np.abs(np.diff(image, axis=1)).max())


@pytest.mark.parametrize('channels, dtype', [(1, np.uint8), (3, np.uint8), (1, np.uint16)])
def test_rectify_writes_the_erp_pair(tmp_path, rig_file, channels, dtype):
    rig, params = rig_file
    images = [pattern(channels, dtype), pattern(channels, dtype, phase=1.3)]
    paths = [_write(tmp_path / f'in{i}.png', image) for i, image in enumerate(images)]
    out = tmp_path / 'out'
    assert main(_rectify_args(params, *paths, out)) == 0
    maps = erp.build_maps(rig)
    assert maps.valid.any() and not maps.valid.all()
    valid = cv2.imread(str(out / 'valid.png'), cv2.IMREAD_UNCHANGED)
    assert valid.dtype == np.uint8 and valid.shape == (ERP_SIZE[1], ERP_SIZE[0])
    np.testing.assert_array_equal(valid, np.where(maps.valid, 255, 0))
    for cam, image in enumerate(images):
        result = cv2.imread(str(out / f'erp{cam}.png'), cv2.IMREAD_UNCHANGED)
        assert result.dtype == image.dtype
        assert result.shape == (ERP_SIZE[1], ERP_SIZE[0]) + image.shape[2:]
        fixed = erp.remap(image, maps, cam, fixed_point=erp.fixed_point_maps(maps, cam))
        np.testing.assert_array_equal(result, fixed)
        _assert_close_to_float_remap(result, image, maps, cam)
        assert not result[~maps.camera(cam)[1]].any(), 'pixels outside the lens must be 0'


def _assert_close_to_float_remap(result, image, maps, cam):
    """Fixed-point maps move each sample by at most 1/64 px per axis: bound the change.

    Within half a pixel of the image edge bilinear sampling blends with the 0
    border, so there the bound uses the step to that border.
    """
    error = np.abs(result.astype(np.int64) - erp.remap(image, maps, cam))
    error = error.max(axis=-1) if error.ndim == 3 else error
    map_xy = maps.camera(cam)[0]
    height, width = image.shape[:2]
    inner = (map_xy[..., 0] >= 0) & (map_xy[..., 0] <= width - 1) & \
        (map_xy[..., 1] >= 0) & (map_xy[..., 1] <= height - 1)
    assert inner.sum() > 0.5 * maps.camera(cam)[1].sum()
    assert error[inner].max() <= 1 + _max_step(image) / 32.0
    if image.dtype == np.uint8:
        assert error[inner].max() <= 1
    padding = ((1, 1), (1, 1)) + ((0, 0),) * (image.ndim - 2)
    assert error.max() <= 1 + _max_step(np.pad(image, padding)) / 32.0


def _fails(argv, capsys, *fragments):
    """Assert exit code 2 and a stderr error line holding every fragment."""
    assert main([str(a) for a in argv]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert any(line.startswith(ERROR_PREFIX) and all(f in line for f in fragments)
               for line in lines), (fragments, lines)


def test_missing_and_unreadable_images(tmp_path, rig_file, capsys):
    _, params = rig_file
    good = _write(tmp_path / 'good.png', pattern(1, np.uint8))
    absent, text = tmp_path / 'absent.png', tmp_path / 'text.png'
    text.write_text('not an image\n')
    out = tmp_path / 'out'
    _fails(_rectify_args(params, good, absent, out), capsys, f'--cam1 {absent}: no such file')
    _fails(_rectify_args(params, text, good, out), capsys, f'--cam0 {text}: not a readable image')
    assert not out.exists()


def test_image_size_must_match_the_rig(tmp_path, rig_file, capsys):
    _, params = rig_file
    good = _write(tmp_path / 'good.png', pattern(1, np.uint8))
    wrong = _write(tmp_path / 'wrong.png', pattern(1, np.uint8, size=(100, 90)))
    _fails(_rectify_args(params, good, wrong, tmp_path / 'out'), capsys,
           f'--cam1 {wrong}: image is 100 x 90, the rig expects {FISHEYE} x {FISHEYE}')
    assert not (tmp_path / 'out').exists()


def test_a_nul_byte_in_the_params_file_is_one_line(tmp_path, capsys):
    nul = tmp_path / 'nul.yaml'
    nul.write_bytes(b'disparity_node:\n  ros__parameters:\n    rig: {baseline: 0.2\x00}\n')
    assert main(['rectify', '--params', str(nul)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines == [f'{ERROR_PREFIX}params file {nul}: not valid YAML: unacceptable character '
                     '#x0000: special characters are not allowed in "<unicode string>", '
                     'position 58'], lines


def test_bad_params_files(tmp_path, capsys):
    broken = tmp_path / 'broken.yaml'
    broken.write_text('disparity_node:\n  ros__parameters: {rig: [1, 2}\n')
    _fails(['rectify', '--params', broken], capsys, f'params file {broken}: not valid YAML')
    absent = tmp_path / 'absent.yaml'
    _fails(['rectify', '--params', absent], capsys, f'params file {absent}: cannot read it')
    listed = tmp_path / 'listed.yaml'
    listed.write_text('disparity_node:\n  ros__parameters: [1, 2]\n')
    _fails(['rectify', '--params', listed], capsys, f'params file {listed}: disparity_node: '
           'ros__parameters must be a mapping of parameter names, got list')
    latin = tmp_path / 'latin.yaml'
    latin.write_bytes('disparity_node:\n  ros__parameters: {frame_id: caméra}\n'.encode('latin-1'))
    _fails(['rectify', '--params', latin], capsys, f'params file {latin}: not UTF-8 text')
    mixed = tmp_path / 'mixed.yaml'
    mixed.write_text('1: a\nb: c\n')  # top-level keys of two types
    _fails(['rectify', '--params', mixed], capsys, f"params file {mixed}: no 'disparity_node: "
           "ros__parameters:' section (found top-level keys ['1', 'b'])")


def test_incomplete_command_lines(tmp_path, rig_file, capsys):
    _, params = rig_file
    good = _write(tmp_path / 'good.png', pattern(1, np.uint8))
    _fails(['rectify', '--params', params, '--cam0', good], capsys,
           'rectifying needs all of --cam0, --cam1 and --out')
    _fails(['rectify', '--cam0', good, '--cam1', good, '--out', tmp_path], capsys, 'give --params')
    assert main(['rectify', '--params', str(params)]) == 0


def expected_kalibr_rig(fov_deg=(180.0, 180.0), size=(640, 640), alpha=(-90, 90), beta=(-90, 90)):
    """The rig of CAMCHAIN, written out independently of the importer."""
    cams = [CameraParams(model='equidistant', width=96, height=96,
                         intrinsics=(28.0, 28.1, 47.5, 47.4),
                         distortion=(0.01, -0.003, 0.0005, -0.0001), fov_deg=fov)
            for fov in fov_deg]
    grid = ErpGrid(orientation='left_right', width=size[0], height=size[1],
                   alpha_range=tuple(math.radians(v) for v in alpha),
                   beta_range=tuple(math.radians(v) for v in beta))
    return Rig(orientation='left_right', rotation=np.eye(3), translation=[-0.12, 0.001, 0.0],
               cam0=cams[0], cam1=cams[1], erp=grid)


def _assert_same_rig(actual, expected):
    assert actual.orientation == expected.orientation
    np.testing.assert_array_equal(actual.rotation, expected.rotation)
    np.testing.assert_array_equal(actual.translation, expected.translation)
    assert actual.cam0 == expected.cam0 and actual.cam1 == expected.cam1
    assert actual.erp == expected.erp
    assert actual.reference_direction is None


@pytest.fixture
def camchain(tmp_path):
    path = tmp_path / 'camchain.yaml'
    path.write_text(CAMCHAIN)
    return path


@pytest.fixture
def template(tmp_path):
    """A params template: ERP grid, lens fields of view and non-geometry keys."""
    section = {'cam0': {'fov_deg': 170.0, 'model': 'unified'}, 'cam1': {'fov_deg': 175.0},
               'erp': {'width': 48, 'height': 32, 'alpha_range_deg': [-80.0, 80.0],
                       'beta_range_deg': [-100.0, 110.0]},
               'rig': {'reference_direction': [0.0, 0.1, 1.0]},
               'flow': {'backend': 'dis'}, 'output_frame_id': 'rig_rect'}
    path = tmp_path / 'template.yaml'
    path.write_text(yaml.safe_dump({'disparity_node': {'ros__parameters': section}}))
    return path


@pytest.mark.parametrize('fov_args, fovs', [([], (180.0, 180.0)),
                                            (['--fov-deg', '190'], (190.0, 190.0))])
def test_kalibr_import_without_template(tmp_path, camchain, capsys, fov_args, fovs):
    out = tmp_path / 'imported.yaml'
    argv = ['rectify', '--kalibr', str(camchain), '--write-params', str(out), *fov_args]
    assert main(argv) == 0
    assert str(out) in capsys.readouterr().out
    _assert_same_rig(load_rig(out), expected_kalibr_rig(fov_deg=fovs))


@pytest.mark.parametrize('fov_args, fovs', [([], (170.0, 175.0)),
                                            (['--fov-deg', '185'], (185.0, 185.0))])
def test_kalibr_import_with_template(tmp_path, camchain, template, fov_args, fovs):
    out = tmp_path / 'imported.yaml'
    argv = ['rectify', '--kalibr', str(camchain), '--params', str(template),
            '--write-params', str(out), *fov_args]
    assert main(argv) == 0
    expected = expected_kalibr_rig(fov_deg=fovs, size=(48, 32), alpha=(-80, 80), beta=(-100, 110))
    _assert_same_rig(load_rig(out), expected)
    flat = load_params_file(out)
    assert flat['flow.backend'] == 'dis' and flat['output_frame_id'] == 'rig_rect'


def test_kalibr_import_then_rectify(tmp_path, camchain, template):
    images = [_write(tmp_path / f'in{i}.png', pattern(3, np.uint8, phase=i)) for i in (0, 1)]
    argv = ['rectify', '--kalibr', str(camchain), '--params', str(template),
            '--write-params', str(tmp_path / 'imported.yaml'), '--cam0', str(images[0]),
            '--cam1', str(images[1]), '--out', str(tmp_path / 'out')]
    assert main(argv) == 0
    valid = cv2.imread(str(tmp_path / 'out' / 'valid.png'), cv2.IMREAD_UNCHANGED)
    maps = erp.build_maps(expected_kalibr_rig(fov_deg=(170.0, 175.0), size=(48, 32),
                                              alpha=(-80, 80), beta=(-100, 110)))
    np.testing.assert_array_equal(valid, np.where(maps.valid, 255, 0))


def test_kalibr_errors(tmp_path, camchain, capsys):
    _fails(['rectify', '--kalibr', camchain], capsys, '--kalibr needs --write-params OUT.yaml')
    out = tmp_path / 'imported.yaml'
    _fails(['rectify', '--kalibr', camchain, '--write-params', out, '--orientation', 'top_bottom'],
           capsys, 'rig.translation: the baseline direction', 'from top_bottom')
    broken = tmp_path / 'broken.yaml'
    broken.write_text('cam0: [1, 2\n')
    _fails(['rectify', '--kalibr', broken, '--write-params', out], capsys,
           f'kalibr file {broken}: not valid YAML')
    assert not out.exists()
    nowhere = tmp_path / 'no_such_folder' / 'imported.yaml'
    _fails(['rectify', '--kalibr', camchain, '--write-params', nowhere], capsys,
           f'{nowhere}: cannot write the params file (No such file or directory)')
    assert not nowhere.parent.exists()


def _run_script(command, repo_root, cwd):
    # The checkout comes first on the path, as in the in-process tests (pytest.ini).
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(repo_root), os.environ.get('PYTHONPATH')) if p))
    return subprocess.run([str(c) for c in command], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=60, stdin=subprocess.DEVNULL)


@pytest.mark.parametrize('launcher', ['console_script', 'python_m'])
def test_command_line_entry_points(tmp_path, rig_file, repo_root, launcher):
    if launcher == 'console_script' and not SCRIPT.is_file():
        pytest.skip(f'{SCRIPT} is not installed (run scripts/bootstrap.sh)')
    command = [SCRIPT] if launcher == 'console_script' else \
        [sys.executable, '-m', 'sphstereo_ros.cli']
    helped = _run_script([*command, '--help'], repo_root, tmp_path)
    assert helped.returncode == 0 and 'rectify' in helped.stdout and 'usage' in helped.stdout
    _, params = rig_file
    paths = [_write(tmp_path / f'in{i}.png', pattern(1, np.uint8, phase=i)) for i in (0, 1)]
    done = _run_script([*command, *_rectify_args(params, *paths, tmp_path / 'out')],
                       repo_root, tmp_path)
    assert done.returncode == 0, done.stderr
    for name in ('erp0.png', 'erp1.png', 'valid.png'):
        assert (tmp_path / 'out' / name).is_file(), name
    failed = _run_script([*command, 'rectify', '--params', tmp_path / 'absent.yaml'],
                         repo_root, tmp_path)
    assert failed.returncode == 2
    assert failed.stderr.splitlines() == [
        f'{ERROR_PREFIX}params file {tmp_path / "absent.yaml"}: cannot read it '
        '(No such file or directory)']


def test_kalibr_import_that_cannot_write_blames_the_output_not_the_camchain(tmp_path, camchain,
                                                                             capsys):
    folder = tmp_path / 'a_folder'
    folder.mkdir()
    assert main(['rectify', '--kalibr', str(camchain), '--fov-deg', '195', '--write-params',
                 str(folder)]) == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith(f'{ERROR_PREFIX}{folder}: cannot write the params file'), line
    assert 'kalibr file' not in line


def test_print_transform_gives_the_rect_frame_in_cam0_s_frame(tmp_path, capsys):
    from sphstereo_ros.config import write_params
    from sphstereo_ros.geometry.rig import make_rig, rect_quaternion
    rig = make_rig(fisheye_size=64, erp_size=(32, 32), baseline_tilt_deg=5.0)
    params = write_params(rig, tmp_path / 'rig.yaml', extra={'frame_id': 'front_optical'})
    assert main(['rectify', '--params', str(params), '--print-transform']) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith('parent front_optical, child front_optical_rect: '
                               'translation 0 0 0, quaternion (x y z w) ')
    np.testing.assert_allclose([float(v) for v in lines[0].split()[-4:]],
                               rect_quaternion(rig), atol=1e-9)
    np.testing.assert_allclose([[float(v) for v in line.split()] for line in lines[2:5]],
                               rig.R_rect0, atol=1e-9)
    assert lines[5].startswith('ros2 run tf2_ros static_transform_publisher --x 0 ')
    assert lines[5].endswith('--frame-id front_optical --child-frame-id front_optical_rect')
    assert main(['rectify', '--params', str(params), '--print-transform', '--frame-id', 'a',
                 '--rect-frame-id', 'b']) == 0
    assert capsys.readouterr().out.splitlines()[-1].endswith('--frame-id a --child-frame-id b')
    assert main(['rectify', '--params', str(params), '--frame-id', 'a']) == 2
    assert 'go with --print-transform' in capsys.readouterr().err
