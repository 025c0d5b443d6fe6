#!/usr/bin/env python3
"""Run the concealed-case suite of the mismatch diagnosis at full size; print the README table.

For every case of ``wind_node.analysis.diagnosis.concealed.CASES`` (each effect of the contract's list
hidden in a simulated recording beside correctly modelled ones, two effects at once, a clean
recording, a tube resonance and a boom vibration) and several seeds (turbulence and noise) and
starting headings, simulate, diagnose and check:

- detected: the concealed effect named first and its parameter within the stated tolerance
  (for ``two_effects``: both named first and second, both parameters within tolerance);
- closer: reprocessing with the fitted installation brings the wind >= 50 % closer to the truth;
- false attribution: a run that names an effect that is not hidden in it (for the clean and
  outside-the-list cases: any explanation);
- unexplained: the ``unexplained`` flag (expected true only for effects outside the list);
- size: the concealed effect over turbulence + noise on its most visible residual channel, per
  sample and per 1-s mean (median over seeds).

Usage: python3 tools/concealed_cases.py [--seeds 5] [--scale 1.0] [--cases a,b,...]

``--grid``: the air-condition grid instead (``concealed.AIR_GRID``: calm / moderate / strong
von Karman turbulence x steady / drifting mean wind x zero / slowly varying mean vertical wind).
Per condition: clean flights (``--clean-seeds``) and each listed single effect
(``--effect-seeds`` seeds each), reporting the detection rate, false attributions (an effect
named that is not hidden), false "unexplained" (true on a clean or single-effect flight),
ambiguous-or-undetermined and nothing-named counts, and the coverage of the stated intervals
(how often the truth lies within +-2 sigma of a named hidden effect's fitted parameter). Then,
per turbulence level, each hidden effect's evidence and the bound no fit can beat: how often the
effect's own test, told which effect is hidden, would name it (``concealed.oracle_detection``)
at the naming threshold and at a generous one.
``--jobs N`` runs N flights at once (the machine may be shared: default 1).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from wind_node.analysis.diagnosis.concealed import (  # noqa: E402
    AIR_GRID,
    CASES,
    LISTED,
    PROGRAMMES,
    TURBULENCE,
    oracle_detection,
    run_case,
)

HEADINGS = (None, 40.0, 160.0, 290.0, 200.0, 330.0, 110.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds per case (default 5)")
    ap.add_argument("--scale", type=float, default=1.0, help="programme duration scale (default 1)")
    ap.add_argument(
        "--cases",
        default="",
        help="comma-separated case names (default all; with "
        "--grid: the single effects flown, 'clean' for the clean flights only)",
    )
    ap.add_argument(
        "--turb-factor",
        type=float,
        default=1.0,
        help="multiply every case's turbulence sigma (harder cases: > 1)",
    )
    ap.add_argument("--grid", action="store_true", help="the air-condition grid (see above)")
    ap.add_argument("--clean-seeds", type=int, default=3, help="grid: clean flights per condition")
    ap.add_argument("--effect-seeds", type=int, default=1, help="grid: seeds per listed effect per condition")
    ap.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="grid: index of the first seed per cell (default 0; e.g. 1 after a run of one seed: new flights)",
    )
    ap.add_argument("--air", default="", help="grid: comma-separated condition names (default all)")
    ap.add_argument(
        "--effects-air",
        default="",
        help="grid: conditions in which the single effects are flown (default all; "
        "clean flights are flown in every condition)",
    )
    ap.add_argument("--jobs", type=int, default=1, help="flights run at once (default 1)")
    args = ap.parse_args(argv)
    if args.grid:
        return grid(args)
    names = [c for c in args.cases.split(",") if c] or list(CASES)
    rows = []
    t_all = time.perf_counter()
    tot = {"runs": 0, "det": 0, "det_n": 0, "false": 0, "listed_false": 0, "listed_runs": 0}
    for name in names:
        case = CASES[name]
        if args.turb_factor != 1.0:
            case = dataclasses.replace(case, turb_sigma=case.turb_sigma * args.turb_factor)
        res = []
        for k in range(args.seeds):
            seed = 1000 + 17 * k + 3 * list(CASES).index(name)
            heading = HEADINGS[k % len(HEADINGS)]
            t0 = time.perf_counter()
            o = run_case(case, seed, args.scale, heading=heading)
            dt = time.perf_counter() - t0
            hidden = {e for e in (case.effect, case.second) if e}
            false = [e for e in o.named if e not in hidden]
            if case.second:
                detected = set(o.named[:2]) == hidden and o.params_ok
            elif case.effect:
                detected = o.first_ok and o.params_ok
            else:
                detected = None
            res.append((o, detected, false, dt))
            print(
                f"  {name:25s} seed {seed:5d} heading {heading if heading is not None else 'default':>7} "
                f"{dt:5.1f} s  named {o.named}  params {o.fitted}  closer "
                f"{'-' if o.closer_pct is None else f'{o.closer_pct:.0f} %'}  "
                f"unexplained {o.unexplained}" + (f"  ambiguous {o.ambiguous}" if o.ambiguous else ""),
                file=sys.stderr,
                flush=True,
            )
        n = len(res)
        det = [d for _, d, _, _ in res if d is not None]
        closer = [o.closer_pct for o, _, _, _ in res if o.closer_pct is not None]
        sizes = [o.size_ratio for o, _, _, _ in res if o.size_ratio]
        nfalse = sum(1 for _, _, f, _ in res if f)
        namb = sum(1 for o, _, f, _ in res if f and all(e in o.ambiguous for e in f))
        unexpl = sum(1 for o, _, _, _ in res if o.unexplained)
        tot["runs"] += n
        tot["false"] += nfalse
        if det:
            tot["det"] += sum(det)
            tot["det_n"] += len(det)
            tot["listed_runs"] += n
            tot["listed_false"] += nfalse
        rows.append(
            {
                "case": name,
                "programme": case.programme,
                "runs": n,
                "detected": f"{sum(det)}/{len(det)}" if det else "-",
                "closer": (
                    f"{sum(1 for c in closer if c >= 50)}/{len(closer)} (median {statistics.median(closer):.0f} %)"
                    if closer
                    else "-"
                ),
                "false": f"{nfalse}/{n}" + (f" ({namb} flagged ambiguous)" if namb else ""),
                "unexplained": f"{unexpl}/{n}",
                "size": (
                    f"{statistics.median(s[0] for s in sizes):.2f} / {statistics.median(s[1] for s in sizes):.2f}"
                    if sizes
                    else "-"
                ),
                "time": f"{statistics.mean(r[3] for r in res):.1f}",
            }
        )
    print()
    print(
        "| case | programme | detected (named first, parameter in tolerance) | wind >= 50 % closer | "
        "false attribution | unexplained | size / (turbulence+noise), per sample / 1-s | s per run |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['programme']} | {r['detected']} | {r['closer']} | {r['false']} | "
            f"{r['unexplained']} | {r['size']} | {r['time']} |"
        )
    print()
    if tot["det_n"]:
        print(
            f"detection rate over the concealed listed effects: {tot['det']}/{tot['det_n']} = "
            f"{100.0 * tot['det'] / tot['det_n']:.1f} %"
        )
    print(
        f"false-attribution rate over the concealed cases (runs naming an effect not hidden in "
        f"them): {tot['listed_false']}/{tot['listed_runs']} = "
        f"{100.0 * tot['listed_false'] / max(tot['listed_runs'], 1):.1f} %"
    )
    print(
        f"false-attribution rate over all runs (incl. clean and outside-the-list): "
        f"{tot['false']}/{tot['runs']} = {100.0 * tot['false'] / max(tot['runs'], 1):.1f} %"
    )
    print(
        "programmes: "
        + "; ".join(f"{k}: {(v.__doc__ or k).strip().splitlines()[0]}" for k, v in PROGRAMMES.items())
    )
    print(
        f"scale {args.scale}, {args.seeds} seeds per case, turbulence x{args.turb_factor:g}, "
        f"total {time.perf_counter() - t_all:.0f} s"
    )
    return 0


def _grid_run(job):
    """One grid flight (in a worker): the outcome reduced to what the table needs."""
    cname, seed, scale, air_key, heading = job
    air = next(a for a in AIR_GRID if a.name == air_key)
    case = CASES[cname]
    t0 = time.perf_counter()
    o = run_case(case, seed, scale, heading=heading, air=air)
    hidden = {e for e in (case.effect, case.second) if e}
    return {
        "case": cname,
        "seed": seed,
        "air": air_key,
        "named": o.named,
        "hidden": sorted(hidden),
        "first_ok": o.first_ok,
        "params_ok": o.params_ok,
        "fitted": o.fitted,
        "unexplained": o.unexplained,
        "ambiguous": o.ambiguous,
        "undetermined": o.undetermined,
        "coverage": o.coverage,
        "ambiguous_alternatives": o.ambiguous_alternatives,
        "closer": o.closer_pct,
        "evidence": o.evidence,
        "evidence_net": o.evidence_net,
        "resolved": o.resolved,
        "cannot_tell": o.cannot_tell,
        "s": time.perf_counter() - t0,
    }


def grid(args: argparse.Namespace) -> int:
    from multiprocessing import Pool

    conds = [a for a in AIR_GRID if not args.air or a.name in args.air.split(",")]
    pick = [c for c in args.cases.split(",") if c]
    jobs = []
    for air in conds:
        ai = AIR_GRID.index(air)  # seeds as in the full grid, whichever cells are picked
        for k in range(
            args.first_seed, args.first_seed + (args.clean_seeds if not pick or "clean" in pick else 0)
        ):
            jobs.append(("clean", 5000 + 101 * ai + 7 * k, args.scale, air.name, HEADINGS[k % len(HEADINGS)]))
        if args.effects_air and air.name not in args.effects_air.split(","):
            continue
        for ei, name in enumerate(LISTED):
            if pick and name not in pick:
                continue
            for k in range(args.first_seed, args.first_seed + args.effect_seeds):
                seed = 7000 + 101 * ai + 13 * ei + 3 * k
                jobs.append((name, seed, args.scale, air.name, HEADINGS[(ei + k + ai) % len(HEADINGS)]))
    t_all = time.perf_counter()
    results = []
    run = Pool(args.jobs).imap_unordered if args.jobs > 1 else map
    for r in run(_grid_run, jobs):
        results.append(r)
        print(
            f"  {r['air']:26s} {r['case']:24s} seed {r['seed']:5d} {r['s']:5.1f} s named {r['named']} "
            f"params {r['fitted']} unexplained {r['unexplained']}"
            + (f" undetermined {r['undetermined']}" if r["undetermined"] else "")
            + (f" ambiguous {r['ambiguous']}" if r["ambiguous"] else "")
            + (
                f" cover {[(c[0], round(c[1], 4), round(c[2], 4), c[4], c[5]) for c in r['coverage']]}"
                if r["coverage"]
                else ""
            )
            + (f" evidence {r['evidence']:.0f}" if r["evidence"] is not None else ""),
            file=sys.stderr,
            flush=True,
        )
    print()
    print(
        "| air (turbulence / mean wind / mean vertical wind) | clean: named / unexplained | "
        "single effects: detected | ambiguous or undetermined | nothing named | named, parameter "
        "outside tolerance | wrong effect named | false unexplained | +-2 sigma covers truth | "
        "95 % interval (selection-adjusted) covers truth |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    tot = {}
    for air in conds:
        rs = [r for r in results if r["air"] == air.name]
        row = _grid_row(rs)
        for k, v in row.items():
            a = tot.setdefault(air.turbulence, {})
            a[k] = [x + y for x, y in zip(a.get(k, [0, 0]), v)]
        print(f"| {air.name} | " + " | ".join(f"{a}/{b}" for a, b in row.values()) + " |")
    print()
    print(
        "| turbulence (pooled over wind conditions) | "
        + " | ".join(
            (
                "clean named",
                "clean unexplained",
                "detected",
                "ambiguous/undetermined",
                "nothing",
                "parameter off",
                "wrong",
                "false unexplained",
                "+-2 sigma covers",
                "interval covers",
            )
        )
        + " |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for turb, row in tot.items():
        print(
            f"| {turb} ({TURBULENCE[turb][0]} m/s, L {TURBULENCE[turb][1]:.0f} m) | "
            + " | ".join(
                f"{a}/{b}" + (f" ({100.0 * a / b:.0f} %)" if b and k in ("det", "cover", "cover_iv") else "")
                for k, (a, b) in row.items()
            )
            + " |"
        )
    # how much the flight and the air let each effect show: the chi^2 its own signature makes
    # against the noise model (concealed.evidence); below the naming threshold no fit can name it
    from wind_node.analysis.diagnosis.core import Options
    from wind_node.analysis.diagnosis.effects import EFFECTS

    opt = Options()
    tau = opt.tau_in
    turbs = list(tot)
    print()
    print(
        "| evidence: chi2 the hidden effect makes at most (median over its flights) | "
        + " | ".join(turbs)
        + " |"
    )
    print("|---|" + "---|" * len(turbs))
    for name in LISTED:
        cells = []
        for turb in turbs:
            ev = [
                r["evidence"]
                for r in results
                if r["case"] == name and r["evidence"] is not None and r["air"].startswith(turb + "/")
            ]
            cells.append(f"{statistics.median(ev):.0f}" if ev else "-")
        if any(c != "-" for c in cells):
            print(f"| {name} | " + " | ".join(cells) + " |")
    for turb in turbs:
        sing = _single(results, turb, "evidence")
        able = [r for r in sing if r["evidence"] >= tau]
        det = [r for r in able if _found(r)]
        print(
            f"{turb}: {len(able)}/{len(sing)} single-effect flights with evidence >= {tau:g} "
            f"(the in-sample naming threshold); detected {len(det)}/{len(able)} of those"
        )
    # what no fit could beat on these flights: the effect's own test, told which effect is hidden
    # and with nothing else fitted (concealed.oracle_detection), at the diagnosis' threshold and
    # at a generous one (chi^2_1 exceeded by pure Gaussian noise once in 10^4 tests)
    from scipy.stats import chi2

    for turb in turbs:
        sing = _single(results, turb, "evidence")
        if not sing:
            continue
        found = sum(1 for r in sing if _found(r))
        ks = [len(EFFECTS[r["hidden"][0]].params) for r in sing]
        at_tau = [oracle_detection(r["evidence"], opt.naming_threshold(k), k) for r, k in zip(sing, ks)]
        at_low = [oracle_detection(r["evidence"], float(chi2.isf(1e-4, k)), k) for r, k in zip(sing, ks)]
        # beside the air's nuisances (what a fit that does not take the air for the effect keeps)
        net = [oracle_detection(r["evidence_net"], opt.naming_threshold(k), k) for r, k in zip(sing, ks)]
        print(
            f"{turb}: the effect's own test, told which effect is hidden, would name "
            f"{100 * sum(at_tau) / len(sing):.0f} % at the naming threshold (chi^2 {tau:g} for one "
            f"parameter) and {100 * sum(at_low) / len(sing):.0f} % at the chi^2 that pure Gaussian "
            f"noise passes once in 1e4 tests ({float(chi2.isf(1e-4, 1)):.1f} for one); with the "
            f"nuisances fitted beside it {100 * sum(net) / len(sing):.0f} % at the naming threshold; "
            f"found {found}/{len(sing)} ({100 * found / len(sing):.0f} %)"
        )
    # the report's own statement of what the flight resolves (resolution.py), against the truth:
    # a hidden change at least its detectable change should be named in ~90 % of flights
    for turb in turbs:
        sing = _single(results, turb, "resolved")
        big = [r for r in sing if r["resolved"]]
        small = [r for r in sing if not r["resolved"]]
        miss = [r for r in sing if not _found(r)]
        print(
            f"{turb}: hidden change >= the report's detectable change: detected "
            f"{sum(map(_found, big))}/{len(big)}; below it: detected {sum(map(_found, small))}/{len(small)}; "
            f"misses the report listed in cannot_tell: {sum(1 for r in miss if r['cannot_tell'])}/{len(miss)}, "
            f"below the stated detectable change: {sum(1 for r in miss if not r['resolved'])}/{len(miss)}"
        )
    print(
        f"\nscale {args.scale}, {args.clean_seeds} clean flights and {args.effect_seeds} seed(s) per "
        f"listed effect per condition, total {time.perf_counter() - t_all:.0f} s"
    )
    return 0


def _found(r):
    """A grid flight's hidden effect named first, its parameters within tolerance."""
    return r["first_ok"] and r["params_ok"]


def _single(results, turb, key):
    """The single-effect grid flights in ``turb`` turbulence that have ``key``."""
    return [
        r for r in results if r["case"] != "clean" and r["air"].startswith(turb + "/") and r[key] is not None
    ]


def _grid_row(rs):
    """{key: (count, of)} for one set of grid results."""
    clean = [r for r in rs if r["case"] == "clean"]
    single = [r for r in rs if r["case"] != "clean"]
    det = [r for r in single if _found(r)]
    # a wrong effect named, unless it is flagged ambiguous with the hidden effect as its tie
    # (INTERFACE.md: an ambiguous explanation is a question for the next flight)
    wrong = [
        r
        for r in rs
        if any(
            e not in r["hidden"] and not (set(r["ambiguous_alternatives"].get(e, ())) & set(r["hidden"]))
            for e in r["named"]
        )
    ]
    amb = [
        r
        for r in single
        if not _found(r)
        and r not in wrong
        and (
            set(r["hidden"])
            & (
                set(r["undetermined"])
                | set(r["ambiguous"])
                | {a for v in r["ambiguous_alternatives"].values() for a in v}
            )
        )
    ]
    nothing = [r for r in single if not r["named"] and r not in amb]
    # the hidden effect named but its parameter outside the case's tolerance
    off = [r for r in single if r not in det and r not in wrong and r not in amb and r not in nothing]
    cov = [c for r in single for c in r["coverage"]]
    return {
        "clean_named": (sum(1 for r in clean if r["named"]), len(clean)),
        "clean_unexpl": (sum(1 for r in clean if r["unexplained"]), len(clean)),
        "det": (len(det), len(single)),
        "amb": (len(amb), len(single)),
        "nothing": (len(nothing), len(single)),
        "off": (len(off), len(single)),
        "wrong": (len(wrong), len(rs)),
        "false_unexpl": (sum(1 for r in rs if r["unexplained"]), len(rs)),
        "cover": (sum(1 for c in cov if c[4]), len(cov)),
        "cover_iv": (sum(1 for c in cov if c[5]), len(cov)),
    }


if __name__ == "__main__":
    sys.exit(main())
