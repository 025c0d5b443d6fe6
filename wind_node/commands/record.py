"""``windcomp record OUT [--topics ...]``: record topics into a rosbag2 (MCAP) bag, raw, crash-safe
to the last second (the recorder node: wind_node.live.recorder)."""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time

from wind_node.live.graph import Graph, install_stop_handlers
from wind_node.live.recorder import RecorderNode


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp record``."""
    p = parser
    p.add_argument('out', help='bag directory to write (must not exist)')
    p.add_argument(
        '--topics', nargs='+', default=None, metavar='TOPIC', help='topics to record (default: every topic)'
    )
    p.add_argument('--exclude', nargs='+', default=['/rosout', '/parameter_events'], metavar='TOPIC')
    p.add_argument('--compression', default='zstd', choices=('zstd', 'lz4', 'none'))
    p.add_argument(
        '--chunk-seconds',
        type=float,
        default=0.5,
        help='flush + fsync interval (default 0.5 s): a power cut loses less than 1 s',
    )
    p.add_argument(
        '--duration',
        type=float,
        default=0.0,
        metavar='S',
        help='stop after S seconds (default: until Ctrl-C / SIGTERM)',
    )
    p.add_argument('--domain-id', type=int, default=None, help='ROS domain id (default: ROS_DOMAIN_ID)')


def main(args: argparse.Namespace) -> int:
    """Record until --duration, SIGINT or SIGTERM; exit status 0, or 1 when the recording
    failed (full disk...: what was written is kept, ``windcomp recover OUT`` completes it)."""
    if not (math.isfinite(args.duration) and args.duration >= 0):
        raise ValueError(f'--duration must be a finite number of seconds >= 0, not {args.duration}')
    if not (math.isfinite(args.chunk_seconds) and args.chunk_seconds > 0):
        raise ValueError(f'--chunk-seconds must be a finite number > 0, not {args.chunk_seconds}')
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
            if args.duration and now - t0 >= args.duration:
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
