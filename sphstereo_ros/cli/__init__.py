"""The ``sphstereo`` command line: the package's pipeline on files and datasets.

Each subcommand lives in its own module with ``add_parser(subparsers)``; this
module collects them. ``main(argv=None)`` returns the exit code: 0 on success,
2 for bad input (a missing or unreadable file, an invalid parameter file, an
image that does not match the rig), with one line on stderr saying which.
"""
from __future__ import annotations

import argparse
import sys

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


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CliError, ValueError) as exc:
        print(f'sphstereo {args.command}: error: {exc}', file=sys.stderr)
        return 2

