"""The ``sphstereo`` command line: the package's pipeline on files and datasets.

Each subcommand lives in its own module with ``add_parser(subparsers)``; this
module collects them. ``main(argv=None)`` returns the exit code: 0 on success,
2 for bad input (a missing or unreadable file, an invalid parameter file, an
image that does not match the rig, an output the file system refuses), with one
line on stderr saying which; 130 after Ctrl-C and 143 after SIGTERM, with one line
too, once the subcommand has cleaned up what it had begun to write.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading

from . import bench, disparity, evaluate, generate, rectify
from .common import CliError

SUBCOMMANDS = (rectify, generate, disparity, evaluate, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='sphstereo',
        description='Omnidirectional stereo with baseline-aligned equirectangular '
                    'rectification (sphstereo_ros).')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for module in SUBCOMMANDS:
        module.add_parser(subparsers)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that its clean-up runs as for Ctrl-C."""


def _terminate(signum, frame):
    raise Terminated()


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return int(args.func(args) or 0)
    except (CliError, ValueError) as exc:
        print(f'sphstereo {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:  # an output the file system refuses (full, read-only, ...)
        where = f'{exc.filename}: ' if getattr(exc, 'filename', None) else ''
        print(f'sphstereo {args.command}: error: {where}{exc.strerror or exc}',
              file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        terminated = isinstance(exc, Terminated)
        print(f"\nsphstereo {args.command}: {'terminated' if terminated else 'interrupted'}",
              file=sys.stderr)
        return 143 if terminated else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)

