"""Node throughput: sim_node -> disparity_node over DDS, against the bare pipeline.

Three processes on one machine, all with the Fast DDS profile
config/fastdds_large_images.xml: sim_node publishing the rig's fisheye pair (1024 x
1024 rgb8 for config/left_right.yaml) at ``--rate-hz``; disparity_node with the same
params file; this process, subscribing ``disparity`` (raw, so that only the stamp is
decoded) and ``/diagnostics``. Before the nodes start and after they stop, the bare
pipeline (``StereoPipeline.from_params`` on the same file and the same images) is
timed here for ``--bare-frames`` frames, with no node running; and then for twice as
many frames beside the same input load without the node: sim_node publishing to a
process that only receives the images (benchmarks/bench_receive.py), so that what the
node costs beyond taking its input can be told apart from what the input costs the
machine.

Reported: the bare pipeline's rate before and after; the node's output rate and
latency (header stamp to receipt here: p50, p95, max) after ``--warmup-s``; the
node's input figures from its diagnostics (pairs, drops, received images); CPU use of
each process, and CPU seconds per frame of the node and of the bare pipeline (less
sensitive to other work on the machine than rates are); the node's CPU by thread group
(the executor thread with every callback, Fast DDS's threads, the worker with OpenCV's
pool); the node's resident memory
(VmRSS) 60 s after the first output and at the end; the machine's load; exit codes
after SIGINT.

Usage (from the checkout):
    .venv/bin/python benchmarks/bench_node.py [--duration 120] [--rate-hz 30]
        [--params config/left_right.yaml] [--set flow.dis.preset=ultrafast ...]

"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / 'config' / 'fastdds_large_images.xml'
TICK_S = 1.0 / os.sysconf('SC_CLK_TCK')


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--params', type=Path, default=ROOT / 'config' / 'left_right.yaml')
    parser.add_argument('--duration', type=float, default=120.0,
                        help='seconds of load after the first disparity (default 120)')
    parser.add_argument('--rate-hz', type=float, default=30.0, help="sim_node's rate")
    parser.add_argument('--warmup-s', type=float, default=10.0,
                        help='outputs in the first seconds are left out of rate and latency')
    parser.add_argument('--bare-frames', type=int, default=20)
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                        help='a parameter for disparity_node and the bare pipeline alike')
    return parser.parse_args()


def ros_env() -> dict:
    """Environment of every process: the profile, localhost discovery, our ament prefix."""
    env = dict(os.environ, RMW_IMPLEMENTATION='rmw_fastrtps_cpp',
               FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE),
               FASTDDS_DEFAULT_PROFILES_FILE=str(PROFILE))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 101))
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    return env


def overrides(items) -> dict:
    return {key: yaml.safe_load(value) for key, value in (item.split('=', 1) for item in items)}


def bare_pipeline(pipeline, images, frames: int) -> dict:
    """Frames per second of the pipeline alone (two untimed warm-up frames first)."""
    for _ in range(2):
        pipeline(*images)
    stages, start, cpu_start = [], time.perf_counter(), time.process_time()
    for _ in range(frames):
        stages.append(pipeline(*images).timings)
    seconds = time.perf_counter() - start
    return {'rate_hz': frames / seconds, 'frames': frames,
            'cpu_s_per_frame': (time.process_time() - cpu_start) / frames,
            'stage_mean_s': {k: float(np.mean([s[k] for s in stages])) for k in stages[0]}}


def bare_beside_input(args, pipeline, images, env: dict, log_dir: Path) -> dict:
    """The bare pipeline while ``sim_node`` publishes the same input to another process
    that only receives it (benchmarks/bench_receive.py, with reuse_freed_memory): the
    machine about as loaded as in the node run, without the node. Twice
    ``--bare-frames`` frames."""
    sim, receiver = start('sim_node', sim_args(args), env, log_dir), None
    # With reuse_freed_memory the receiver costs what taking the images costs inside
    # disparity_node (its executor and Fast DDS threads, reported by thread below); with
    # glibc's defaults a plain receiver needs more than twice as much (docs/benchmarks.md).
    out = ''
    try:
        receiver = subprocess.Popen(
            [sys.executable, str(ROOT / 'benchmarks' / 'bench_receive.py'), '--child',
             'reuse_freed_memory', '--seconds', '3600'], env=env, stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(8.0)  # discovery and the receiver's 5 s of warm-up
        figures = bare_pipeline(pipeline, images, 2 * args.bare_frames)
    finally:
        if receiver is not None:
            receiver.send_signal(signal.SIGINT)
            try:
                out, err = receiver.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                receiver.kill()
                out, err = receiver.communicate()
            if receiver.returncode != 0:
                print(f'receiver exited with {receiver.returncode}:\n{err[-2000:]}',
                      flush=True)
        interrupt(sim)
    lines = [line for line in out.splitlines() if line.startswith('{')]
    figures['receiver'] = json.loads(lines[-1]) if lines else None
    return figures


def sim_args(args) -> list:
    return ['-p', f'rig_params_file:={args.params}', '-p', f'rate_hz:={args.rate_hz}',
            '-p', 'encoding:=rgb8']


def describe(pipeline) -> str:
    """What the run measured: the installed package, the backend's options, EACS settings."""
    import sphstereo_ros
    options = getattr(pipeline.backend, 'params', {})
    return (f'{Path(sphstereo_ros.__file__).parent} ({checkout_commit()}), backend '
            f'{pipeline.backend.name} {options}, consistency_check {pipeline.consistency_check}'
            f' ({pipeline.consistency_px} px), ERP {pipeline.rig.erp.width} x '
            f'{pipeline.rig.erp.height}')


def checkout_commit() -> str:
    done = subprocess.run(['git', '-C', str(ROOT), 'describe', '--always', '--dirty'],
                          capture_output=True, text=True)
    return f'checkout {done.stdout.strip()}' if done.returncode == 0 else 'checkout unknown'


def start(name: str, args: list, env: dict, log_dir: Path) -> subprocess.Popen:
    exe = Path(sys.prefix) / 'lib' / 'sphstereo_ros' / name
    with open(log_dir / f'{name}.log', 'wb') as log:
        return subprocess.Popen([str(exe), '--ros-args', *args], env=env,
                                stdin=subprocess.DEVNULL, stdout=log, stderr=log)


def proc_status_kb(pid: int, field: str = 'VmRSS') -> int:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith(field + ':'):
            return int(line.split()[1])
    raise KeyError(field)


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    return _stat_cpu_s(Path(f'/proc/{pid}/stat'))


def _stat_cpu_s(stat: Path) -> float:
    fields = stat.read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def thread_cpu_s(pid: int) -> dict:
    """CPU seconds so far of a process's threads in three groups: ``executor`` (the main
    thread, which spins the executor: every callback), ``dds`` (Fast DDS's own threads,
    named dds.*) and ``worker`` (the rest: the worker thread and OpenCV's pool)."""
    groups = {'executor': 0.0, 'dds': 0.0, 'worker': 0.0}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            name, seconds = (task / 'comm').read_text().strip(), _stat_cpu_s(task / 'stat')
        except OSError:  # the thread ended meanwhile
            continue
        key = ('executor' if task.name == str(pid) else 'dds' if name.startswith('dds.')
               else 'worker')
        groups[key] += seconds
    return groups


class Probe:
    """Subscribes ``disparity`` raw (stamp decoded from the CDR header) and /diagnostics."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from stereo_msgs.msg import DisparityImage
        self._rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node('bench_node_probe')
        self.outputs, self.diagnostics, self._lock = [], None, threading.Lock()
        self.node.create_subscription(DisparityImage, 'disparity', self._on_disparity,
                                      QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
                                      raw=True)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        threading.Thread(target=self.executor.spin, daemon=True).start()

    def _on_disparity(self, data: bytes) -> None:
        now_ns = time.time_ns()
        # CDR: 4 bytes of encapsulation (00 01: little endian), then std_msgs/Header.stamp.
        sec, nanosec = struct.unpack_from('<iI', data, 4)
        with self._lock:
            self.outputs.append((now_ns, sec * 1_000_000_000 + nanosec))

    def _on_diagnostics(self, msg) -> None:
        values = {s.name: {kv.key: kv.value for kv in s.values} for s in msg.status
                  if s.name.startswith('disparity_node')}
        if values:
            with self._lock:
                self.diagnostics = values

    def snapshot(self):
        with self._lock:
            return list(self.outputs), self.diagnostics

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown()


def output_figures(outputs, warmup_s: float) -> dict:
    received = np.array([r for r, _ in outputs], dtype=np.int64)
    stamps = np.array([s for _, s in outputs], dtype=np.int64)
    keep = received >= received[0] + int(warmup_s * 1e9)
    received, stamps = received[keep], stamps[keep]
    latency = (received - stamps) * 1e-9
    span = (received[-1] - received[0]) * 1e-9
    return {'frames': int(keep.sum()), 'window_s': span,
            'rate_hz': (len(received) - 1) / span if span > 0 else float('nan'),
            'latency_s': {name: float(f(latency)) for name, f in (
                ('p50', np.median), ('p95', lambda x: np.percentile(x, 95)), ('max', np.max))}}


def interrupt(process: subprocess.Popen) -> int | None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        return process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        return None


def wait_for_output(probe: Probe, procs: dict, timeout_s: float = 180.0) -> float:
    deadline = time.monotonic() + timeout_s
    while not probe.snapshot()[0]:
        for name, proc in procs.items():
            if proc.poll() is not None:
                raise SystemExit(f'{name} exited with {proc.returncode} before any output')
        if time.monotonic() > deadline:
            raise SystemExit(f'no disparity within {timeout_s} s')
        time.sleep(0.1)
    return time.monotonic()


def load(args, env, log_dir: Path, node_args: list) -> dict:
    """Run both nodes for ``args.duration`` s after the first output; the figures."""
    probe = Probe()
    procs = {'disparity_node': start('disparity_node', node_args, env, log_dir)}
    procs['sim_node'] = start('sim_node', sim_args(args), env, log_dir)
    rss, load_1min, cpu0 = [], [], {}
    try:
        t0 = wait_for_output(probe, procs)
        cpu0 = {name: cpu_s(p.pid) for name, p in procs.items()}
        threads0 = thread_cpu_s(procs['disparity_node'].pid)
        while (elapsed := time.monotonic() - t0) < args.duration:
            rss.append((round(elapsed, 1), proc_status_kb(procs['disparity_node'].pid)))
            load_1min.append(os.getloadavg()[0])
            time.sleep(min(5.0, max(0.0, args.duration - elapsed)))
        rss.append((round(time.monotonic() - t0, 1), proc_status_kb(procs['disparity_node'].pid)))
        elapsed = time.monotonic() - t0
        cpu = {name: (cpu_s(p.pid) - cpu0[name]) / elapsed for name, p in procs.items()}
        threads = {key: (value - threads0[key]) / elapsed for key, value in
                   thread_cpu_s(procs['disparity_node'].pid).items()}
        outputs, diagnostics = probe.snapshot()
        cpu_per_frame = cpu['disparity_node'] * elapsed / len(outputs)
    finally:
        codes = {name: interrupt(p) for name, p in procs.items()}
        probe.close()
    at_60 = min(rss, key=lambda item: abs(item[0] - 60.0))
    return {'output': output_figures(outputs, args.warmup_s), 'diagnostics': diagnostics,
            'cpu_share': cpu, 'node_threads_cpu_share': threads,
            'node_cpu_s_per_frame': cpu_per_frame, 'exit_codes': codes,
            'load_1min': {'mean': float(np.mean(load_1min)), 'max': float(np.max(load_1min))},
            'rss_kb': {'samples': rss, 'at_60s': at_60, 'end': rss[-1]}}


def main() -> None:
    args = parse_args()
    env = ros_env()
    os.environ.update(env)  # this process's participant uses the profile too
    from sphstereo_ros.params import load_params_file, rig_from_params
    from sphstereo_ros.pipeline import StereoPipeline
    from sphstereo_ros.ros.sim_node import render
    flat = {**load_params_file(args.params), **overrides(args.set)}
    rig = rig_from_params(flat)
    rendered = render(rig, scene='room', seed=0, supersampling=1, with_gt=False)
    images = (rendered.image0, rendered.image1)
    pipeline = StereoPipeline.from_params(flat)  # built once: the same maps in every bare run
    print(f'pipeline: {describe(pipeline)}', flush=True)
    node_args = ['--params-file', str(args.params)]
    for key, value in overrides(args.set).items():
        node_args += ['-p', f'{key}:={json.dumps(value) if not isinstance(value, str) else value}']
    bare = {}
    with tempfile.TemporaryDirectory() as log_dir:
        bare['before'] = bare_pipeline(pipeline, images, args.bare_frames)
        print_bare('before', bare['before'])
        bare['loaded_before'] = bare_beside_input(args, pipeline, images, env, Path(log_dir))
        print_bare('loaded_before', bare['loaded_before'])
        figures = load(args, env, Path(log_dir), node_args)
        logs = {p.name: p.read_text(errors='replace')[-2000:] for p in Path(log_dir).iterdir()}
        bare['after'] = bare_pipeline(pipeline, images, args.bare_frames)
        print_bare('after', bare['after'])
        bare['loaded_after'] = bare_beside_input(args, pipeline, images, env, Path(log_dir))
        print_bare('loaded_after', bare['loaded_after'])
    report(args, bare, figures, logs)


BARE_WHEN = {'before': 'before the node run, machine otherwise idle',
             'after': 'after the node run, machine otherwise idle',
             'loaded_before': 'before the node run, beside sim_node and a process receiving '
                              'its images',
             'loaded_after': 'after the node run, beside sim_node and a process receiving '
                             'its images'}


def print_bare(when: str, bare: dict) -> None:
    receiver = bare.get('receiver')
    extra = (f"; the receiver took {receiver['images_per_s']:.1f} images/s with "
             f"{receiver['cores']:.2f} cores" if receiver else '')
    print(f"bare pipeline {BARE_WHEN[when]}: {bare['rate_hz']:.2f} Hz over {bare['frames']} "
          f"frames, {bare['cpu_s_per_frame'] * 1e3:.0f} ms CPU per frame, stages "
          + ', '.join(f'{k} {v * 1e3:.0f} ms' for k, v in bare['stage_mean_s'].items())
          + extra, flush=True)


def report(args, bare: dict, figures: dict, logs: dict) -> None:
    out, diag = figures['output'], figures['diagnostics'] or {}
    inputs = diag.get('disparity_node: input pairs', {})
    output = diag.get('disparity_node: disparity output', {})
    cameras = diag.get('disparity_node: cameras', {})
    usage = resource.getrusage(resource.RUSAGE_SELF)
    ratios = [100 * out['rate_hz'] / bare[when]['rate_hz'] for when in ('before', 'after')]
    loaded = [100 * out['rate_hz'] / bare[when]['rate_hz'] for when in ('loaded_before',
                                                                        'loaded_after')]
    print(f"node output: {out['rate_hz']:.2f} Hz ({out['frames']} frames over "
          f"{out['window_s']:.0f} s after {args.warmup_s:g} s warm-up) = {ratios[0]:.0f} % / "
          f'{ratios[1]:.0f} % of the bare pipeline before / after on the otherwise idle '
          f'machine, {loaded[0]:.0f} % / {loaded[1]:.0f} % of it beside the same input load')
    print('latency stamp -> receipt: ' + ', '.join(
        f'{k} {v * 1e3:.0f} ms' for k, v in out['latency_s'].items()))
    print(f"node diagnostics: input pairs {inputs.get('Actual frequency (Hz)')} Hz, matched "
          f"{inputs.get('Pairs matched')}, received cam0 {cameras.get('Received cam0')} "
          f"cam1 {cameras.get('Received cam1')}, replaced unprocessed "
          f"{output.get('Pairs replaced unprocessed')}, stage means: " + ', '.join(
              f"{k[6:-9]} {float(v) * 1e3:.0f} ms" for k, v in output.items()
              if k.startswith('Stage ') and k.endswith(' mean (s)')))
    print(f"CPU per output frame: disparity_node {figures['node_cpu_s_per_frame'] * 1e3:.0f} ms"
          ' (callbacks included)')
    print('CPU (cores busy): ' + ', '.join(f'{k} {v:.2f}' for k, v in
                                           figures['cpu_share'].items())
          + f', this process {(usage.ru_utime + usage.ru_stime):.0f} s in all; machine load '
          f"(1 min) mean {figures['load_1min']['mean']:.1f}, max {figures['load_1min']['max']:.1f}"
          f' on {os.cpu_count()} cores')
    print('disparity_node threads (cores busy): ' + ', '.join(
        f'{k} {v:.3f}' for k, v in figures['node_threads_cpu_share'].items()))
    rss = figures['rss_kb']
    change = 100 * (rss['end'][1] - rss['at_60s'][1]) / rss['at_60s'][1]
    print(f"disparity_node VmRSS: {rss['at_60s'][1] / 1024:.0f} MiB at {rss['at_60s'][0]:.0f} s,"
          f" {rss['end'][1] / 1024:.0f} MiB at {rss['end'][0]:.0f} s ({change:+.1f} %)")
    print(f"exit codes after SIGINT: {figures['exit_codes']}")
    if any(code != 0 for code in figures['exit_codes'].values()):
        for name, text in logs.items():
            print(f'--- {name} (tail)\n{text}')
    print(json.dumps({'bare': bare, **figures}, default=str))


if __name__ == '__main__':
    main()
