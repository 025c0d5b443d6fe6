#!/usr/bin/env python3
"""Benchmark of ``windcomp diagnose``: a 30-minute, 100 Hz recording, diagnosed end to end.

A calibration flight (wind_node.sim scenario ``calibration``) is simulated with the Caravan truth
installation, cut to 30 minutes and written as a rosbag2/MCAP recording; the installation file
leaves out part of the sideslip static-pressure error and the pressure delay. Timed: the command
(read the bag, diagnose, report, plots, fitted file) and, separately, the diagnosis alone with
its stages, and as a baseline in the same invocation the diagnosis without the nuisance columns.
Prints the figures and the ratio; asserts nothing.

Usage: python3 tools/bench_diagnose.py [--minutes 30] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def cut(streams, t_end):
    out = {}
    for name, cols in streams.items():
        m = cols["t"] <= t_end
        out[name] = {k: v[m] for k, v in cols.items()}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--keep", help="keep the recording, report and plots in this directory")
    args = ap.parse_args(argv)

    from wind_node.commands.simulate import write_recording
    from wind_node.config import save_config
    from wind_node.diagnosis import cli
    from wind_node.diagnosis.core import diagnose
    from wind_node.sim.scenarios import get_scenario
    from wind_node.sim.simulate import simulate

    t0 = time.perf_counter()
    scale = 0.25
    while True:
        cfg = get_scenario("calibration", seed=3, duration_scale=scale,
                           installation={"pressure_delay_s": 0.04})
        res = simulate(cfg)
        dur = res.streams["probe"]["t"][-1] - res.streams["probe"]["t"][0]
        if dur >= 60.0 * args.minutes:
            break
        scale *= 1.2 * 60.0 * args.minutes / dur
    streams = cut(res.streams, res.streams["probe"]["t"][0] + 60.0 * args.minutes)
    n = streams["probe"]["t"].size
    t_sim = time.perf_counter() - t0
    inst = res.installation.replace(static_error_beta_poly=(0.0, -10.0, -1.2), pressure_delay_s=0.0)

    work = args.keep or tempfile.mkdtemp(prefix="bench_diagnose_")
    os.makedirs(work, exist_ok=True)
    bag = os.path.join(work, "recording")
    if os.path.exists(bag):
        import shutil
        shutil.rmtree(bag)
    t0 = time.perf_counter()
    write_recording(streams, bag)
    t_write = time.perf_counter() - t0
    cfg_path = os.path.join(work, "installation.yaml")
    save_config(inst, cfg_path)

    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    a = p.parse_args([bag, "--config", cfg_path, "--report", os.path.join(work, "report.json"),
                      "--write-config", os.path.join(work, "fitted.yaml"), "--quiet"])
    t0 = time.perf_counter()
    cli.main(a)
    t_cli = time.perf_counter() - t0

    stages = []
    last = [time.perf_counter()]

    def progress(msg):
        now = time.perf_counter()
        stages.append((msg, now - last[0]))
        last[0] = now

    t0 = time.perf_counter()
    d = diagnose(streams, inst, progress=progress)
    t_diag = time.perf_counter() - t0
    progress("end")

    print(f"recording: {60.0 * args.minutes / 60:.0f} min, probe {n} scans at "
          f"{1.0 / d.blocks.dt:.0f} Hz (simulated in {t_sim:.1f} s, written in {t_write:.1f} s)")
    print(f"windcomp diagnose (read bag + diagnose + report + plots + fitted file): {t_cli:.1f} s")
    print(f"diagnose() alone: {t_diag:.1f} s, {d.ev.runs + d.jev.runs} estimator runs "
          f"({n * (d.ev.runs + d.jev.runs) / t_diag / 1e6:.1f} M samples/s overall)")
    for (msg, _), (_, dt) in zip(stages[:-1], stages[1:]):
        print(f"  {dt:6.2f} s  {msg}")
    # baseline in the same invocation (the host's speed moves): the same diagnosis without the
    # nuisance columns (the plain steady-air self reference of before)
    from wind_node.diagnosis.core import Options
    t0 = time.perf_counter()
    d0 = diagnose(streams, inst, options=Options(nuisances=False))
    t_base = time.perf_counter() - t0
    print(f"baseline, diagnose() without nuisances: {t_base:.1f} s; with them {t_diag:.1f} s "
          f"(ratio {t_diag / max(t_base, 1e-9):.2f}); {len(d.nuis_idx)} nuisance columns beside "
          f"{d.n_eff} effect columns")
    print("baseline found:", ", ".join(ex.effect for ex in d0.explanations) or "nothing")
    print("found:", ", ".join(f"{ex.effect} " + ", ".join(f"{k}={v:.4g}" for k, v in ex.values_after.items())
                              for ex in d.explanations) or "nothing")
    print(f"work directory: {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
