"""``sphstereo calibrate``: a rig whose cam1 rotation is off is refined from a dataset
folder (ground truth not needed) or from image files; and its errors."""
import dataclasses
import shutil

import cv2
import numpy as np
import pytest
import yaml

from sphstereo_ros.calibration.rotation import rotation_error_deg, turn_cam1
from sphstereo_ros.cli import main
from sphstereo_ros.config import load_rig, write_params
from sphstereo_ros.params import load_params_file
from sphstereo_ros.synthetic.dataset import generate_dataset

TURN_DEG = (0.5, -0.7, 0.4)
ERROR_PREFIX = 'sphstereo calibrate: error: '





@pytest.fixture(scope='module')
def folders(tmp_path_factory):
    """(the true rig, a dataset folder whose rig.yaml has cam1 turned, without ground
    truth)."""
    root = tmp_path_factory.mktemp('calibrate')
    data = generate_dataset(root / 'data', frames=2, seed=5, erp_size=(192, 192),
                            fisheye_size=240, scene='room')
    truth = load_rig(data / 'rig.yaml')
    extra = {'flow': {'backend': 'dis'}, 'eacs': {'consistency_px': 3.0},
             'frame_id': 'front_optical'}
    write_params(turn_cam1(truth, TURN_DEG), data / 'rig.yaml', extra=extra)
    for folder in ('gt_disparity', 'gt_range', 'occluded', 'in_fov', 'sky'):
        shutil.rmtree(data / folder, ignore_errors=True)  # it must not need them
    return truth, data


def _one_error_line(capsys, *fragments):
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(ERROR_PREFIX), lines
    assert all(f in lines[0] for f in fragments), (fragments, lines[0])


def test_a_dataset_folder_without_ground_truth_is_refined(folders, tmp_path, capsys):
    truth, data = folders
    out = tmp_path / 'refined.yaml'
    assert main(['calibrate', '--dataset', str(data), '--write-params', str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("cam1's rotation corrected by (degrees about cam1's axes) x ")
    assert 'orthogonal residual' in printed[1] and printed[-1] == f'wrote {out}'
    before, after = (float(w) for w in
                     [printed[1].split(': ')[1].split(' px')[0],
                      printed[1].split('before, ')[1].split(' px')[0]])
    assert before > 0.5 and after < 0.25
    refined = load_rig(out)
    assert rotation_error_deg(refined, truth) < 0.05
    np.testing.assert_allclose(refined.cam1_centre, truth.cam1_centre, atol=1e-9)
    # the input's other keys are kept: a complete parameter file
    flat = load_params_file(out)
    assert flat['flow.backend'] == 'dis' and flat['eacs.consistency_px'] == 3.0
    assert flat['frame_id'] == 'front_optical'
    assert '/**' in yaml.safe_load(out.read_text())


def test_image_files_with_a_params_file(folders, tmp_path, capsys):
    truth, data = folders
    out = tmp_path / 'refined.yaml'
    cam0 = [str(data / 'cam0' / f'{i:06d}.png') for i in range(2)]
    cam1 = [str(data / 'cam1' / f'{i:06d}.png') for i in range(2)]
    assert main(['calibrate', '--params', str(data / 'rig.yaml'), '--cam0', *cam0,
                 '--cam1', *cam1, '--write-params', str(out)]) == 0
    assert rotation_error_deg(load_rig(out), truth) < 0.05


def test_bad_input(folders, tmp_path, capsys):
    truth, data = folders
    out = tmp_path / 'out.yaml'
    assert main(['calibrate', '--write-params', str(out)]) == 2
    _one_error_line(capsys, 'give --dataset DIR, or --params')
    cam0 = str(data / 'cam0' / '000000.png')
    assert main(['calibrate', '--params', str(data / 'rig.yaml'), '--cam0', cam0,
                 '--cam1', cam0, cam0, '--write-params', str(out)]) == 2
    _one_error_line(capsys, '--cam0 has 1 files, --cam1 2')
    assert main(['calibrate', '--dataset', str(tmp_path / 'none'), '--write-params',
                 str(out)]) == 2
    _one_error_line(capsys, 'not a folder')
    assert main(['calibrate', '--dataset', str(data), '--write-params',
                 str(tmp_path / 'no' / 'out.yaml')]) == 2
    _one_error_line(capsys, '--write-params', 'no folder')
    # too few valid pixels: a pair of unrelated noise images matches almost nowhere
    rng = np.random.default_rng(0)
    noise = []
    for cam in (0, 1):
        noise.append(tmp_path / f'noise{cam}.png')
        cv2.imwrite(str(noise[-1]), rng.integers(0, 255, (240, 240, 3), dtype=np.uint8))
    assert main(['calibrate', '--params', str(data / 'rig.yaml'), '--cam0', str(noise[0]),
                 '--cam1', str(noise[1]), '--write-params', str(out)]) == 2
    _one_error_line(capsys, 'cannot calibrate: ', 'valid matches away from the poles; at '
                    'least 2000 are needed')
    # no overlap: 120-degree lenses looking opposite ways share no ERP pixel
    narrow = dataclasses.replace(truth, cam0=dataclasses.replace(truth.cam0, fov_deg=120.0),
                                 cam1=dataclasses.replace(truth.cam1, fov_deg=120.0))
    away = tmp_path / 'away.yaml'
    write_params(turn_cam1(narrow, (0.0, 180.0, 0.0)), away)
    assert main(['calibrate', '--params', str(away), '--cam0', cam0, '--cam1', cam0,
                 '--write-params', str(out)]) == 2
    _one_error_line(capsys, 'no pixel of the ERP grid is seen by both cameras')
    assert not out.exists()


def _images(tmp_path, data, *kinds):
    """Image files: 'good' (the dataset's frame 0, per camera), 'black', 'same' (cam0's
    image as cam1's)."""
    paths = {0: [], 1: []}
    for index, kind in enumerate(kinds):
        for cam in (0, 1):
            if kind == 'black':
                path = tmp_path / f'black{index}_{cam}.png'
                cv2.imwrite(str(path), np.zeros((240, 240, 3), np.uint8))
            else:
                path = data / f"cam{0 if kind == 'same' else cam}" / '000000.png'
            paths[cam].append(str(path))
    return ['--cam0', *paths[0], '--cam1', *paths[1]]


def test_degenerate_pairs_are_left_out_or_refused(folders, tmp_path, capsys):
    """A black pair once gave '+0.0000 +- 0.0000' and a written file; with a good pair, its
    zero-flow matches collapsed the correction to 0; identical images gave +- 0.0000."""
    truth, data = folders
    out = tmp_path / 'out.yaml'
    base = ['calibrate', '--params', str(data / 'rig.yaml'), '--write-params', str(out)]
    assert main(base + _images(tmp_path, data, 'black')) == 2
    _one_error_line(capsys, 'cannot calibrate: every pair was left out: pair 1: ',
                    'cam0 blinded: 0.0% of what it sees has texture')
    assert main(base + _images(tmp_path, data, 'same')) == 2
    _one_error_line(capsys, 'cannot calibrate: ', 'cam0 and cam1 send the same image')
    assert not out.exists()
    assert main(base + _images(tmp_path, data, 'good', 'black')) == 0
    printed = capsys.readouterr().out
    assert 'of 1 pair(s)' in printed and 'pair 2 left out: ' in printed
    assert rotation_error_deg(load_rig(out), truth) < 0.05  # the good pair's correction


def test_a_backend_that_cannot_see_a_rotation_or_has_no_weights_is_refused(folders, tmp_path,
                                                                         capsys):
    """SGBM (no flow across the baseline) once printed '+0.0000 +- 0.0000' for a rig 0.86
    degrees off and exited 0; RAFT ran with random weights."""
    truth, data = folders
    out = tmp_path / 'out.yaml'
    base = ['calibrate', '--dataset', str(data), '--write-params', str(out)]
    assert main(base + ['--backend', 'sgbm']) == 2
    _one_error_line(capsys, "flow backend 'sgbm' measures no flow across the baseline")
    assert main(base + ['--backend', 'raft_small']) == 2
    _one_error_line(capsys, "flow.backend 'raft_small' needs weights", '--weights')
    assert main(base + ['--weights', str(tmp_path / 'w.pth')]) == 2
    _one_error_line(capsys, "--weights applies to the raft backends, not 'dis'")
    assert not out.exists()
