"""Node throughput: sim_node -> disparity_node over DDS, against the bare pipeline.

Three processes on one machine, all with the Fast DDS profile
config/fastdds_large_images.xml: sim_node publishing the rig's fisheye pair (1024 x
1024 rgb8 for config/left_right.yaml) at ``--rate-hz``; disparity_node with the same
params file; this process, subscribing ``disparity`` (raw, so that only the stamp is
decoded) and ``/diagnostics``. Before the nodes start and after they stop, the bare
pipeline (``StereoPipeline.from_config`` on the same file and the same images) is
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
(VmRSS, with its child processes) 60 s after the first output and at the end; the machine's load; exit codes
after SIGINT.

With ``--interleave`` the bare pipeline is instead timed between phases of the node run:
the run alternates a bare phase (``--bare-phase-s``; sim_node paused with SIGSTOP, so the
node idles and the machine carries only the bare pipeline) and a node phase
(``--node-phase-s``; sim_node resumed, outputs counted after 2 s of settling) until the
node phases add up to ``--duration``. Each node phase's rate is set against the mean of
the bare phases on either side of it, so a machine whose speed drifts over minutes moves
both figures alike; reported are the ratio of every phase, their median and range, and
the ratio of the totals. Memory is sampled after each node phase, and "after 1 minute"
means after 60 s of load.

``--bare-beside-publisher`` adds, after each bare phase on the idle machine, a second
bare phase beside the camera stream alone: a second sim_node, started with the first and
paused outside these phases, publishes the same pairs at the same rate into a namespace
nobody subscribes to, so the machine carries the camera's rendering and serialisation
but nobody's taking of the images. (It does not pause disparity_node instead: with its
reader stopped, Fast DDS in sim_node used about 0.4 instead of 0.13 of a core.) Each
node phase is then also set against the mean of these phases on either side of it.
``--input-nice-ab N`` raises the niceness of disparity_node's executor and Fast DDS
threads by N in every other node phase (the worker and OpenCV's pool unchanged; lowering
it again needs root) and reports the two sets of phases apart.

Usage (from the checkout):
    .venv/bin/python benchmarks/bench_node.py [--duration 120] [--rate-hz 30]
        [--params config/left_right.yaml] [--set flow.dis.preset=ultrafast ...]
        [--interleave [--node-phase-s 30] [--bare-phase-s 8] [--bare-beside-publisher]
                      [--input-nice-ab N]]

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
    parser.add_argument('--interleave', action='store_true',
                        help='alternate node phases and bare-pipeline phases through the run '
                             '(sim_node paused with SIGSTOP during the latter), so that the '
                             "machine's drift affects both alike")
    parser.add_argument('--node-phase-s', type=float, default=30.0,
                        help='with --interleave: seconds of each node phase (default 30)')
    parser.add_argument('--bare-phase-s', type=float, default=8.0,
                        help='with --interleave: seconds of each bare phase (default 8)')
    parser.add_argument('--bare-beside-publisher', action='store_true',
                        help='with --interleave: after each bare phase on the idle machine, '
                             'a second one beside the same camera stream, published by a '
                             'second sim_node into a namespace nobody subscribes to')
    parser.add_argument('--input-nice-ab', type=int, default=0, metavar='N',
                        help='with --interleave: every other node phase with the niceness of '
                             "disparity_node's input threads (executor, Fast DDS) raised by N")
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


def bare_for_seconds(pipeline, images, seconds: float) -> dict:
    """Frames per second of the pipeline alone over about ``seconds`` (one untimed
    warm-up frame first: the caches after a node phase)."""
    pipeline(*images)
    stages, start, cpu_start = [], time.perf_counter(), time.process_time()
    while time.perf_counter() - start < seconds:
        stages.append(pipeline(*images).timings)
    elapsed = time.perf_counter() - start
    return {'rate_hz': len(stages) / elapsed, 'frames': len(stages), 'seconds': elapsed,
            'cpu_s_per_frame': (time.process_time() - cpu_start) / max(len(stages), 1),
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
    options, eacs = getattr(pipeline.backend, 'params', {}), pipeline.eacs
    return (f'{Path(sphstereo_ros.__file__).parent} ({checkout_commit()}), backend '
            f'{pipeline.backend.name} {options}, consistency_check {eacs.consistency_check}'
            f' ({eacs.consistency_px} px), ERP {pipeline.rig.erp.width} x '
            f'{pipeline.rig.erp.height}')


def checkout_commit() -> str:
    done = subprocess.run(['git', '-C', str(ROOT), 'describe', '--always', '--dirty'],
                          capture_output=True, text=True)
    return f'checkout {done.stdout.strip()}' if done.returncode == 0 else 'checkout unknown'


def start(name: str, args: list, env: dict, log_dir: Path,
          log_name: str | None = None) -> subprocess.Popen:
    exe = Path(sys.prefix) / 'lib' / 'sphstereo_ros' / name
    with open(log_dir / f'{log_name or name}.log', 'wb') as log:
        return subprocess.Popen([str(exe), '--ros-args', *args], env=env,
                                stdin=subprocess.DEVNULL, stdout=log, stderr=log)


def proc_status_kb(pid: int, field: str = 'VmRSS') -> int:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith(field + ':'):
            return int(line.split()[1])
    raise KeyError(field)


def children_of(pid: int) -> list[int]:
    """Process ids of ``pid``'s child processes (none if it has ended)."""
    found = []
    try:
        tasks = list(Path(f'/proc/{pid}/task').iterdir())
    except OSError:
        return found
    for task in tasks:
        try:
            found += [int(child) for child in (task / 'children').read_text().split()]
        except OSError:
            continue
    return found


def tree_rss_kb(pid: int) -> int:
    """VmRSS of a process and of its child processes (with ``worker_process`` the
    pipeline lives in a child), kB."""
    total = proc_status_kb(pid)
    for child in children_of(pid):
        try:
            total += tree_rss_kb(child)
        except (OSError, KeyError):  # it ended meanwhile
            pass
    return total


def cpu_s(pid: int) -> float:
    """User + system CPU seconds so far of a process and its child processes."""
    total = _stat_cpu_s(Path(f'/proc/{pid}/stat'))
    for child in children_of(pid):
        try:
            total += cpu_s(child)
        except OSError:  # it ended meanwhile
            pass
    return total


def _stat_cpu_s(stat: Path) -> float:
    fields = stat.read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def thread_cpu_s(pid: int) -> dict:
    """CPU seconds so far of a process's threads in three groups: ``executor`` (the main
    thread, which spins the executor: every callback), ``dds`` (Fast DDS's own threads,
    named dds.*) and ``worker`` (the rest: the worker thread and OpenCV's pool), and
    ``children`` (its child processes: the pipeline with ``worker_process``)."""
    groups = {'executor': 0.0, 'dds': 0.0, 'worker': 0.0}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            name, seconds = (task / 'comm').read_text().strip(), _stat_cpu_s(task / 'stat')
        except OSError:  # the thread ended meanwhile
            continue
        key = ('executor' if task.name == str(pid) else 'dds' if name.startswith('dds.')
               else 'worker')
        groups[key] += seconds
    groups['children'] = max(0.0, cpu_s(pid) - _stat_cpu_s(Path(f'/proc/{pid}/stat')))
    return groups


def input_threads(pid: int) -> list[int]:
    """Thread ids of a node's executor (its main thread) and Fast DDS threads."""
    found = []
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            name = (task / 'comm').read_text().strip()
        except OSError:
            continue
        if task.name == str(pid) or name.startswith('dds.'):
            found.append(int(task.name))
    return found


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
            rss.append((round(elapsed, 1), tree_rss_kb(procs['disparity_node'].pid)))
            load_1min.append(os.getloadavg()[0])
            time.sleep(min(5.0, max(0.0, args.duration - elapsed)))
        rss.append((round(time.monotonic() - t0, 1), tree_rss_kb(procs['disparity_node'].pid)))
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
    from sphstereo_ros.config import pipeline_config
    from sphstereo_ros.disparity.pipeline import StereoPipeline
    from sphstereo_ros.params import load_params_file
    from sphstereo_ros.ros.sim_node import render
    flat = {**load_params_file(args.params), **overrides(args.set)}
    config = pipeline_config(flat)
    rig = config.rig
    rendered = render(rig, scene='room', seed=0, supersampling=1, with_gt=False)
    images = (rendered.image0, rendered.image1)
    pipeline = StereoPipeline.from_config(config)  # built once: the same maps in every bare run
    print(f'pipeline: {describe(pipeline)}', flush=True)
    node_args = ['--params-file', str(args.params)]
    for key, value in overrides(args.set).items():
        node_args += ['-p', f'{key}:={json.dumps(value) if not isinstance(value, str) else value}']
    bare = {}
    if args.interleave:
        with tempfile.TemporaryDirectory() as log_dir:
            figures = load_interleaved(args, env, Path(log_dir), node_args, pipeline, images)
            logs = {p.name: p.read_text(errors='replace')[-2000:]
                    for p in Path(log_dir).iterdir()}
        report_interleaved(args, figures, logs)
        return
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


def wait_quiet(probe: Probe, quiet_s: float = 0.5, timeout_s: float = 5.0) -> None:
    """Until no disparity has arrived for ``quiet_s`` (the node has finished its last pair)."""
    deadline = time.monotonic() + timeout_s
    count = len(probe.snapshot()[0])
    while time.monotonic() < deadline:
        time.sleep(quiet_s)
        now = len(probe.snapshot()[0])
        if now == count:
            return
        count = now


def load_interleaved(args, env, log_dir: Path, node_args: list, pipeline, images) -> dict:
    """Both nodes for ``args.duration`` s of node phases, bare phases between (see the
    module docstring); the figures."""
    settle_s = 2.0
    probe = Probe()
    procs = {'disparity_node': start('disparity_node', node_args, env, log_dir)}
    procs['sim_node'] = start('sim_node', sim_args(args), env, log_dir)
    sim_pid, idle_pid = procs['sim_node'].pid, None
    bares, bares_pub, phases, rss, load_1min, paused = [], [], [], [], [], set()
    try:
        if args.bare_beside_publisher:
            procs['sim_node_unsubscribed'] = start(
                'sim_node', sim_args(args) + ['-r', '__ns:=/bench_unsubscribed',
                                              '-r', '__node:=sim_node_unsubscribed'],
                env, log_dir, 'sim_node_unsubscribed')
            idle_pid = procs['sim_node_unsubscribed'].pid
        wait_for_output(probe, procs)
        if idle_pid is not None:
            os.kill(idle_pid, signal.SIGSTOP)
            paused.add(idle_pid)
        time.sleep(args.warmup_s)
        loaded_s = args.warmup_s
        cpu0 = {name: cpu_s(p.pid) for name, p in procs.items()}
        threads0 = thread_cpu_s(procs['disparity_node'].pid)
        outputs_before = len(probe.snapshot()[0])
        node_time = 0.0
        while True:
            os.kill(sim_pid, signal.SIGSTOP)
            paused.add(sim_pid)
            wait_quiet(probe)
            bares.append(bare_for_seconds(pipeline, images, args.bare_phase_s))
            print(f"bare phase {len(bares)}: {bares[-1]['rate_hz']:.2f} Hz", flush=True)
            if args.bare_beside_publisher:
                # A second sim_node, the same stream into a namespace nobody subscribes
                # to: the camera's cost on the machine without anyone taking the images.
                # (Pausing disparity_node instead is no good: with its reader stopped,
                # Fast DDS in sim_node spends three times the processor time.)
                os.kill(idle_pid, signal.SIGCONT)
                paused.discard(idle_pid)
                time.sleep(1.0)
                sim_cpu0, t0 = cpu_s(idle_pid), time.perf_counter()
                bares_pub.append(bare_for_seconds(pipeline, images, args.bare_phase_s))
                bares_pub[-1]['sim_node_cores'] = (cpu_s(idle_pid) - sim_cpu0) / (
                    time.perf_counter() - t0)
                os.kill(idle_pid, signal.SIGSTOP)
                paused.add(idle_pid)
                print(f"bare phase {len(bares_pub)} beside the publisher: "
                      f"{bares_pub[-1]['rate_hz']:.2f} Hz (sim_node "
                      f"{bares_pub[-1]['sim_node_cores']:.3f} cores)", flush=True)
            if node_time >= args.duration - 1e-6:
                break
            if args.input_nice_ab:
                nice = args.input_nice_ab * (len(phases) % 2)
                for tid in input_threads(procs['disparity_node'].pid):
                    os.setpriority(os.PRIO_PROCESS, tid, nice)
            os.kill(sim_pid, signal.SIGCONT)
            paused.discard(sim_pid)
            for name, proc in procs.items():
                if proc.poll() is not None:
                    raise SystemExit(f'{name} exited with {proc.returncode} during the run')
            time.sleep(settle_s)
            begin_ns, sim_cpu0 = time.time_ns(), cpu_s(sim_pid)
            phase_s = min(args.node_phase_s, args.duration - node_time)
            time.sleep(phase_s)
            end_ns = time.time_ns()
            sim_cores = (cpu_s(sim_pid) - sim_cpu0) / ((end_ns - begin_ns) * 1e-9)
            node_time += phase_s
            loaded_s += settle_s + phase_s
            rss.append((round(loaded_s, 1), tree_rss_kb(procs['disparity_node'].pid)))
            load_1min.append(os.getloadavg()[0])
            received = np.array([r for r, _ in probe.snapshot()[0]], dtype=np.int64)
            count = int(((received >= begin_ns) & (received < end_ns)).sum())
            phases.append({'nice': args.input_nice_ab * (len(phases) % 2),
                           'begin_ns': begin_ns, 'end_ns': end_ns, 'frames': count,
                           'rate_hz': count / ((end_ns - begin_ns) * 1e-9),
                           'sim_node_cores': sim_cores})
            print(f"node phase {len(phases)}: {phases[-1]['rate_hz']:.2f} Hz, VmRSS "
                  f'{rss[-1][1] / 1024:.0f} MiB after {loaded_s:.0f} s of load', flush=True)
        outputs, diagnostics = probe.snapshot()
        cpu_seconds = {name: cpu_s(p.pid) - cpu0[name] for name, p in procs.items()}
        threads = {key: (value - threads0[key]) / node_time for key, value in
                   thread_cpu_s(procs['disparity_node'].pid).items()}
        cpu_per_frame = cpu_seconds['disparity_node'] / max(len(outputs) - outputs_before, 1)
    finally:
        for pid in paused:
            os.kill(pid, signal.SIGCONT)
        codes = {name: interrupt(p) for name, p in procs.items()}
        probe.close()
    for i, phase in enumerate(phases):
        phase['bare_hz'] = 0.5 * (bares[i]['rate_hz'] + bares[i + 1]['rate_hz'])
        phase['ratio'] = phase['rate_hz'] / phase['bare_hz']
        if bares_pub:
            phase['bare_pub_hz'] = 0.5 * (bares_pub[i]['rate_hz'] + bares_pub[i + 1]['rate_hz'])
            phase['ratio_pub'] = phase['rate_hz'] / phase['bare_pub_hz']
    in_phase = [(r, s) for r, s in outputs
                if any(p['begin_ns'] <= r < p['end_ns'] for p in phases)]
    latency = np.array([(r - s) * 1e-9 for r, s in in_phase])
    ratios = np.array([p['ratio'] for p in phases])
    bare_total = sum(b['frames'] for b in bares) / sum(b['seconds'] for b in bares)
    node_total = sum(p['frames'] for p in phases) / sum(
        (p['end_ns'] - p['begin_ns']) * 1e-9 for p in phases)
    at_60 = min(rss, key=lambda item: abs(item[0] - 60.0))
    beside = {}
    if bares_pub:
        ratios_pub = np.array([p['ratio_pub'] for p in phases])
        pub_total = sum(b['frames'] for b in bares_pub) / sum(b['seconds'] for b in bares_pub)
        beside = {'bare_pub_phases': bares_pub, 'bare_pub_rate_hz': pub_total,
                  'ratio_pub': {'median': float(np.median(ratios_pub)),
                                'min': float(ratios_pub.min()),
                                'max': float(ratios_pub.max()),
                                'of_totals': node_total / pub_total}}
    return {'phases': phases, 'bare_phases': bares, **beside,
            'ratio': {'median': float(np.median(ratios)), 'min': float(ratios.min()),
                      'max': float(ratios.max()), 'of_totals': node_total / bare_total},
            'node_rate_hz': node_total, 'bare_rate_hz': bare_total,
            'latency_s': {name: float(f(latency)) for name, f in (
                ('p50', np.median), ('p95', lambda x: np.percentile(x, 95)), ('max', np.max))},
            'diagnostics': diagnostics, 'node_threads_cpu_share': threads,
            'cpu_s': cpu_seconds, 'node_cpu_s_per_frame': cpu_per_frame, 'exit_codes': codes,
            'load_1min': {'mean': float(np.mean(load_1min)), 'max': float(np.max(load_1min))},
            'rss_kb': {'samples': rss, 'at_60s': at_60, 'end': rss[-1]}}


def report_interleaved(args, figures: dict, logs: dict) -> None:
    r = figures['ratio']
    phases = figures['phases']
    print(f"node output over {len(phases)} phases of {args.node_phase_s:g} s: "
          f"{figures['node_rate_hz']:.2f} Hz; bare pipeline over {len(figures['bare_phases'])} "
          f"phases between them: {figures['bare_rate_hz']:.2f} Hz")
    print(f"node rate / bare rate around it, per phase: median {100 * r['median']:.0f} %, "
          f"range {100 * r['min']:.0f}-{100 * r['max']:.0f} %; ratio of the totals "
          f"{100 * r['of_totals']:.0f} %")
    if args.input_nice_ab:
        for nice in (0, args.input_nice_ab):
            ratios = [p['ratio'] for p in phases if p['nice'] == nice]
            extra = ''
            if 'ratio_pub' in figures:
                pub = [p['ratio_pub'] for p in phases if p['nice'] == nice]
                extra = f", beside the publisher median {100 * np.median(pub):.0f} %"
            print(f"input threads at nice {nice}: {len(ratios)} phases, "
                  f"{np.mean([p['rate_hz'] for p in phases if p['nice'] == nice]):.2f} Hz, "
                  f"ratio median {100 * np.median(ratios):.0f} %" + extra)
    print('per phase (node Hz / bare Hz around it): ' + ', '.join(
        f"{p['rate_hz']:.1f}/{p['bare_hz']:.1f}" for p in phases))
    if 'ratio_pub' in figures:
        rp = figures['ratio_pub']
        print(f"bare pipeline beside the unsubscribed publisher: "
              f"{figures['bare_pub_rate_hz']:.2f} Hz; node rate / that rate, per phase: "
              f"median {100 * rp['median']:.0f} %, range {100 * rp['min']:.0f}-"
              f"{100 * rp['max']:.0f} %; ratio of the totals {100 * rp['of_totals']:.0f} %")
        print('per phase (node Hz / bare Hz beside the publisher around it): ' + ', '.join(
            f"{p['rate_hz']:.1f}/{p['bare_pub_hz']:.1f}" for p in phases))
        print(f"sim_node cores: {np.mean([p['sim_node_cores'] for p in phases]):.3f} in the "
              f"node phases, {np.mean([b['sim_node_cores'] for b in figures['bare_pub_phases']]):.3f}"
              ' in the bare phases beside it')
    print('latency stamp -> receipt in the node phases: ' + ', '.join(
        f'{k} {v * 1e3:.0f} ms' for k, v in figures['latency_s'].items()))
    diag = figures['diagnostics'] or {}
    cameras = diag.get('disparity_node: cameras', {})
    output = diag.get('disparity_node: disparity output', {})
    print(f"node diagnostics: received cam0 {cameras.get('Received cam0')} cam1 "
          f"{cameras.get('Received cam1')}, replaced unprocessed "
          f"{output.get('Pairs replaced unprocessed')}, stage means: " + ', '.join(
              f"{k[6:-9]} {float(v) * 1e3:.1f} ms" for k, v in output.items()
              if k.startswith('Stage ') and k.endswith(' mean (s)')))
    stages = [b['stage_mean_s'] for b in figures['bare_phases']]
    print('bare pipeline stage means: ' + ', '.join(
        f'{k} {1e3 * np.mean([s[k] for s in stages]):.1f} ms' for k in stages[0]))
    print(f"CPU per output frame: disparity_node {figures['node_cpu_s_per_frame'] * 1e3:.0f} ms"
          ' (callbacks included); bare pipeline '
          f"{1e3 * np.mean([b['cpu_s_per_frame'] for b in figures['bare_phases']]):.0f} ms")
    print('disparity_node threads (cores busy in the node phases): ' + ', '.join(
        f'{k} {v:.3f}' for k, v in figures['node_threads_cpu_share'].items()))
    print(f"machine load (1 min) mean {figures['load_1min']['mean']:.1f}, max "
          f"{figures['load_1min']['max']:.1f} on {os.cpu_count()} cores")
    rss = figures['rss_kb']
    change = 100 * (rss['end'][1] - rss['at_60s'][1]) / rss['at_60s'][1]
    print(f"disparity_node VmRSS: {rss['at_60s'][1] / 1024:.0f} MiB after {rss['at_60s'][0]:.0f}"
          f" s of load, {rss['end'][1] / 1024:.0f} MiB after {rss['end'][0]:.0f} s "
          f'({change:+.1f} %)')
    print(f"exit codes after SIGINT: {figures['exit_codes']}")
    if any(code != 0 for code in figures['exit_codes'].values()):
        for name, text in logs.items():
            print(f'--- {name} (tail)\n{text}')
    print(json.dumps(figures, default=str))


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
