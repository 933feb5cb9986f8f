"""The live demo (scripts/demo.sh): backend choice, and one short real run."""
import os
import re
import subprocess
import sys

import cv2
import pytest

from sphstereo_ros.ros import demo


@pytest.fixture
def no_cache(monkeypatch):
    monkeypatch.setattr(demo, 'torch_cache_weights', lambda: None)


def test_raft_when_weights_and_a_gpu_are_at_hand_dis_otherwise(tmp_path, no_cache):
    weights = tmp_path / 'raft.pth'
    weights.write_bytes(b'checkpoint')
    given = demo.choose_backend('auto', str(weights), tmp_path / 'repo', cuda=True)
    assert given.name == 'raft_small' and f'flow.raft.checkpoint:={weights}' in given.overrides
    assert 'given with --weights' in given.reason and 'CUDA' in given.reason
    on_cpu = demo.choose_backend('auto', str(weights), tmp_path / 'repo', cuda=False)
    assert on_cpu.name == 'dis' and 'no CUDA device' in on_cpu.reason
    forced = demo.choose_backend('raft_small', str(weights), tmp_path / 'repo', cuda=False)
    assert forced.name == 'raft_small'
    (tmp_path / 'shared' / 'models').mkdir(parents=True)
    (tmp_path / 'shared' / 'models' / 'raft-small.pth').write_bytes(b'shared')
    shared = demo.choose_backend('auto', None, tmp_path / 'repo', cuda=True)
    assert shared.name == 'raft_small' and 'shared pretrained file' in shared.reason
    nothing = demo.choose_backend('auto', None, tmp_path / 'elsewhere' / 'repo', cuda=True)
    assert nothing.name == 'dis' and 'no RAFT weights at hand' in nothing.reason
    assert nothing.overrides == ('flow.backend:=dis',)
    assert demo.choose_backend('dis', str(weights), tmp_path / 'repo', cuda=True).name == 'dis'


def test_backend_choice_errors(tmp_path, no_cache):
    with pytest.raises(ValueError, match='--weights .*missing.pth: no such file'):
        demo.choose_backend('auto', str(tmp_path / 'missing.pth'), tmp_path)
    with pytest.raises(ValueError, match='raft_small: no weights at hand'):
        demo.choose_backend('raft_small', None, tmp_path / 'repo')


def test_a_short_demo_run_streams_scores_and_draws(repo_root, tmp_path):
    env = dict(os.environ)
    profile = str(repo_root / 'config' / 'fastdds_large_images.xml')
    env.update(FASTRTPS_DEFAULT_PROFILES_FILE=profile, FASTDDS_DEFAULT_PROFILES_FILE=profile,
               RMW_IMPLEMENTATION='rmw_fastrtps_cpp', ROS_LOG_DIR=str(tmp_path / 'log'))
    # a params file after the rig's: here the confidence threshold off, which shows in
    # the density (measured 91 % without it, 64 % with the default 0.3)
    dense = tmp_path / 'dense.yaml'
    dense.write_text('/**/disparity_node:\n  ros__parameters:\n'
                     '    eacs: {confidence_threshold: 0.0}\n')
    run = subprocess.run(
        [sys.executable, '-m', 'sphstereo_ros.ros.demo', '--backend', 'dis', '--duration', '3',
         '--rate', '5', '--orientation', 'top_bottom', '--out', str(tmp_path / 'out'),
         '--params', str(dense)],
        cwd=repo_root, env=env, capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'flow backend dis: asked for with --backend dis' in run.stdout
    lines = [line for line in run.stdout.splitlines() if line.startswith('t ')]
    assert len(lines) >= 2 and all('disparity out' in line and 'MAE' in line for line in lines)
    mae = float(re.search(r'\| MAE \(px\), mean over frames +\| ([0-9.]+) \|', run.stdout)[1])
    assert 0.0 < mae < 0.5  # measured 0.31 on this rig and scene without the threshold
    density = float(re.search(r'\| density \(%\), mean over frames +\| ([0-9.]+) \|',
                              run.stdout)[1])
    assert density > 80
    published = int(re.search(r'\| pairs published by sim_node +\| (\d+) \|', run.stdout)[1])
    received = re.search(r'\| images received by disparity_node, cam0 / cam1 +\| (\d+) / (\d+)',
                         run.stdout)
    assert 0 < int(received[1]) <= published and 0 < int(received[2]) <= published
    for node in ('sim_node', 'disparity_node'):
        assert re.search(rf'exit code of {node} +\| 0 \|', run.stdout)
    picture = cv2.imread(str(tmp_path / 'out' / 'demo_top_bottom.png'))
    assert picture is not None and picture.shape[1] == 2 * 384
    assert 'Traceback' not in run.stdout + run.stderr


def test_more_images_received_than_published_is_a_crosstalk_warning():
    from sphstereo_ros.ros.demo import crosstalk_warning
    assert crosstalk_warning('205', {'cam0': '205', 'cam1': '203'}, '7') is None
    assert crosstalk_warning('?', {'cam0': '300', 'cam1': '300'}, '7') is None
    # a Ctrl-C between sim_node's two publishes: cam0's image of an uncounted pair
    assert crosstalk_warning('205', {'cam0': '206', 'cam1': '205'}, '7') is None
    warning = crosstalk_warning('205', {'cam0': '207', 'cam1': '205'}, '7')
    assert 'cam0: 2 more' in warning and 'cam1' not in warning
    assert 'ROS_DOMAIN_ID 7' in warning


def test_a_missing_params_file_is_one_error_line(repo_root, tmp_path):
    run = subprocess.run([sys.executable, '-m', 'sphstereo_ros.ros.demo', '--params',
                          str(tmp_path / 'none.yaml'), '--out', str(tmp_path / 'out')],
                         cwd=repo_root, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1] == \
        f'demo: error: --params {tmp_path / "none.yaml"}: no such file'
