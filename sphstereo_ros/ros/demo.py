"""The live demo: ``sim_node`` and ``disparity_node`` as two processes over DDS.

``python -m sphstereo_ros.ros.demo [--orientation top_bottom] [--duration 20]`` (what
``scripts/demo.sh`` runs) starts both console scripts with the rig YAML of the chosen
orientation, watches ``disparity``, ``gt/disparity`` and ``/diagnostics`` from a third
node in this process, prints one live line per second (input and output rate, latency,
running MAE and D1-all against the ground truth), stops both processes with SIGINT,
prints a summary table and writes a picture of the whole pipeline.

The flow backend (``--backend auto``): RAFT (``raft_small``) where weights are at hand
(``--weights``, the torch cache, or the workspace's shared pretrained file) and a CUDA
device runs it; DIS otherwise, because RAFT on a few CPU cores turns the live demo into
a slide show (measured on 2 cores at ERP 640 x 640: one disparity every 8 s, against
about 2 per second with DIS). ``--backend raft_small`` runs RAFT wherever it is. The
demo says which backend it used and why. Nothing here computes disparity: the node does, the demo only scores
what arrives (the ground truth comes from ``sim_node``).
"""
from __future__ import annotations

import argparse
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Image
from stereo_msgs.msg import DisparityImage

from ..config import rig_from_params
from ..device import runtime
from ..disparity.metrics import disparity_metrics
from ..disparity.visualize import overview
from ..geometry.erp import ORIENTATIONS, build_maps, remap
from ..params import load_params_file
from . import conversions
from .sync import stamp_to_ns

SHARED_WEIGHTS = Path('..') / 'shared' / 'models' / 'raft-small.pth'
RELIABLE = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
#: Ground-truth stamps and unscored disparities kept (at most) while they await each
#: other: 20 s at 10 Hz, for RAFT on a CPU (identical ground truth is stored once).
KEEP = 200
#: Seconds a process gets to exit after SIGINT before it is killed.
STOP_TIMEOUT_S = 10.0


def repo_root() -> Path:
    """The checkout holding ``config/`` (this file is ``sphstereo_ros/ros/demo.py``)."""
    return Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class BackendChoice:
    """The flow backend of the demo: ``overrides`` are ``-p`` arguments of the node."""

    name: str
    overrides: tuple[str, ...]
    reason: str


def torch_cache_weights() -> Path | None:
    """torchvision's raft_small C_T_V2 file in the torch cache, where it is."""
    try:
        from ..disparity.flow.raft_weights import cached_weights_path
    except ImportError:  # no torch or torchvision
        return None
    path = cached_weights_path('small', 'C_T_V2')
    return path if path.is_file() else None


def choose_backend(requested: str, weights: str | None, root: Path,
                   cuda: bool | None = None) -> BackendChoice:
    """The backend the demo runs and why (``requested``: auto | dis | raft_small).

    ``cuda``: whether a CUDA device is present (default: ask torch).

    Raises:
        ValueError: ``--weights`` names no file, or raft_small is asked for without weights.
    """
    if weights is not None and not Path(weights).is_file():
        raise ValueError(f'--weights {weights}: no such file')
    if requested == 'dis':
        return BackendChoice('dis', ('flow.backend:=dis',), 'asked for with --backend dis')
    found = []
    if weights is not None:
        found.append((Path(weights).resolve(), 'given with --weights'))
    cached = torch_cache_weights()
    if cached is not None:
        found.append((cached, 'found in the torch cache'))
    shared = (root / SHARED_WEIGHTS).resolve()
    if shared.is_file():
        found.append((shared, 'the shared pretrained file of this workspace'))
    if not found:
        if requested == 'raft_small':
            raise ValueError('--backend raft_small: no weights at hand; give --weights FILE')
        return BackendChoice('dis', ('flow.backend:=dis',),
                             'no RAFT weights at hand (no --weights, none in the torch cache, '
                             f'no {SHARED_WEIGHTS}); DIS needs none')
    path, where = found[0]
    raft = BackendChoice('raft_small', ('flow.backend:=raft_small',
                                        f'flow.raft.checkpoint:={path}'),
                         f'RAFT weights at hand: {path} ({where})')
    if requested == 'raft_small':
        return raft
    if cuda if cuda is not None else runtime.cuda_available():
        return BackendChoice(raft.name, raft.overrides, raft.reason + ', on the CUDA device')
    return BackendChoice('dis', ('flow.backend:=dis',),
                         f'RAFT weights at hand ({path}) but no CUDA device: RAFT on the CPU '
                         'would give about one disparity every few seconds; '
                         '--backend raft_small runs it anyway')


@dataclass
class Scores:
    """What the watcher saw; updated from the executor thread under ``lock``."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    gt: dict = field(default_factory=dict)           # stamp ns -> float32 (H, W), NaN invalid
    pending: dict = field(default_factory=dict)      # stamp ns -> disparity (awaiting gt)
    received: list = field(default_factory=list)     # (receive monotonic s, latency s)
    metrics: list = field(default_factory=list)      # per scored frame
    last_disparity: np.ndarray | None = None
    last_gt: np.ndarray | None = None
    raw: list = field(default_factory=lambda: [None, None])
    diagnostics: dict = field(default_factory=dict)  # status name -> {key: value}


def _nan_invalid(pixels: np.ndarray) -> np.ndarray:
    return np.where(pixels >= 0.0, pixels, np.float32(np.nan)).astype(np.float32)


class Watcher(Node):
    """Subscribes the demo's topics and scores each disparity against its ground truth."""

    def __init__(self, scores: Scores, **kwargs):
        super().__init__('demo_watcher', **kwargs)
        self.scores = scores
        self.create_subscription(DisparityImage, 'disparity', self._on_disparity, RELIABLE)
        self.create_subscription(Image, 'gt/disparity', self._on_gt, RELIABLE)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.raw_subscriptions = [self.create_subscription(
            Image, f'cam{cam}/image_raw', lambda m, c=cam: self._on_raw(m, c), RELIABLE)
            for cam in (0, 1)]

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_disparity(self, msg: DisparityImage) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        latency = (self._now_ns() - stamp) * 1e-9
        disparity = _nan_invalid(conversions.image_to_numpy(msg.image))
        with self.scores.lock:
            self.scores.received.append((time.monotonic(), latency))
            self.scores.last_disparity = disparity
            self.scores.pending[stamp] = disparity
            self._score_locked()

    def _on_gt(self, msg: Image) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        gt = _nan_invalid(conversions.image_to_numpy(msg))
        with self.scores.lock:
            last = self.scores.last_gt
            if last is not None and np.array_equal(gt, last, equal_nan=True):
                gt = last  # a static scene: one image in memory, however many stamps
            self.scores.gt[stamp] = gt
            self.scores.last_gt = gt
            self._score_locked()

    def _score_locked(self) -> None:
        for stamp in [s for s in self.scores.pending if s in self.scores.gt]:
            disparity = self.scores.pending.pop(stamp)
            self.scores.metrics.append(disparity_metrics(disparity, self.scores.gt[stamp]))
        # Keep the last KEEP of each: a disparity lags its ground truth by its latency.
        for table in (self.scores.gt, self.scores.pending):
            while len(table) > KEEP:
                table.pop(next(iter(table)))

    def _on_raw(self, msg: Image, cam: int) -> None:
        with self.scores.lock:
            if self.scores.raw[cam] is None:
                self.scores.raw[cam] = conversions.image_to_numpy(msg, want='rgb')

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        with self.scores.lock:
            for status in msg.status:
                self.scores.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}


def _float(values: dict, key: str) -> float:
    try:
        return float(values.get(key, 'nan'))
    except ValueError:
        return math.nan


def _mean(metrics: list, key: str) -> float:
    values = [m[key] for m in metrics if math.isfinite(m[key])]
    return float(np.mean(values)) if values else math.nan


def live_line(scores: Scores, elapsed_s: float, window_s: float = 5.0) -> str:
    """One status line: rates, latency percentiles and running accuracy."""
    now = time.monotonic()
    with scores.lock:
        recent = [lat for t, lat in scores.received if now - t <= window_s]
        latencies = [lat for _, lat in scores.received[-50:]]
        metrics = list(scores.metrics)
        inputs = scores.diagnostics.get('disparity_node: input pairs', {})
    rate_in = _float(inputs, 'Actual frequency (Hz)')
    rate_out = len(recent) / min(window_s, max(elapsed_s, 1e-3))
    p50, p95 = (np.percentile(latencies, (50, 95)) if latencies else (math.nan, math.nan))
    return (f't {elapsed_s:5.1f} s | pairs in {rate_in:5.1f} Hz | disparity out '
            f'{rate_out:5.2f} Hz | latency p50 {p50:6.3f} s p95 {p95:6.3f} s | '
            f'MAE {_mean(metrics, "MAE"):6.3f} px | D1-all {_mean(metrics, "D1_all"):6.2f} % | '
            f'frames {len(metrics)}')


def console_script(name: str) -> Path:
    """An installed console script of this environment (bin/ of sys.prefix)."""
    path = Path(sys.prefix) / 'bin' / name
    if not path.is_file():
        raise ValueError(f'{path}: not installed; run scripts/bootstrap.sh first')
    return path


def start(name: str, arguments: list[str], log_path: Path) -> subprocess.Popen:
    log = open(log_path, 'wb')
    try:
        return subprocess.Popen([str(console_script(name)), *arguments], stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    finally:
        log.close()  # the child holds its own descriptor


def stop(process: subprocess.Popen) -> int:
    """SIGINT, then wait; killed (and reported as such) after STOP_TIMEOUT_S."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode


def make_picture(scores: Scores, rig, title: str) -> np.ndarray | None:
    """The overview picture of the last disparity, or None before one has arrived."""
    with scores.lock:
        raw, disparity, gt = list(scores.raw), scores.last_disparity, scores.last_gt
    if disparity is None or raw[0] is None or raw[1] is None:
        return None
    maps = build_maps(rig)
    bgr = [cv2.cvtColor(image, cv2.COLOR_RGB2BGR) for image in raw]
    erp = [remap(image, maps, cam) for cam, image in enumerate(bgr)]
    return overview(fisheye0=bgr[0], fisheye1=bgr[1], erp0=erp[0], erp1=erp[1],
                    disparity=disparity, ground_truth=gt,
                    disparity_axis=rig.erp.disparity_axis, title=title)


def published_pairs(log_path: Path) -> str:
    """The pairs sim_node says it published (its last line), or '?'."""
    try:
        found = re.findall(r'published (\d+) pairs', log_path.read_text(errors='replace'))
    except OSError:
        return '?'
    return found[-1] if found else '?'


def crosstalk_warning(published: str, received: dict, domain: str | None) -> str | None:
    """A warning when disparity_node counted more images of a camera than sim_node sent
    (``received``: 'Received camN' -> count): another ROS graph on the same domain is
    publishing on the same topics, and the figures mix both.

    One image more than the pairs counted is no sign of that: sim_node counts a pair
    once both images are out, and a Ctrl-C can land between its two publishes."""
    if not published.isdigit():
        return None
    extra = {cam: int(n) - int(published) for cam, n in received.items()
             if str(n).isdigit() and int(n) > int(published) + 1}
    if not extra:
        return None
    return (f'[demo] warning: disparity_node received more images than sim_node published '
            f"({', '.join(f'{cam}: {n} more' for cam, n in extra.items())}): another ROS "
            f'graph on ROS_DOMAIN_ID {domain or 0} publishes on the same topics, so the '
            'figures above mix both; run again with another ROS_DOMAIN_ID')


def summary(scores: Scores, choice: BackendChoice, duration_s: float, codes: dict,
            published: str = '?', streamed: int | None = None) -> str:
    """The demo's closing table; the mean output rate is ``streamed`` disparities (those
    received while streaming; default: all) over ``duration_s``."""
    with scores.lock:
        latencies = [lat for _, lat in scores.received]
        metrics = list(scores.metrics)
        inputs = scores.diagnostics.get('disparity_node: input pairs', {})
        output = scores.diagnostics.get('disparity_node: disparity output', {})
        cameras = scores.diagnostics.get('disparity_node: cameras', {})
    p50, p95 = (np.percentile(latencies, (50, 95)) if latencies else (math.nan, math.nan))
    received = ' / '.join(cameras.get(f'Received cam{cam}', '?') for cam in (0, 1))
    rows = [('backend', f'{choice.name} ({output.get("Device", "?")})'),
            ('pairs published by sim_node', published),
            ('images received by disparity_node, cam0 / cam1', received),
            ('pairs matched by disparity_node', inputs.get('Pairs matched', '?')),
            ('disparities received', str(len(latencies))),
            ('mean output rate (Hz)',
             f'{(len(latencies) if streamed is None else streamed) / duration_s:.2f}'),
            ('latency stamp to receipt p50 / p95 (s)', f'{p50:.3f} / {p95:.3f}'),
            ('pairs replaced unprocessed (latest wins)',
             output.get('Pairs replaced unprocessed', '?')),
            ('orthogonal residual p50 (px)', output.get('Orthogonal residual p50 (px)', '?')),
            ('frames scored against ground truth', str(len(metrics)))]
    for key, unit in (('MAE', 'px'), ('RMSE', 'px'), ('D1_all', '%'), ('px1', '%'),
                      ('density', '%')):
        rows.append((f'{key} ({unit}), mean over frames', f'{_mean(metrics, key):.3f}'))
    rows += [(f'exit code of {name}', str(code)) for name, code in codes.items()]
    width = max(len(name) for name, _ in rows)
    lines = [f'| {"figure".ljust(width)} | value |', f'|{"-" * (width + 2)}|-------|']
    lines += [f'| {name.ljust(width)} | {value} |' for name, value in rows]
    return '\n'.join(lines)


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.splitlines()[0])
    parser.add_argument('--orientation', choices=ORIENTATIONS, default='left_right')
    parser.add_argument('--duration', type=float, default=20.0,
                        help='seconds of streaming after both nodes are up (default 20)')
    parser.add_argument('--rate', type=float, default=15.0,
                        help='sim_node rate, Hz (15: faster than the node, so that the '
                        'camera does not cap its rate)')
    parser.add_argument('--scene', choices=('room', 'outdoor', 'lowtex'), default='room')
    parser.add_argument('--backend', choices=('auto', 'dis', 'raft_small'), default='auto')
    parser.add_argument('--weights', help='RAFT-small weights file (original or torchvision '
                        'format)')
    parser.add_argument('--params', action='append', default=[], metavar='FILE',
                        help="a params file for disparity_node after the rig's (its keys "
                        'win; repeatable): to try settings in the demo')
    parser.add_argument('--out', default='out/demo', help='folder for the picture and logs')
    parser.add_argument('--startup-timeout', type=float, default=120.0,
                        help='seconds to wait for the first disparity (default 120)')
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    root = repo_root()
    try:
        choice = choose_backend(args.backend, args.weights, root)
    except ValueError as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 2
    params_file = root / 'config' / f'{args.orientation}.yaml'
    rig = rig_from_params(load_params_file(params_file))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f'[demo] {args.orientation} rig ({params_file}), flow backend {choice.name}: '
          f'{choice.reason}')
    node_args = ['--ros-args', '--params-file', str(params_file)]
    for extra in args.params:
        if not Path(extra).is_file():
            print(f'demo: error: --params {extra}: no such file', file=sys.stderr)
            return 2
        node_args += ['--params-file', str(Path(extra).resolve())]
    for item in choice.overrides:
        node_args += ['-p', item]
    sim_args = ['--ros-args', '-p', f'rig_params_file:={params_file}', '-p',
                f'scene:={args.scene}', '-p', f'rate_hz:={args.rate}', '-p', 'publish_gt:=true']
    context = Context()
    rclpy.init(context=context, args=[], signal_handler_options=SignalHandlerOptions.NO)
    scores = Scores()
    watcher = Watcher(scores, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(watcher)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    processes, codes = {}, {}
    interrupted, begin, streamed_s, streamed = False, time.monotonic(), None, None
    try:
        processes['disparity_node'] = start('disparity_node', node_args,
                                            out / 'disparity_node.log')
        processes['sim_node'] = start('sim_node', sim_args, out / 'sim_node.log')
        print(f'[demo] started sim_node and disparity_node (logs in {out}); waiting for the '
              'first disparity ...')
        begin = time.monotonic()
        while not scores.received:
            dead = [name for name, p in processes.items() if p.poll() is not None]
            if dead or time.monotonic() - begin > args.startup_timeout:
                what = f'{dead[0]} exited' if dead else 'no disparity arrived'
                print(f'[demo] error: {what}; see {out / (dead[0] if dead else "disparity_node")}'
                      '.log', file=sys.stderr)
                return 1
            time.sleep(0.1)
        print(f'[demo] first disparity after {time.monotonic() - begin:.1f} s; streaming for '
              f'{args.duration:g} s')
        begin = time.monotonic()
        with scores.lock:
            scores.received.clear()
        next_line = begin + 1.0
        while time.monotonic() - begin < args.duration:
            time.sleep(max(0.0, next_line - time.monotonic()))
            next_line += 1.0
            if all(image is not None for image in scores.raw):
                for subscription in watcher.raw_subscriptions:
                    watcher.destroy_subscription(subscription)
                watcher.raw_subscriptions = []
            print(live_line(scores, time.monotonic() - begin), flush=True)
        streamed_s = time.monotonic() - begin  # the rate is over this, not the stopping
        with scores.lock:
            streamed = len(scores.received)
    except KeyboardInterrupt:
        interrupted = True
        print('[demo] interrupted; stopping the nodes')
    finally:
        if 'sim_node' in processes:
            codes['sim_node'] = stop(processes['sim_node'])
            if not interrupted:  # the node's last diagnostics then count every pair it got
                time.sleep(1.5)
        if 'disparity_node' in processes:
            codes['disparity_node'] = stop(processes['disparity_node'])
        executor.shutdown(timeout_sec=2.0)
        watcher.destroy_node()
        context.try_shutdown()
    duration = max(streamed_s if streamed_s is not None else time.monotonic() - begin, 1e-3)
    print()
    published = published_pairs(out / 'sim_node.log')
    print(summary(scores, choice, duration, codes, published, streamed=streamed))
    with scores.lock:
        cameras = scores.diagnostics.get('disparity_node: cameras', {})
    warning = crosstalk_warning(published, {f'cam{c}': cameras.get(f'Received cam{c}', '?')
                                            for c in (0, 1)}, os.environ.get('ROS_DOMAIN_ID'))
    if warning:
        print(warning, file=sys.stderr)
    title = (f'sphstereo_ros demo: {args.orientation}, {choice.name}, '
             f'{args.scene} scene')
    picture = make_picture(scores, rig, title)
    if picture is not None:
        path = out / f'demo_{args.orientation}.png'
        cv2.imwrite(str(path), picture)
        print(f'\n[demo] picture: {path.resolve()}')
    failed = [name for name, code in codes.items() if code != 0]
    if failed:
        print(f'[demo] error: {", ".join(failed)} did not exit cleanly; see the logs in {out}',
              file=sys.stderr)
        return 1
    return 130 if interrupted else 0


if __name__ == '__main__':
    sys.exit(main())
