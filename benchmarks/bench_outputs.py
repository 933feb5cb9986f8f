"""What the outputs for the rest of a stack cost: the depth views, the scan and the
coloured cloud against a frame that publishes the disparity alone (docs/benchmarks.md,
"Outputs for the stack").

The shipped rig file (``--rig``, the real-time profile at ERP 640 x 640) and one rendered
synthetic pair; then, interleaved in one process so that the machine's load falls on both
alike, ``--frames`` frames of each configuration, timed from the images to the last
message built (the pipeline, then ``outputs.frame_messages``, which the node publishes):

- ``disparity``: the node's defaults (the disparity alone);
- ``stack``: three 90-degree 320 x 320 views (``config/views.yaml``), the scan and the
  coloured cloud (``publish_points``, ``points.color``), which also need the range and the
  rectified image from every frame;
- ``stack_stride2``: the same with ``points.stride: 2``.

Medians are reported, with the share the stack adds.

Usage (from the checkout):
    .venv/bin/python benchmarks/bench_outputs.py [--rig left_right] [--frames 30]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def configurations(root: Path) -> dict:
    from sphstereo_ros.params import load_params_file
    views = load_params_file(root / 'config' / 'views.yaml')
    stack = {**views, 'publish_scan': True, 'publish_points': True, 'points.color': True}
    return {'disparity': {}, 'stack': stack, 'stack_stride2': {**stack, 'points.stride': 2}}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rig', default='left_right', choices=('left_right', 'top_bottom'))
    parser.add_argument('--frames', type=int, default=30)
    parser.add_argument('--json', type=Path, help='also write the figures here')
    args = parser.parse_args(argv)

    import numpy as np
    from std_msgs.msg import Header

    from sphstereo_ros.config import node_config, pipeline_config, rig_from_params
    from sphstereo_ros.geometry.rig import rect_quaternion
    from sphstereo_ros.params import load_params_file
    from sphstereo_ros.pipelines import make_pipeline
    from sphstereo_ros.ros import node_params, outputs
    from sphstereo_ros.ros.disparity_node import State
    from sphstereo_ros.synthetic.render import render_pair
    from sphstereo_ros.synthetic.scenes import make_scene

    flat = load_params_file(ROOT / 'config' / f'{args.rig}.yaml')
    rig = rig_from_params(flat)
    scene = make_scene('room', 3, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    images = render_pair(scene, rig, supersampling=1)
    runs = {}
    for name, extra in configurations(ROOT).items():
        values = {**flat, **extra}
        node_params.check_known(values, 'disparity_node')
        settings = node_config(values)
        pipeline = make_pipeline(pipeline_config(node_params.pipeline_params(values)),
                                 **outputs.pipeline_needs(settings))
        state = State(pipeline=pipeline, prepared=outputs.prepare(pipeline, settings),
                      rect_quaternion=rect_quaternion(pipeline.rig))
        runs[name] = (pipeline, settings, state)
    header = Header(frame_id='cam0_optical')
    times = {name: [] for name in runs}
    for frame in range(args.frames + 2):  # two warm-up rounds
        for name, (pipeline, settings, state) in runs.items():
            start = time.perf_counter()
            result = pipeline(*images)
            messages, _ = outputs.frame_messages(state, settings, result, header, 'cam1')
            if frame >= 2:
                times[name].append(time.perf_counter() - start)
    medians = {name: statistics.median(t) * 1e3 for name, t in times.items()}
    added = {name: 100.0 * (medians[name] / medians['disparity'] - 1.0)
             for name in medians if name != 'disparity'}
    figures = {'rig': args.rig, 'frames': args.frames, 'median_ms': medians,
               'adds_percent': added, 'messages': [o.key for o, _ in messages]}
    print(json.dumps(figures, indent=1))
    print(f"{args.rig}: disparity alone {medians['disparity']:.1f} ms a frame; with three "
          f"views, the scan and the coloured cloud {medians['stack']:.1f} ms "
          f"(+{added['stack']:.1f} %), with the cloud at stride 2 "
          f"{medians['stack_stride2']:.1f} ms (+{added['stack_stride2']:.1f} %)")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
