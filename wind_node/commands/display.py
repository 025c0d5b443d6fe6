"""``windcomp display [--config CFG]``: subscribe to the running graph and serve the cabin web
display, the IWG1 UDP feed and a Foxglove WebSocket server (all on 127.0.0.1 unless configured
otherwise; the display node: wind_node.live.display.node)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from wind_node.live.display.options import add_display_options, display_params_from_args
from wind_node.live.display.params import DisplayParams


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp display``."""
    add_display_options(parser)


def _error(exc: object) -> int:
    """The one-line error of wind_node.cli (``windcomp display: error: ...``), exit status 2."""
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    print(f'windcomp display: error: {msg}', file=sys.stderr)
    return 2


def main(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM; exit status 0, or 2 with one line on stderr for bad
    parameters, nothing to serve, or a server that cannot start (host:port in use, unknown host)."""
    try:
        params = display_params_from_args(args)
        p = DisplayParams.from_mapping(params)
        if not (p.web_enable or p.iwg1_enable or p.foxglove_enable):
            # it would subscribe and serve nobody until killed
            raise ValueError(
                'nothing to serve: the web display, IWG1 and Foxglove are all disabled '
                '(--no-web, --no-iwg1, --no-foxglove or the config\'s *_enable: false)'
            )
    except ValueError as exc:
        return _error(exc)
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
            return _error(exc)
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
