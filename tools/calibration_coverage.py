"""How often the calibration's stated +-2 sigma covers the simulator's truth, over independent flights.

Each seed is an independent calibration flight of the simulator's ``calibration`` programme (its
own turbulence, sensor noise and GPS noise), calibrated from a deliberately wrong installation
(gains 10-15 % off, offsets 1-1.5 deg off, no static source error model) with the tower's ground
pressure as the absolute reference. For every fitted parameter: error against the truth, stated
sigma, and whether |error| <= 2 sigma. The static source error is scored at the anchor q_c (its
level) and by its shape (dps at the highest minus the lowest flown q_c; also without the
reference, where only the shape is observable); the sideslip term at +7 deg. Each method's fitted
installation is then applied to an independent validation flight (another seed, scale 0.3) and
its 1-s wind compared with the truth (the true installation's own figure beside it).

    python3 tools/calibration_coverage.py [--seeds 8] [--first-seed 100] [--scale 1.0]
        [--turbulence SIGMA,L] [--vertical-wind MEAN,SLOW] [--drifting] [--methods dlr,und,aventech]
        [--jobs 2]

Prints one line per seed and the coverage and wind summaries. A few minutes per seed on a busy
host (simulation ~10 s, calibration ~15-40 s).
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

PARAMS = (
    "alpha_gain",
    "alpha_offset_deg",
    "beta_gain",
    "beta_offset_deg",
    "dps_level",
    "dps_shape",
    "dps_shape_noref",
    "dps_beta_7deg",
)


def wrong_installation(truth):
    """The tests' wrong start: every fitted parameter off, no static error model."""
    return truth.replace(
        alpha_gain=0.9,
        alpha_offset_deg=1.0,
        beta_gain=0.9,
        beta_offset_deg=-1.2,
        static_error_poly=(0.0, 0.0, 0.0, 0.0),
        static_error_beta_poly=(0.0, 0.0, 0.0),
        static_error_alpha_poly=(0.0, 0.0, 0.0),
    )


def wind_rms_1hz(air, truth):
    """(horizontal, vertical) RMS of the 1-s mean wind error, m/s."""
    n = 100
    N = (len(truth["t"]) // n) * n
    d = {c: np.nanmean((air[c] - truth[c])[:N].reshape(-1, n), axis=1) for c in "uvw"}
    g = np.isfinite(d["u"] + d["v"] + d["w"])
    return float(np.sqrt(np.mean(d["u"][g] ** 2 + d["v"][g] ** 2))), float(np.sqrt(np.mean(d["w"][g] ** 2)))


def _poly_sigma(step, q_rows):
    """sigma of a linear combination of the fitted polynomial terms (rows over the terms)."""
    from wind_node.analysis.calibration.dlr import Q_SCALE

    names = step.points["poly_names"]
    cov = step.points["cov_poly"]
    g = np.array(
        [[1.0 if int(nm[1:]) == 0 else (q / Q_SCALE) ** int(nm[1:]) for nm in names] for q in q_rows]
    )
    g = g[0] - g[1] if len(q_rows) == 2 else g[0]
    return float(math.sqrt(max(g @ cov @ g, 0.0)))


def score(out, truth, noref_step):
    """{param: (error, sigma)} of one calibration (DLR steps) against the truth installation."""
    from wind_node.physics.static_error import polyval

    f = out.fitted
    by = {s.name: s for s in out.steps["dlr"]}
    r = {}
    for key, step in (
        ("alpha_gain", "attack_gain"),
        ("alpha_offset_deg", "flow_angle_offsets"),
        ("beta_gain", "sideslip_gain"),
        ("beta_offset_deg", "flow_angle_offsets"),
    ):
        st = by.get(step)
        if st is not None and st.ok and key in st.sigma:
            r[key] = (getattr(f, key) - getattr(truth, key), st.sigma[key])
    st = by.get("static_source_error")
    if st is not None and st.ok:
        qa = st.info["anchor_q_c_pa"]
        lo, hi = st.info["valid_q_c_pa"]
        if st.info["level_determined"]:
            # the level-flight error: the q_c polynomial plus the sideslip term at beta_i = 0
            e = (
                polyval(f.static_error_poly, qa)
                + polyval(f.static_error_beta_poly, 0.0)
                - polyval(truth.static_error_poly, qa)
                - polyval(truth.static_error_beta_poly, 0.0)
            )
            r["dps_level"] = (e, st.sigma["dps_at_anchor_pa"])
        e = (
            polyval(f.static_error_poly, hi)
            - polyval(f.static_error_poly, lo)
            - polyval(truth.static_error_poly, hi)
            + polyval(truth.static_error_poly, lo)
        )
        r["dps_shape"] = (e, _poly_sigma(st, [hi, lo]))
    if noref_step is not None and noref_step.ok:
        lo, hi = noref_step.info["valid_q_c_pa"]
        c = noref_step.found["static_error_poly"]
        e = (
            polyval(c, hi)
            - polyval(c, lo)
            - polyval(truth.static_error_poly, hi)
            + polyval(truth.static_error_poly, lo)
        )
        r["dps_shape_noref"] = (e, _poly_sigma(noref_step, [hi, lo]))
    sb = by.get("static_pressure_sideslip")
    if sb is not None and sb.ok and sb.applied:
        g = np.array([7.0, 49.0])
        e = polyval(f.static_error_beta_poly, 7.0) - polyval(truth.static_error_beta_poly, 7.0)
        r["dps_beta_7deg"] = (e, float(math.sqrt(max(g @ sb.points["cov_b12"] @ g, 0.0))))
    return r


def run_seed(seed, scale, over, methods):
    """Calibrate one seed's flight and validate on another; returns (seed, scores, winds, times)."""
    from wind_node.analysis.calibration import dlr
    from wind_node.analysis.calibration.flight import Flight, PressureReference
    from wind_node.analysis.calibration.pipeline import calibrate_streams
    from wind_node.analysis.sim.scenarios import get_scenario
    from wind_node.analysis.sim.simulate import simulate
    from wind_node.physics import estimator

    t0 = time.perf_counter()
    sim = simulate(get_scenario("calibration", seed=seed, duration_scale=scale, **over))
    val = simulate(get_scenario("calibration", seed=10_000 + seed, duration_scale=0.3, **over))
    t1 = time.perf_counter()
    truth = sim.installation
    atm = sim.config.atmosphere
    start = wrong_installation(truth)
    out = calibrate_streams(
        sim.streams,
        start,
        reference=PressureReference(atm.p0, atm.ground_alt, atm.T0),
        run_methods=methods,
        do_checks=False,
        do_uncertainty=False,
    )
    # no reference: only the shape is observable, and as a function of a q_c that carries the
    # level's error (a 200 Pa wrong level moves the shape by ~4 Pa here); scored from a start
    # with the true level so that the shape alone is compared
    st_nr = start.replace(
        static_error_poly=truth.static_error_poly, static_error_beta_poly=truth.static_error_beta_poly
    )
    fl = Flight.from_streams(sim.streams, st_nr)
    noref = dlr.static_source_error(fl, st_nr)
    t2 = time.perf_counter()
    sc = score(out, truth, noref)
    w = {"truth": wind_rms_1hz(estimator.estimate(val.streams, truth), val.truth)}
    for m in methods:
        w[m] = wind_rms_1hz(estimator.estimate(val.streams, out.fitted_by[m]), val.truth)
    return seed, sc, w, (t1 - t0, t2 - t1)


def _collect(r, cover, winds, raw=None):
    seed, sc, w, (ts, tc) = r
    if raw is not None:
        raw.append({"seed": seed, "scores": {p: list(v) for p, v in sc.items()}, "winds": w})
    parts = []
    for p in PARAMS:
        if p in sc:
            e, s = sc[p]
            ok = bool(abs(e) <= 2 * s) if math.isfinite(s) else False
            cover[p].append((ok, e / s if s > 0 else float("inf")))
            parts.append(f"{p} {e:+.4g}/{s:.2g}{'' if ok else ' MISS'}")
    for m, v in w.items():
        winds[m].append(v)
    print(f"seed {seed} (sim {ts:.0f} s, calibrate {tc:.0f} s): " + "; ".join(parts))
    print(
        "    validation wind rms h/w (m/s): " + ", ".join(f"{m} {v[0]:.3f}/{v[1]:.3f}" for m, v in w.items())
    )
    sys.stdout.flush()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--scale", type=float, default=1.0, help="duration_scale of the calibration flight")
    ap.add_argument(
        "--turbulence",
        default=None,
        metavar="SIGMA,L",
        help="isotropic von Karman turbulence sigma (m/s) and length scale (m) instead of the "
        "scenario's 0.15 m/s, 200 m",
    )
    ap.add_argument(
        "--vertical-wind",
        default=None,
        metavar="MEAN,SLOW",
        help="a mean vertical wind (m/s, up) and a slow variation of it (sigma, m/s, over the "
        "diagnosis grid's 'w' air's time, 240 s); that air is 0.15,0.1",
    )
    ap.add_argument(
        "--drifting",
        action="store_true",
        help="the mean wind drifts as in the diagnosis grid's 'drifting' air (2.5 m/s per hour "
        "plus a random 0.3 m/s over ~7 min)",
    )
    ap.add_argument("--methods", default="dlr,und,aventech")
    ap.add_argument("--jobs", type=int, default=1, help="seeds calibrated in parallel (processes)")
    ap.add_argument(
        "--json",
        default=None,
        metavar="FILE",
        help="also write every seed's errors, sigmas " "and validation winds to this file",
    )
    a = ap.parse_args()

    over = {}
    if a.turbulence:
        s, L = (float(x) for x in a.turbulence.split(","))
        over["atmosphere"] = {
            "turbulence": {"sigma": (s, s, s), "length_scale": (L, L, L), "model": "von_karman"}
        }
    from wind_node.analysis.diagnosis.concealed import DRIFT_AIR, W_AIR

    if a.vertical_wind:
        wm, ws = (float(x) for x in a.vertical_wind.split(","))
        over.setdefault("atmosphere", {}).update(W_AIR, w_mean=wm, w_slow_sigma=ws)
    if a.drifting:
        over.setdefault("atmosphere", {}).update(DRIFT_AIR)
    methods = tuple(m for m in a.methods.split(",") if m)
    cover = {p: [] for p in PARAMS}
    winds = {m: [] for m in methods + ("truth",)}
    print(
        f"calibration programme x{a.scale}, seeds {a.first_seed}..{a.first_seed + a.seeds - 1}, "
        f"wrong start, ground pressure reference; turbulence "
        f"{a.turbulence or '0.15 m/s, 200 m (scenario)'}"
        + (f"; mean vertical wind {a.vertical_wind} (mean, slow sigma; m/s)" if a.vertical_wind else "")
        + ("; drifting mean wind" if a.drifting else "")
    )
    sys.stdout.flush()
    seeds = [a.first_seed + k for k in range(a.seeds)]
    raw = []
    job = functools.partial(run_seed, scale=a.scale, over=over, methods=methods)
    if a.jobs > 1:
        import multiprocessing

        with multiprocessing.get_context("fork").Pool(a.jobs) as pool:
            results = pool.imap(job, seeds)
            for r in results:
                _collect(r, cover, winds, raw)
    else:
        for seed in seeds:
            _collect(job(seed), cover, winds, raw)
    if a.json:
        import json

        with open(a.json, "w", encoding="utf-8") as f:
            json.dump({"args": vars(a), "seeds": raw}, f, indent=1)
    print("\ncoverage of +-2 sigma (error/sigma = z):")
    for p in PARAMS:
        c = cover[p]
        if c:
            z = np.array([x[1] for x in c])
            print(
                f"  {p:18s} {sum(x[0] for x in c)}/{len(c)}  |z| median {np.median(np.abs(z)):.2f}, "
                f"max {np.max(np.abs(z)):.2f}"
            )
    allc = [x[0] for c in cover.values() for x in c]
    print(f"  all parameters     {sum(allc)}/{len(allc)} ({100.0 * sum(allc) / max(len(allc), 1):.0f} %)")
    print("\nvalidation flights, 1-s wind error rms (m/s), median [max] over seeds:")
    for m, v in winds.items():
        v = np.array(v)
        print(
            f"  {m:9s} horizontal {np.median(v[:, 0]):.3f} [{v[:, 0].max():.3f}], "
            f"vertical {np.median(v[:, 1]):.3f} [{v[:, 1].max():.3f}]"
        )


if __name__ == "__main__":
    main()
