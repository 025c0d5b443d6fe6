"""``windcomp diagnose RECORDING --config CFG [--simulation SIM] --report R.json
[--write-config FITTED]``: the mismatch diagnosis from the command line.

RECORDING is a rosbag2/MCAP recording, or an NCAR RAF netCDF file (``.nc``), whose stored
solution (TASX, ATTACK, SSLIP, wind, ATX) can be the reference with ``--against-solution``.
Plots (residual against each explanation's driver, before and after) are written next to the
report as ``<report stem>_<rank>_<effect>.png`` unless ``--no-plots``.
"""

from __future__ import annotations

import argparse
import os
import sys

from wind_node.analysis.diagnosis.core import Options, diagnose
from wind_node.analysis.diagnosis.recording import read_recording
from wind_node.physics.installation import Installation


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp diagnose``."""
    parser.add_argument("recording", help="recording: rosbag2 directory / .mcap file, or NCAR RAF .nc")
    parser.add_argument("--config", required=True, help="installation file (ROS 2 parameters YAML)")
    parser.add_argument(
        "--simulation",
        metavar="SIM_BAG",
        help="a simulated recording of the same flight to compare with (default: "
        "simulate the recording from its own trajectory)",
    )
    parser.add_argument(
        "--against-solution",
        action="store_true",
        help="compare with the solution stored in the recording (NCAR netCDF only)",
    )
    parser.add_argument("--report", required=True, metavar="REPORT.json", help="JSON report to write")
    parser.add_argument(
        "--write-config",
        metavar="FITTED_CFG",
        help="write the installation file with the fitted effect(s) applied",
    )
    parser.add_argument("--no-plots", action="store_true", help="do not write the PNG plots")
    parser.add_argument("--block-s", type=float, default=1.0, help="averaging block, s (default 1)")
    parser.add_argument(
        "--wind-window-s",
        type=float,
        default=180.0,
        help="mean wind taken as steady over windows of about this length, s (default 180)",
    )
    parser.add_argument(
        "--folds", type=int, default=5, help="cross-validation folds by manoeuvre (default 5)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress or summary on the terminal")


def main(args: argparse.Namespace) -> int:
    """Diagnose, write the report (and plots, and the fitted file); exit status 0 (bad input: a
    ValueError, one line, exit 2)."""
    from wind_node.io.config import load_config, save_config

    quiet = bool(getattr(args, "quiet", False))

    def progress(msg):
        if not quiet:
            print(f"diagnose: {msg}", file=sys.stderr, flush=True)

    if args.block_s <= 0 or args.wind_window_s <= 0 or args.folds < 2:
        raise ValueError("--block-s and --wind-window-s must be > 0 and --folds >= 2")
    inst: Installation = load_config(args.config)
    streams, solution = read_recording(args.recording, progress)
    if args.against_solution and solution is None:
        raise ValueError("--against-solution needs a recording that stores a solution (NCAR netCDF)")
    sim_streams = None
    if args.simulation:
        sim_streams, _ = read_recording(args.simulation, progress)
    if args.against_solution and sim_streams is not None:
        raise ValueError("give either --simulation or --against-solution, not both")
    opt = Options(block_s=args.block_s, window_s=args.wind_window_s, folds=args.folds)
    d = diagnose(
        streams,
        inst,
        simulation=sim_streams,
        solution=solution if args.against_solution else None,
        options=opt,
        progress=progress,
        name=os.path.basename(os.path.normpath(args.recording)),
    )
    from wind_node.analysis.diagnosis import report as R

    report_dir = os.path.dirname(os.path.abspath(args.report))
    if not os.path.isdir(report_dir):
        raise ValueError(f"{args.report}: directory {report_dir} does not exist")
    plots = {}
    if not args.no_plots and d.explanations:
        stem = os.path.splitext(args.report)[0]
        R.build(d)
        plots = R.make_plots(d, stem)
    rep = R.build(d, plots)
    R.write_json(rep, args.report)
    if args.write_config:
        lines = [f"written by windcomp diagnose from {args.config} and {args.recording}"]
        for e in rep["explanations"]:
            lines.append(
                f"{e['effect']}: "
                + ", ".join(f"{n} {v['from']} -> {v['to']}" for n, v in e["changes"].items())
            )
        if not rep["explanations"]:
            lines.append("no effect fitted: the installation is unchanged")
        save_config(d.inst_fit, args.write_config, template=args.config, comment="\n".join(lines))
    if not quiet:
        print(R.summary(d, rep, args.write_config, args.report))
    return 0
