"""Shared pytest set-up: CUDA skips, thread limits and paths of the checkout.

The test folders mirror the package (``test/geometry`` for ``sphstereo_ros/geometry``
and so on). Each folder is put on ``sys.path`` here, so that a test module can import
the helpers of another by module name (``from test_node_support import Harness``)
whichever folders a run collects.
"""
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
for _folder in sorted(p for p in (REPO_ROOT / 'test').iterdir() if p.is_dir()
                      and not p.name.startswith(('.', '_'))):
    if str(_folder) not in sys.path:
        sys.path.append(str(_folder))
# shared/ lies beside the checkout, never inside it (weights are not versioned).
RAFT_SMALL_WEIGHTS = REPO_ROOT.parent / 'shared' / 'models' / 'raft-small.pth'
TORCH_THREADS = 2


def pytest_collection_modifyitems(config, items):
    """Skip tests marked ``cuda`` when no CUDA device is usable.

    torch is imported only when at least one such test was collected, so a run
    of e.g. the packaging tests alone does not pay for it.
    """
    cuda_items = [item for item in items if item.get_closest_marker('cuda')]
    if not cuda_items:
        return
    import torch

    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason='needs a CUDA device; torch.cuda.is_available() is False')
    for item in cuda_items:
        item.add_marker(skip)


@pytest.fixture(scope='session', autouse=True)
def _few_torch_threads():
    """Run the session with a small, fixed number of torch CPU threads.

    The suite must behave the same on a 2-core CI machine as on a workstation;
    a fixed intra-op thread count keeps timings and float summation order stable.
    """
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(TORCH_THREADS)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope='session')
def repo_root():
    """Path of the checkout's root folder (where package.xml lies)."""
    return REPO_ROOT


@pytest.fixture(scope='session')
def raft_small_weights():
    """Path of the pretrained RAFT-small state dict in shared/models/.

    Skips the test, naming the path, when the file is absent (e.g. a clone
    without the shared folder beside it).
    """
    if not RAFT_SMALL_WEIGHTS.is_file():
        pytest.skip(f'RAFT-small weights not found at {RAFT_SMALL_WEIGHTS}')
    return RAFT_SMALL_WEIGHTS
