"""Benchmark of ``windcomp calibrate`` on a long 100 Hz calibration flight.

Simulates the ``calibration`` scenario stretched to about 2 hours (duration_scale 3, 100 Hz probe
and INS, turbulence and Table-3 noise), writes it as a bag, and runs the calibrate command on it
(read the bag, detect, DLR + UND + Aventech, checks, error propagation, fitted file, HTML report).
Prints the wall time of each stage and the peak memory (ru_maxrss of this process).

    python3 tools/bench_calibrate.py [--scale 3.0] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=3.0, help="duration_scale of the calibration scenario")
    ap.add_argument("--keep", default=None, help="keep the recording and outputs in this directory")
    ap.add_argument("--methods", default="dlr,und,aventech")
    a = ap.parse_args()
    from wind_node.calibration import cli
    from wind_node.commands.simulate import write_simulation
    from wind_node.config import save_config
    from wind_node.sim.scenarios import get_scenario
    from wind_node.sim.simulate import simulate

    d = a.keep or tempfile.mkdtemp(prefix="bench_cal_")
    os.makedirs(d, exist_ok=True)
    t0 = time.perf_counter()
    r = simulate(get_scenario("calibration", seed=1, duration_scale=a.scale))
    n = len(r.truth["t"])
    dur = (r.truth["t"][-1] - r.truth["t"][0]) / 3600.0
    sim_dir = os.path.join(d, "sim")
    if os.path.exists(sim_dir):
        shutil.rmtree(sim_dir)
    write_simulation(r, sim_dir)
    truth = r.installation
    wrong = truth.replace(alpha_gain=0.9, alpha_offset_deg=1.0, beta_gain=0.9, beta_offset_deg=-1.2,
                          static_error_poly=(0.0, 0.0, 0.0, 0.0), static_error_beta_poly=(0.0, 0.0, 0.0))
    cfg = os.path.join(d, "start.yaml")
    save_config(wrong, cfg)
    atm = r.config.atmosphere
    t_sim = time.perf_counter() - t0
    del r
    print(f"flight: {dur:.2f} h, {n} probe samples at 100 Hz (simulated and written in {t_sim:.1f} s)")
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    args = p.parse_args([os.path.join(sim_dir, "recording"), "--config", cfg, "--out",
                         os.path.join(d, "fitted.yaml"), "--ground-pressure", str(atm.p0),
                         "--ground-altitude", str(atm.ground_alt), "--ground-temperature", str(atm.T0),
                         "--methods", a.methods, "--quiet"])
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t1 = time.perf_counter()
    import io
    import contextlib
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        cli.main_calibrate(args)
    wall = time.perf_counter() - t1
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    import json
    rep = json.load(open(os.path.join(d, "fitted_report", "report.json")))
    print(f"windcomp calibrate wall time: {wall:.1f} s (aim < 30 s)")
    print("  stages (s): " + ", ".join(f"{k} {v:.2f}" for k, v in rep["timings_s"].items()))
    print(f"  bag read + config + report: {wall - rep['timings_s']['total']:.1f} s")
    print(f"peak memory (ru_maxrss of the process): {rss / 1024:.0f} MB "
          f"(before calibrate, after simulating: {rss0 / 1024:.0f} MB)")
    after = rep["after"]
    print(f"fitted: alpha_gain {after['alpha_gain']:.4f} (truth {truth.alpha_gain}), beta_gain "
          f"{after['beta_gain']:.4f} ({truth.beta_gain}), eps_b {after['alpha_offset_deg']:.3f} "
          f"({truth.alpha_offset_deg}), eta_b {after['beta_offset_deg']:.3f} ({truth.beta_offset_deg})")
    if not a.keep:
        shutil.rmtree(d)


if __name__ == "__main__":
    main()
