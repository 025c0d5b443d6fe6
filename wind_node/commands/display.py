"""``windcomp display [--config CFG]``: subscribe to the running graph and serve the cabin web
display, the IWG1 UDP feed and a Foxglove WebSocket server (all on 127.0.0.1 unless configured
otherwise; the display node: wind_node.live.display.node)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from wind_node.live.display.options import add_display_options, display_params_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp display``."""
    add_display_options(parser)


def main(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM; exit status 0, 2 for bad parameters, 1 when a server cannot
    start (a port in use)."""
    try:
        params = display_params_from_args(args)
    except ValueError as exc:
        print(f'windcomp display: {exc}', file=sys.stderr)
        return 2
    import rclpy

    from wind_node.live.display.node import start_display
    from wind_node.live.graph import dds_environment, freeze_heap, thaw_heap

    done = threading.Event()

    def _quit(*_):
        done.set()

    dds_environment()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    # Our handlers (after rclpy's): a signal during start-up still ends cleanly.
    old = {s: signal.signal(s, _quit) for s in (signal.SIGINT, signal.SIGTERM)}
    handle = None
    try:
        try:
            handle = start_display(ctx, params)
        except ValueError as exc:
            print(f'windcomp display: {exc}', file=sys.stderr)
            return 1
        print(handle.node.describe(), flush=True)
        freeze_heap(full=True)  # its servers are up: no full collection of them while it shows
        while not done.wait(0.5):
            pass
        return 0
    finally:
        thaw_heap()
        if handle is not None:
            handle.stop()
        for s, h in old.items():
            signal.signal(s, h)
        rclpy.shutdown(context=ctx)
