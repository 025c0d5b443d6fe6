#!/usr/bin/env python3
"""Benchmark: `windcomp process` on a long 100 Hz recording (default one hour).

Simulates a flight of the requested length (the calibration programme stretched to fit), writes
it as a recording, then runs `windcomp process` in a child process and reports its wall time and
peak memory (RSS). With --hours 2 it shows that memory stays flat as the recording grows.
Usage: python3 tools/bench_process.py [--hours 1.0] [--keep DIR]
"""
import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time


def make_recording(hours, where):
    """Simulate the calibration programme stretched to about ``hours`` and write it to ``where``."""
    from wind_node.commands.simulate import write_simulation
    from wind_node.sim import get_scenario, simulate

    # the programme's turns do not stretch: find the scale by proportional steps on the result
    scale, res = 1.0, None
    for _ in range(3):
        res = simulate(get_scenario("calibration", seed=1, duration_scale=scale))
        dur = res.truth["t"][-1] - res.truth["t"][0]
        if abs(dur - hours * 3600) < 0.02 * hours * 3600:
            break
        scale = min(10.0, scale * hours * 3600 / dur)
    t0 = time.perf_counter()
    res = simulate(get_scenario("calibration", seed=1, duration_scale=scale))
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    n = write_simulation(res, where)
    t_write = time.perf_counter() - t0
    dur = res.truth["t"][-1] - res.truth["t"][0]
    return dur, len(res.truth["t"]), n, t_sim, t_write


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--keep", help="keep the recording in this directory")
    args = ap.parse_args()
    tmp = args.keep or tempfile.mkdtemp(prefix="bench_process_")
    flight = os.path.join(tmp, "flight")
    try:
        dur, scans, msgs, t_sim, t_write = make_recording(args.hours, flight)
        size = sum(os.path.getsize(os.path.join(dp, f)) for dp, _, fs in os.walk(flight) for f in fs)
        print(f"recording: {dur / 3600:.2f} h, {scans:,} probe scans, {msgs:,} messages, {size / 1e6:.0f} MB "
              f"(simulated in {t_sim:.1f} s, written in {t_write:.1f} s)")
        out = os.path.join(tmp, "processed")
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "wind_node", "process", os.path.join(flight, "recording"),
                            "--config", os.path.join(flight, "installation.yaml"), "--out", out, "--quiet"],
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(r.stderr.strip())
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        print(r.stdout.strip())
        print(f"windcomp process: {wall:.2f} s wall ({dur / wall:,.0f} x real time), peak RSS {peak:,.0f} MB")
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
