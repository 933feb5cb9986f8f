"""The edges of a node's and the command line's life: a signal while modules are still
being imported, and a params file that is not a regular file."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_node_process import console_script, dds_env
from test_node_support import small_rig, write_small_params


def _lines(text: str) -> list:
    return [line for line in text.splitlines() if line.strip()]


def wait_for_own_code(process, timeout_s=30.0):
    """Until the package's first lines run in ``process``: they catch SIGTERM, which
    Python itself leaves alone (SigCgt in /proc/PID/status). Before that the interpreter
    starts and imports ``site`` (with the environment's .pth files: 10-80 ms here),
    where no program can yet choose what a signal does."""
    deadline = time.monotonic() + timeout_s
    bit = 1 << (signal.SIGTERM - 1)
    while time.monotonic() < deadline and process.poll() is None:
        try:
            for line in Path(f'/proc/{process.pid}/status').read_text().splitlines():
                if line.startswith('SigCgt:') and int(line.split()[1], 16) & bit:
                    return
        except OSError:
            pass
        time.sleep(0.001)
    raise AssertionError('the process never reached its own code')


@pytest.mark.parametrize('delay_s', [0.0, 0.2])
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_node_imports_ends_it_quietly(tmp_path, delay_s, signum):
    path = write_small_params(tmp_path / 'params.yaml', small_rig())
    process = subprocess.Popen([str(console_script('disparity_node')), '--ros-args',
                                '--params-file', str(path)], env=dds_env(), text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               stdin=subprocess.DEVNULL)
    wait_for_own_code(process)
    time.sleep(delay_s)  # the modules (numpy, OpenCV, rclpy ...) take most of a second
    process.send_signal(signum)
    out, err = process.communicate(timeout=30)
    assert process.returncode == 0, (process.returncode, err)
    assert 'Traceback' not in out + err and 'KeyboardInterrupt' not in out + err, err


@pytest.mark.parametrize('delay_s', [0.0, 0.2])
@pytest.mark.parametrize('signum, code, word', [(signal.SIGINT, 130, 'interrupted'),
                                                (signal.SIGTERM, 143, 'terminated')])
def test_a_signal_while_the_cli_imports_gives_its_one_line(tmp_path, delay_s, signum, code,
                                                           word):
    process = subprocess.Popen([str(console_script('sphstereo')), 'generate', '--out',
                                str(tmp_path / 'data'), '--frames', '1000', '--erp', '64',
                                '64', '--fisheye', '80', '--quiet'], text=True, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    wait_for_own_code(process)
    # the modules (numpy, OpenCV ...) take most of a second on a loaded machine, less on an
    # idle one: 1000 frames keep the job alive past the signal wherever it lands
    time.sleep(delay_s)
    process.send_signal(signum)
    out, err = process.communicate(timeout=30)
    lines = _lines(err)
    assert process.returncode == code, (process.returncode, err)
    assert lines == [f'sphstereo: {word}'] or lines == [f'sphstereo generate: {word}'], lines
    assert not (tmp_path / 'data').exists()


def test_the_cli_console_script_ends_with_main_s_code(tmp_path):
    done = subprocess.run([str(console_script('sphstereo')), 'rectify'], text=True,
                          capture_output=True, timeout=60, stdin=subprocess.DEVNULL)
    assert done.returncode == 2 and _lines(done.stderr) == [
        'sphstereo rectify: error: give --params YAML (or --kalibr camchain.yaml '
        '--write-params OUT.yaml)'], done.stderr


@pytest.fixture()
def fifo(tmp_path):
    path = tmp_path / 'params.yaml'
    os.mkfifo(path)
    return path


def test_a_fifo_as_params_file_is_refused_by_node_and_cli(fifo, tmp_path):
    done = subprocess.run([str(console_script('disparity_node')), '--ros-args',
                           '--params-file', str(fifo)], env=dds_env(), text=True,
                          capture_output=True, timeout=30, stdin=subprocess.DEVNULL)
    lines = _lines(done.stdout + done.stderr)
    assert done.returncode == 2 and len(lines) == 1, (done.returncode, lines)
    assert f'params file {fifo}: a FIFO; expected a regular YAML file' in lines[0]
    done = subprocess.run([sys.executable, '-m', 'sphstereo_ros.cli', 'rectify', '--params',
                           str(fifo)], text=True, capture_output=True, timeout=30,
                          stdin=subprocess.DEVNULL, cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 2 and _lines(done.stderr) == [
        f'sphstereo rectify: error: params file {fifo}: a FIFO; expected a regular YAML '
        'file'], done.stderr


@pytest.mark.parametrize('case', ['nul', 'missing', 'folder'])
def test_a_params_file_ros_cannot_parse_is_one_line_naming_it(tmp_path, case):
    path = tmp_path / 'params.yaml'
    if case == 'nul':
        path.write_bytes(b'disparity_node:\n  ros__parameters:\n    rig: {baseline: 0.2\x00}\n')
    elif case == 'folder':
        path.mkdir()
    why = {'nul': 'not valid YAML: unacceptable character #x0000: special characters are '
                  'not allowed in "<unicode string>", position 58',
           'missing': 'cannot read it (No such file or directory)',
           'folder': 'a folder; expected a regular YAML file'}[case]
    done = subprocess.run([str(console_script('disparity_node')), '--ros-args',
                           '--params-file', str(path)], env=dds_env(), text=True,
                          capture_output=True, timeout=30, stdin=subprocess.DEVNULL)
    lines = _lines(done.stdout + done.stderr)
    assert done.returncode == 2 and len(lines) == 1, (done.returncode, lines)
    assert lines[0].endswith(f'[disparity_node]: cannot start: params file {path}: {why}'), \
        lines


@pytest.mark.parametrize('signum, code, word', [(signal.SIGINT, 130, 'interrupted'),
                                                (signal.SIGTERM, 143, 'terminated')])
def test_a_signal_as_the_cli_finishes_is_its_line_or_nothing(tmp_path, signum, code, word):
    """Sent the moment the last output is in place: the command has either ended (0) or
    ends with its one line and 130 / 143; the interpreter's tear-down of torch and OpenCV
    afterwards is skipped, so that no signal kills it without a word."""
    from sphstereo_ros.synthetic.dataset import generate_dataset
    data = generate_dataset(tmp_path / 'data', frames=1, seed=2, erp_size=(64, 64),
                            fisheye_size=96)
    out = tmp_path / 'out'
    process = subprocess.Popen(
        [str(console_script('sphstereo')), 'disparity', '--params', str(data / 'rig.yaml'),
         '--cam0', str(data / 'cam0' / '000000.png'), '--cam1',
         str(data / 'cam1' / '000000.png'), '--out', str(out)],
        text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not (out / 'range.npy').exists() and process.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.002)
    process.send_signal(signum)
    _, err = process.communicate(timeout=30)
    assert process.returncode in (0, code), (process.returncode, err)
    if process.returncode == code:
        assert _lines(err)[-1] in (f'sphstereo: {word}', f'sphstereo disparity: {word}'), err
    assert 'Traceback' not in err
    assert sorted(p.name for p in out.iterdir()) == [
        'confidence.npy', 'confidence.png', 'disparity.npy', 'disparity.png', 'erp0.png',
        'erp1.png', 'range.npy']


@pytest.mark.parametrize('entry', ['sphstereo_ros.cli', 'sphstereo_ros.ros.entry'])
def test_the_console_entries_import_nothing_heavy_before_their_handlers(entry):
    """What the console scripts import before their signal handlers are set: nothing that
    takes long (numpy, OpenCV, torch, rclpy), so that a signal in the import phase finds
    the handlers in place."""
    code = (f'import sys, {entry}; heavy = [m for m in ("numpy", "cv2", "torch", "rclpy") '
            'if m in sys.modules]; print(heavy)')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60, cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0 and done.stdout.strip() == '[]', (done.stdout, done.stderr)


def test_a_signal_an_import_turns_into_an_import_error_still_ends_quietly(monkeypatch):
    """rclpy's C extension, hit by SIGTERM while it loads, raises an ImportError instead of
    the handler's SystemExit: the console script still ends quietly with 0; an
    ImportError with no signal stays an error."""
    import signal as signals
    from sphstereo_ros.ros import entry
    monkeypatch.setattr(entry, '_SIGNALLED', [])

    def load_hit_by_a_signal():
        try:
            signals.raise_signal(signals.SIGTERM)
        except SystemExit:
            raise ImportError('the C extension failed to be imported') from None
    handlers = {s: signals.getsignal(s) for s in (signals.SIGINT, signals.SIGTERM)}
    try:
        with pytest.raises(SystemExit) as ended:
            entry._run(load_hit_by_a_signal)
    finally:  # the process would end here; this one goes on with its own handlers
        for number, handler in handlers.items():
            signals.signal(number, handler)
    assert ended.value.code == 0
    monkeypatch.setattr(entry, '_SIGNALLED', [])

    def broken_install():
        raise ImportError('no rclpy')
    try:
        with pytest.raises(ImportError, match='no rclpy'):
            entry._run(broken_install)
    finally:
        for number, handler in handlers.items():
            signals.signal(number, handler)
