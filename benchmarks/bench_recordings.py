"""What ``sphstereo bag`` costs beyond the pipeline: its rate against the bare pipeline's
on the same frames, and its peak memory against one ``sphstereo disparity`` pair.

A synthetic recording of ``--frames`` pairs (``sphstereo generate --bag``, ERP ``--erp``,
fisheyes 1.25 times that, one sample per pixel) is written once into ``--work``. Then, in
separate processes (peak RSS from ``resource.getrusage(RUSAGE_CHILDREN)`` of each):

- ``sphstereo bag`` over it with the rig's params file (MCAP out): pairs per second from
  its own summary line (from the first message read to OUT complete), and its peak RSS (``ru_maxrss`` of the child itself);
- the bare pipeline (``StereoPipeline``, the same params) over the same images read
  from the bag beforehand, timed around the calls only: frames per second;
- ``sphstereo disparity`` on the first pair: its peak RSS.

Usage (from the checkout):
    .venv/bin/python benchmarks/bench_recordings.py [--frames 300] [--erp 320] [--work DIR]
"""
from __future__ import annotations

import argparse
import json
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable


#: A child that runs ``sphstereo ARGS`` in-process and reports its own peak RSS.
_WRAPPER = ('import resource, sys\n'
            'from sphstereo_ros.cli import main\n'
            'code = main(sys.argv[1:])\n'
            "print('peak-rss-kib', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "
            'file=sys.stderr)\n'
            'sys.exit(code)\n')


def _run(args: list) -> tuple[str, float]:
    """stdout of ``sphstereo args`` in a child, and that child's peak RSS (MiB)."""
    done = subprocess.run([PYTHON, '-c', _WRAPPER, *args], cwd=ROOT, capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f'sphstereo {args}: exit {done.returncode}\n{done.stderr}')
    found = re.search(r'^peak-rss-kib (\d+)$', done.stderr, re.M)
    return done.stdout, int(found[1]) / 1024.0


def _bare(bag: str, params: str) -> None:
    """Child: the bare pipeline over the bag's pairs; prints one JSON line."""
    from sphstereo_ros.config import pipeline_config
    from sphstereo_ros.disparity.pipeline import StereoPipeline
    from sphstereo_ros.params import load_params_file
    from sphstereo_ros.ros import conversions
    from sphstereo_ros.ros.recording import open_reader
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image
    pipeline = StereoPipeline.from_config(pipeline_config(load_params_file(params)))
    reader = open_reader(bag)
    images = {'/cam0/image_raw': [], '/cam1/image_raw': []}
    wanted = [c for c in reader.connections if c.topic in images]
    for connection, _, data in reader.messages(connections=wanted):
        images[connection.topic].append(
            conversions.image_to_numpy(deserialize_message(data, Image)).copy())
    reader.close()
    pairs = list(zip(images['/cam0/image_raw'], images['/cam1/image_raw']))
    pipeline(*pairs[0])  # warm-up
    seconds = 0.0
    for pair in pairs:
        start = time.perf_counter()
        pipeline(*pair)
        seconds += time.perf_counter() - start
    print(json.dumps({'pairs': len(pairs), 'fps': len(pairs) / seconds,
                      'rss_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--frames', type=int, default=300)
    parser.add_argument('--erp', type=int, default=320)
    parser.add_argument('--work', help='folder for the recording (default: a temporary one)')
    parser.add_argument('--bare', nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.bare:
        _bare(*args.bare)
        return 0
    work = Path(args.work or tempfile.mkdtemp(prefix='bench-recordings-'))
    work.mkdir(parents=True, exist_ok=True)
    size = ['--erp', str(args.erp), str(args.erp), '--fisheye', str(args.erp * 5 // 4)]
    data, bag = work / f'data_{args.erp}', work / f'bag_{args.erp}_{args.frames}'
    if not data.exists():
        _run(['generate', '--out', str(data), '--frames', '1', *size, '--quiet',
              '--supersampling', '1'])
    if not bag.exists():
        start = time.perf_counter()
        _run(['generate', '--bag', str(bag), '--frames', str(args.frames), *size,
              '--quiet', '--supersampling', '1'])
        print(f'recording of {args.frames} pairs written in {time.perf_counter() - start:.0f} s')
    params = str(data / 'rig.yaml')
    out = work / f'out_{time.time_ns()}'
    text, bag_rss = _run(['bag', str(bag), '--params', params, '--out', str(out),
                          '--quiet'])
    match = re.search(r'^(\d+) pairs, (\d+) messages written to .* \(([0-9.]+) pairs/s; '
                      r'([0-9.]+) s to start\)', text, re.M)
    done = subprocess.run([PYTHON, __file__, '--bare', str(bag), params], cwd=ROOT,
                          capture_output=True, text=True, check=True)
    bare = json.loads(done.stdout.strip().splitlines()[-1])
    bare_rss = bare['rss_mib']
    one = work / f'one_{time.time_ns()}'
    _, one_rss = _run(['disparity', '--params', params, '--cam0',
                       str(data / 'cam0' / '000000.png'), '--cam1',
                       str(data / 'cam1' / '000000.png'), '--out', str(one)])
    rate = float(match[3])
    print(f'| figure | value |\n|---|---|\n'
          f'| pairs in the bag | {match[1]} |\n'
          f'| sphstereo bag, pairs per second (from the first message read) | {rate:.2f} |\n'
          f'| sphstereo bag, seconds to start (bag opened, pipeline built) | {match[4]} |\n'
          f'| bare pipeline, frames per second (same frames) | {bare["fps"]:.2f} |\n'
          f'| bag rate as a share of the bare pipeline\'s | {100 * rate / bare["fps"]:.1f} % |\n'
          f'| peak RSS, sphstereo bag (MiB) | {bag_rss:.0f} |\n'
          f'| peak RSS, sphstereo disparity on one pair (MiB) | {one_rss:.0f} |\n'
          f'| peak RSS, bare pipeline with every pair in memory (MiB) | {bare_rss:.0f} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
