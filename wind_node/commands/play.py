"""``windcomp play BAG [--rate R] [--loop]``: republish a recording with its recorded timing
(the player node: wind_node.live.player)."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time

from wind_node.live.graph import Graph
from wind_node.live.player import PlayerNode
from wind_node.live.replay import NS, bag_topic_types


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp play``."""
    p = parser
    p.add_argument('bag', help='recording to play (rosbag2 directory or .mcap)')
    p.add_argument(
        '--rate',
        type=float,
        default=1.0,
        help='speed factor over recorded time (0 = as fast as possible; default 1)',
    )
    p.add_argument('--loop', action='store_true', help='start again at the end')
    p.add_argument(
        '--topics', nargs='+', default=None, metavar='TOPIC', help='topics to play (default: all but /clock)'
    )
    p.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    p.add_argument(
        '--exact',
        action='store_true',
        help='publish the stored payload bytes (default: the decoded values re-encoded, '
        'several times faster)',
    )
    p.add_argument(
        '--pace-topic',
        default='',
        metavar='TOPIC',
        help='with --rate 0: stay within --pace-window seconds of this topic\'s stamps',
    )
    p.add_argument('--pace-window', type=float, default=1.0)
    p.add_argument(
        '--wait-subscribers',
        type=float,
        default=2.0,
        metavar='S',
        help='wait up to S seconds for subscribers before playing (default 2)',
    )
    p.add_argument('--domain-id', type=int, default=None, help='ROS domain id (default: ROS_DOMAIN_ID)')


def main(args: argparse.Namespace) -> int:
    """Play to the end (or, with ``--loop``, until SIGINT/SIGTERM); exit status 0 (a failed
    replay is a ValueError: one line, exit 2)."""
    params = {
        'bag': args.bag,
        'rate': float(args.rate),
        'loop': bool(args.loop),
        'clock': not args.no_clock,
        'pace_topic': args.pace_topic,
        'pace_window_s': float(args.pace_window),
        'wait_for_subscribers_s': float(args.wait_subscribers),
        'exact_bytes': bool(args.exact),
    }
    if args.topics:
        params['topics'] = list(args.topics)
    if not (math.isfinite(args.rate) and args.rate >= 0):
        raise ValueError(f'--rate must be a finite number >= 0, not {args.rate}')
    bag_topic_types(args.bag)  # one-line error for a missing, empty or broken bag before ROS
    stop = threading.Event()
    with Graph(args.domain_id) as g:
        node = g.add(PlayerNode('player', params, context=g.context))
        g.start()
        _install_stop(stop)
        t0 = time.monotonic()
        last = t0
        while not node.done.wait(0.2):
            if stop.is_set():
                break
            if time.monotonic() - last >= 5.0:
                last = time.monotonic()
                print(f'play: {node.published} messages in {last - t0:.0f} s', file=sys.stderr)
        node.stop()
        span = ((node.last_ns or 0) - (node.first_ns or 0)) / NS
        print(
            f'played {node.published} messages ({span:.1f} s of recording, {node.loops} '
            f'loop(s)) in {time.monotonic() - t0:.1f} s'
        )
        if node.error:
            raise ValueError(node.error)
    return 0


def _install_stop(event: threading.Event) -> None:
    # a replay holds no file open for writing: one signal ends it, no second-signal exit
    def handler(signum, frame):
        event.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, handler)
        except ValueError:  # not the main thread
            pass
