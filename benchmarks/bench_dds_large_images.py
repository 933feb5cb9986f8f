"""How many large images reach a subscriber in another process, with and without the
Fast DDS profile config/fastdds_large_images.xml.

For each case a subscriber process and a publisher process are started; the publisher
waits until it has matched the subscriber, sends ``--count`` 640 x 640 bgr8 images
(1.2 MB) at ``--rate-hz``, and the subscriber reports how many arrived. Cases: a
best-effort (sensor-data QoS) subscriber and a reliable one, each without the profile
and with it named by FASTRTPS_DEFAULT_PROFILES_FILE (the variable Fast DDS 2.14 of
ROS 2 Jazzy reads) or by FASTDDS_DEFAULT_PROFILES_FILE (the name Fast DDS 3 uses).

Usage (from the checkout, ROS environment as scripts/test.sh sets it):
    .venv/bin/python benchmarks/bench_dds_large_images.py [--count 50] [--rate-hz 10]
Prints one line per case: ``case  reliability  received/sent``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

PROFILE = Path(__file__).resolve().parents[1] / 'config' / 'fastdds_large_images.xml'
TOPIC = 'bench_large_images'
SIZE = 640
VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
CASES = {'no profile': {}, 'profile via FASTRTPS_DEFAULT_PROFILES_FILE':
         {'FASTRTPS_DEFAULT_PROFILES_FILE': str(PROFILE)},
         'profile via FASTDDS_DEFAULT_PROFILES_FILE':
         {'FASTDDS_DEFAULT_PROFILES_FILE': str(PROFILE)}}


def _qos(reliability: str):
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    return QoSProfile(history=qos_profile_sensor_data.history, depth=qos_profile_sensor_data.depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                      else ReliabilityPolicy.BEST_EFFORT)


def _spin_until(node, predicate, timeout_s: float) -> bool:
    import rclpy
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.01)
    return predicate()


def run_subscriber(reliability: str, quiet_s: float, timeout_s: float) -> None:
    """Count images until ``quiet_s`` after the publisher went away (or ``timeout_s``)."""
    import rclpy
    from sensor_msgs.msg import Image
    rclpy.init()
    node = rclpy.create_node('bench_dds_subscriber')
    got = []
    sub = node.create_subscription(Image, TOPIC, lambda m: got.append(len(m.data)),
                                   _qos(reliability))
    print('ready', flush=True)
    _spin_until(node, lambda: sub.get_publisher_count() > 0, timeout_s)
    _spin_until(node, lambda: sub.get_publisher_count() == 0, timeout_s)
    _spin_until(node, lambda: False, quiet_s)
    print(json.dumps({'received': len(got), 'sizes': sorted(set(got))}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def run_publisher(count: int, rate_hz: float, timeout_s: float) -> None:
    """Wait for a subscriber, then publish ``count`` bgr8 images at ``rate_hz``."""
    import numpy as np
    import rclpy
    from sensor_msgs.msg import Image
    from sphstereo_ros.ros.conversions import numpy_to_image
    rclpy.init()
    node = rclpy.create_node('bench_dds_publisher')
    pub = node.create_publisher(Image, TOPIC, _qos('reliable'))
    image = np.random.default_rng(0).integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    msg = numpy_to_image(image, 'bgr8', frame_id='bench')
    if not _spin_until(node, lambda: pub.get_subscription_count() > 0, timeout_s):
        raise SystemExit('no subscriber matched')
    _spin_until(node, lambda: False, 0.5)  # let the reader side finish matching too
    start = time.monotonic()
    for i in range(count):
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
        _spin_until(node, lambda: False, max(0.0, start + (i + 1) / rate_hz - time.monotonic()))
    _spin_until(node, lambda: False, 1.0)  # reliable: give repairs time
    node.destroy_node()
    rclpy.try_shutdown()


def run_case(env_extra: dict, reliability: str, count: int, rate_hz: float) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in VARIABLES}
    env.update(env_extra)
    me = [sys.executable, __file__]
    sub = subprocess.Popen([*me, '--role', 'sub', '--reliability', reliability], env=env,
                           stdout=subprocess.PIPE, text=True)
    try:
        assert sub.stdout.readline().strip() == 'ready'
        subprocess.run([*me, '--role', 'pub', '--count', str(count), '--rate-hz',
                        str(rate_hz)], env=env, check=True, timeout=60 + count / rate_hz)
        out, _ = sub.communicate(timeout=30)
    finally:
        if sub.poll() is None:
            sub.kill()
            sub.wait()
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=('driver', 'pub', 'sub'), default='driver')
    parser.add_argument('--reliability', choices=('best_effort', 'reliable'),
                        default='best_effort')
    parser.add_argument('--count', type=int, default=50)
    parser.add_argument('--rate-hz', type=float, default=10.0)
    args = parser.parse_args()
    if args.role == 'sub':
        return run_subscriber(args.reliability, quiet_s=1.0, timeout_s=60.0)
    if args.role == 'pub':
        return run_publisher(args.count, args.rate_hz, timeout_s=30.0)
    print(f'{SIZE} x {SIZE} bgr8 ({SIZE * SIZE * 3 / 1e6:.2f} MB), {args.count} images at '
          f'{args.rate_hz:g} Hz, RMW_IMPLEMENTATION='
          f"{os.environ.get('RMW_IMPLEMENTATION', '(default: rmw_fastrtps_cpp)')}")
    for name, env_extra in CASES.items():
        for reliability in ('best_effort', 'reliable'):
            result = run_case(env_extra, reliability, args.count, args.rate_hz)
            print(f"{name:45s} {reliability:12s} {result['received']}/{args.count}", flush=True)


if __name__ == '__main__':
    main()
