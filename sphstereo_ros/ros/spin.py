"""The console-script life of a node: init, spin until Ctrl-C, clean shutdown, exit code.

Shared by ``disparity_node`` and ``sim_node`` (the Jazzy ``main(args=None)`` idiom).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException

from ..params import read_params_document


#: How long an exception from spinning may precede the context's shutdown by a SIGINT.
SHUTDOWN_GRACE_S = 1.0


def shutting_down(grace_s: float = SHUTDOWN_GRACE_S, context=None) -> bool:
    """True when the ROS ``context`` (None: the default one) is shut down now or within
    ``grace_s``.

    rclpy shuts the context down on SIGINT from a thread of its own, so the exception
    the signal caused inside a take can be raised a moment before ``rclpy.ok()`` turns
    false.
    """
    deadline = time.monotonic() + grace_s
    while rclpy.ok(context=context):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def ignore_interrupts() -> bool:
    """From now on SIGINT does nothing in this process (SIGTERM and SIGKILL still end
    it); only from the main thread, where Python handles signals. True if set."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return True


def spin_node(make_node: Callable[[], object], name: str, args=None, *,
              still_busy: Callable[[object], bool] = lambda node: False) -> int:
    """Run ``make_node()`` until Ctrl-C or ROS shutdown; return the exit code.

    0 after a clean shutdown; 1 when the node refuses a parameter at start-up
    (a ``ValueError``: one log line naming it, no traceback); 2 when ROS itself cannot
    start (e.g. a params file its parser refuses). When ``still_busy(node)`` holds
    after the node is destroyed (a worker thread inside a computation that cannot be
    interrupted), the process ends at once with the code rather than tearing the
    interpreter down under that thread.
    """
    logger = rclpy.logging.get_logger(logger_name(sys.argv if args is None else args, name))
    try:
        # Read here first: ROS's parser would wait on a FIFO for ever, and its errors take
        # two lines without saying what is wrong.
        for path in params_files(sys.argv if args is None else args):
            read_params_document(path)
    except ValueError as exc:
        logger.error(f'cannot start: {exc}')
        return 2
    try:
        rclpy.init(args=args)
    except Exception as exc:  # the rcl error text names the file and the line
        logger.error(f'cannot start: {exc}')
        return 2
    node, code = None, 0
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if node is None and isinstance(exc, ValueError) and rclpy.ok():
            logger.error(str(exc))  # ConfigError etc., at start-up
            code = 1
        elif not shutting_down():
            raise
        # Otherwise rclpy's SIGINT handler shuts the context down and its
        # KeyboardInterrupt landed inside a take or publish, where pybind11 turns it into
        # a RuntimeError: part of shutting down, not an error.
    finally:
        # Shutting down takes at most about a second (the worker's stop); a second
        # Ctrl-C meanwhile (an impatient user, a launcher forwarding the terminal's
        # SIGINT) must not break it off with a KeyboardInterrupt traceback.
        ignore_interrupts()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_interrupts()  # rclpy's shutdown puts back the handler it found
    if node is not None and still_busy(node):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def logger_name(arguments, name: str) -> str:
    """The logger name of the node ``name`` under the remaps of ROS ``arguments``
    (``-r __node:=stereo_front``, ``-r __ns:=/front``, also ``name:__node:=...``), as
    rclpy names a node's logger (``front.stereo_front``): a start-up error before the
    node exists carries its real name."""
    arguments, namespace = list(arguments), ''
    for i, word in enumerate(arguments[:-1]):
        if word not in ('-r', '--remap'):
            continue
        target, _, value = arguments[i + 1].partition(':=')
        node, _, key = target.rpartition(':')
        if node not in ('', name) or not value:
            continue
        if key in ('__node', '__name'):
            name = value
        elif key == '__ns':
            namespace = value
    return '.'.join([part for part in namespace.split('/') if part] + [name])


def params_files(arguments) -> list:
    """The files named by ``--params-file`` in ROS arguments."""
    arguments = list(arguments)
    return [arguments[i + 1] for i, word in enumerate(arguments[:-1])
            if word == '--params-file']
