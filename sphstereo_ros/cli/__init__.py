"""The ``sphstereo`` command line: the package's pipeline on files and datasets.

Each subcommand lives in its own module with ``add_parser(subparsers)``; this
module collects them. ``main(argv=None)`` returns the exit code: 0 on success,
2 for bad input (a missing or unreadable file, an invalid parameter file, an
image that does not match the rig, an output the file system refuses), with one
line on stderr saying which; 130 after Ctrl-C and 143 after SIGTERM, with one line
too, once the subcommand has cleaned up what it had begun to write. A Python warning
raised meanwhile (a library's ``UserWarning``, say) is one line too, ``sphstereo
COMMAND: warning: ...``, printed once per text.

Importing this package is cheap: the subcommands (numpy, OpenCV, torch for RAFT) are
imported by :func:`main`, after its signal handlers are in place, so that a Ctrl-C in
the first moments ends with the same one line as later. The console script is
:func:`console_main`.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import warnings


class CliError(Exception):
    """Bad input on the command line; the message says which file and why."""


def subcommands() -> tuple:
    """The subcommand modules, in the order of ``sphstereo --help``."""
    from . import bag, bench, calibrate, disparity, evaluate, generate, mask, rectify
    return (rectify, generate, disparity, evaluate, bag, calibrate, mask, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='sphstereo',
        description='Omnidirectional stereo with baseline-aligned equirectangular '
                    'rectification (sphstereo_ros).')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for module in subcommands():
        module.add_parser(subparsers)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that its clean-up runs as for Ctrl-C."""


def _terminate(signum, frame):
    _CONSOLE['signalled'] = signum
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


#: The console script's state: once its work is over, a signal ends the process at once
#: with its line (nothing is left to clean up), instead of raising where nothing catches.
#: ``signalled`` is the last signal raised into the work: a library that turns the
#: exception into another on its way out (numpy's ``tofile`` gives a TypeError) still
#: ends as that signal, not as an error.
_CONSOLE = {'active': False, 'working': False, 'signalled': None}


def _console_signal(signum, frame):
    if _CONSOLE['working']:
        _CONSOLE['signalled'] = signum
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
    word, code = ('terminated', 143) if signum == signal.SIGTERM else ('interrupted', 130)
    _end(code, f'sphstereo: {word}')


def main(argv=None) -> int:
    """The command line; returns the exit code (module docstring)."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        if _CONSOLE['active']:  # kept after main returns: see console_main
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, _console_signal)
        else:
            previous = {signum: signal.signal(signum, _terminate)
                        for signum in (signal.SIGINT, signal.SIGTERM)}
    state = {'command': 'sphstereo'}
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warnings(state)
            return _run(argv, state)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _run(argv, state: dict) -> int:
    _CONSOLE['signalled'] = None
    try:
        try:
            _CONSOLE['working'] = True  # a signal from here on raises where the work is
            args = build_parser().parse_args(argv)
            state['command'] = f'sphstereo {args.command}'
            return int(args.func(args) or 0)
        except Exception:
            if _CONSOLE['signalled'] is None:
                raise
            # the signal's exception, turned into another by a library on its way out
            raise (Terminated() if _CONSOLE['signalled'] == signal.SIGTERM
                   else KeyboardInterrupt()) from None
    except (CliError, ValueError) as exc:
        print(f"{state['command']}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output the file system refuses (full, read-only, ...)
        where = f'{exc.filename}: ' if getattr(exc, 'filename', None) else ''
        print(f"{state['command']}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        word = 'terminated' if isinstance(exc, Terminated) else 'interrupted'
        print(f"\n{state['command']}: {word}", file=sys.stderr)
        return 143 if word == 'terminated' else 130
    finally:
        _CONSOLE['working'] = False


def _one_line_warnings(state: dict):
    """A ``warnings.showwarning`` that prints each text once, on one line, after the
    command's name (the default adds the source line of the warning as a second)."""
    shown = set()

    def show(message, category, filename, lineno, file=None, line=None):
        text = ' '.join(str(message).split())
        if text not in shown:
            shown.add(text)
            print(f"{state['command']}: warning: {text}", file=sys.stderr)
    return show


def console_main() -> None:
    """The ``sphstereo`` console script: :func:`main`, then the process ends at once.

    Its SIGINT and SIGTERM handlers are set first and stay: while the work runs they raise
    where it is (its clean-up runs, then one line and 130 or 143); before and after it
    they end the process with that line. Its outputs are complete and closed when
    :func:`main` returns; ending with ``os._exit`` skips the interpreter's tear-down of
    torch and OpenCV (up to a second), during which a signal would otherwise kill the
    process with no word.
    """
    _CONSOLE['active'] = True
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _console_signal)
    try:
        code = main()
    except KeyboardInterrupt as exc:  # landed as the work ended, outside its handlers
        _CONSOLE['working'] = False
        terminated = isinstance(exc, Terminated)
        _end(143 if terminated else 130,
             f"sphstereo: {'terminated' if terminated else 'interrupted'}")
    _end(code)


def _end(code: int, line: str | None = None) -> None:
    if line:
        print(f'\n{line}', file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
