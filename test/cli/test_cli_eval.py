"""``sphstereo eval``: a generated two-frame dataset end to end, JSON keys, progress, errors."""
import json
import shutil
import sys

import cv2
import numpy as np
import pytest

from sphstereo_ros.cli import main
from sphstereo_ros.config import pipeline_config, rig_to_params
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.params import flatten
from sphstereo_ros.synthetic.dataset import generate_dataset
from sphstereo_ros.synthetic.reader import Dataset
from test_cli_disparity import fixed_partial_names

ERROR_PREFIX = 'sphstereo eval: error: '
JSON_KEYS = ('MAE', 'MSE', 'RMSE', 'D1_all', 'px1', 'px3', 'px5', 'density', 'fps')


@pytest.fixture(scope='module', params=['left_right', 'top_bottom'])
def dataset(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp('eval') / request.param
    return generate_dataset(folder, orientation=request.param, frames=2, seed=5,
                            erp_size=(96, 96), fisheye_size=160, photometric='mild')


def _one_error_line(capsys, *fragments):
    """stderr holds exactly one line: the error, with every fragment."""
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(ERROR_PREFIX), lines
    assert all(fragment in lines[0] for fragment in fragments), (fragments, lines[0])


def test_eval_writes_the_table_and_json_of_every_frame(dataset, tmp_path, capsys):
    out = tmp_path / 'eval.json'
    assert main(['eval', '--dataset', str(dataset), '--json', str(out)]) == 0
    stdout, stderr = capsys.readouterr()
    assert stderr == '', 'no progress bar when stderr is not a terminal'
    lines = stdout.splitlines()
    assert lines[0].startswith(f'dataset {dataset}, backend dis')
    assert [line.split()[0] for line in lines[2:5]] == ['000000', '000001', 'mean']
    assert lines[-1].startswith('fps ')
    summary = json.loads(out.read_text())
    assert summary['backend'] == 'dis' and len(summary['frames']) == 2
    mean = summary['mean']
    assert set(JSON_KEYS) <= set(mean)
    assert all(np.isfinite(mean[key]) for key in JSON_KEYS)
    assert mean['RMSE'] == pytest.approx(np.sqrt(mean['MSE']))
    assert 0 < mean['density'] <= 100 and mean['fps'] > 0
    assert mean['px1'] >= mean['px3'] >= mean['px5'] and mean['px3'] >= mean['D1_all']


def test_eval_figures_are_those_of_the_pipeline_against_the_ground_truth(dataset, tmp_path):
    """Recomputed here from the pipeline result and the stored ground truth, by hand."""
    out = tmp_path / 'eval.json'
    assert main(['eval', '--dataset', str(dataset), '--json', str(out), '--quiet']) == 0
    frames = json.loads(out.read_text())['frames']
    data = Dataset(dataset)
    pipeline = StereoPipeline.from_config(pipeline_config(flatten(rig_to_params(data.rig))))
    for index, figures in enumerate(frames):
        frame = data.read_frame(index)
        estimate = pipeline(frame.image0, frame.image1).disparity
        truth = np.isfinite(frame.disparity) & ~frame.sky
        both = truth & np.isfinite(estimate)
        error = np.abs(estimate[both] - frame.disparity[both])
        assert figures['MAE'] == pytest.approx(error.mean(), rel=1e-5)
        assert figures['px1'] == pytest.approx(100 * np.mean(error > 1), rel=1e-5)
        assert figures['density'] == pytest.approx(100 * both.sum() / truth.sum(), rel=1e-5)
        d1 = (error > 3) & (error > 0.05 * np.abs(frame.disparity[both]))
        assert figures['D1_all'] == pytest.approx(100 * d1.mean(), rel=1e-5, abs=1e-9)


def test_progress_bar_on_a_terminal_or_when_asked(dataset, capsys, monkeypatch):
    assert main(['eval', '--dataset', str(dataset), '--progress', '--frames', '1']) == 0
    err = capsys.readouterr().err
    assert '[' in err and '] 1/1' in err and 'MAE' in err and err.endswith('\n')
    monkeypatch.setattr(sys.stderr, 'isatty', lambda: True)
    assert main(['eval', '--dataset', str(dataset)]) == 0
    err = capsys.readouterr().err
    assert '] 1/2' in err and '] 2/2' in err
    assert main(['eval', '--dataset', str(dataset), '--quiet']) == 0
    assert capsys.readouterr().err == ''


def test_missing_dataset_folder(tmp_path, capsys):
    assert main(['eval', '--dataset', str(tmp_path / 'none')]) == 2
    _one_error_line(capsys, f'--dataset path: {tmp_path / "none"} is not a directory')


@pytest.mark.parametrize('remove, fragment', [
    ('rig.yaml', 'missing rig.yaml'),
    ('gt_disparity', 'missing folder gt_disparity/'),
    ('cam1/000001.png', '1 of the frames in cam0/ have no file here, e.g. 000001.png'),
    ('gt_range/000000.npy', '1 of the frames in cam0/ have no file here, e.g. 000000.npy'),
])
def test_dataset_folder_missing_pieces(dataset, tmp_path, capsys, remove, fragment):
    copy = shutil.copytree(dataset, tmp_path / 'copy')
    target = copy / remove
    shutil.rmtree(target) if target.is_dir() else target.unlink()
    assert main(['eval', '--dataset', str(copy)]) == 2
    _one_error_line(capsys, '--dataset', fragment)


def test_unreadable_image_and_image_of_the_wrong_size(dataset, tmp_path, capsys):
    copy = shutil.copytree(dataset, tmp_path / 'copy')
    (copy / 'cam0' / '000000.png').write_bytes(b'not a png')
    assert main(['eval', '--dataset', str(copy)]) == 2
    _one_error_line(capsys, str(copy / 'cam0' / '000000.png'), 'colour PNG, got None')
    cv2.imwrite(str(copy / 'cam0' / '000000.png'), np.zeros((100, 120, 3), np.uint8))
    assert main(['eval', '--dataset', str(copy)]) == 2
    _one_error_line(capsys, 'expected a (160, 160, 3) colour PNG, got (100, 120, 3)')


def test_bad_options(dataset, tmp_path, capsys, monkeypatch):
    assert main(['eval', '--dataset', str(dataset), '--frames', '0']) == 2
    _one_error_line(capsys, '--frames: expected a positive number of frames, got 0')
    assert main(['eval', '--dataset', str(dataset), '--backend', 'sgbm', '--weights',
                 'x.pth']) == 2
    _one_error_line(capsys, "--weights applies to the raft backends, not 'sgbm'")
    assert main(['eval', '--dataset', str(dataset), '--quiet', '--json',
                 str(tmp_path / 'no' / 'such' / 'dir.json')]) == 2
    _one_error_line(capsys, f'--json {tmp_path / "no" / "such" / "dir.json"}: cannot write it')
    earlier = tmp_path / 'earlier.json'
    earlier.write_text('{"an": "earlier result"}')
    fixed_partial_names(monkeypatch)
    (tmp_path / '.earlier.partial.json').mkdir()  # the new one cannot be written
    assert main(['eval', '--dataset', str(dataset), '--quiet', '--json', str(earlier)]) == 2
    _one_error_line(capsys, f'--json {earlier}: cannot write it')
    assert earlier.read_text() == '{"an": "earlier result"}'  # not truncated


def test_non_occluded_means_are_pooled_over_the_pixels_of_all_frames(dataset, tmp_path):
    out = tmp_path / 'eval.json'
    assert main(['eval', '--dataset', str(dataset), '--json', str(out), '--quiet']) == 0
    summary = json.loads(out.read_text())
    data = Dataset(dataset)
    pipeline = StereoPipeline.from_config(pipeline_config(flatten(rig_to_params(data.rig))))
    errors, scored, truth = [], 0, 0
    for index in range(len(data)):
        frame = data.read_frame(index)
        estimate = pipeline(frame.image0, frame.image1).disparity
        noc = np.isfinite(frame.disparity) & ~frame.sky & ~frame.occluded
        both = noc & np.isfinite(estimate)
        errors.append(np.abs(estimate[both] - frame.disparity[both]))
        scored, truth = scored + both.sum(), truth + noc.sum()
    error = np.concatenate(errors)
    mean = summary['mean']
    assert mean['MAE_noc'] == pytest.approx(error.mean(), rel=1e-5)
    assert mean['density_noc'] == pytest.approx(100 * scored / truth, rel=1e-5)
    assert (mean['count_noc'], mean['gt_count_noc']) == (scored, truth)


def test_the_rig_of_a_settings_file_never_replaces_the_datasets(dataset, tmp_path):
    """Only flow and EACS settings come from --params: a rig key in the file (here a
    reference direction, which would turn the rectification) is left out."""
    settings = tmp_path / 'settings.yaml'
    settings.write_text('disparity_node:\n  ros__parameters:\n'
                        '    rig: {reference_direction: [0.0, -0.5, 1.0]}\n'
                        '    erp: {width: 64, height: 64}\n'
                        '    eacs: {consistency_px: 2.0}\n')
    plain, with_file = tmp_path / 'plain.json', tmp_path / 'file.json'
    two_px = tmp_path / 'two_px.yaml'
    two_px.write_text('disparity_node:\n  ros__parameters:\n    eacs: {consistency_px: 2.0}\n')
    assert main(['eval', '--dataset', str(dataset), '--json', str(plain), '--quiet',
                 '--params', str(two_px)]) == 0
    assert main(['eval', '--dataset', str(dataset), '--json', str(with_file), '--quiet',
                 '--params', str(settings)]) == 0
    assert json.loads(with_file.read_text())['frames'] == json.loads(plain.read_text())['frames']
    # and the settings do apply: the 2 px check differs from the default 3 px one
    default = tmp_path / 'default.json'
    assert main(['eval', '--dataset', str(dataset), '--json', str(default), '--quiet']) == 0
    assert json.loads(default.read_text())['mean']['density'] != \
        json.loads(plain.read_text())['mean']['density']


def test_json_has_no_nan(dataset, tmp_path):
    """A figure with nothing scored is null, so strict JSON readers take the file."""
    settings = tmp_path / 'far.yaml'  # every pixel rejected: nothing is scored
    settings.write_text('disparity_node:\n  ros__parameters:\n'
                        '    eacs: {negative_tolerance_px: 0.0, consistency_px: 0.0}\n'
                        '    depth: {min_range_m: 1.0e+4}\n')
    out = tmp_path / 'eval.json'
    assert main(['eval', '--dataset', str(dataset), '--json', str(out), '--quiet',
                 '--params', str(settings)]) == 0
    text = out.read_text()
    assert 'NaN' not in text and json.loads(text)['mean']['MAE'] is None
    json.loads(text, parse_constant=lambda name: pytest.fail(f'{name} in the JSON'))


def test_an_error_after_the_progress_line_starts_a_line_of_its_own(dataset, tmp_path, capsys):
    broken = tmp_path / 'broken'
    shutil.copytree(dataset, broken)
    (broken / 'gt_disparity' / '000001.npy').write_bytes(b'')  # the second frame is bad
    assert main(['eval', '--dataset', str(broken), '--progress']) == 2
    lines = capsys.readouterr().err.rstrip('\n').split('\n')  # '\r' is not a line end here
    assert len(lines) == 2 and lines[0].startswith('\r[') and '1/' in lines[0], lines
    assert lines[-1].startswith('sphstereo eval: error: --dataset ') and 'not a readable' in lines[-1]


def test_a_library_warning_during_a_command_is_one_line_once(dataset, capsys, monkeypatch):
    import torch

    from sphstereo_ros.cli import evaluate

    def run_with_warnings(args):
        for _ in range(3):  # torch's own UserWarning, three times
            torch.tensor(torch.zeros(2))
        return 0
    monkeypatch.setattr(evaluate, 'run', run_with_warnings)
    assert main(['eval', '--dataset', str(dataset)]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert lines == ['sphstereo eval: warning: To copy construct from a tensor, it is '
                     'recommended to use sourceTensor.detach().clone() or '
                     'sourceTensor.detach().clone().requires_grad_(True), rather than '
                     'torch.tensor(sourceTensor).'], lines


def test_json_has_the_rejections_the_range_bands_and_the_sparsification(dataset, tmp_path):
    out = tmp_path / 'eval.json'
    assert main(['eval', '--dataset', str(dataset), '--json', str(out), '--quiet']) == 0
    summary = json.loads(out.read_text())
    mean, frames = summary['mean'], summary['frames']
    assert set(mean['rejected']) == {'occluded', 'ambiguous', 'disagrees', 'speckles',
                                     'low_confidence'}
    assert all(set(f['rejected']) == set(mean['rejected']) for f in frames)
    # pooled: the per-frame counts over the pooled count of scored pixels
    total = sum(f['rejected']['occluded'] for f in frames)
    assert mean['rejected']['occluded'] == pytest.approx(100.0 * total / mean['gt_count'])
    bands = mean['bands']
    assert list(bands) == ['under_2B', '2B_to_4B', 'over_4B']
    assert sum(b['scored'] for b in bands.values()) == mean['gt_count']
    for name, band in bands.items():
        counted = [f['bands'][name] for f in frames]
        assert band['scored'] == sum(c['scored'] for c in counted)
        if band['scored']:
            assert band['density'] == pytest.approx(
                100.0 * sum(c['valid'] for c in counted) / band['scored'])
            assert 0 <= band['wrong_valid'] <= band['density']
    curve = mean['sparsification']
    assert curve['by_confidence'][0] == pytest.approx(mean['MAE'], rel=1e-6)
    assert curve['oracle'][0] == pytest.approx(mean['MAE'], rel=1e-6)
    assert all(a >= b - 1e-9 for a, b in zip(curve['by_confidence'], curve['oracle']))
    assert curve['ause'] > 0


def test_wrong_valid_needs_both_3_px_and_5_percent_in_range():
    from types import SimpleNamespace
    from sphstereo_ros.cli.evaluate import wrong_valid
    truth = SimpleNamespace(disparity=np.array([[10.0, 10.0, 10.0, 1.0, 10.0]]),
                            range=np.array([[1.0, 1.0, 1.0, 10.0, 1.0]]))
    # 4 px off and 20 % in range; 4 px off but 4 % in range; 2 px off and 20 %;
    # 0.2 px off and 20 % (far: a fraction of a pixel); invalid
    result = SimpleNamespace(disparity=np.array([[14.0, 14.0, 12.0, 1.2, np.nan]]),
                             range_m=np.array([[0.8, 0.96, 0.8, 8.0, np.nan]]))
    assert wrong_valid(result, truth).tolist() == [[True, False, False, False, False]]
