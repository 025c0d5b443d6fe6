#!/usr/bin/env python3
"""Benchmark: the estimator on N samples in one call (default 10^7), one core, both paths.

For the numba kernel (physics/kernel.py) and the numpy reference path of ``estimate_aligned``:
samples per second by process time and by wall time (best of --repeat), the real-time factor at
100 Hz, the peak memory (RSS) of a run, and how close the run comes to the machine's
memory-bandwidth limit (measured here with a large numpy copy, against the bytes the estimator
must at least read and write per sample). Also the kernel's JIT cost: the first call of a fresh
process (compile, or load from numba's cache) and a call of N = 1 against the numpy path's.
Each path runs in its own child process so that its peak RSS is its own. And end to end, as a
command runs it (``estimator.estimate``): ``align`` of recorded-like streams (INS between the probe
samples, temperature and humidity at a tenth of the rate) followed by ``estimate_aligned``, each
path with its own alignment (numba: ``kernel.align_batch``; numpy: ``alignment.align_stream``, the
reference), outputs allocated by the call as a command's are; then the ratio numba / numpy of the
end-to-end rates measured in this invocation.
Usage: python3 tools/bench_estimator.py [--n 10000000] [--repeat 3] [--backend both|numba|numpy]
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from wind_node.physics import estimator  # noqa: E402
from wind_node.physics.installation import Installation  # noqa: E402

INST = Installation(
    lever_arm=(3.2, -2.5, 0.6),
    alpha_gain=0.78,
    alpha_offset_deg=2.5,
    beta_gain=1.04,
    beta_offset_deg=0.3,
    static_error_poly=(30.0, 0.09, -4e-6, 0.0),
    static_error_beta_poly=(0.0, -10.0, -1.63),
    temperature_recovery=0.97,
)


def aligned_inputs(n, rng):
    """Plausible Caravan-like inputs at the probe times (what ``estimator.align`` returns)."""
    a = {"t": 1.78e9 + np.arange(n) * 0.01}
    a["p_si"] = rng.uniform(60000, 95000, n)
    a["q_ci"] = rng.uniform(1500, 4000, n)
    a["dp_alpha"] = a["q_ci"] * 0.0789 * rng.normal(2.0, 1.0, n)
    a["dp_beta"] = a["q_ci"] * 0.0789 * rng.normal(0.0, 1.0, n)
    a["T_total"] = rng.uniform(260, 300, n)
    a["rh"] = rng.uniform(0, 1, n)
    for k in ("roll", "pitch"):
        a[k] = rng.normal(0, 0.2, n)
    a["heading"] = rng.uniform(0, 2 * np.pi, n)
    for k in ("p", "q", "r"):
        a[k] = rng.normal(0, 0.05, n)
    for k in ("v_n", "v_e"):
        a[k] = rng.normal(0, 60, n)
    a["v_d"] = rng.normal(0, 2, n)
    a["flags"] = np.zeros(n, dtype=np.uint32)
    return a


def peak_rss_mb():
    """Peak RSS of this process so far (MB): VmHWM of its own address space. (ru_maxrss would
    count the RSS of the fork this child was exec'd from: the parent's bandwidth copy, 1.6 GB.)"""
    try:
        with open("/proc/self/status") as f:
            return next(int(x.split()[1]) for x in f if x.startswith("VmHWM")) / 1024
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def copy_bandwidth(nbytes=800_000_000):
    """Sustained read+write bandwidth of a large array copy, bytes/s."""
    src = np.ones(nbytes // 8)
    dst = np.empty_like(src)
    best = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        np.copyto(dst, src)
        best = max(best, 2 * nbytes / (time.perf_counter() - t0))
    return best


def child(n, repeat, backend):
    """One path in this process: prints a JSON line of its figures."""
    t0 = time.perf_counter()
    a1 = aligned_inputs(1, np.random.default_rng(1))
    estimator.estimate_aligned(a1, INST, backend=backend)  # JIT: compile or load from the cache
    first = time.perf_counter() - t0
    reps = 300
    t0 = time.process_time()
    for _ in range(reps):
        estimator.estimate_aligned(a1, INST, backend=backend)
    one = (time.process_time() - t0) / reps
    a = aligned_inputs(n, np.random.default_rng(0))
    rss0 = peak_rss_mb()
    best_cpu = best_wall = float("inf")
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        out = estimator.estimate_aligned(a, INST, backend=backend)
        best_cpu = min(best_cpu, time.process_time() - c0)
        best_wall = min(best_wall, time.perf_counter() - w0)
        del out
    rss = peak_rss_mb()
    # end to end, what a command runs: the streams as recorded (INS between the probe samples,
    # temperature and humidity at a tenth of the rate) aligned, then estimated
    streams = streams_from(a)
    del a
    e2e_cpu = e2e_wall = align_cpu = float("inf")
    estimator.align({k: {c: v[:10] for c, v in s.items()} for k, s in streams.items()}, INST, backend=backend)
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        al = estimator.align(streams, INST, backend=backend)
        c1 = time.process_time()
        out = estimator.estimate_aligned(al, INST, backend=backend)
        e2e_cpu = min(e2e_cpu, time.process_time() - c0)
        e2e_wall = min(e2e_wall, time.perf_counter() - w0)
        align_cpu = min(align_cpu, c1 - c0)
        del out, al
    print(
        json.dumps(
            {
                "backend": backend,
                "first_call_s": first,
                "one_sample_us": one * 1e6,
                "cpu_s": best_cpu,
                "wall_s": best_wall,
                "rss_mb": rss,
                "rss_inputs_mb": rss0,
                "e2e_cpu_s": e2e_cpu,
                "e2e_wall_s": e2e_wall,
                "align_cpu_s": align_cpu,
            }
        )
    )


def streams_from(a):
    """Recorded-like streams around the aligned inputs: the probe at its times, attitude and
    velocity 3 ms later (interpolated at every sample), temperature and humidity every 10th."""
    t = a["t"]
    probe = {"t": t, **{k: a[k] for k in ("p_si", "q_ci", "dp_alpha", "dp_beta")}}
    ti = t + 0.003
    att = {"t": ti, **{k: a[k] for k in ("roll", "pitch", "heading", "p", "q", "r")}}
    vel = {"t": ti, **{k: a[k] for k in ("v_n", "v_e", "v_d")}}
    slow = slice(None, None, 10)
    tem = {"t": t[slow], "T_total": a["T_total"][slow]}
    hum = {"t": t[slow], "rh": a["rh"][slow]}
    return {"probe": probe, "attitude": att, "velocity": vel, "temperature": tem, "humidity": hum}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--backend", choices=("both", "numba", "numpy"), default="both")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.n, args.repeat, args.backend)
        return
    from wind_node.physics import kernel

    if args.backend in ("both", "numba") and not kernel.available():
        print(f"numba kernel unavailable: {kernel.unavailable_reason()}")
        if args.backend == "numba":
            sys.exit(1)
    backends = [
        b for b in ("numba", "numpy") if args.backend in ("both", b) and (b == "numpy" or kernel.available())
    ]
    n_in = len(kernel.IN_ORDER)
    bytes_per_sample = 8 * (n_in + len(estimator.OUTPUT_KEYS)) + 4 + 4  # float64 in/out + flags in/out
    bw = copy_bandwidth()
    limit = bw / bytes_per_sample
    print(
        f"estimator on {args.n:,} samples in one call, one core, best of {args.repeat}; "
        f"{bytes_per_sample} B/sample must move; memory bandwidth (numpy copy) {bw / 1e9:.1f} GB/s "
        f"-> bound {limit / 1e6:.1f} M samples/s"
    )
    e2e_rates = {}
    for b in backends:
        res = subprocess.run(
            [
                sys.executable,
                os.path.abspath(__file__),
                "--child",
                "--n",
                str(args.n),
                "--repeat",
                str(args.repeat),
                "--backend",
                b,
            ],
            capture_output=True,
            text=True,
            check=False,
        )
        if res.returncode != 0:
            print(f"{b}: failed\n{res.stderr.strip()}")
            continue
        r = json.loads(res.stdout.strip().splitlines()[-1])
        cpu, wall = args.n / r["cpu_s"], args.n / r["wall_s"]
        print(
            f"{b:5s}: {cpu / 1e6:6.2f} M samples/s (process time), {wall / 1e6:6.2f} M samples/s (wall) "
            f"= {cpu / 100:,.0f} x real time at 100 Hz; {cpu / limit:.0%} of the bandwidth bound; "
            f"peak RSS {r['rss_mb']:,.0f} MB (inputs {r['rss_inputs_mb']:,.0f} MB); "
            f"N = 1: {r['one_sample_us']:.0f} us a call; "
            f"first call of the process {r['first_call_s']:.2f} s"
        )
        e2e = e2e_rates[b] = args.n / r["e2e_cpu_s"]
        print(
            f"{b:5s}  end to end (align + estimate, what a command runs): {e2e / 1e6:6.2f} M samples/s "
            f"(process time; wall {args.n / r['e2e_wall_s'] / 1e6:.2f} M/s), of which the alignment "
            f"{r['align_cpu_s'] / r['e2e_cpu_s']:.0%} ({args.n / r['align_cpu_s'] / 1e6:.2f} M samples/s alone)"
        )
    if len(e2e_rates) == 2:
        print(
            f"end to end numba / numpy (this invocation): {e2e_rates['numba'] / e2e_rates['numpy']:.2f}x; "
            f"aim >= 5 M samples/s: numba {e2e_rates['numba'] / 1e6:.2f} M samples/s"
        )
    if "numba" in backends:
        print(
            "(numba first call: JIT compile when numba's cache in wind_node/physics/__pycache__ is "
            "cold or stale, else a cache load; delete kernel.*.nbi/nbc there to time a cold compile)"
        )


if __name__ == "__main__":
    main()
