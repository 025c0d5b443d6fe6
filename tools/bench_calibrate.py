"""Benchmark of ``windcomp calibrate`` on a 2-hour 100 Hz calibration flight: wall time and peak memory.

Simulates the ``calibration`` scenario stretched by ``--scale`` (4 = 1.94 h, 697k probe samples at
100 Hz, turbulence and Table-3 noise), writes it as a bag with a deliberately wrong installation file,
then runs ``python3 -m wind_node calibrate`` on it as a subprocess (read the bag, detect, DLR + UND +
Aventech, checks, error propagation, fitted file, HTML report). Prints the command's wall time,
its CPU time (with its helper process's) and peak memory (VmHWM of the command's process: not
the simulation's; ``bench_process._child``, byte code compiled first as ``pip install`` does), and the wall/CPU seconds of each stage from the report's ``report.json``.

    python3 tools/bench_calibrate.py [--scale 4] [--keep DIR] [--reuse] [--methods dlr,und,aventech]

``--keep DIR`` keeps the recording and outputs; with ``--reuse`` a recording kept there before is
used again (no simulation). The machine may be shared: the CPU times are the comparable figures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_process import _child as run_child  # noqa: E402
from bench_process import installed  # noqa: E402


def _prepare(d, scale):
    """Simulate and write the flight, the wrong start file and the ground reference; returns the
    truth installation's fitted fields (dict) for the comparison."""
    from wind_node.analysis.sim.recording import write_simulation
    from wind_node.analysis.sim.scenarios import get_scenario
    from wind_node.analysis.sim.simulate import simulate
    from wind_node.io.config import save_config

    t0 = time.perf_counter()
    r = simulate(get_scenario("calibration", seed=1, duration_scale=scale))
    sim_dir = os.path.join(d, "sim")
    if os.path.exists(sim_dir):
        shutil.rmtree(sim_dir)
    write_simulation(r, sim_dir)
    truth = r.installation
    wrong = truth.replace(
        alpha_gain=0.9,
        alpha_offset_deg=1.0,
        beta_gain=0.9,
        beta_offset_deg=-1.2,
        static_error_poly=(0.0, 0.0, 0.0, 0.0),
        static_error_beta_poly=(0.0, 0.0, 0.0),
    )
    save_config(wrong, os.path.join(d, "start.yaml"))
    atm = r.config.atmosphere
    meta = {
        "n": int(len(r.truth["t"])),
        "hours": float((r.truth["t"][-1] - r.truth["t"][0]) / 3600.0),
        "p0": atm.p0,
        "h0": atm.ground_alt,
        "T0": atm.T0,
        "scale": scale,
        "truth": {
            k: getattr(truth, k) for k in ("alpha_gain", "beta_gain", "alpha_offset_deg", "beta_offset_deg")
        },
        "simulate_s": time.perf_counter() - t0,
    }
    with open(os.path.join(d, "bench.json"), "w", encoding="utf-8") as f:
        json.dump(meta, f)
    return meta


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=4.0, help="duration_scale of the calibration scenario")
    ap.add_argument("--keep", default=None, help="keep the recording and outputs in this directory")
    ap.add_argument("--reuse", action="store_true", help="reuse the recording kept in --keep DIR")
    ap.add_argument("--methods", default="dlr,und,aventech")
    ap.add_argument(
        "--baseline-root",
        default=None,
        metavar="DIR",
        help="also run the same command with the code of another checkout (e.g. /work/main) "
        "in this invocation and print the ratio (the host's speed moves)",
    )
    a = ap.parse_args()

    d = a.keep or tempfile.mkdtemp(prefix="bench_cal_")
    os.makedirs(d, exist_ok=True)
    meta_path = os.path.join(d, "bench.json")
    meta = None
    if a.reuse and os.path.exists(meta_path):
        with open(meta_path, encoding="utf-8") as f:
            meta = json.load(f)
        if meta.get("scale") != a.scale:
            meta = None
    if meta is None:
        meta = _prepare(d, a.scale)
        print(
            f"flight: {meta['hours']:.2f} h, {meta['n']} probe samples at 100 Hz "
            f"(simulated and written in {meta['simulate_s']:.1f} s)"
        )
    else:
        print(f"flight: {meta['hours']:.2f} h, {meta['n']} probe samples at 100 Hz (reused from {d})")

    out = os.path.join(d, "fitted.yaml")

    def command(root, out):
        cmd = [
            sys.executable,
            "-m",
            "wind_node",
            "calibrate",
            os.path.join(d, "sim", "recording"),
            "--config",
            os.path.join(d, "start.yaml"),
            "--out",
            out,
            "--ground-pressure",
            str(meta["p0"]),
            "--ground-altitude",
            str(meta["h0"]),
            "--ground-temperature",
            str(meta["T0"]),
            "--methods",
            a.methods,
            "--quiet",
        ]
        env = dict(
            os.environ, PYTHONPATH=os.path.abspath(root) + os.pathsep + os.environ.get("PYTHONPATH", "")
        )
        installed(root)
        try:
            wall, cpu, peak, _ = run_child(cmd, env=env, cwd=root)
        except SystemExit as exc:  # the command failed: its stderr
            return None, str(exc)
        return (wall, cpu, peak), ""

    base = None
    if a.baseline_root:
        base, why = command(a.baseline_root, os.path.join(d, "fitted_baseline.yaml"))
        print(
            f"baseline {a.baseline_root}: "
            + (f"wall {base[0]:.1f} s, CPU {base[1]:.1f} s" if base else f"failed: {why[:200]}")
        )
    res, why = command(ROOT, out)
    if res is None:
        raise SystemExit(f"windcomp calibrate failed: {why}")
    wall, cpu, peak = res
    with open(os.path.join(d, "fitted_report", "report.json"), encoding="utf-8") as f:
        rep = json.load(f)
    tw, tc = rep["timings_s"], rep.get("cpu_s", {})
    print(
        f"windcomp calibrate (subprocess): wall {wall:.1f} s (aim < 30 s), CPU {cpu:.1f} s"
        + (f"; against the baseline: wall x{wall / base[0]:.2f}, CPU x{cpu / base[1]:.2f}" if base else "")
    )
    # VmHWM of the command's own process (a child's ru_maxrss would count this process's RSS at
    # the fork, the simulated flight's)
    print(f"peak memory of the calibrate command (its process's VmHWM): {peak:.0f} MB")
    print(f"  {'stage':<14}{'wall s':>8}{'CPU s':>8}")
    staged_w = staged_c = 0.0
    for k, v in tw.items():
        if k == "total":
            continue
        staged_w += v
        staged_c += tc.get(k, float("nan"))
        print(f"  {k:<14}{v:8.2f}{tc.get(k, float('nan')):8.2f}")
    print(
        f"  {'other':<14}{wall - staged_w:8.2f}{cpu - staged_c:8.2f}   (python start-up, imports, "
        "config files, fitted file"
        + (
            "; the other methods ran in a child process beside the "
            "chosen one: their stages overlap in wall time (their CPU, "
            "the child's, is in the command's total)"
            if staged_w > wall
            else ""
        )
        + ")"
    )
    af, tr = rep["after"], meta["truth"]
    print(
        f"fitted: alpha_gain {af['alpha_gain']:.4f} (truth {tr['alpha_gain']}), beta_gain "
        f"{af['beta_gain']:.4f} ({tr['beta_gain']}), eps_b {af['alpha_offset_deg']:.3f} "
        f"({tr['alpha_offset_deg']}), eta_b {af['beta_offset_deg']:.3f} ({tr['beta_offset_deg']})"
    )
    if not a.keep:
        shutil.rmtree(d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
