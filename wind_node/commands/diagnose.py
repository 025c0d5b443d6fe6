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
starting (no ``fork``, other threads running, a daemonic parent) leaves that work to this
process, with the same result.
"""

from __future__ import annotations

import argparse
import os
import sys

from wind_node.analysis.diagnosis import report as R
from wind_node.analysis.diagnosis.core import Options, diagnose
from wind_node.analysis.diagnosis.recording import read_recording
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


def _forkable() -> bool:
    """Helpers may be forked: Linux's ``fork``, and no other thread in this process (a fork
    copies only the calling thread: a lock another thread held would stay locked in the child)."""
    import multiprocessing as mp
    import threading

    return (
        sys.platform.startswith("linux")
        and "fork" in mp.get_all_start_methods()
        and (threading.active_count() == 1)
    )


def _send(conn, msg) -> None:
    try:
        conn.send(msg)
    except Exception as exc:  # noqa: BLE001 - e.g. an exception that does not pickle
        try:
            conn.send(("fail", [], f"{type(exc).__name__}: {exc}"))
        except Exception:  # noqa: BLE001 - the parent is gone: nothing to tell
            pass


def _child(work, conn, other, *args) -> None:
    """Entry of a forked helper: the parent's end of the pipe closed (so that the parent's exit
    ends the helper's wait), work(conn, *args); quiet on Ctrl-C (the parent reports it)."""
    other.close()
    try:
        work(conn, *args)
    except KeyboardInterrupt:
        pass
    finally:
        conn.close()


def _read_work(conn, paths) -> None:
    msgs = []
    try:
        out = [read_recording(p, msgs.append) for p in paths]
    except Exception as exc:  # noqa: BLE001 - sent to the parent, which raises it
        _send(conn, ("error", msgs, exc))
        return
    _send(conn, ("ok", msgs, out))


def _plot_work(conn) -> None:
    """Waits for "import" (matplotlib, while the parent diagnoses), then for the plot specs."""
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
        _send(conn, ("ok", [], R.render_plots(specs, stem)))
    except Exception as exc:  # noqa: BLE001 - the parent draws them itself
        _send(conn, ("fail", [], f"{type(exc).__name__}: {exc}"))


class _Helper:
    """One forked helper process and its pipe (``proc`` None: it did not start)."""

    def __init__(self, work, *args) -> None:
        self.proc = self.conn = None
        if not _forkable():
            return
        try:
            import multiprocessing as mp

            ctx = mp.get_context("fork")
            mine, theirs = ctx.Pipe()
            for stream in (sys.stdout, sys.stderr):  # a fork copies unwritten output
                stream.flush()
            proc = ctx.Process(target=_child, args=(work, theirs, mine, *args), daemon=True)
            proc.start()
            theirs.close()
        except Exception:  # noqa: BLE001 - no helper: the work is done in this process
            return
        self.proc, self.conn = proc, mine

    def send(self, msg) -> bool:
        if self.proc is None:
            return False
        try:
            self.conn.send(msg)
            return True
        except Exception:  # noqa: BLE001 - a dead helper: the caller does the work
            self.close()
            return False

    def receive(self, timeout: float | None = None):
        """("ok" | "error" | "fail", progress messages, payload), or None when the helper died,
        did not start or said nothing within ``timeout`` s (then it is ended)."""
        if self.proc is None:
            return None
        import time

        t_end = None if timeout is None else time.monotonic() + timeout
        try:
            while not self.conn.poll(0.2):
                if not self.proc.is_alive() and not self.conn.poll(0):
                    return None
                if t_end is not None and time.monotonic() > t_end:
                    return None
            return self.conn.recv()
        except Exception:  # noqa: BLE001 - EOF, a broken pipe, a message that does not unpickle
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
    if args.block_s <= 0 or args.wind_window_s <= 0 or args.folds < 2:
        raise ValueError("--block-s and --wind-window-s must be > 0 and --folds >= 2")
    from wind_node.io.config import load_config

    inst: Installation = load_config(args.config)
    paths = [args.recording] + ([args.simulation] if args.simulation else [])
    # forked before this process starts any thread
    reader = _Helper(_read_work, paths)
    plotter = None if args.no_plots else _Helper(_plot_work)
    try:
        return _run(args, inst, quiet, reader, plotter)
    finally:
        reader.close()
        if plotter is not None:
            plotter.close()


def _run(args, inst, quiet, reader, plotter) -> int:
    from wind_node.analysis.diagnosis import data as D
    from wind_node.io.config import save_config

    def progress(msg):
        if not quiet:
            print(f"diagnose: {msg}", file=sys.stderr, flush=True)

    recordings = None
    if reader.proc is not None:
        if D.FAST_PATHS:
            D.kernel_ready()  # while the helper reads (~0.5-1 s of loading numba and the kernel)
        got = reader.receive()
        if got is not None:
            kind, msgs, payload = got
            for m in msgs:
                progress(m)
            if kind == "error":
                raise payload
            if kind == "ok":
                recordings = payload
    if recordings is None:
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
        name=os.path.basename(os.path.normpath(args.recording)),
        on_step=on_step,
    )
    rep = R.build(d)
    if plotter is not None and d.explanations:
        got = plotter.receive(PLOT_TIMEOUT_S) if specs else None
        if got is not None and got[0] == "ok":
            plots = got[2]
        else:
            plots = R.render_plots(specs or R.plot_specs(d), stem)
        R.add_plots(rep, plots)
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
