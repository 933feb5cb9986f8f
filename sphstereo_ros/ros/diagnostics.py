"""Rate, latency and quality figures of the node, and their diagnostic_msgs form.

Every time is passed in as seconds on one clock (the node's ROS clock; plain numbers
in tests), so nothing here reads a clock or sleeps. All classes are thread-safe:
subscription callbacks, the worker thread and the 1 Hz diagnostics timer may use them
at once. Key names follow diagnostic_updater's FrequencyStatus ("Actual frequency
(Hz)" ...) and TimeStampStatus ("Earliest timestamp delay:" = smallest delay, "Latest
timestamp delay:" = largest), values are formatted as it does (``%f``).
"""
from __future__ import annotations

import math
import threading
from collections import Counter, deque
from dataclasses import dataclass
from typing import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header

from .sync import SyncStats


@dataclass(frozen=True)
class RateSnapshot:
    """Events counted by a :class:`RateWindow`; ``duration_s`` is shorter at start-up."""

    events_in_window: int
    events_total: int
    duration_s: float
    rate_hz: float


#: Rejection reasons of images before they can pair (the others: pairs, CameraInfo, the
#: pipeline).
IMAGE_REASONS = ('encoding', 'size', 'data', 'format')


class RateWindow:
    """Events in the sliding window ``(now - window_s, now]`` -> frequency in Hz."""

    def __init__(self, *, window_s: float, start_s: float):
        if not (window_s > 0 and math.isfinite(window_s)):
            raise ValueError(f'window_s must be a finite number > 0, got {window_s}')
        self._window_s, self._start_s = window_s, start_s
        self._times: deque[float] = deque()
        self._total = 0
        self._lock = threading.Lock()

    def restart(self, now_s: float) -> None:
        """An empty window from ``now_s`` (a new time line, or waking from idle); the count
        since start-up is kept."""
        with self._lock:
            self._times.clear()
            self._start_s = now_s

    def tick(self, now_s: float) -> None:
        """Record one event at ``now_s`` (seconds, not decreasing between calls)."""
        with self._lock:
            self._times.append(now_s)
            self._total += 1
            self._prune(now_s)

    def _prune(self, now_s: float) -> None:
        while self._times and self._times[0] <= now_s - self._window_s:
            self._times.popleft()

    def snapshot(self, now_s: float) -> RateSnapshot:
        """Events in the window ending at ``now_s`` divided by the time it covers."""
        with self._lock:
            self._prune(now_s)
            duration = min(self._window_s, max(0.0, now_s - self._start_s))
            count = len(self._times)
            return RateSnapshot(count, self._total, duration, count / duration if duration else 0.0)


@dataclass(frozen=True)
class WindowStats:
    """Summary of the samples in a :class:`LatencyWindow`, in the samples' unit."""

    count: int
    last: float
    mean: float
    p50: float
    p95: float
    min: float
    max: float


class LatencyWindow:
    """The last ``size`` samples of one figure (seconds for latencies, pixels for residuals)."""

    def __init__(self, *, size: int):
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f'size must be an integer >= 1, got {size!r}')
        self._samples: deque[float] = deque(maxlen=size)
        self._lock = threading.Lock()

    def add(self, value: float) -> None:
        with self._lock:
            self._samples.append(float(value))

    def snapshot(self) -> WindowStats | None:
        """Last, mean, median, 95th percentile, min and max; None before the first sample."""
        with self._lock:
            if not self._samples:
                return None
            values = np.array(self._samples)
        p50, p95 = np.percentile(values, [50, 95])
        return WindowStats(values.size, float(values[-1]), float(values.mean()), float(p50),
                           float(p95), float(values.min()), float(values.max()))


#: A stamp this far ahead of the node's clock (seconds) makes the input status WARN,
#: diagnostic_updater's TimeStampStatus default (its ``min_acceptable`` of -1 s).
FUTURE_STAMP_S = 1.0


@dataclass(frozen=True)
class Limits:
    """Thresholds of the diagnostic levels; 0 switches a check off.

    WARN: output rate below ``expected_rate_hz``, p95 latency above ``max_latency_s``,
    median orthogonal residual above ``max_orthogonal_px``. ERROR: no pair for ``stale_s``.
    """

    expected_rate_hz: float = 0.0
    max_latency_s: float = 0.0
    max_orthogonal_px: float = 0.0
    stale_s: float = 5.0

    def __post_init__(self):
        for name, value in vars(self).items():
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f'{name} must be a finite number >= 0, got {value}')


def _kv(key: str, value) -> KeyValue:
    """A KeyValue; floats written as ``%f``, like diagnostic_updater."""
    return KeyValue(key=key, value='%f' % value if isinstance(value, float) else str(value))


def _frequency_values(rate: RateSnapshot, target_hz: float) -> list[KeyValue]:
    values = [_kv('Events in window', rate.events_in_window),
              _kv('Events since startup', rate.events_total),
              _kv('Duration of window (s)', float(rate.duration_s)),
              _kv('Actual frequency (Hz)', float(rate.rate_hz))]
    if target_hz > 0:
        values.append(_kv('Target frequency (Hz)', float(target_hz)))
    return values


def _window_values(label: str, stats: WindowStats | None, unit: str,
                   fields=('last', 'mean', 'p50', 'p95', 'max')) -> list[KeyValue]:
    return [_kv(f'{label} {field} ({unit})', getattr(stats, field) if stats else math.nan)
            for field in fields]


def _sync_values(sync: SyncStats) -> list[KeyValue]:
    values = [_kv('Pairs matched', sync.pairs)]
    for label, counts in (('Dropped unpaired', sync.dropped),
                          ('Stamps backwards', sync.backwards), ('Zero stamps', sync.zero_stamps)):
        values += [_kv(f'{label} cam{cam}', n) for cam, n in enumerate(counts)]
    return values


class PipelineMonitor:
    """All figures of one disparity node, turned into a DiagnosticArray on request.

    Args:
        node_name: prefix of the status names (``'<node_name>: input pairs'`` and
            ``'<node_name>: disparity output'``).
        hardware_id: the rig's name, as DiagnosticStatus.hardware_id.
        device, backend: reported as they are (e.g. ``'cuda:0'``, ``'raft_small'``).
        limits: the level thresholds.
        start_s: start-up time in seconds.
        window_s: length of the rate windows in seconds; samples: length of the
            latency, stage-time and residual windows.
    """

    def __init__(self, *, node_name: str, hardware_id: str, device: str, backend: str,
                 limits: Limits, start_s: float, window_s: float = 5.0, samples: int = 100):
        self._names = (f'{node_name}: input pairs', f'{node_name}: disparity output')
        self._hardware_id, self._device, self._backend = hardware_id, device, backend
        self._limits, self._start_s, self._samples = limits, start_s, samples
        self._window_s = window_s
        self._pairs_in = RateWindow(window_s=window_s, start_s=start_s)
        self._frames_out = RateWindow(window_s=window_s, start_s=start_s)
        self._stamp_delay = LatencyWindow(size=samples)
        self._latency = LatencyWindow(size=samples)
        self._orthogonal = LatencyWindow(size=samples)
        self._stages: dict[str, LatencyWindow] = {}
        #: The last frame's pixels, per cent of the ERP grid: valid, and per EACS rule.
        self._pixels: dict[str, float] = {}
        self._rejected, self._replaced = Counter(), 0
        self._last_pair_s: float | None = None
        self._last_frame_s: float | None = None
        self._idle: str | None = None
        self._listening: tuple = ()  # the outputs with a subscriber at the last frame
        self._fault: str | None = None  # of the last frame: a blinded or duplicated camera
        self._refused = Counter()  # images refused since the last pair, by reason
        self._lock = threading.Lock()

    def set_limits(self, limits: Limits, *, backend: str, device: str,
                   hardware_id: str | None = None) -> None:
        """New level thresholds, pipeline names and hardware id (parameters set while
        the node runs)."""
        with self._lock:
            self._limits, self._backend, self._device = limits, backend, device
            if hardware_id is not None:
                self._hardware_id = hardware_id

    def set_idle(self, reason: str | None, now_s: float) -> None:
        """Idle for ``reason`` (e.g. no subscriber on any output), or at work again
        (None): while idle every status is OK and says why; on waking, the rate windows
        and silence clocks start again at ``now_s``."""
        with self._lock:
            self._idle = reason
        if reason is None:
            self.restart(now_s)

    def set_listening(self, keys) -> None:
        """The outputs that had a subscriber at the last frame (the only ones built)."""
        with self._lock:
            self._listening = tuple(keys)

    @property
    def idle(self) -> str | None:
        """Why the node is idle, or None while it works."""
        with self._lock:
            return self._idle

    def output_rate_hz(self, now_s: float) -> float | None:
        """The output rate over the last window; None within a window of the start (or
        of a restart), when too little has been seen to call it low."""
        with self._lock:
            if now_s - self._start_s < self._window_s:
                return None
        return self._frames_out.snapshot(now_s).rate_hz

    def restart(self, now_s: float) -> None:
        """Start the rate windows and the silence clocks again at ``now_s``: the ROS clock
        began only now (simulated time, ``/clock`` arriving after start-up) or jumped
        back (a bag played again). Counts and latency samples are kept; the stamp delays
        of the input, measured against the old time line (before ``/clock``: against 0),
        start again."""
        with self._lock:
            self._start_s, self._last_pair_s, self._last_frame_s = now_s, None, None
            self._fault = None  # of a frame before the restart
            self._pairs_in.restart(now_s)  # 'Events since startup' go on counting
            self._frames_out.restart(now_s)
            self._stamp_delay = LatencyWindow(size=self._samples)

    def pair_received(self, *, now_s: float, stamp_s: float) -> None:
        """A stereo pair stamped ``stamp_s`` was accepted at ``now_s``."""
        self._pairs_in.tick(now_s)
        self._stamp_delay.add(now_s - stamp_s)
        with self._lock:
            self._last_pair_s = now_s
            self._refused.clear()

    def rejected(self, reason: str) -> None:
        """An input message was refused (``reason`` e.g. ``'encoding'``, ``'size'``)."""
        with self._lock:
            self._rejected[reason] += 1
            if reason in IMAGE_REASONS:
                self._refused[reason] += 1

    def seconds_since_pair(self, now_s: float) -> float:
        """Seconds since the last pair was matched (since the start with none yet)."""
        with self._lock:
            last = self._start_s if self._last_pair_s is None else self._last_pair_s
        return now_s - last

    def pair_replaced(self) -> None:
        """A newer pair replaced one the worker had not started on."""
        with self._lock:
            self._replaced += 1

    def frame_published(self, *, now_s: float, stamp_s: float,
                        stage_times_s: Mapping[str, float],
                        orthogonal_median_px: float | None = None,
                        fault: str | None = None,
                        pixels: Mapping[str, float] | None = None) -> None:
        """A disparity stamped ``stamp_s`` went out at ``now_s``; stage times in seconds;
        ``fault``: why every pixel of it is invalid (a blinded or duplicated camera), an
        ERROR of the output status until a frame without one; ``pixels``: the frame's
        shares of the ERP grid, per cent, ``valid`` and one per EACS rule that rejected
        pixels (``occluded``, ``ambiguous``, ``disagrees``, ``speckles``,
        ``low_confidence``)."""
        self._frames_out.tick(now_s)
        self._latency.add(now_s - stamp_s)
        if orthogonal_median_px is not None:
            self._orthogonal.add(orthogonal_median_px)
        with self._lock:
            self._last_frame_s, self._fault = now_s, fault
            if pixels is not None:
                self._pixels = dict(pixels)
            for name, seconds in stage_times_s.items():
                self._stages.setdefault(name, LatencyWindow(size=self._samples)).add(seconds)

    def to_diagnostics(self, *, now_s: float, stamp, sync: SyncStats | None = None
                       ) -> DiagnosticArray:
        """The DiagnosticArray at ``now_s``; ``stamp`` (builtin_interfaces/Time) heads it."""
        statuses = [self._input_status(now_s, sync), self._output_status(now_s)]
        idle = self.idle
        if idle is not None:  # nothing asked for, nothing wrong
            for status, what in zip(statuses, ('no input taken', 'nothing computed')):
                status.level, status.message = DiagnosticStatus.OK, f'Idle: {idle}; {what}'
        for status in statuses:
            status.hardware_id = self._hardware_id
        return DiagnosticArray(header=Header(stamp=stamp), status=statuses)

    def _input_status(self, now_s: float, sync: SyncStats | None) -> DiagnosticStatus:
        with self._lock:
            last, rejected = self._last_pair_s, sorted(self._rejected.items())
        delay = self._stamp_delay.snapshot()
        silent_s = now_s - (self._start_s if last is None else last)
        values = _frequency_values(self._pairs_in.snapshot(now_s), 0.0) + [
            _kv('Earliest timestamp delay:', delay.min if delay else math.nan),
            _kv('Latest timestamp delay:', delay.max if delay else math.nan),
            _kv('Time since last pair (s)', float(silent_s))]
        if sync is not None:
            values += _sync_values(sync)
        values += [_kv(f'Rejected: {reason}', n) for reason, n in rejected]
        status = DiagnosticStatus(name=self._names[0], values=values,
                                  level=DiagnosticStatus.OK, message='Pairs arriving')
        if delay and delay.min < -FUTURE_STAMP_S:  # as TimeStampStatus, "too far in future"
            status.level = DiagnosticStatus.WARN
            status.message = (f'Stamps up to {-delay.min:.3g} s ahead of this node\'s clock '
                              '(clocks not synchronised, or a bad stamp): latencies are off')
        if self._limits.stale_s > 0 and silent_s > self._limits.stale_s:
            status.level = DiagnosticStatus.ERROR
            status.message = (f'No stereo pair for {silent_s:.1f} s'
                              + (' since start-up' if last is None else '')
                              + self._refused_note())
        return status

    def _refused_note(self) -> str:
        """``'; images refused: encoding (82 since the last pair)'`` when images have been
        refused since the last pair was matched (the real reason of a silence), else ''."""
        with self._lock:
            top = self._refused.most_common(1)
        if not top:
            return ''
        return f'; images refused: {top[0][0]} ({top[0][1]} since the last pair; see the log)'

    def _output_status(self, now_s: float) -> DiagnosticStatus:
        limits = self._limits
        rate = self._frames_out.snapshot(now_s)
        latency, orthogonal = self._latency.snapshot(), self._orthogonal.snapshot()
        with self._lock:
            stages, replaced = dict(self._stages), self._replaced
            listening = self._listening
            pixels = dict(self._pixels)
            last, last_pair = self._last_frame_s, self._last_pair_s
            rejected, fault = self._rejected.most_common(1), self._fault
        silent_s = now_s - (self._start_s if last is None else last)
        values = _frequency_values(rate, limits.expected_rate_hz)
        values.append(_kv('Time since last disparity (s)', float(silent_s)))
        values += _window_values('Latency', latency, 's')
        for name, window in stages.items():
            values += _window_values(f'Stage {name}', window.snapshot(), 's', ('mean', 'p95'))
        values += _window_values('Orthogonal residual', orthogonal, 'px', ('last', 'p50'))
        values += [_kv('Pixels valid (%)' if name == 'valid' else
                       f'Pixels rejected: {name} (%)', float(share))
                   for name, share in pixels.items()]
        values += [_kv('Outputs with subscribers', ', '.join(listening) or 'none'),
                   _kv('Pairs replaced unprocessed', replaced), _kv('Device', self._device),
                   _kv('Backend', self._backend)]
        warnings = []
        if limits.expected_rate_hz > 0 and rate.rate_hz < limits.expected_rate_hz:
            warnings.append(f'Rate {rate.rate_hz:.2f} Hz below {limits.expected_rate_hz:.2f} Hz')
        if limits.max_latency_s > 0 and latency and latency.p95 > limits.max_latency_s:
            warnings.append(f'P95 latency {latency.p95:.3f} s above {limits.max_latency_s:.3f} s')
        residual_px = orthogonal.p50 if orthogonal else 0.0
        if limits.max_orthogonal_px > 0 and residual_px > limits.max_orthogonal_px:
            warnings.append(f'Orthogonal residual {residual_px:.2f} px above '
                            f'{limits.max_orthogonal_px:.2f} px (calibration?)')
        level = DiagnosticStatus.WARN if warnings else DiagnosticStatus.OK
        if limits.stale_s > 0 and silent_s > limits.stale_s:
            since = ' since start-up' if last is None else ''
            if last_pair is not None and now_s - last_pair <= limits.stale_s:
                # Pairs arrive, yet nothing goes out: every pair is refused or fails.
                level = DiagnosticStatus.ERROR
                reason = (f'; most rejected: {rejected[0][0]} ({rejected[0][1]})'
                          if rejected else '')
                warnings.insert(0, f'Pairs arrive but no disparity for {silent_s:.1f} s'
                                f'{since}{reason}')
            else:  # the input status reports the silence as its error
                level = DiagnosticStatus.WARN
                warnings.insert(0, f'No disparity for {silent_s:.1f} s{since}: no input'
                                + self._refused_note())
        if fault is not None:
            level = DiagnosticStatus.ERROR
            warnings.insert(0, f'{fault}: every pixel published invalid')
        return DiagnosticStatus(
            name=self._names[1], values=values, level=level,
            message='; '.join(warnings) if warnings else 'Publishing disparity')
