"""``sphstereo generate``: dataset folders from the command line, and its errors."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sphstereo_ros import config
from sphstereo_ros.cli import main
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.synthetic import benchmark
from sphstereo_ros.synthetic.dataset import generate_dataset
from sphstereo_ros.synthetic.reader import Dataset

SMALL = ['--erp', '96', '80', '--fisheye', '160']


def files_of(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob('*'))
            if p.is_file()}


def test_generate_writes_what_the_library_writes(tmp_path, capsys):
    argv = ['generate', '--out', str(tmp_path / 'cli'), '--orientation', 'top_bottom',
            '--frames', '2', '--seed', '4', '--baseline', '0.3', '--photometric', 'mild',
            '--misalignment-deg', '0.5', '0', '-1', '--scene', 'outdoor', *SMALL]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert 'wrote 2 frame(s)' in out and 'frame 2/2' in err
    assert '\r' not in err and 'frame 1/2' in err.splitlines()[0], 'a line per frame in a log'
    data = Dataset(tmp_path / 'cli')
    assert len(data) == 2 and data.rig.orientation == 'top_bottom'
    assert data.rig.baseline == pytest.approx(0.3)
    assert (data.rig.erp.width, data.rig.erp.height, data.rig.cam0.width) == (96, 80, 160)
    library = generate_dataset(tmp_path / 'lib', orientation='top_bottom', frames=2, seed=4,
                               baseline=0.3, photometric='mild', scene='outdoor',
                               misalignment_deg=(0.5, 0.0, -1.0), erp_size=(96, 80),
                               fisheye_size=160)
    assert files_of(tmp_path / 'cli') == files_of(library)
    assert main(argv[:2] + [str(tmp_path / 'other'), *argv[3:], '--seed', '5', '--quiet']) == 0
    assert capsys.readouterr().err == ''
    first, other = Dataset(tmp_path / 'cli').read_frame(0), Dataset(tmp_path / 'other').read_frame(0)
    assert not np.array_equal(first.image0, other.image0)


def test_generate_renders_the_rig_of_a_params_file(tmp_path):
    rig = make_rig(orientation='left_right', fisheye_size=128, erp_size=(64, 64),
                          baseline=0.4, fov_deg=200.0)
    config.write_params(rig, tmp_path / 'rig.yaml')
    assert main(['generate', '--params', str(tmp_path / 'rig.yaml'), '--out',
                 str(tmp_path / 'data'), '--frames', '1', '--quiet']) == 0
    data = Dataset(tmp_path / 'data')
    assert data.rig.baseline == pytest.approx(0.4) and data.rig.cam0.fov_deg == 200.0
    frame = data.read_frame(0)
    assert frame.image0.shape == (128, 128, 3) and frame.disparity.shape == (64, 64)


def test_benchmark_option_prints_the_cached_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(benchmark.BENCHMARKS, 'tiny', {
        'orientation': 'left_right', 'frames': 1, 'seed': 1, 'scene': 'room',
        'erp_size': (64, 64), 'fisheye_size': 96})
    assert main(['generate', '--benchmark', 'tiny', '--cache', str(tmp_path), '--quiet']) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / 'tiny')
    assert len(Dataset(tmp_path / 'tiny')) == 1


@pytest.mark.parametrize('extra, message', [
    (['--frames', '0'], 'frames: expected a positive integer'),
    (['--seed', '-3'], 'seed: expected a non-negative integer'),
    (['--baseline', '-0.2'], 'baseline: got -0.2, expected a positive number'),
    (['--fisheye', '0'], 'fisheye_size: got 0'),
    (['--supersampling', '0'], 'supersampling'),
    (['--params', 'missing.yaml'], 'missing.yaml'),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, extra, message):
    out = tmp_path / 'data'
    assert main(['generate', '--out', str(out), '--frames', '1', *SMALL, *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith('sphstereo generate: error:') and message in err
    assert err.count('\n') == 1
    assert not out.exists() or not any(out.iterdir())


def test_a_folder_with_files_is_never_overwritten(tmp_path, capsys):
    (tmp_path / 'keep.txt').write_text('precious')
    assert main(['generate', '--out', str(tmp_path), '--frames', '1', *SMALL]) == 2
    assert 'not empty' in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['keep.txt']
    assert main(['generate', '--frames', '1']) == 2
    assert '--out' in capsys.readouterr().err


def test_an_output_the_file_system_refuses_is_one_line(tmp_path, capsys):
    (tmp_path / 'afile').write_text('not a folder')
    assert main(['generate', '--out', str(tmp_path / 'afile' / 'ds'), '--frames', '1',
                 '--quiet', *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('sphstereo generate: error: ') and len(err.splitlines()) == 1, err
    assert 'afile' in err and 'Traceback' not in err


@pytest.mark.parametrize('signum, code, word', [(signal.SIGINT, 130, 'interrupted'),
                                                (signal.SIGTERM, 143, 'terminated')])
def test_a_signal_while_generating_leaves_nothing_and_says_so(tmp_path, signum, code, word):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    process = subprocess.Popen(
        [sys.executable, '-m', 'sphstereo_ros.cli', 'generate', '--out', str(tmp_path / 'ds'),
         '--frames', '50', '--erp', '256', '256', '--fisheye', '320'], env=env,
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob('.ds.*.partial/cam0/*.png')):  # a frame written
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.05)
    process.send_signal(signum)
    out, err = process.communicate(timeout=30)
    assert process.returncode == code, err
    assert err.strip().splitlines()[-1] == f'sphstereo generate: {word}', err
    assert 'Traceback' not in err
    assert list(tmp_path.iterdir()) == []  # neither the dataset nor its hidden staging


def test_a_full_disk_names_out_not_the_hidden_staging_folder(tmp_path, capsys,
                                                              monkeypatch):
    from sphstereo_ros.synthetic import dataset
    def onto_a_full_disk(path, data):  # /dev/full: every write fails with ENOSPC
        Path('/dev/full').write_bytes(data)
    monkeypatch.setattr(dataset, '_write_bytes', onto_a_full_disk)
    out = tmp_path / 'ds'
    assert main(['generate', '--out', str(out), '--frames', '1', '--quiet', *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f'sphstereo generate: error: {out}: No space left on device', err
    assert list(tmp_path.iterdir()) == []  # neither the dataset nor its staging


@pytest.mark.parametrize('target', ['empty_folder', 'nowhere'])
def test_a_symbolic_link_as_out_is_refused_before_rendering(tmp_path, capsys, target):
    (tmp_path / 'empty_folder').mkdir()
    link = tmp_path / 'link'
    link.symlink_to(tmp_path / target)  # to an empty folder, or dangling
    assert main(['generate', '--out', str(link), '--frames', '1', '--quiet', *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f'sphstereo generate: error: --out {link}: is a symbolic link; give the ' \
                  'folder it should be', err


def test_a_signal_a_library_turns_into_another_error_still_ends_as_the_signal(
        tmp_path, capsys, monkeypatch):
    """numpy's ``tofile`` hit by Ctrl-C mid-write raises a TypeError instead of the
    KeyboardInterrupt: the command still ends as interrupted (130, one line), and the
    staging folder is gone."""
    from sphstereo_ros.synthetic import dataset
    real = dataset.write_frame
    calls = []

    def interrupted_in_a_library(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                raise TypeError('expected str, bytes or os.PathLike object, '
                                'not BufferedWriter') from None
        return real(*args, **kwargs)
    monkeypatch.setattr(dataset, 'write_frame', interrupted_in_a_library)
    assert main(['generate', '--out', str(tmp_path / 'ds'), '--frames', '3', '--quiet',
                 *SMALL]) == 130
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == 'sphstereo generate: interrupted', err
    assert list(tmp_path.iterdir()) == [] and len(calls) == 2
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    # with no signal, the same error is a bug and stays one
    monkeypatch.setattr(dataset, 'write_frame', lambda *a, **k: (_ for _ in ()).throw(
        TypeError('a real bug')))
    with pytest.raises(TypeError, match='a real bug'):
        main(['generate', '--out', str(tmp_path / 'ds2'), '--frames', '1', '--quiet',
              *SMALL])
