"""A one-item, latest-wins slot and the worker thread that drains it.

The node's subscription callbacks put stereo pairs into a :class:`LatestSlot`; one
:class:`Worker` thread takes them out and runs the pipeline. A robot wants the newest
disparity, not a backlog: a pair put while an older one still waits replaces it, and
the replacement is reported so that the node can count the drop. Nothing here imports
rclpy, so it is tested without ROS.
"""
from __future__ import annotations

import threading
from typing import Any, Callable

#: How often (seconds) an idle worker looks at its stop flag; bounds the stop latency.
POLL_S = 0.05


class LatestSlot:
    """Holds at most one item; :meth:`put` replaces a waiting one (latest wins)."""

    def __init__(self):
        self._item: Any = None
        self._full = False
        self._closed = False
        self._replaced = 0
        self._cond = threading.Condition()

    def put(self, item: Any) -> bool:
        """Store ``item``; True when it replaced an item nobody had taken (a drop).

        After :meth:`close` the item is discarded and False returned.
        """
        with self._cond:
            if self._closed:
                return False
            replaced = self._full
            self._item, self._full = item, True
            self._replaced += replaced
            self._cond.notify()
            return replaced

    def take(self, timeout_s: float) -> tuple[bool, Any]:
        """``(True, item)`` as soon as one is stored, ``(False, None)`` after ``timeout_s``.

        Also returns ``(False, None)`` at once when the slot is closed.
        """
        with self._cond:
            self._cond.wait_for(lambda: self._full or self._closed, timeout=timeout_s)
            if self._closed or not self._full:
                return False, None
            item, self._item, self._full = self._item, None, False
            return True, item

    def close(self) -> None:
        """Drop any waiting item and wake a waiting :meth:`take`; later puts are ignored."""
        with self._cond:
            self._closed, self._item, self._full = True, None, False
            self._cond.notify_all()

    @property
    def replaced(self) -> int:
        """Items replaced before anyone took them, since construction."""
        with self._cond:
            return self._replaced


class Worker:
    """A daemon thread calling ``process(item)`` for every item taken from ``slot``.

    Args:
        slot: where the items come from.
        process: called in the worker thread, one item at a time.
        on_error: called in the worker thread with the item and the exception when
            ``process`` raises; the thread then goes on with the next item.
        name: the thread's name (shows in debuggers and thread dumps).
    """

    def __init__(self, *, slot: LatestSlot, process: Callable[[Any], None],
                 on_error: Callable[[Any, BaseException], None], name: str = 'worker'):
        self._slot, self._process, self._on_error = slot, process, on_error
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ok, item = self._slot.take(POLL_S)
            if not ok:
                continue
            try:
                self._process(item)
            except Exception as exc:  # one bad frame must not end the node
                try:
                    self._on_error(item, exc)
                except Exception:  # nor a failing report of it (e.g. during shutdown)
                    pass

    def stop(self, timeout_s: float = 1.0) -> bool:
        """Ask the thread to end, close the slot, wait up to ``timeout_s``.

        Returns True when the thread has ended. An item being processed is finished
        first (a flow computation cannot be interrupted); the thread is a daemon, so a
        longer one never keeps the process alive.
        """
        self._stop.set()
        self._slot.close()
        if self._thread.ident is not None:
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()
