"""Pairing of the two cameras' messages by header stamp.

Plain Python, no rclpy node: callbacks hand in ``(camera, stamp_ns, payload)`` and get
back the pairs that the message completes. Each camera's stamps must increase; a
message whose stamp is not later than its camera's previous one is dropped and
counted, as is a message without a stamp (0).

Both modes run one rule over the two queues (oldest first). Let ``a`` be the older
and ``b`` the newer of the two queue heads:

- if ``b - a > tolerance``, ``a`` can never be paired (every later message of the
  other camera is later than ``b``) and is dropped;
- if ``a == b``, they are paired;
- otherwise the message after ``a`` on its camera decides: if it is closer to ``b``,
  ``a`` is dropped; if not, ``(a, b)`` is the closest pair either message can get,
  since later messages only move further away. Until that next message arrives,
  the pair waits.

Exact mode is this rule with a tolerance of 0. In approximate mode a pair whose
stamps differ therefore comes out one frame of the earlier camera late, the price of
never pairing a message with a worse partner than a later one would have been
(message_filters' ApproximateTime waits in the same way). Messages are never reused;
each queue holds at most ``queue_size`` messages, the oldest dropped first.
"""
from __future__ import annotations

import numbers
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Pair:
    """Two messages paired by stamp; stamps in nanoseconds."""

    stamp0_ns: int
    stamp1_ns: int
    payload0: Any
    payload1: Any


@dataclass(frozen=True)
class SyncStats:
    """Counters since start-up; tuples are indexed by camera (0, 1)."""

    pairs: int
    dropped: tuple[int, int]       # queued messages that never found a partner
    backwards: tuple[int, int]     # stamp not later than the camera's previous one
    zero_stamps: tuple[int, int]   # stamp 0 (unset) or negative
    queued: tuple[int, int]        # messages waiting now


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def stamp_to_ns(stamp) -> int:
    """Nanoseconds of a builtin_interfaces/Time (``sec``, ``nanosec``)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class StereoSync:
    """Thread-safe pairing of cam0 and cam1 messages (see the module docstring).

    Args:
        approximate: pair stamps that differ by up to ``tolerance_s``; False pairs
            identical stamps only and ignores ``tolerance_s``.
        tolerance_s: largest stamp difference of a pair in seconds, >= 0.
        queue_size: most messages kept per camera while waiting, >= 1.
    """

    def __init__(self, *, approximate: bool = False, tolerance_s: float = 0.0,
                 queue_size: int = 10):
        if not (tolerance_s >= 0.0 and tolerance_s < float('inf')):
            raise ValueError(f'tolerance_s must be a finite number >= 0, got {tolerance_s}')
        if not _is_int(queue_size) or queue_size < 1:
            raise ValueError(f'queue_size must be an integer >= 1, got {queue_size!r}')
        self._tolerance_ns = round(tolerance_s * 1e9) if approximate else 0
        self._queue_size = queue_size
        self._lock = threading.Lock()
        self._queues = (deque(), deque())
        self._last_ns = [None, None]
        self._pairs = 0
        self._dropped = [0, 0]
        self._backwards = [0, 0]
        self._zero = [0, 0]

    def add(self, cam: int, stamp_ns: int, payload: Any) -> list[Pair]:
        """Queue one message of camera ``cam`` (0 or 1) stamped ``stamp_ns`` (int, ns).

        Returns:
            the pairs this message completes, oldest first (in exact mode at most
            one; in approximate mode a late message can settle two); usually empty.
        """
        if not _is_int(cam) or cam not in (0, 1):
            raise ValueError(f'cam must be 0 or 1, got {cam!r}')
        if not _is_int(stamp_ns):
            raise ValueError(f'stamp_ns must be an integer, got {type(stamp_ns).__name__}')
        stamp_ns = int(stamp_ns)
        with self._lock:
            if stamp_ns <= 0:
                self._zero[cam] += 1
                return []
            last = self._last_ns[cam]
            if last is not None and stamp_ns <= last:
                self._backwards[cam] += 1
                return []
            self._last_ns[cam] = stamp_ns
            queue = self._queues[cam]
            queue.append((stamp_ns, payload))
            if len(queue) > self._queue_size:
                queue.popleft()
                self._dropped[cam] += 1
            return self._match()

    def _match(self) -> list[Pair]:
        pairs = []
        queues = self._queues
        while queues[0] and queues[1]:
            head0, head1 = queues[0][0][0], queues[1][0][0]
            older, newer_ns = (0, head1) if head0 < head1 else (1, head0)
            gap = abs(head0 - head1)
            if gap > self._tolerance_ns:
                self._drop_head(older)
            elif gap == 0:
                pairs.append(self._pop_pair())
            elif len(queues[older]) < 2:
                break  # the older camera's next message decides
            elif abs(queues[older][1][0] - newer_ns) < gap:
                self._drop_head(older)
            else:
                pairs.append(self._pop_pair())
        return pairs

    def _drop_head(self, cam: int) -> None:
        self._queues[cam].popleft()
        self._dropped[cam] += 1

    def _pop_pair(self) -> Pair:
        (stamp0, payload0), (stamp1, payload1) = (q.popleft() for q in self._queues)
        self._pairs += 1
        return Pair(stamp0, stamp1, payload0, payload1)

    def reset(self) -> None:
        """Forget queued messages and previous stamps (after a clock jump); keep counters.

        Queued messages are counted as dropped.
        """
        with self._lock:
            for cam, queue in enumerate(self._queues):
                self._dropped[cam] += len(queue)
                queue.clear()
            self._last_ns = [None, None]

    @property
    def stats(self) -> SyncStats:
        """A consistent snapshot of the counters."""
        with self._lock:
            return SyncStats(pairs=self._pairs, dropped=tuple(self._dropped),
                             backwards=tuple(self._backwards), zero_stamps=tuple(self._zero),
                             queued=tuple(len(q) for q in self._queues))
