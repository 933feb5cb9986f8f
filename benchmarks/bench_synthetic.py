"""Synthetic data speed on this machine: rendering a fisheye pair and its ground truth.

Usage: .venv/bin/python benchmarks/bench_synthetic.py [--fisheye 640] [--erp 512]
       [--supersampling 2] [--runs 3]
Prints a Markdown table: median and max over the runs, seconds, per scene kind.
"""
import argparse
import time

import numpy as np

from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import SCENE_KINDS, make_scene


def timed(fn, runs):
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), float(np.max(times))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--fisheye', type=int, default=640)
    parser.add_argument('--erp', type=int, default=512)
    parser.add_argument('--supersampling', type=int, default=2)
    parser.add_argument('--runs', type=int, default=3)
    args = parser.parse_args()
    rig = make_rig(orientation='left_right', fisheye_size=args.fisheye,
                   erp_size=(args.erp, args.erp), misalignment_deg=(0.4, -0.7, 0.3))
    centres = np.stack([np.zeros(3), rig.cam1_centre])
    print(f'| scene | render {args.fisheye} x {args.fisheye} pair, {args.supersampling} x '
          f'{args.supersampling} SS (s, median / max) | ground truth {args.erp} x {args.erp} '
          '(s, median / max) |')
    print('|---|---|---|')
    for kind in SCENE_KINDS:
        scene = make_scene(kind, 7, camera_centres=centres)
        render = timed(lambda: render_pair(scene, rig, supersampling=args.supersampling),
                       args.runs)
        truth = timed(lambda: compute_ground_truth(scene, rig), args.runs)
        print(f'| {kind} | {render[0]:.2f} / {render[1]:.2f} | {truth[0]:.2f} / {truth[1]:.2f} |')


if __name__ == '__main__':
    main()
