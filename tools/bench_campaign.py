#!/usr/bin/env python3
"""Benchmark: a campaign of `windcomp process` over a set of flights, aggregate throughput.

Simulates one flight (the calibration programme stretched to --minutes), copies it --flights
times into a folder, then in the same invocation times:
  baseline  one `windcomp process` a flight, one after another (what a shell loop does);
  campaign  `windcomp process FOLDER --jobs 1` and `--jobs N` (default: the machine's cores);
  dask      (--dask) the same on a Dask LocalCluster bound to 127.0.0.1 with N worker processes.
Prints each one's wall time, aggregate real-time factor (recorded hours / wall) and samples/s,
and its ratio to the baseline.
Usage: python3 tools/bench_campaign.py [--flights 6] [--minutes 10] [--jobs N] [--dask]
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def windcomp(*args):
    from bench_process import user_env

    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "wind_node", *args], capture_output=True, text=True, env=user_env()
    )
    if r.returncode != 0:
        raise SystemExit(r.stderr.strip())
    return time.perf_counter() - t0


def main():
    from bench_process import installed, make_recording

    installed(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # as a user's install

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=6)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--jobs", type=int, default=os.cpu_count())
    ap.add_argument("--dask", action="store_true", help="also on a Dask LocalCluster (127.0.0.1)")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bench_campaign_")
    try:
        one = os.path.join(tmp, "one")
        dur, scans, msgs, _, _ = make_recording(args.minutes / 60.0, one)
        folder = os.path.join(tmp, "flights")
        for i in range(args.flights):
            shutil.copytree(one, os.path.join(folder, f"flight{i:02d}"))
        hours = args.flights * dur / 3600
        print(
            f"{args.flights} flights of {dur / 60:.1f} min ({scans:,} probe scans, {msgs:,} messages "
            f"each): {hours:.2f} h recorded, {args.flights * scans / 1e6:.2f} M samples"
        )
        results = {}
        t0 = time.perf_counter()
        for i in range(args.flights):
            f = os.path.join(folder, f"flight{i:02d}")
            windcomp(
                "process",
                os.path.join(f, "recording"),
                "--config",
                os.path.join(f, "installation.yaml"),
                "--out",
                os.path.join(tmp, "loop", f"flight{i:02d}"),
                "--quiet",
            )
        results["baseline: one windcomp process a flight, in turn"] = time.perf_counter() - t0
        for jobs in sorted({1, args.jobs}):
            out = os.path.join(tmp, f"campaign{jobs}")
            results[f"campaign --jobs {jobs}"] = windcomp(
                "process", folder, "--out", out, "--jobs", str(jobs), "--quiet"
            )
            with open(os.path.join(out, "campaign.json")) as fh:
                s = json.load(fh)
            assert s["ok"] == args.flights, s
        if args.dask:
            from distributed import LocalCluster

            with LocalCluster(
                n_workers=args.jobs,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
            ) as cluster:
                results[f"dask LocalCluster, {args.jobs} workers (scheduler up)"] = windcomp(
                    "process",
                    folder,
                    "--out",
                    os.path.join(tmp, "dask"),
                    "--scheduler",
                    cluster.scheduler_address,
                    "--quiet",
                )
        base = next(iter(results.values()))
        samples = args.flights * scans
        for what, wall in results.items():
            print(
                f"{what:55s} {wall:7.2f} s wall  {hours * 3600 / wall:7,.0f}x real time  "
                f"{samples / wall / 1e6:5.2f} M samples/s  {base / wall:4.2f}x the baseline"
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
