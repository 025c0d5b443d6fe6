"""``windcomp process IN_BAG --config CFG --out OUT_BAG``: the estimator over a recording
(wind_node.analysis.processing); several recordings, or a folder of them, make a campaign
(wind_node.analysis.campaign)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from wind_node.analysis.campaign import add_campaign_options
from wind_node.analysis.processing import ProcessError, process_recording
from wind_node.commands import positive_seconds
from wind_node.io.config import load_config, load_sigmas


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp process``."""
    p = parser
    p.add_argument(
        "input",
        nargs="*",
        help="input recording (rosbag2 directory or .mcap); several, or a "
        "folder of them, make a campaign (wind_node.analysis.campaign)",
    )
    p.add_argument(
        "--config",
        help="installation file (ROS 2 parameters YAML); in a campaign the "
        "default is each flight's installation.yaml beside its recording",
    )
    p.add_argument(
        "--out",
        required=True,
        help="output bag directory (must not exist); in a campaign " "the directory of the output bags",
    )
    p.add_argument(
        "--window",
        type=_window_seconds,
        default=120.0,
        help="seconds of recording per processing window (at least 1)",
    )
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    add_campaign_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _window_seconds(text: str) -> float:
    """argparse type of --window: seconds >= 1 (a window shorter than that holds a few scans, and
    1e-9 s made 10^10 windows of a 15-s recording: no end)."""
    value = positive_seconds(text)
    if value < 1.0:
        raise argparse.ArgumentTypeError(f"must be at least 1 s, not {text}")
    return value


class _Terminated(KeyboardInterrupt):
    """SIGTERM raised as Ctrl-C is: the same clean-up (the writer child stopped, the partial
    output removed) instead of a death that leaves both behind; the cli exits 143 on it."""

    exit_status = 143


def _terminated(signum, frame) -> None:
    raise _Terminated()


def main(args: argparse.Namespace) -> int:
    """Process one recording (or run the campaign); exit status 0 (bad input: one line, exit 2)."""
    from wind_node.analysis import campaign

    inputs = args.input
    if not inputs and not args.list:
        raise ProcessError("no input recording given")
    if len(inputs) > 1 or args.list or campaign.is_campaign_input(inputs[0]):
        if args.jobs is not None and args.jobs < 1:
            raise ProcessError(f"--jobs must be >= 1, got {args.jobs}")
        return campaign.campaign_main(
            "process",
            inputs,
            args.out,
            args.config,
            args.list,
            args.jobs,
            args.scheduler,
            options={"window": args.window, "compression": args.compression},
            quiet=args.quiet,
        )
    if not args.config:
        raise ProcessError("--config is required (the installation file of the recording)")
    inst = load_config(args.config)
    sigmas = load_sigmas(args.config)
    progress = None
    if not args.quiet:

        def progress(n, win):
            print(f"  {n} samples processed (to t = {win.stop_ns / 1e9:.1f} s)", file=sys.stderr)

    from wind_node.io.bag import BagWriteError
    from wind_node.io.bag.writer import remove_failed_output

    # signal handlers can be set only in the main thread (a test may run main elsewhere)
    main_thread = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    try:
        with remove_failed_output(args.out):  # a failed run leaves nothing that blocks a rerun
            res = process_recording(
                inputs[0], inst, args.out, args.window, args.compression, progress, sigmas
            )
    except BagWriteError as exc:  # the writer's message offers `recover`; here the output is gone
        why = getattr(exc, "reason", None) or "writing failed"
        raise ProcessError(
            f"{args.out}: {why}; the output was removed (process again once there is room)"
        ) from exc
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old_term)
    bad = ", ".join(f"{k} {v}" for k, v in sorted(res["flags"].items())) or "none"
    dropped = ", ".join(f"{k} {v}" for k, v in sorted(res.get("inputs", {}).items())) or "none"
    print(
        f"processed {res['samples']} samples in {res['seconds']:.2f} s -> {args.out}; flagged: {bad}; "
        f"inputs: {dropped}"
    )
    return 0
