"""All or none holds for two writers at once: each has partial files of its own, and the
final set of files comes from one of them."""
import subprocess
import sys
import threading

import cv2
import numpy as np
import pytest

from sphstereo_ros import params
from sphstereo_ros.cli import common
from sphstereo_ros.synthetic.dataset import generate_dataset


def _outputs(value: int) -> dict:
    return {'disparity.npy': np.full((40, 50), value, np.float32),
            'range.npy': np.full((40, 50), -value, np.float32),
            'erp1.png': np.full((40, 50, 3), value, np.uint8)}


def _writer_of(folder) -> set:
    """The values the files in ``folder`` were written with (one value: one writer)."""
    seen = {int(np.load(folder / 'disparity.npy')[0, 0]), -int(np.load(folder / 'range.npy')[0, 0])}
    image = cv2.imread(str(folder / 'erp1.png'))
    seen |= set(np.unique(image).tolist())
    return seen


def test_a_writer_interrupted_between_writing_and_renaming_keeps_its_own_files(
        tmp_path, monkeypatch):
    """A writes its partial files, B writes and publishes all of its own, then A publishes:
    both succeed and the folder holds A's set, whole."""
    b_done, a_waiting = threading.Event(), threading.Event()
    publish = common._publish

    def slow_for_a(folder, written):
        if threading.current_thread().name == 'A':
            a_waiting.set()
            assert b_done.wait(10.0)
        publish(folder, written)

    monkeypatch.setattr(common, '_publish', slow_for_a)
    errors = []

    def write(value):
        try:
            common.write_outputs(tmp_path, _outputs(value))
        except BaseException as exc:  # noqa: BLE001 (reported below)
            errors.append(exc)

    a = threading.Thread(target=write, args=(1,), name='A')
    a.start()
    assert a_waiting.wait(10.0)
    write(2)  # B, in this thread, while A's partial files are written and not yet renamed
    assert _writer_of(tmp_path) == {2}
    b_done.set()
    a.join(10.0)
    assert not errors, errors
    assert _writer_of(tmp_path) == {1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ['disparity.npy', 'erp1.png',
                                                          'range.npy']


def test_two_text_writers_at_once_each_leave_a_whole_file(tmp_path):
    path, errors = tmp_path / 'eval.json', []

    def write(letter):
        try:
            for _ in range(20):
                params.replace_text(path, letter * 2_000_000)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(letter,)) for letter in 'ab']
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(60.0)
    assert not errors, errors
    text = path.read_text()
    assert text in ('a' * 2_000_000, 'b' * 2_000_000)
    assert [p.name for p in tmp_path.iterdir()] == ['eval.json']


@pytest.fixture(scope='module')
def two_frames(tmp_path_factory):
    folder = tmp_path_factory.mktemp('concurrent') / 'data'
    generate_dataset(folder, orientation='left_right', frames=2, seed=4, erp_size=(96, 96),
                     fisheye_size=160)
    return folder


def test_two_disparity_runs_into_one_folder_both_succeed_with_one_set(two_frames, tmp_path):
    out = tmp_path / 'out'
    runs = []
    for name in ('000000', '000001'):
        alone = tmp_path / f'alone_{name}'
        command = [sys.executable, '-m', 'sphstereo_ros.cli', 'disparity', '--params',
                   str(two_frames / 'rig.yaml'), '--cam0', str(two_frames / 'cam0' / f'{name}.png'),
                   '--cam1', str(two_frames / 'cam1' / f'{name}.png'), '--out']
        subprocess.run(command + [str(alone)], check=True, capture_output=True)
        runs.append((command, alone))
    for _ in range(3):
        started = [subprocess.Popen(command + [str(out)], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
                   for command, _ in runs]
        results = [(p.wait(120), p.stderr.read()) for p in started]
        assert all(code == 0 for code, _ in results), results
        matches = [all((out / f).read_bytes() == (alone / f).read_bytes() for f in
                       ('disparity.npy', 'range.npy', 'erp0.png', 'erp1.png', 'disparity.png'))
                   for _, alone in runs]
        assert matches.count(True) == 1, matches  # the whole set of exactly one run
        assert not list(out.glob('.*'))  # no partial file left behind
