"""``sphstereo bag``: the pipeline over a rosbag2, the node's outputs into another."""
from __future__ import annotations

import sys
import time

from ..params import ConfigError, load_params_file
from .common import CliError

HELP = "run the pipeline over a rosbag2's camera topics and write the node's outputs to one"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser('bag', help=HELP, description=HELP + ' (docs/node.md, '
                                   '"Recordings").')
    parser.add_argument('input', metavar='IN', help='rosbag2 folder (MCAP or sqlite3)')
    parser.add_argument('--params', required=True,
                        help="parameter YAML of the rig and the node's settings (its "
                        'topics.*, outputs, sync and pipeline keys)')
    parser.add_argument('--out', required=True, help='new rosbag2 folder for the outputs')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                        help="OUT's storage format (default mcap, Jazzy's default)")
    parser.add_argument('--cam0-topic', help='cam0 topic (default: topics.cam0_image)')
    parser.add_argument('--cam1-topic', help='cam1 topic (default: topics.cam1_image)')
    parser.add_argument('--copy-inputs', action='store_true',
                        help="copy every topic of IN into OUT too, as it is (the cameras, "
                        "their CameraInfo, a synthetic recording's gt/disparity), so that OUT "
                        'replays alone and sphstereo eval --bag can score it')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    parser.set_defaults(func=run)


def _progress(quiet: bool, *, force: bool = False, clock=time.perf_counter):
    """The progress line's callable (None with ``quiet``, or off a terminal unless
    ``force``): a bar over the recording's time, pairs done, their rate and the time
    left at that rate."""
    if quiet or not (force or sys.stderr.isatty()):
        return None
    start = clock()

    def report(done_ns: int, total_ns: int, pairs: int) -> None:
        width, share = 24, min(1.0, done_ns / max(1, total_ns))
        filled = int(width * share)
        elapsed = clock() - start
        rate = pairs / elapsed if elapsed > 0 else 0.0
        left = elapsed * (1.0 - share) / share if share > 0 else float('nan')
        print(f'\r[{"#" * filled}{"-" * (width - filled)}] {pairs} pairs, {rate:.1f}/s, '
              f'{left:.0f} s left', end='', file=sys.stderr, flush=True)
    return report


def run(args) -> int:
    from ..ros.recording import BagError, BagSummary, process_bag  # rclpy, rosbags: here
    params = load_params_file(args.params)
    report = _progress(args.quiet)
    summary = BagSummary()
    try:
        process_bag(args.input, args.out, params, storage=args.storage,
                    copy_inputs=args.copy_inputs, cam_topics=(args.cam0_topic, args.cam1_topic),
                    progress=report, summary=summary)
    except (BagError, ConfigError, ValueError) as exc:
        raise CliError(str(exc)) from None
    except KeyboardInterrupt:
        print(f'{summary.pairs} pairs done; nothing written to {args.out}', file=sys.stderr)
        raise
    finally:
        if report is not None:
            print(file=sys.stderr)
    dropped = ', '.join(f'{reason} {count}' for reason, count in summary.dropped.items())
    rate = summary.pairs / summary.seconds if summary.seconds > 0 else float('nan')
    print(f'{summary.pairs} pairs, {summary.outputs_written} messages written to '
          f'{summary.out} ({rate:.2f} pairs/s; {summary.setup_seconds:.1f} s to start); '
          f'dropped: {dropped or "none"}')
    return 0
