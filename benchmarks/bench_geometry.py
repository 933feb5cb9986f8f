"""Geometry speed on this machine: building the ERP maps and remapping one image.

Usage: .venv/bin/python benchmarks/bench_geometry.py [--erp 1600] [--fisheye 1280] [--runs 30]
Prints a Markdown table (median and p95 of the runs, milliseconds).
"""
import argparse
import time

import cv2
import numpy as np

from sphstereo_ros.geometry.erp import build_maps, fixed_point_maps, remap
from sphstereo_ros.geometry.rig import make_rig


def timed(fn, runs):
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times)), float(np.percentile(times, 95))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--erp', type=int, default=1600)
    parser.add_argument('--fisheye', type=int, default=1280)
    parser.add_argument('--runs', type=int, default=30)
    args = parser.parse_args()
    rig = make_rig(orientation='left_right', fisheye_size=args.fisheye, fov_deg=195.0,
                   erp_size=(args.erp, args.erp), misalignment_deg=(1.0, -0.5, 0.7))
    rng = np.random.default_rng(0)
    image = cv2.resize(rng.integers(0, 256, (args.fisheye // 8, args.fisheye // 8, 3), np.uint8),
                       (args.fisheye, args.fisheye), interpolation=cv2.INTER_CUBIC)
    rows = [('build both maps (float32)', timed(lambda: build_maps(rig), max(3, args.runs // 10)))]
    maps = build_maps(rig)
    rows.append(('convert map to fixed point (one camera)',
                 timed(lambda: fixed_point_maps(maps, 0), args.runs)))
    fixed = fixed_point_maps(maps, 0)
    rows.append(('remap one RGB image, float maps', timed(lambda: remap(image, maps, 0), args.runs)))
    rows.append(('remap one RGB image, fixed-point maps',
                 timed(lambda: remap(image, maps, 0, fixed_point=fixed), args.runs)))
    print(f'ERP {args.erp} x {args.erp} from {args.fisheye} x {args.fisheye} fisheyes, '
          f'cv2 threads {cv2.getNumThreads()}')
    print('| step | median ms | p95 ms |\n|---|---:|---:|')
    for name, (median, p95) in rows:
        print(f'| {name} | {median:.1f} | {p95:.1f} |')


if __name__ == '__main__':
    main()
