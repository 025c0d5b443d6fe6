"""Benchmark of the simulator: prints wall time and memory for a long flight.

    python3 -m wind_node.analysis.sim.bench [--minutes 30] [--rate 100]

(A tools/ script may simply call ``main()``.)
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import tracemalloc
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; prints its figures, returns the exit status."""
    ap = argparse.ArgumentParser(prog="sim-bench", description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=100.0, help="probe and INS rate, Hz")
    ap.add_argument("--scenario", default="level")
    a = ap.parse_args(argv)
    from wind_node.analysis.sim.scenarios import get_scenario
    from wind_node.analysis.sim.simulate import simulate

    base = {"level": 300.0, "turbulence": 360.0}
    if a.scenario not in base:
        print("bench: --scenario must be level or turbulence (fixed-length legs)", file=sys.stderr)
        return 2
    scale = a.minutes * 60.0 / base[a.scenario]
    cfg = get_scenario(a.scenario, seed=1, duration_scale=scale, rates={"probe": a.rate, "ins": a.rate})
    simulate(get_scenario(a.scenario, duration_scale=0.05))  # warm-up imports and caches
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    res = simulate(cfg)
    dt = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    simulate(cfg)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    n = res.truth["t"].size
    print(f"scenario {a.scenario}: {n / a.rate / 60:.1f} min at {a.rate:g} Hz, {n} probe samples")
    print(f"simulate: {dt:.2f} s wall ({n / dt / 1e3:.0f} k samples/s)")
    print(
        f"peak traced allocation: {peak / 2**20:.0f} MiB; " f"max RSS growth {(rss1 - rss0) / 1024:.0f} MiB"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
