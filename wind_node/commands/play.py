"""``windcomp play BAG [--rate R] [--loop]``: republish a recording with its recorded timing
(the player node: wind_node.live.player)."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time

from msgs_adapters.topics import CLOCK_TOPIC
from wind_node.commands import positive_seconds
from wind_node.live.graph import Graph
from wind_node.live.player import PlayerNode, check_pace
from wind_node.live.replay import NS, bag_message_counts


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
        help='with --rate 0: stay within --pace-window seconds of this topic\'s stamps (a topic '
        'of the bag or a wind node output, e.g. /wind)',
    )
    p.add_argument(
        '--pace-window',
        type=positive_seconds,
        default=1.0,
        metavar='S',
        help='seconds of recording the player may run ahead of --pace-topic (default 1)',
    )
    p.add_argument(
        '--wait-subscribers',
        type=float,
        default=2.0,
        metavar='S',
        help='wait up to S seconds for subscribers before playing (default 2; 0 = do not wait)',
    )
    p.add_argument('--domain-id', type=int, default=None, help='ROS domain id (default: ROS_DOMAIN_ID)')


def main(args: argparse.Namespace) -> int:
    """Play to the end (or, with ``--loop``, until SIGINT/SIGTERM); exit status 0 (a failed
    replay is a ValueError: one line, exit 2). A bag with nothing to play ends at once; with
    ``--loop`` it is refused."""
    if not (math.isfinite(args.rate) and args.rate >= 0):
        raise ValueError(f'--rate must be a finite number >= 0, not {args.rate}')
    if not (math.isfinite(args.wait_subscribers) and args.wait_subscribers >= 0):
        raise ValueError(
            f'--wait-subscribers must be a finite number of seconds >= 0, not {args.wait_subscribers}'
        )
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
    # before ROS: one-line errors for a missing, empty or broken bag, a pace topic never heard
    counts = bag_message_counts(args.bag)
    check_pace(args.bag, counts, args.pace_topic, args.pace_window)
    missing = [t for t in args.topics or () if t not in counts]
    if missing:
        raise ValueError(f'{args.bag}: no topic {", ".join(missing)} in the bag')
    played = [t for t in args.topics or counts if t != CLOCK_TOPIC]  # the player's exclude
    if not sum(counts[t] for t in played):
        if args.loop:  # a loop of nothing: refused, it could only spin or sleep forever
            raise ValueError(f'{args.bag}: no message to play (--loop needs at least one)')
        print('played 0 messages (the bag holds none to play)')
        return 0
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
