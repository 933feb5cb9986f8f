"""Side by side in one run: the CPU stages as they were at a git revision against the
checkout's (docs/benchmarks.md, "Stage table").

One frame of the shipped rig file's real-time profile (ERP 640 x 640, the near-range
defaults) is computed once; then, interleaved so that the machine's load falls on both
alike, ``--runs`` times each:

- EACS (``select_disparity``) of the revision against the checkout's, on the same flows;
- the range (``range_from_disparity``) of the revision against the checkout's, on the same
  disparity;
- DIS's two flows one after the other (``concurrent`` False) against at once.

Each pair of results is also compared: the same arrays, bit for bit, or the script says
where they differ.

Usage (from the checkout):
    .venv/bin/python benchmarks/experiments/ab_cpu_stages.py --old 0da7d33 [--runs 30]
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def old_module(revision: str, path: str, name: str, folder: Path):
    """The module ``path`` of the package at ``revision``, imported as ``name`` (it must
    import nothing of the package relatively)."""
    text = subprocess.run(['git', '-C', str(ROOT), 'show', f'{revision}:{path}'], check=True,
                          capture_output=True, text=True).stdout
    text = text.replace('from .erp import', 'from sphstereo_ros.geometry.erp import')
    file = folder / f'{name}.py'
    file.write_text(text)
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def same(a, b) -> bool:
    import numpy as np
    if dataclasses.is_dataclass(a):
        return all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, tuple):
        return all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    return a == b or (a != a and b != b)


def interleaved(runs: int, cases: dict) -> dict:
    times = {name: [] for name in cases}
    for _ in range(runs):
        for name, call in cases.items():
            start = time.perf_counter()
            call()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) * 1e3 for name, t in times.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--old', required=True, help='the git revision to compare with')
    parser.add_argument('--runs', type=int, default=30)
    parser.add_argument('--rig', default='left_right', choices=('left_right', 'top_bottom'))
    args = parser.parse_args(argv)

    import numpy as np

    from sphstereo_ros.config import pipeline_config, rig_from_params
    from sphstereo_ros.disparity import eacs
    from sphstereo_ros.geometry import triangulation
    from sphstereo_ros.params import load_params_file
    from sphstereo_ros.pipelines import make_pipeline
    from sphstereo_ros.ros import node_params
    from sphstereo_ros.synthetic.render import render_pair
    from sphstereo_ros.synthetic.scenes import make_scene

    flat = load_params_file(ROOT / 'config' / f'{args.rig}.yaml')
    rig = rig_from_params(flat)
    pipeline = make_pipeline(pipeline_config(node_params.pipeline_params(flat)))
    scene = make_scene('room', 3, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    erp0, erp1 = pipeline.rectify(*render_pair(scene, rig, supersampling=1))
    found = pipeline.search(erp0, erp1)
    axis = rig.erp.disparity_axis
    start = (found.flow(axis=axis), found.flow(axis=axis, backward=True))
    backend = pipeline.backend
    forward, backward = backend.forward_backward(erp0, erp1, start=start)
    s = pipeline.eacs
    options = dict(axis=axis, in_view=pipeline.maps.valid, backward_flow=backward,
                   consistency_px=s.consistency_px,
                   negative_tolerance_px=s.negative_tolerance_px,
                   max_disparity_px=pipeline.max_disparity_px, speckle_size=s.speckle_size,
                   speckle_range_px=s.speckle_range_px, search=found,
                   agreement_px=s.search_agreement_px)
    disparity = eacs.select_disparity(forward, **options).disparity
    with tempfile.TemporaryDirectory() as folder:
        old_eacs = old_module(args.old, 'sphstereo_ros/disparity/eacs.py', 'old_eacs',
                              Path(folder))
        old_range = old_module(args.old, 'sphstereo_ros/geometry/triangulation.py',
                               'old_triangulation', Path(folder))
        range_args = (disparity, rig.erp, rig.baseline)
        range_options = dict(min_range=pipeline.min_range_m, max_range=pipeline.max_range_m)

        def dis(concurrent):
            def call():
                backend.concurrent = concurrent
                return backend.forward_backward(erp0, erp1, start=start)
            return call
        cases = {
            'eacs old': lambda: old_eacs.select_disparity(forward, **options),
            'eacs new': lambda: eacs.select_disparity(forward, **options),
            'range old': lambda: old_range.range_from_disparity(*range_args, **range_options),
            'range new': lambda: triangulation.range_from_disparity(*range_args,
                                                                    **range_options),
            'flow one after the other': dis(False),
            'flow at once': dis(True),
        }
        medians = interleaved(args.runs, cases)
        checks = {
            'eacs': same(old_eacs.select_disparity(forward, **options),
                         eacs.select_disparity(forward, **options)),
            'range': same(old_range.range_from_disparity(*range_args, **range_options),
                          triangulation.range_from_disparity(*range_args, **range_options)),
            'flow': same(dis(False)(), dis(True)()),
        }
    backend.concurrent = True
    print(f'{args.rig}, {args.runs} interleaved runs, against {args.old}:')
    print('| stage | before | now | the same results |')
    print('|---|---|---|---|')
    for stage, (old, new) in (('eacs', ('eacs old', 'eacs new')),
                              ('range', ('range old', 'range new')),
                              ('flow', ('flow one after the other', 'flow at once'))):
        print(f'| {stage} | {medians[old]:.2f} ms | {medians[new]:.2f} ms | '
              f"{'bit for bit' if checks[stage] else 'NO'} |")
    return 0 if all(checks.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
