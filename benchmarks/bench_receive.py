"""CPU cost of receiving large images in Python, with glibc's malloc defaults and with
``sphstereo_ros.ros.memory.reuse_freed_memory``, and with the latter taking the serialized
bytes (``raw=True``) instead of messages.

``sim_node`` publishes the fisheye pair of ``config/left_right.yaml`` (1024 x 1024 rgb8)
at ``--rate-hz`` with the Fast DDS profile config/fastdds_large_images.xml. For each case
in turn (``--repeats`` times, alternating) a subscriber process takes both cameras'
images with disparity_node's QoS, wraps each in a numpy view and drops it, and reports
the CPU (user + system, all its threads) per second and per image over ``--seconds``
after a few seconds of warm-up. Nothing else is done with the images, so the figures are
the cost of the middleware, rclpy's message conversion and the memory behind them.

Usage (from the checkout):
    .venv/bin/python benchmarks/bench_receive.py [--rate-hz 30] [--seconds 20] [--repeats 2]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'benchmarks'))
from bench_node import interrupt, ros_env, start  # noqa: E402

CASES = ('glibc defaults', 'reuse_freed_memory', 'raw, reuse_freed_memory')


def subscriber(case: str, seconds: float) -> None:
    """Child process: receive and count for ``seconds`` after 5 s of warm-up, or until
    SIGINT; then print one JSON line of figures."""
    import numpy as np
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from sensor_msgs.msg import Image
    from sphstereo_ros.ros.memory import reuse_freed_memory
    from sphstereo_ros.ros.disparity_node import image_qos
    from sphstereo_ros.ros.spin import shutting_down
    applied = reuse_freed_memory() if case.endswith('reuse_freed_memory') else False
    raw = case.startswith('raw')
    rclpy.init()
    node = rclpy.create_node('bench_receive')
    count = [0]

    def on_image(msg) -> None:
        np.frombuffer(msg if raw else msg.data, np.uint8)
        count[0] += 1

    for cam in (0, 1):
        node.create_subscription(Image, f'cam{cam}/image_raw', on_image,
                                 image_qos('best_effort'), raw=raw)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    begin = time.monotonic()
    start = None
    try:
        while rclpy.ok() and time.monotonic() < begin + 5.0 + seconds:
            executor.spin_once(timeout_sec=0.1)
            if start is None and time.monotonic() >= begin + 5.0:
                start = count[0], time.process_time(), time.monotonic()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:  # a SIGINT inside a take, turned into a RuntimeError by pybind11
        if not shutting_down():
            raise
    if start is not None:
        n0, c0, t0 = start
        n1, c1, t1 = count[0], time.process_time(), time.monotonic()
        print(json.dumps({'case': case, 'applied': applied,
                          'images_per_s': (n1 - n0) / (t1 - t0), 'cores': (c1 - c0) / (t1 - t0),
                          'ms_per_image': 1e3 * (c1 - c0) / max(n1 - n0, 1)}), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(
        description='CPU cost of receiving large images, glibc malloc defaults against '
                    'sphstereo_ros.ros.memory.reuse_freed_memory')
    parser.add_argument('--rate-hz', type=float, default=30.0)
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--repeats', type=int, default=2)
    parser.add_argument('--child', choices=CASES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        subscriber(args.child, args.seconds)
        return
    env = ros_env()
    with tempfile.TemporaryDirectory() as log_dir:
        run(args, env, Path(log_dir))


def run(args, env: dict, log_dir: Path) -> None:
    sim = start('sim_node', ['-p', f'rig_params_file:={ROOT / "config" / "left_right.yaml"}',
                             '-p', f'rate_hz:={args.rate_hz}', '-p', 'encoding:=rgb8'],
                env, log_dir)
    try:
        time.sleep(5.0)
        for _ in range(args.repeats):
            for case in CASES:
                done = subprocess.run([sys.executable, __file__, '--child', case, '--seconds',
                                       str(args.seconds)], env=env, capture_output=True,
                                      text=True, timeout=args.seconds + 60)
                lines = [line for line in done.stdout.splitlines() if line.startswith('{')]
                if done.returncode != 0 or not lines:
                    raise SystemExit(f'{case}: subscriber failed\n{done.stderr[-2000:]}')
                row = json.loads(lines[-1])
                print(f"{case:20s} applied {row['applied']!s:5s}  {row['images_per_s']:5.1f} "
                      f"images/s  {row['cores']:.3f} cores  {row['ms_per_image']:.2f} ms CPU "
                      'per image', flush=True)
    finally:
        print(f'sim_node exit code after SIGINT: {interrupt(sim)}')


if __name__ == '__main__':
    main()
