#!/usr/bin/env python3
"""Benchmark: the estimator on N samples in one call (default 10^7), one core.

Prints samples per second, the real-time factor at 100 Hz, peak memory (RSS), and how close the
run comes to the machine's memory-bandwidth limit (measured here with a large numpy copy, against
the bytes the estimator must at least read and write per sample).
Usage: python3 tools/bench_estimator.py [--n 10000000] [--repeat 3]
"""
import argparse
import os
import resource
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from wind_node.physics import estimator  # noqa: E402
from wind_node.physics.installation import Installation  # noqa: E402

INST = Installation(lever_arm=(3.2, -2.5, 0.6), alpha_gain=0.78, alpha_offset_deg=2.5, beta_gain=1.04,
                    beta_offset_deg=0.3, static_error_poly=(30.0, 0.09, -4e-6, 0.0),
                    static_error_beta_poly=(0.0, -10.0, -1.63), temperature_recovery=0.97)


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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    a = aligned_inputs(args.n, rng)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    best = float("inf")
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        out = estimator.estimate_aligned(a, INST)
        best = min(best, time.perf_counter() - t0)
        del out
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rate = args.n / best
    bw = copy_bandwidth()
    n_in = sum(1 for k in a if k not in ("t", "flags", "alt", "lat", "lon"))
    bytes_per_sample = 8 * (n_in + len(estimator.OUTPUT_KEYS)) + 4 + 4  # float64 in/out + flags in/out
    limit = bw / bytes_per_sample
    print(f"estimator: {args.n:,} samples in {best:.2f} s (best of {args.repeat}) = {rate / 1e6:.2f} M samples/s "
          f"on one core = {rate / 100:,.0f} x real time at 100 Hz")
    print(f"peak RSS {rss:,.0f} MB (inputs alone {rss0:,.0f} MB); {bytes_per_sample} B/sample must move")
    print(f"memory bandwidth (numpy copy) {bw / 1e9:.1f} GB/s -> bound {limit / 1e6:.1f} M samples/s; "
          f"the estimator reaches {rate / limit:.0%} of it (it is compute-bound: transcendental functions)")


if __name__ == "__main__":
    main()
