#!/usr/bin/env python3
"""Benchmark of ``windcomp diagnose``: a 30-minute, 100 Hz recording, diagnosed end to end.

A calibration flight (wind_node.analysis.sim scenario ``calibration``) is simulated with the Caravan truth
installation, cut to 30 minutes and written as a rosbag2/MCAP recording; the installation file
leaves out part of the sideslip static-pressure error and the pressure delay. Timed, wall and CPU
(user + system, all threads):

- the command as a user runs it: ``python3 -m wind_node diagnose REC --config CFG --report R
  --write-config F`` in a new process (start-up, imports, reading the bag, diagnosis, report,
  plots, fitted file), ``--repeat`` times; with ``--compare-tree DIR`` (repeatable) the same
  command from other source trees (e.g. the main checkout) too, alternately, and the ratios,
  with the host's load as each run starts;
- in this process, ``diagnose()`` alone with its stages, and as baselines in the same
  invocation: the reference path (``diagnosis.data.FAST_PATHS = False``: the numpy estimator,
  one thread) and the diagnosis without the nuisance columns.

Whether numba's cache holds the compiled estimator is printed: without it the diagnosis takes
the numpy path (a first run after installing, until any windcomp node or test has built it).
Prints figures and ratios; asserts nothing.

Usage: python3 tools/bench_diagnose.py [--minutes 30] [--keep DIR | --recording DIR]
       [--repeat N] [--compare-tree DIR ...] [--cold] [--no-baselines]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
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


def cpu_self():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def command(tree, bag, cfg, work, tag, extra_env=None):
    """(wall s, CPU s) of ``python3 -m wind_node diagnose`` run from source tree ``tree``, byte
    code compiled first and the child in a user's environment (``bench_process.installed``,
    ``user_env``), as an installed windcomp runs."""
    from bench_process import installed, user_env

    installed(tree)
    env = dict(
        user_env(),
        PYTHONPATH=os.pathsep.join(p for p in (tree, os.environ.get("PYTHONPATH")) if p),
        **(extra_env or {}),
    )
    out = os.path.join(work, f"cmd_{tag}")
    os.makedirs(out, exist_ok=True)
    argv = [
        sys.executable,
        "-m",
        "wind_node",
        "diagnose",
        bag,
        "--config",
        cfg,
        "--report",
        os.path.join(out, "report.json"),
        "--write-config",
        os.path.join(out, "fitted.yaml"),
        "--quiet",
    ]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(
        argv, env=env, cwd=tree, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{tag}: exit {proc.returncode}: {proc.stderr.strip()[-500:]}")
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def make_recording(args):
    """(work dir, bag, installation file, streams, Installation, how it was made)."""
    from wind_node.analysis.sim.recording import write_recording
    from wind_node.io.config import load_config, save_config

    if args.recording:
        from msgs_adapters.convert import columns_to_streams
        from wind_node.io.bag import read_bag

        work = args.recording
        bag = os.path.join(work, "recording")
        cfg_path = os.path.join(work, "installation.yaml")
        return work, bag, cfg_path, columns_to_streams(read_bag(bag)), load_config(cfg_path), "reused"
    from wind_node.analysis.sim.scenarios import get_scenario
    from wind_node.analysis.sim.simulate import simulate

    t0 = time.perf_counter()
    scale = 0.25
    while True:
        cfg = get_scenario(
            "calibration", seed=3, duration_scale=scale, installation={"pressure_delay_s": 0.04}
        )
        res = simulate(cfg)
        dur = res.streams["probe"]["t"][-1] - res.streams["probe"]["t"][0]
        if dur >= 60.0 * args.minutes:
            break
        scale *= 1.2 * 60.0 * args.minutes / dur
    streams = cut(res.streams, res.streams["probe"]["t"][0] + 60.0 * args.minutes)
    t_sim = time.perf_counter() - t0
    inst = res.installation.replace(static_error_beta_poly=(0.0, -10.0, -1.2), pressure_delay_s=0.0)
    work = args.keep or tempfile.mkdtemp(prefix="bench_diagnose_")
    os.makedirs(work, exist_ok=True)
    bag = os.path.join(work, "recording")
    if os.path.exists(bag):
        shutil.rmtree(bag)
    t0 = time.perf_counter()
    write_recording(streams, bag)
    t_write = time.perf_counter() - t0
    cfg_path = os.path.join(work, "installation.yaml")
    save_config(inst, cfg_path)
    return work, bag, cfg_path, streams, inst, f"simulated in {t_sim:.1f} s, written in {t_write:.1f} s"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--keep", help="keep the recording, report and plots in this directory")
    ap.add_argument(
        "--recording",
        metavar="DIR",
        help="use the recording and installation.yaml an earlier --keep left in DIR",
    )
    ap.add_argument("--repeat", type=int, default=2, help="runs of the command (default 2)")
    ap.add_argument(
        "--compare-tree",
        metavar="DIR",
        action="append",
        default=[],
        help="also time the command from this source tree, alternately (ratio); may be repeated",
    )
    ap.add_argument("--no-baselines", action="store_true", help="skip the in-process diagnose() runs")
    ap.add_argument(
        "--cold",
        action="store_true",
        help="also run the command once with an empty numba cache (NUMBA_CACHE_DIR): "
        "the first run after installing, on the numpy estimator",
    )
    args = ap.parse_args(argv)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    work, bag, cfg_path, streams, inst, made = make_recording(args)
    n = streams["probe"]["t"].size
    from wind_node.physics import kernel

    cached = kernel.available() and kernel._cached()
    print(
        f"recording: {n / 100.0 / 60.0:.0f} min, probe {n} scans ({made}); compiled estimator in "
        f"numba's cache: {'yes' if cached else 'no (the numpy path)'}; host load "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs",
        flush=True,
    )

    trees = [("this tree", root)]
    for k, tree in enumerate(args.compare_tree):
        trees.append(
            (f"compare tree {k + 1}" if len(args.compare_tree) > 1 else "compare tree", os.path.abspath(tree))
        )
    times = {tag: [] for tag, _ in trees}
    loads = {tag: [] for tag, _ in trees}  # the 1-min load average as each run starts
    for i in range(max(1, args.repeat)):
        # this tree first, then last, alternately; the others rotate between
        order = trees if i % 2 == 0 else trees[::-1]
        for tag, tree in order:
            loads[tag].append(os.getloadavg()[0])
            times[tag].append(command(tree, bag, cfg_path, work, tag.replace(" ", "_")))
    for tag, tree in trees:
        walls = ", ".join(f"{w:.1f}" for w, _ in times[tag])
        cpus = ", ".join(f"{c:.1f}" for _, c in times[tag])
        ld = ", ".join(f"{x:.1f}" for x in loads[tag])
        print(
            f"windcomp diagnose (new process: start, read bag, diagnose, report, plots, fitted "
            f"file), {tag} ({tree}): wall {walls} s; CPU {cpus} s; host load at start {ld}",
            flush=True,
        )
    a = min(w for w, _ in times["this tree"])
    ca = min(c for _, c in times["this tree"])
    for tag, _tree in trees[1:]:
        b = min(w for w, _ in times[tag])
        cb = min(c for _, c in times[tag])
        print(
            f"  best of each: this tree {a:.1f} s wall / {ca:.1f} s CPU, {tag} {b:.1f} s "
            f"wall / {cb:.1f} s CPU: ratio {a / b:.2f} wall, {ca / cb:.2f} CPU",
            flush=True,
        )
        pairs = [w / v for (w, _), (v, _) in zip(times["this tree"], times[tag])]
        print("  run by run (the same round): ratio " + ", ".join(f"{x:.2f}" for x in pairs), flush=True)
    if args.cold:
        with tempfile.TemporaryDirectory(prefix="numba_empty_") as empty:
            w, c = command(root, bag, cfg_path, work, "cold", {"NUMBA_CACHE_DIR": empty})
        print(
            f"windcomp diagnose with an empty numba cache (numpy estimator), this tree: wall "
            f"{w:.1f} s; CPU {c:.1f} s",
            flush=True,
        )
    if args.no_baselines:
        print(f"work directory: {work}")
        return 0

    from wind_node.analysis.diagnosis import data as D
    from wind_node.analysis.diagnosis.core import Options, diagnose

    stages = []
    last = [time.perf_counter()]

    def progress(msg):
        now = time.perf_counter()
        stages.append((msg, now - last[0]))
        last[0] = now

    def timed(**kw):
        t0, c0 = time.perf_counter(), cpu_self()
        d = diagnose(streams, inst, **kw)
        return d, time.perf_counter() - t0, cpu_self() - c0

    last[0] = time.perf_counter()
    d, t_diag, c_diag = timed(progress=progress)
    progress("end")
    print(
        f"diagnose() alone: {t_diag:.1f} s wall, {c_diag:.1f} s CPU, {d.ev.runs + d.jev.runs} "
        f"estimator runs (estimator {'kernel' if kernel.is_warm() else 'numpy'}, "
        f"{D.workers()} threads for the signatures)"
    )
    for (msg, _), (_, dt) in zip(stages[:-1], stages[1:]):
        print(f"  {dt:6.2f} s  {msg}")
    # baselines in the same invocation (the host's speed moves)
    D.FAST_PATHS = False
    try:
        dr, t_ref, c_ref = timed()
    finally:
        D.FAST_PATHS = True
    print(
        f"baseline, the reference path (numpy estimator, one thread): {t_ref:.1f} s wall, "
        f"{c_ref:.1f} s CPU; fast / reference: {t_diag / max(t_ref, 1e-9):.2f} wall, "
        f"{c_diag / max(c_ref, 1e-9):.2f} CPU"
    )
    d0, t_base, _ = timed(options=Options(nuisances=False))
    print(
        f"baseline, diagnose() without nuisances: {t_base:.1f} s; with them {t_diag:.1f} s "
        f"(ratio {t_diag / max(t_base, 1e-9):.2f}); {len(d.nuis_idx)} nuisance columns beside "
        f"{d.n_eff} effect columns"
    )
    print("baseline found:", ", ".join(ex.effect for ex in d0.explanations) or "nothing")

    def found(dd):
        return (
            "; ".join(
                f"{ex.effect} "
                + ", ".join(f"{k}={v:.6g} +- {s:.2g}" for (k, v), s in zip(ex.values_after.items(), ex.sigma))
                for ex in dd.explanations
            )
            or "nothing"
        )

    print("found:", found(d))
    print("found by the reference path:", found(dr))
    print(f"work directory: {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
