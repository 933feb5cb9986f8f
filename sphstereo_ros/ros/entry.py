"""The console scripts of the nodes, quiet from their first instant.

A node's module imports rclpy, numpy and OpenCV, which takes most of a second. A Ctrl-C
or SIGTERM in that time would end the process with a KeyboardInterrupt traceback; here
it ends it at once with exit code 0, as a Ctrl-C does later (``spin.spin_node``). This
module imports nothing heavy itself.
"""
from __future__ import annotations

import signal
import sys


#: The signals :func:`_quiet_exit` has taken (a library may turn its SystemExit into
#: another exception on the way out of an import: rclpy's C extension gives an
#: ImportError).
_SIGNALLED = []


def _quiet_exit(signum, frame):
    _SIGNALLED.append(signum)
    raise SystemExit(0)


def _run(load) -> None:
    handled = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.signal(signum, _quiet_exit) for signum in handled}
    try:
        main = load()
    except KeyboardInterrupt:  # a signal that came before the handlers were set
        sys.exit(0)
    except Exception:
        if _SIGNALLED:  # the signal's exit, turned into another exception by an import
            sys.exit(0)
        raise
    for signum, handler in previous.items():
        signal.signal(signum, handler)
    sys.exit(main())


def disparity_node() -> None:
    """``disparity_node``."""
    def load():
        from .disparity_node import main
        return main
    _run(load)


def sim_node() -> None:
    """``sim_node``."""
    def load():
        from .sim_node import main
        return main
    _run(load)


def managed_disparity_node() -> None:
    """``managed_disparity_node``: disparity_node as a lifecycle node."""
    def load():
        from .managed_node import main
        return main
    _run(load)
