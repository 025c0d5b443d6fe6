"""``windcomp diagnose RECORDING --config CFG [--simulation SIM] --report R.json
[--write-config FITTED]``: the mismatch diagnosis from the command line.

RECORDING is a rosbag2/MCAP recording, or an NCAR RAF netCDF file (``.nc``), whose stored
solution (TASX, ATTACK, SSLIP, wind, ATX) can be the reference with ``--against-solution``.
Plots (residual against each explanation's driver, before and after) are written next to the
report as ``<report stem>_<rank>_<effect>.png`` unless ``--no-plots``.

Speed (the diagnosis itself holds both cores only while it computes the signatures): two forked
helper processes take work off the main line. One reads the recording while this process loads
the estimator's compiled kernel; the other imports matplotlib at once and draws the plots from
the fitted diagnosis while this process locates the mismatches. Either helper failing or not
starting (``wind_node.analysis.children.can_fork``: no ``fork``, one core, other threads running, a
daemonic parent) leaves that work to this process, with the same result (a bad recording then
raises its one-line error here).
"""

from __future__ import annotations

import argparse
import os
import sys

from wind_node.analysis.children import can_fork, start_in_child
from wind_node.analysis.diagnosis import report as R
from wind_node.analysis.diagnosis.core import Options, diagnose
from wind_node.analysis.diagnosis.recording import read_recording
from wind_node.commands import check_output_file, positive_seconds
from wind_node.physics.installation import Installation

PLOT_TIMEOUT_S = 60.0  # a plot helper silent this long is given up: the plots are drawn here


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
        help="write the installation file with the fitted effect(s) applied (an ambiguous one is not: its parameters stay as in --config, and the file says so)",
    )
    parser.add_argument("--no-plots", action="store_true", help="do not write the PNG plots")
    parser.add_argument(
        "--block-s", type=positive_seconds, default=1.0, help="averaging block, s (default 1)"
    )
    parser.add_argument(
        "--wind-window-s",
        type=positive_seconds,
        default=180.0,
        help="mean wind taken as steady over windows of about this length, s (default 180)",
    )
    parser.add_argument(
        "--folds", type=int, default=5, help="cross-validation folds by manoeuvre (default 5)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress or summary on the terminal")


def _read_all(paths):
    """(progress messages, [(streams, solution)] of each path): the reading, in a forked child."""
    msgs = []
    return msgs, [read_recording(p, msgs.append) for p in paths]


def _send(conn, msg) -> None:
    try:
        conn.send(msg)
    except Exception:  # noqa: BLE001 - the parent is gone, or a result that does not pickle
        pass


def _plot_work(conn) -> None:
    """The plot helper: waits for "import" (matplotlib, while the parent diagnoses), then for
    (plot specs, stem), draws them and answers {effect: path} (None: the parent draws)."""
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg != "import":
                break
            try:
                import matplotlib

                matplotlib.use("Agg")
                import matplotlib.pyplot  # noqa: F401
            except Exception:  # noqa: BLE001 - render_plots below says what is wrong
                pass
        if msg is None:
            return
        specs, stem = msg
        try:
            _send(conn, R.render_plots(specs, stem))
        except Exception:  # noqa: BLE001 - the parent draws them itself
            _send(conn, None)
    except KeyboardInterrupt:  # the parent reports it
        pass
    finally:
        conn.close()


class _Plotter:
    """The forked plot helper and its pipe (``proc`` None: it did not start, or is done)."""

    def __init__(self) -> None:
        self.proc = self.conn = None
        if not can_fork():
            return
        try:
            import multiprocessing as mp

            ctx = mp.get_context("fork")
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=self._child, args=(theirs, mine), daemon=True)
            proc.start()
            theirs.close()
        except Exception:  # noqa: BLE001 - no helper: the plots are drawn in this process
            return
        self.proc, self.conn = proc, mine

    @staticmethod
    def _child(conn, other) -> None:
        other.close()  # the parent's end: its exit then ends the helper's wait
        _plot_work(conn)

    def send(self, msg) -> bool:
        if self.proc is None:
            return False
        try:
            self.conn.send(msg)
            return True
        except Exception:  # noqa: BLE001 - a dead helper: this process draws
            self.close()
            return False

    def receive(self, timeout: float) -> dict | None:
        """The helper's answer, or None when it died, did not start or said nothing within
        ``timeout`` s (it is ended then)."""
        if self.proc is None:
            return None
        import time

        t_end = time.monotonic() + timeout
        try:
            while not self.conn.poll(0.2):
                if time.monotonic() > t_end or (not self.proc.is_alive() and not self.conn.poll(0)):
                    return None
            return self.conn.recv()
        except Exception:  # noqa: BLE001 - EOF, a broken pipe, an answer that does not unpickle
            return None
        finally:
            self.close()

    def close(self) -> None:
        if self.proc is None:
            return
        proc, self.proc = self.proc, None
        try:
            self.conn.close()
        except OSError:
            pass
        # done (it has answered) or no longer needed (an error here): no waiting for it
        proc.join(0.05)
        if proc.is_alive():
            proc.terminate()
            proc.join(2.0)


def main(args: argparse.Namespace) -> int:
    """Diagnose, write the report (and plots, and the fitted file); exit status 0 (bad input: a
    ValueError, one line, exit 2)."""
    quiet = bool(getattr(args, "quiet", False))
    if not (args.block_s > 0 and args.wind_window_s > 0) or args.folds < 2:  # NaN too (a caller's Namespace)
        raise ValueError("--block-s and --wind-window-s must be > 0 and --folds >= 2")
    from wind_node.io.config import load_config

    if args.write_config:
        check_output_file(args.write_config, "--write-config", args.config, args.report)
    check_output_file(args.report, "--report", args.config)
    inst: Installation = load_config(args.config)
    paths = [args.recording] + ([args.simulation] if args.simulation else [])
    # forked before this process starts any thread (a fork copies unwritten output)
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    reader = start_in_child(lambda: _read_all(paths)) if can_fork() else None
    plotter = None if args.no_plots else _Plotter()
    try:
        return _run(args, inst, quiet, reader, plotter)
    finally:
        if plotter is not None:
            plotter.close()


def _run(args, inst, quiet, reader, plotter) -> int:
    from wind_node.analysis.diagnosis import data as D
    from wind_node.io.config import save_config

    def progress(msg):
        if not quiet:
            print(f"diagnose: {msg}", file=sys.stderr, flush=True)

    recordings = None
    if reader is not None:
        if D.FAST_PATHS:
            D.kernel_ready()  # while the helper reads (~1 s of loading numba and the kernel)
        got = reader()
        if got is not None:
            msgs, recordings = got
            for m in msgs:
                progress(m)
    if recordings is None:  # no helper, or it failed: read here (a bad recording raises here)
        recordings = [read_recording(args.recording, progress)]
        if args.simulation:
            recordings.append(read_recording(args.simulation, progress))
    streams, solution = recordings[0]
    if args.against_solution and solution is None:
        raise ValueError("--against-solution needs a recording that stores a solution (NCAR netCDF)")
    sim_streams = recordings[1][0] if args.simulation else None
    if args.against_solution and sim_streams is not None:
        raise ValueError("give either --simulation or --against-solution, not both")
    report_dir = os.path.dirname(os.path.abspath(args.report))
    if not os.path.isdir(report_dir):
        raise ValueError(f"{args.report}: directory {report_dir} does not exist")
    stem = os.path.splitext(args.report)[0]
    specs = []

    def on_step(name, d):
        if plotter is None:
            return
        if name == "prepared":
            # from here this process keeps about one core busy: the helper imports matplotlib
            plotter.send("import")
        elif name == "fitted" and d.explanations:
            # the plots need only the fit: the helper draws them while the mismatches are located
            specs.extend(R.plot_specs(d))
            plotter.send((specs, stem))

    opt = Options(block_s=args.block_s, window_s=args.wind_window_s, folds=args.folds)
    d = diagnose(
        streams,
        inst,
        simulation=sim_streams,
        solution=solution if args.against_solution else None,
        options=opt,
        progress=progress,
        name=os.path.normpath(args.recording),  # as given: in a campaign every bag may be "recording"
        on_step=on_step,
    )
    rep = R.build(d)
    if plotter is not None and d.explanations:
        got = plotter.receive(PLOT_TIMEOUT_S) if specs else None
        if got is not None:
            plots = got
        else:
            plots = R.render_plots(specs or R.plot_specs(d), stem)
        R.add_plots(rep, plots)
    R.write_json(rep, args.report)
    withheld: list[str] = []
    if args.write_config:
        inst_out, _, withheld = R.written_installation(d)
        lines = [f"written by windcomp diagnose from {args.config} and {args.recording}"]
        for e in rep["explanations"]:
            if e["effect"] in withheld:
                alt = e["alternatives"][0]["effect"] if e["alternatives"] else "another effect"
                lines.append(
                    f"{e['effect']}: not written (ambiguous: this flight cannot tell it from {alt}; "
                    "a question for the next flight)"
                )
                continue
            lines.append(
                f"{e['effect']}: "
                + ", ".join(f"{n} {v['from']} -> {v['to']}" for n, v in e["changes"].items())
            )
        if not rep["explanations"]:
            lines.append("no effect fitted: the installation is unchanged")
        save_config(inst_out, args.write_config, template=args.config, comment="\n".join(lines))
    if not quiet:
        print(R.summary(d, rep, args.write_config, args.report, withheld))
    return 0
