"""``windcomp record OUT [--topics ...]``: record topics into a rosbag2 (MCAP) bag, raw, crash-safe
to the last second (the recorder node: wind_node.live.recorder)."""

from __future__ import annotations

import argparse
import sys
import threading
import time

from wind_node.commands import positive_seconds
from wind_node.live.graph import Graph, install_stop_handlers
from wind_node.live.recorder import RecorderNode, full_topic_name


def _topic_name(text: str) -> str:
    """argparse type: a ROS topic name, resolved (``wind`` -> ``/wind``); a usage error
    otherwise (an invalid name would record nothing)."""
    try:
        return full_topic_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp record``."""
    p = parser
    p.add_argument('out', help='bag directory to write (must not exist)')
    p.add_argument(
        '--topics',
        nargs='+',
        type=_topic_name,
        default=None,
        metavar='TOPIC',
        help='topics to record (default: every topic)',
    )
    p.add_argument(
        '--exclude',
        nargs='+',
        type=_topic_name,  # resolved as --topics: `diagnostics` excludes /diagnostics
        default=['/rosout', '/parameter_events'],
        metavar='TOPIC',
    )
    p.add_argument('--compression', default='zstd', choices=('zstd', 'lz4', 'none'))
    p.add_argument(
        '--chunk-seconds',
        type=positive_seconds,
        default=0.5,
        help='flush + fsync interval (default 0.5 s): a power cut loses less than 1 s',
    )
    p.add_argument(
        '--duration',
        type=positive_seconds,
        default=None,
        metavar='S',
        help='stop after S seconds (> 0; default: until Ctrl-C / SIGTERM)',
    )
    p.add_argument('--domain-id', type=int, default=None, help='ROS domain id (default: ROS_DOMAIN_ID)')


def main(args: argparse.Namespace) -> int:
    """Record until --duration, SIGINT or SIGTERM; exit status 0, or 1 when the recording
    failed (full disk...: what was written is kept, ``windcomp recover OUT`` completes it)."""
    params = {
        'out': args.out,
        'compression': args.compression,
        'chunk_seconds': float(args.chunk_seconds),
        'exclude': list(args.exclude),
    }
    if args.topics:
        params['topics'] = list(args.topics)
    stop = threading.Event()
    install_stop_handlers(stop)
    with Graph(args.domain_id) as g:
        node = g.add(RecorderNode('recorder', params, context=g.context))
        g.start()
        print(f'recording to {args.out} (Ctrl-C to stop)', file=sys.stderr)
        t0 = time.monotonic()
        last = t0
        while not stop.wait(0.2):
            now = time.monotonic()
            if args.duration is not None and now - t0 >= args.duration:
                break
            if now - last >= 5.0:
                last = now
                print(
                    f'record: {node.total} messages on {len(node.counts)} topics'
                    + (f' (STOPPED: {node.dropped} dropped)' if node.failed else ''),
                    file=sys.stderr,
                )
        g.close()
        per = ', '.join(f'{t} {n}' for t, n in sorted(node.counts.items()))
        if node.failed:
            print(
                f'record: FAILED: {node.failed}; {node.dropped} messages dropped after the ' f'failure',
                file=sys.stderr,
            )
            return 1
        print(f'recorded {node.total} messages -> {args.out} ({per or "no topics"})')
    return 0
