"""scripts/ros_env.sh: every run of the scripts gets a ROS domain of its own."""
import fcntl
import os
import shutil
import subprocess

import pytest

pytestmark = pytest.mark.skipif(shutil.which('flock') is None, reason='needs flock(1)')


def domain_of(repo_root, tmp_path, **env):
    script = (f'set -euo pipefail; root={repo_root}; venv={repo_root}/.venv; '
              f'source {repo_root}/scripts/ros_env.sh; echo "$ROS_DOMAIN_ID"')
    environ = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    done = subprocess.run(['bash', '-c', script], env={**environ, 'TMPDIR': str(tmp_path),
                                                       **env},
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    return int(done.stdout.strip())


def test_a_domain_another_run_holds_is_never_taken(repo_root, tmp_path):
    held = []
    try:
        for domain in range(1, 101):
            if domain != 77:
                handle = open(tmp_path / f'sphstereo_ros.domain.{domain}.lock', 'w')
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                held.append(handle)
        assert domain_of(repo_root, tmp_path) == 77
    finally:
        for handle in held:
            handle.close()
    assert 1 <= domain_of(repo_root, tmp_path) <= 100


def test_a_domain_set_by_the_user_is_kept(repo_root, tmp_path):
    assert domain_of(repo_root, tmp_path, ROS_DOMAIN_ID='142') == 142
