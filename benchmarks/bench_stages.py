"""Where a frame's milliseconds go, the node's own work included (docs/benchmarks.md,
"Stage table").

The shipped rig file of each orientation (its real-time profile, ERP 640 x 640, the
near-range defaults), one rendered pair sent as 1024 x 1024 rgb8 ``sensor_msgs/Image``s,
and per frame, timed one by one in this process as the node does them:

- ``convert``: both images from message to pixels (``image_for_pipeline``);
- ``pair``: both into the node's pairing (``StereoSync.add``);
- the pipeline's own stages (``rectify``, ``search``, ``flow``, ``eacs``, ``range``);
- ``messages``: the outputs' messages (``outputs.frame_messages``: the disparity alone,
  the default);
- ``publish``: publishing them with a real rclpy publisher (serialisation and the
  middleware's write; one subscriber in another context takes them);
- ``diagnostics``: one ``/diagnostics`` array built and published, once a second, so
  per frame its cost over the frame rate.

Medians over ``--frames`` frames after two warm-up frames.

Usage (from the checkout, ``source scripts/ros_env.sh`` first for ROS):
    .venv/bin/python benchmarks/bench_stages.py [--frames 30] [--orientation both]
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

STAGES = ('convert', 'pair', 'rectify', 'search', 'flow', 'eacs', 'confidence', 'range',
          'messages',
          'publish', 'diagnostics')


def run(orientation: str, frames: int) -> dict:
    import numpy as np
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from stereo_msgs.msg import DisparityImage

    from sphstereo_ros.config import node_config, pipeline_config, rig_from_params
    from sphstereo_ros.geometry.rig import rect_quaternion
    from sphstereo_ros.params import load_params_file
    from sphstereo_ros.pipelines import make_pipeline
    from sphstereo_ros.ros import conversions, node_params, outputs
    from sphstereo_ros.ros.diagnostics import Limits, PipelineMonitor
    from sphstereo_ros.ros.disparity_node import State, image_for_pipeline
    from sphstereo_ros.ros.sync import StereoSync
    from sphstereo_ros.synthetic.render import render_pair
    from sphstereo_ros.synthetic.scenes import make_scene

    flat = load_params_file(ROOT / 'config' / f'{orientation}.yaml')
    rig = rig_from_params(flat)
    settings = node_config(flat)
    pipeline = make_pipeline(pipeline_config(node_params.pipeline_params(flat)),
                             **outputs.pipeline_needs(settings))
    state = State(pipeline=pipeline, prepared=outputs.prepare(pipeline, settings),
                  rect_quaternion=rect_quaternion(pipeline.rig))
    scene = make_scene('room', 3, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    images = render_pair(scene, rig, supersampling=1)
    sizes = [(c.width, c.height) for c in (rig.cam0, rig.cam1)]
    context = Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node('stage_bench', context=context)
    listener = rclpy.create_node('stage_bench_listener', context=context)
    publisher = node.create_publisher(DisparityImage, 'disparity', outputs.OUTPUT_QOS)
    diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
    listener.create_subscription(DisparityImage, 'disparity', lambda m: None,
                                 outputs.OUTPUT_QOS)
    monitor = PipelineMonitor(node_name='stage_bench', hardware_id='bench', device='cpu',
                              backend=pipeline.backend.name, limits=Limits(), start_s=0.0)
    sync = StereoSync(approximate=False, tolerance_s=0.01, queue_size=5)
    times = {stage: [] for stage in STAGES}
    rate_hz = None
    try:
        for index in range(frames + 2):
            messages_in = [conversions.numpy_to_image(image, 'rgb8',
                                                      frame_id=f'cam{cam}_optical')
                           for cam, image in enumerate(images)]
            for msg in messages_in:
                msg.header.stamp.sec = index + 1
            timed = {}
            start = time.perf_counter()
            pixels = [image_for_pipeline(msg, sizes[cam]) for cam, msg in
                      enumerate(messages_in)]
            timed['convert'] = time.perf_counter() - start
            start = time.perf_counter()
            pairs = []
            for cam, msg in enumerate(messages_in):
                pairs += sync.add(cam, (index + 1) * 10**9, pixels[cam])
            timed['pair'] = time.perf_counter() - start
            pair = pairs[0]
            result = pipeline(pair.payload0, pair.payload1)
            timed.update({k: v for k, v in result.timings.items() if k != 'total'})
            start = time.perf_counter()
            built, _ = outputs.frame_messages(state, settings, result, messages_in[0].header,
                                              'cam1_optical')
            timed['messages'] = time.perf_counter() - start
            start = time.perf_counter()
            for _, message in built:
                publisher.publish(message)
            timed['publish'] = time.perf_counter() - start
            frame_s = sum(timed.values())
            monitor.frame_published(now_s=float(index), stamp_s=float(index),
                                    stage_times_s=timed, orthogonal_median_px=None,
                                    pixels={'valid': 50.0})
            start = time.perf_counter()
            diagnostics.publish(monitor.to_diagnostics(now_s=float(index),
                                                       stamp=node.get_clock().now().to_msg()))
            per_array = time.perf_counter() - start
            rate_hz = 1.0 / frame_s
            timed['diagnostics'] = per_array / rate_hz  # one array a second
            if index >= 2:
                for stage in STAGES:
                    times[stage].append(timed.get(stage, 0.0))
    finally:
        node.destroy_node()
        listener.destroy_node()
        rclpy.shutdown(context=context)
    medians = {stage: statistics.median(values) * 1e3 for stage, values in times.items()}
    return {'orientation': orientation, 'frames': frames, 'median_ms': medians,
            'total_ms': sum(medians.values())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--frames', type=int, default=30)
    parser.add_argument('--orientation', default='both',
                        choices=('both', 'left_right', 'top_bottom'))
    parser.add_argument('--json', type=Path, help='also write the figures here')
    args = parser.parse_args(argv)
    orientations = ('left_right', 'top_bottom') if args.orientation == 'both' else \
        (args.orientation,)
    results = [run(orientation, args.frames) for orientation in orientations]
    print('| stage | ' + ' | '.join(r['orientation'] for r in results) + ' |')
    print('|---|' + '---|' * len(results))
    for stage in STAGES:
        print(f'| {stage} | ' + ' | '.join(f"{r['median_ms'][stage]:.2f} ms" for r in results)
              + ' |')
    print('| total | ' + ' | '.join(f"{r['total_ms']:.1f} ms" for r in results) + ' |')
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
