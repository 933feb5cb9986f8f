"""``sphstereo bench``: rows, stages, baseline comparison, JSON and argument errors (tiny sizes).

Only the structure is checked: figures are machine-dependent and live in
docs/benchmarks.md.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from sphstereo_ros.benchmarking import timing as bench
from sphstereo_ros.cli import main
from sphstereo_ros.geometry.rig import make_rig

TINY = ['bench', '--erp', '64', '--fisheye', '96', '--warmup', '0', '--runs', '2',
        '--iterations', '1', '--images', 'random']


def test_rows_for_cpu_backends_and_raft_with_baseline(tmp_path, capsys):
    out = tmp_path / 'bench.json'
    code = main(TINY + ['--backend', 'dis', 'raft_small', '--device', 'cpu', '--baseline',
                        '--variant', 'device', '--variant', 'lean:corr=lowmem,iterations=2',
                        '--json', str(out)])
    assert code == 0
    report = json.loads(out.read_text())
    rows = {(r['backend'], r['variant']): r for r in report['rows']}
    assert set(rows) == {('dis', 'pipeline'), ('raft_small', 'baseline'),
                         ('raft_small', 'device'), ('raft_small', 'lean')}
    for row in rows.values():
        assert 'error' not in row and row['runs'] == 2 and row['erp'] == 64
        stages = row['stages']
        assert {'to_numpy', 'rectify', 'flow', 'eacs', 'message', 'total'} <= set(stages)
        assert stages['total']['p95_ms'] >= stages['total']['median_ms'] > 0
        assert row['fps'] == pytest.approx(1e3 / stages['total']['median_ms'])
        assert row['host_peak_mb'] > 0 and row['device_peak_mb'] is None
    assert rows[('raft_small', 'baseline')]['iterations'] == 20
    assert rows[('raft_small', 'lean')]['corr'] == 'lowmem'
    assert rows[('raft_small', 'lean')]['iterations'] == 2
    assert 'random weights (timing only)' in rows[('raft_small', 'device')]['notes']
    assert rows[('raft_small', 'device')]['speedup_vs_baseline'] > 0
    assert rows[('raft_small', 'device')]['accuracy'] is None  # random weights
    assert report['machine']['cores'] >= 1 and report['date']
    text = capsys.readouterr().out
    assert '| ERP | backend | device | variant | total ms (p95) | fps |' in text
    assert 'speed-up vs baseline' in text


def test_synthetic_frames_carry_ground_truth_and_accuracy(tmp_path):
    out = tmp_path / 'bench.json'
    assert main(['bench', '--erp', '48', '--fisheye', '96', '--warmup', '0', '--runs', '1',
                 '--frames', '2', '--backend', 'dis', '--json', str(out)]) == 0
    row = json.loads(out.read_text())['rows'][0]
    assert row['frames'] == 2 and 0 <= row['accuracy']['MAE'] < 5
    assert 0 < row['accuracy']['density'] <= 100


def test_frames_helpers():
    rig = make_rig(fisheye_size=64, erp_size=(32, 32))
    frame = bench.random_frames(rig, 1)[0]
    assert frame.image0.shape == (64, 64, 3) and frame.gt_disparity is None
    np.testing.assert_array_equal(frame.image1[:, :-4], frame.image0[:, 4:])
    stats = bench.summarise([{'flow': 0.001, 'total': 0.002}, {'flow': 0.003, 'total': 0.004}])
    assert list(stats) == ['flow', 'total'] and stats['flow']['median_ms'] == pytest.approx(2.0)
    assert bench.agreement_mae([np.array([1.0, np.nan])], [np.array([1.5, 2.0])]) == 0.5


@pytest.mark.parametrize('args, message', [
    (['--runs', '0'], '--runs must be >= 1'),
    (['--variant', 'x:speed=1'], "KEY one of"),
    (['--variant', 'x'], "expected 'device', 'pipeline' or NAME:KEY=VALUE"),
    (['--variant', 'x:iterations=abc'], "'iterations=abc': 'abc' is not a valid value of iterations"),
    (['--backend', 'raft_small', '--device', 'cuda'], 'not present on this machine'),
    (['--erp', '8'], 'sizes must be >= 16'),
])
def test_bad_arguments_exit_2_with_a_reason(args, message, capsys):
    import torch

    if 'cuda' in args and torch.cuda.is_available():
        pytest.skip('this machine has CUDA')
    assert main(TINY + args) == 2
    assert message in capsys.readouterr().err


def test_a_failing_case_is_reported_and_the_run_goes_on(tmp_path, capsys):
    out = tmp_path / 'bench.json'
    code = main(TINY + ['--backend', 'raft_small', 'dis', '--device', 'cpu',
                        '--variant', 'bad:cuda_graphs=on', '--json', str(out)])
    assert code == 1
    rows = json.loads(out.read_text())['rows']
    assert 'cuda_graphs needs a CUDA device' in rows[0]['error']
    assert rows[1]['backend'] == 'dis' and 'error' not in rows[1]
    assert 'failed cases:' in capsys.readouterr().out


def test_the_command_line_loads_without_torch():
    # bench builds RAFT paths lazily: `sphstereo --help` and the CPU backends never pay
    # for importing torch.
    code = 'import sys, sphstereo_ros.cli; print("torch" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'False'


@pytest.mark.parametrize('where', ['no_folder', 'a_folder'])
def test_a_json_path_that_cannot_be_written_is_refused_before_the_benchmark(tmp_path, capsys,
                                                                            where):
    path = tmp_path / 'missing' / 'bench.json' if where == 'no_folder' else tmp_path
    assert main(TINY + ['--backend', 'dis', '--json', str(path)]) == 2
    out, err = capsys.readouterr()
    why = f'no folder {tmp_path / "missing"}' if where == 'no_folder' else \
        'a folder is in its place'
    assert err.splitlines() == [f'sphstereo bench: error: --json {path}: cannot write it '
                                f'({why})'], err
    assert out == ''  # no row was timed: the table and each row's progress line are absent
