"""reuse_freed_memory: image-sized buffers freed and allocated again stop page-faulting.

The setting is process-wide, so each case runs in a fresh interpreter. The workload is
a subscriber's: several 3 MB buffers alive at once (middleware copy, Python message,
what the callback makes of it), freed, and the same again for the next image, in the
main thread and in another thread (an executor thread allocates in an arena of its own).
Transparent huge pages are turned off in the child (a kernel set to ``always`` would
back the buffers with 2 MB pages and few faults), and no malloc tuning from the
environment reaches it.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    platform.system() != 'Linux' or platform.libc_ver()[0] != 'glibc',
    reason='mallopt thresholds are glibc malloc behaviour')

WORKLOAD = r'''
import ctypes, json, resource, sys, threading
ctypes.CDLL(None).prctl(41, 1, 0, 0, 0)  # PR_SET_THP_DISABLE
import numpy as np
from sphstereo_ros.ros.memory import reuse_freed_memory
applied = reuse_freed_memory() if sys.argv[1] == 'on' else None
image = np.ones(3 << 20, np.uint8)

def frames(n):
    for _ in range(n):
        held = [bytes(image) for _ in range(4)]
        del held

def faults():
    frames(3)  # warm up: the first buffers fault in either case
    before = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
    frames(20)
    return resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - before

result = {'main': faults()}
thread = threading.Thread(target=lambda: result.update(thread=faults()))
thread.start()
thread.join()
print(json.dumps({'applied': applied, **result}))
'''


def run(setting: str) -> dict:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith('MALLOC_') and k != 'GLIBC_TUNABLES'}
    done = subprocess.run([sys.executable, '-c', WORKLOAD, setting], capture_output=True,
                          text=True, check=True, timeout=120, env=env)
    return json.loads(done.stdout)


def test_reused_buffers_do_not_fault_again():
    default, reused = run('off'), run('on')
    assert reused['applied'] is True
    pages_per_buffer = (3 << 20) // 4096
    # glibc defaults: the 80 buffers of 20 frames are faulted in afresh (most pages of each).
    for where in ('main', 'thread'):
        assert default[where] > 40 * pages_per_buffer, (where, default)
        assert reused[where] < 0.02 * default[where], (where, default, reused)
