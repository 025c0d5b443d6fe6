"""The diagnosis report (INTERFACE.md, "The mismatch diagnosis report"), terminal summary, plots.

``build(d)`` gives the JSON dict: the contract's keys ``mismatches``, ``explanations`` (best
first), ``unexplained``, plus tables that back them: residual RMS per channel and manoeuvre
before and after, the candidates and why each was or was not named, the spectral lines, the
manoeuvre segments and wind windows used.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.diagnosis import effects as E
from wind_node.analysis.diagnosis import evidence as EV
from wind_node.analysis.diagnosis import nuisance as NU
from wind_node.analysis.diagnosis.locate import describe_mismatches
from wind_node.analysis.diagnosis.reference import WORDS
from wind_node.analysis.diagnosis.resolution import report_entry as resolution_entry

if TYPE_CHECKING:
    from wind_node.analysis.diagnosis.core import Diagnosis, Explanation
    from wind_node.physics.installation import Installation


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _rms(x, m):
    m = m & np.isfinite(x)
    return float(np.sqrt(np.mean(x[m] ** 2))) if np.any(m) else None


def _field_value(inst, field):
    v = getattr(inst, field)
    return list(v) if isinstance(v, tuple) else v


def explanation_details(d: Diagnosis, ex: Explanation) -> dict:
    """Main channel, active blocks, driver, shares per manoeuvre kind, sentence, RMS before/after."""
    nb = d.nb
    c = ex.J @ ex.delta if ex.delta.size else np.zeros(d.nc * nb)
    cw = d.noise.whiten(c)
    energy = [float(np.sum(cw[i * nb : (i + 1) * nb] ** 2)) for i in range(d.nc)]
    main_i = int(np.argmax(energy))
    main = d.channels[main_i]
    cm = c[main_i * nb : (main_i + 1) * nb]
    valid = d.ref.valid
    amax = float(np.max(np.abs(cm[valid]))) if np.any(valid) else 0.0
    active = valid & (np.abs(cm) >= 0.25 * amax) if amax > 0 else valid.copy()
    if np.count_nonzero(active) < 10:
        active = valid.copy()
    # where the effect acts: share of its raw size (file as given minus fitted, main channel)
    raw = EV.raw_effect(ex.bm_before, ex.bm_after, np.nan_to_num(d.drv["heading"]))
    e_b = np.where(valid, np.nan_to_num(raw[main]) ** 2, 0.0)
    tot = float(e_b.sum()) or 1.0
    shares = {}
    for lab in set(d.labels[valid]):
        if lab:
            shares[lab] = float(e_b[d.labels == lab].sum()) / tot
    shares = {k: v for k, v in sorted(shares.items(), key=lambda kv: -kv[1]) if v >= 0.01}
    rb = ex.r_before[main_i * nb : (main_i + 1) * nb]
    ra = ex.r_after[main_i * nb : (main_i + 1) * nb]
    shape = EV.shape_text(ex.effect, raw, d.drv, valid, ex.params, ex.inst_before, ex.inst_after, d.channels)
    nval = max(int(np.count_nonzero(valid)), 1)
    tshares = {
        lab: float(np.count_nonzero(valid & (d.labels == lab))) / nval for lab in set(d.labels[valid]) if lab
    }
    sentence = EV.sentence(
        ex.effect,
        shape,
        EV.where_text(shares, tshares),
        ex.params,
        ex.sigma,
        ex.values_before,
        ex.values_after,
        d.ref.units,
        ex.cv_fraction,
        ex.fold_wins,
        d.nfolds,
        getattr(ex, "values_alone", None),
    )
    per_m = {}
    for lab in sorted(set(d.labels[valid])):
        if not lab:
            continue
        m = valid & (d.labels == lab)
        per_m[lab] = {"before": _rms(rb, m), "after": _rms(ra, m), "blocks": int(np.count_nonzero(m))}
    return {
        "main": main,
        "main_i": main_i,
        "active": active,
        "shares": shares,
        "sentence": sentence,
        "rms_before": _rms(rb, active),
        "rms_after": _rms(ra, active),
        "per_manoeuvre": per_m,
        "rb": rb,
        "ra": ra,
        "driver": EV.driver_for(ex.effect, main),
        "raw": raw,
    }


NUISANCE_CAP = 0.9  # correlation with a nuisance above which confidence is at most moderate


def _confidence(ex):
    z = math.sqrt(max(ex.gain_cv, 0.0))
    alt = sorted(ex.alternatives, key=lambda a: -a[1])
    tie = [a for a in alt if a[1] >= ex.score - max(10.0, 0.05 * abs(ex.score))]
    close = [a for a in alt if a[1] > 0.8 * ex.score]
    nuis = [(a, r) for a, r in getattr(ex, "identifiability", []) if a in NU.NUISANCE_IDS]
    if tie:
        level = "ambiguous"
    elif close or (nuis and nuis[0][1] > NUISANCE_CAP) or getattr(ex, "pair_correlation", 0.0) > 0.95:
        # with a nuisance this close, the finding rests on the nuisance's prior as much as on
        # the manoeuvres
        level = "moderate"
    elif z >= 15:
        level = "high"
    elif z >= 8:
        level = "good"
    else:
        level = "moderate"
    return level, z, alt[:3]


def written_installation(d: Diagnosis) -> tuple[Installation, list[str], list[str]]:
    """What ``--write-config`` writes: the fitted installation with every explanation applied
    but the ambiguous ones, whose parameters stay at the given installation's values
    (INTERFACE.md: an ambiguous explanation is a question for the next flight, not a finding).
    Returns (Installation, effects written, effects withheld)."""
    back, written, withheld = [], [], []
    for ex in d.explanations:
        if _confidence(ex)[0] == "ambiguous":
            withheld.append(ex.effect)
            back.extend((p, ex.values_before[p.name]) for p in ex.params)
        else:
            written.append(ex.effect)
    return (E.with_values(d.inst_fit, back) if back else d.inst_fit), written, withheld


def _alternatives(ex, alt):
    """The contract's alternatives: effects that tie (by score), then the nuisances and effects
    whose signature is correlated with this one on this flight, each with the manoeuvre that
    would separate them."""
    out = [{"effect": a, "score": round(s, 1), "separated_by": NU.separating(ex.effect, a)} for a, s in alt]
    seen = {a for a, _ in alt}
    for a, rho in getattr(ex, "identifiability", []):
        if a in seen or rho < 0.5:
            continue
        out.append(
            {
                "effect": a,
                "score": round(float(ex.score) * rho * rho, 1),
                "correlation": round(float(rho), 3),
                "separated_by": NU.separating(ex.effect, a),
            }
        )
        seen.add(a)
    return out


def _identifiability(d):
    """Per candidate effect: the nuisances and effects that could make the same signature on
    this flight (correlation of the signatures, whitened), and the manoeuvre that separates."""
    out = {}
    for eid, alts in getattr(d, "identifiability", {}).items():
        top = [(a, r) for a, r in alts if r >= 0.3][:4]
        out[eid] = [
            {"effect": a, "correlation": round(float(r), 3), "separated_by": NU.separating(eid, a)}
            for a, r in top
        ]
    return out


def _undetermined(d):
    """Effects this flight cannot tell from the atmosphere: they would be named if the air were
    as steady as the plain reference assumes; not applied to any written file."""
    out = []
    for u in getattr(d, "undetermined", []):
        alt = u.nuisance_alternatives
        first = alt[0][0]
        out.append(
            {
                "effect": u.effect,
                "confidence": "ambiguous",
                "parameters_if_it_were": {p.name: round(float(v), 6) for p, v in zip(u.params, u.delta)},
                "sigma_if_it_were": {p.name: round(float(s), 6) for p, s in zip(u.params, u.sigma)},
                "alternatives": [
                    {
                        "effect": a,
                        "score": round(float(u.score) * r * r, 1),
                        "correlation": round(float(r), 3),
                    }
                    for a, r in alt
                    if r >= 0.3
                ]
                + [
                    {
                        "effect": x,
                        "score": round(float(u.score) * alt[0][1] ** 2, 1),
                        "correlation": round(float(alt[0][1]), 3),
                    }
                    for x in NU.ALIASES.get(first, ())
                ],
                "separated_by": NU.separating(u.effect, first),
                "evidence": (
                    f"{u.effect} would remove held-out chi2 {u.gain_cv:.0f} if the air were "
                    f"steady, but {first} (correlation {alt[0][1]:.2f}) explains the same "
                    f"residual: {u.with_nuisances.reason or 'not separable'}; to decide, fly "
                    f"{NU.SHOWS_IN.get(u.effect, 'its manoeuvre')}"
                ),
            }
        )
    return out


def _nuisances(d):
    """The nuisances' fitted values (after the explanations), per group: RMS and largest."""
    out = {}
    fit = getattr(d, "nuis_fit", None)
    if fit is None or not d.nuis_idx:
        return out
    for g, cols in d.nuis_groups.items():
        v = np.array([fit[d.nuis_idx.index(j)] for j in cols])
        p = d.meta[cols[0]][1]
        # the fit moves the residual by +N d: the air (as the recording shows it) is -d
        out[g] = {
            "mean": round(float(-np.mean(v)), 4),
            "rms": round(float(np.sqrt(np.mean(v**2))), 4),
            "max_abs": round(float(np.max(np.abs(v))), 4),
            "unit": p.unit,
            "prior_sigma": p.scale,
            "columns": len(cols),
        }
    return out


def build(d: Diagnosis, plots: dict[str, str] | None = None) -> dict:
    """The JSON report of a finished :class:`Diagnosis` (plots: {effect: path} to record)."""
    plots = plots or {}
    explanations = []
    d.details = []
    for _k, ex in enumerate(d.explanations):
        det = explanation_details(d, ex)
        d.details.append(det)
        level, z, alt = _confidence(ex)
        fields = []
        for p in ex.params:
            if p.field not in fields:
                fields.append(p.field)
        params = {f: _field_value(d.inst_fit, f) for f in fields}
        sentence = det["sentence"]
        if level == "ambiguous":
            sentence += (
                f"; {alt[0][0]} explains these data almost as well (this flight cannot "
                f"tell them apart; {ex.effect} needs the smaller change)"
            )
        entry = {
            "effect": ex.effect,
            "parameters": params,
            "evidence": sentence,
            "residual_rms_before": det["rms_before"],
            "residual_rms_after": det["rms_after"],
            "channel": det["main"],
            "unit": d.ref.units[det["main"]],
            "changes": {
                p.name: {
                    "from": ex.values_before[p.name],
                    "to": ex.values_after[p.name],
                    "sigma": float(s),
                    "interval_95": None if iv is None else [float(iv[0]), float(iv[1])],
                    "unit": p.unit,
                }
                for p, s, iv in zip(ex.params, ex.sigma, ex.intervals)
            },
            "selection_adjusted": bool(ex.selection_adjusted),
            "chi2_gain": round(ex.dchi2, 1),
            "heldout_chi2_gain": round(ex.gain_cv, 1),
            "heldout_reduction_pct": round(ex.cv_fraction, 1),
            "folds_improved": f"{ex.fold_wins}/{d.nfolds}",
            "manoeuvre_share": {k2: round(v, 3) for k2, v in det["shares"].items()},
            "per_manoeuvre": det["per_manoeuvre"],
            "confidence": level,
            "alternatives": _alternatives(ex, alt),
        }
        explanations.append(entry)
    mismatches = []
    remaining_keys = {(m["channel"], m["segment"]) for m in d.remaining}
    for m in d.mismatches:
        e = dict(m)
        e["explained"] = (m["channel"], m["segment"]) not in remaining_keys
        mismatches.append(e)
    t0 = float(d.blocks.t[np.isfinite(d.blocks.t)][0]) - 0.5 * d.blocks.block_s
    t1 = float(d.blocks.t[np.isfinite(d.blocks.t)][-1]) + 0.5 * d.blocks.block_s
    for ln in d.lines:
        mismatches.append(
            {
                "channel": ln["channel"],
                "t_start": t0,
                "t_end": t1,
                "segment": f"whole recording: spectral line at {ln['freq_hz']:.2f} Hz",
                "rms": ln["rms"],
                "unit": "Pa",
                "manoeuvre": "all",
                "kind": "spectral_line",
                "freq_hz": ln["freq_hz"],
                "power_ratio": ln["ratio"],
                "explained": False,
            }
        )
    valid = d.ref.valid
    res = {"before": {}, "after": {}}
    for key, blocks in (("before", d.res_before_blocks), ("after", d.res_after_blocks)):
        for ch, r in blocks.items():
            row = {"all": _rms(r, valid)}
            for lab in sorted(set(d.labels[valid])):
                if lab:
                    row[lab] = _rms(r, valid & (d.labels == lab))
            res[key][ch] = row
    reasons = []
    if d.lines:
        reasons.append(
            "spectral line(s) no listed effect makes: "
            + ", ".join(
                f"{ln['channel']} {ln['freq_hz']:.1f} Hz ({ln['ratio']:.1f}x the background)"
                for ln in d.lines
            )
        )
    if d.remaining_strong:
        reasons.append(
            f"{len(d.remaining_strong)} channel/manoeuvre span(s) still systematic after "
            f"the explanations, e.g. {d.remaining_strong[0]['channel']} in "
            f"{d.remaining_strong[0]['segment']}"
        )
    for g, ratio in getattr(d, "nuis_implausible", {}).items():
        reasons.append(
            f"the residual would need {g} at {ratio:.1f}x its plausible size: not the "
            f"atmosphere; a systematic pattern no listed effect explains"
        )
    last = d.rounds[-1] if d.rounds else []
    cands = [
        {
            "effect": c.effect,
            "named": False,
            "reason": c.reason or "passes, ranked lower",
            "chi2_gain": round(c.dchi2, 1),
            "heldout_chi2_gain": round(c.gain_cv, 1),
            "not_identifiable": c.dropped,
        }
        for c in sorted(last, key=lambda c: -c.score)
    ]
    named = {ex.effect for ex in d.explanations}
    changed = {}
    for f in (
        "lever_arm",
        "alpha_gain",
        "alpha_offset_deg",
        "beta_gain",
        "beta_offset_deg",
        "static_error_poly",
        "static_error_beta_poly",
        "static_error_alpha_poly",
        "pressure_delay_s",
        "heading_offset_deg",
        "stagnation_loss",
        "temperature_recovery",
        "moist_air",
    ):
        a, b = _field_value(d.inst0, f), _field_value(d.inst_fit, f)
        if a != b:
            changed[f] = {"from": a, "to": b}
    resolution, cannot_tell = resolution_entry(d)
    out = {
        "mismatches": mismatches,
        "explanations": explanations,
        "unexplained": bool(d.unexplained),
        "unexplained_reasons": reasons,
        "mode": d.mode,
        "reference": d.ref.note
        or {
            "self": "self-simulation: recorded INS trajectory, installation "
            "file, mean wind per window with nuisances fitted beside the "
            "effects (slow mean vertical wind, wind drift and shear, GPS "
            "altitude error; turbulence in the noise model), hydrostatic "
            "static pressure"
        }.get(d.mode, d.mode),
        "recording": d.name,
        "duration_s": round(float(t1 - t0), 1),
        "block_s": d.blocks.block_s,
        "channels": {
            c: {
                "unit": d.ref.units[c],
                "noise_sigma": float(d.noise.sigma[i]),
                "ar": [round(float(x), 3) for x in d.noise.phi[i]],
                "inflation": round(float(d.noise.inflation[i]), 2),
            }
            for i, c in enumerate(d.channels)
        },
        "residuals": res,
        "installation_changes": changed,
        "candidates": [c for c in cands if c["effect"] not in named],
        "undetermined": _undetermined(d),
        "identifiability": _identifiability(d),
        "resolution": resolution,
        "cannot_tell": cannot_tell,
        "nuisances": _nuisances(d),
        "input_gaps": getattr(d, "input_gaps", {}),
        "spectral_lines": d.lines,
        "remaining_mismatches": d.remaining[:50],
        "segments": [
            {
                "name": s.name,
                "manoeuvre": s.label,
                "t_start": float(d.blocks.t[s.b0] - 0.5 * d.blocks.block_s),
                "t_end": float(d.blocks.t[s.b1 - 1] + 0.5 * d.blocks.block_s),
                "fold": s.fold,
            }
            for s in d.segs
        ],
        "wind_windows": [
            [float(d.blocks.t[a] - 0.5 * d.blocks.block_s), float(d.blocks.t[b - 1] + 0.5 * d.blocks.block_s)]
            for a, b in d.wins
        ],
        "elapsed_s": round(float(getattr(d, "elapsed", 0.0)), 2),
    }
    return add_plots(_plain(out), plots)


def add_plots(report: dict, plots: dict[str, str]) -> dict:
    """Record the plots ({effect: PNG path}) in a built report's explanations (in place)."""
    for entry in report["explanations"]:
        if entry["effect"] in plots:
            entry["plot"] = str(plots[entry["effect"]])
    return report


def write_json(report: dict, path: str) -> None:
    """The report as JSON, whole or not at all (``io.files.write_text_atomically``)."""
    from wind_node.io.files import write_text_atomically

    write_text_atomically(path, json.dumps(report, indent=1) + "\n")


def plot_specs(d: Diagnosis) -> list[dict]:
    """What each explanation's plot shows (residual against its driver, before and after), as
    plain arrays and labels: :func:`render_plots` draws them (in this process or a child). Needs
    only the fit (``_finalise``), not the located mismatches."""
    if not getattr(d, "details", None):
        d.details = [explanation_details(d, ex) for ex in d.explanations]
    specs = []
    for k, (ex, det) in enumerate(zip(d.explanations, d.details)):
        key = det["driver"]
        x = EV.driver_values(d.drv, key)
        m = det["active"] & np.isfinite(x)
        if np.count_nonzero(m) < 5:
            m = d.ref.valid & np.isfinite(x)
        binned = None
        if np.count_nonzero(m) >= 20:
            edges = np.unique(np.quantile(x[m], np.linspace(0, 1, 16)))
            if edges.size > 2:
                xc, mb, ma = [], [], []
                for lo, hi in zip(edges[:-1], edges[1:]):
                    s = m & (x >= lo) & (x <= hi)
                    if np.count_nonzero(s) >= 3:
                        xc.append(0.5 * (lo + hi))
                        mb.append(np.mean(det["rb"][s]))
                        ma.append(np.mean(det["ra"][s]))
                binned = (xc, mb, ma)
        w = EV.DRIVER[key]
        specs.append(
            {
                "effect": ex.effect,
                "name": f"{k + 1}_{ex.effect}",
                "x": x[m],
                "before": det["rb"][m],
                "after": det["ra"][m],
                "binned": binned,
                "xlabel": f"{w[1]} ({w[2]})",
                "ylabel": f"{WORDS[det['main']]} residual ({d.ref.units[det['main']]})",
                "title": f"{k + 1}. {ex.effect}: residual against its driver",
            }
        )
    return specs


def render_plots(specs: list[dict], stem: str) -> dict[str, str]:
    """Draw :func:`plot_specs` into ``<stem>_<rank>_<effect>.png``: {effect: path}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = {}
    for sp in specs:
        fig, ax = plt.subplots(figsize=(7.0, 4.5))
        ax.plot(sp["x"], sp["before"], ".", ms=3, alpha=0.35, color="tab:red", label="before (file as given)")
        ax.plot(sp["x"], sp["after"], ".", ms=3, alpha=0.35, color="tab:blue", label="after (fitted)")
        if sp["binned"] is not None:
            xc, mb, ma = sp["binned"]
            ax.plot(xc, mb, "-", color="darkred", lw=2, label="before, binned mean")
            ax.plot(xc, ma, "-", color="navy", lw=2, label="after, binned mean")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel(sp["xlabel"])
        ax.set_ylabel(sp["ylabel"])
        ax.set_title(sp["title"], fontsize=11)
        ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        path = f"{stem}_{sp['name']}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths[sp["effect"]] = path
    return paths


def make_plots(d: Diagnosis, stem: str) -> dict[str, str]:
    """Residual against the effect's driver, before and after, one PNG per explanation."""
    return render_plots(plot_specs(d), stem)


def summary(
    d: Diagnosis,
    report: dict,
    config_out: str | None = None,
    report_path: str | None = None,
    withheld: list[str] | None = None,
) -> str:
    """Readable terminal summary of a report (``withheld``: the ambiguous effects that the
    written installation ``config_out`` leaves out, :func:`written_installation`)."""
    L = []
    L.append(
        f"windcomp diagnose: {report['recording']} ({report['duration_s']:.0f} s, "
        f"{len(report['segments'])} manoeuvre segments, {len(report['wind_windows'])} wind windows)"
    )
    L.append(f"reference: {report['reference']}")
    ms = [m for m in report["mismatches"] if m.get("kind") != "spectral_line"]
    if ms or d.lines:
        L.append(
            f"mismatches: {len(ms)} systematic channel/manoeuvre spans"
            + (f", {len(d.lines)} spectral line(s)" if d.lines else "")
        )
        for part in describe_mismatches(ms):
            L.append(f"  {part}")
        for m in ms[:3]:
            L.append(
                f"  strongest: {m['channel']} in {m['segment']} "
                f"({m['rms']:.3g} {m['unit']} rms, driven by {', '.join(m['drivers']) or 'a mean offset'})"
            )
    else:
        L.append("mismatches: none beyond turbulence and noise")
    if report["explanations"]:
        L.append("explanations (best first):")
        for k, e in enumerate(report["explanations"]):
            ch = ", ".join(
                f"{n} {v['from']:.4g} -> {v['to']:.4g} +- {v['sigma']:.2g}"
                + (
                    f" (95 % {v['interval_95'][0]:.4g} .. {v['interval_95'][1]:.4g}, selection-adjusted)"
                    if e.get("selection_adjusted") and v.get("interval_95")
                    else ""
                )
                if not isinstance(v["to"], bool)
                else f"{n} -> {v['to']}"
                for n, v in e["changes"].items()
            )
            L.append(f"  {k + 1}. {e['effect']} [{e['confidence']}]: {ch}")
            L.append(f"     {e['evidence']}")
            rb, ra = e["residual_rms_before"], e["residual_rms_after"]
            if rb is not None and ra is not None:
                L.append(
                    f"     {WORDS[e['channel']]} residual rms {rb:.3g} -> {ra:.3g} {e['unit']}"
                    + (f"  (plot: {e['plot']})" if e.get("plot") else "")
                )
    else:
        L.append("explanations: none")
    for u in report.get("undetermined", []):
        L.append(
            f"  cannot tell: {u['effect']} or {u['alternatives'][0]['effect']} "
            f"(correlation {u['alternatives'][0]['correlation']:.2f}); to decide, fly "
            f"{u['separated_by']}"
        )
    named = {e["effect"] for e in report["explanations"]}
    blind = [c for c in report.get("cannot_tell", []) if c["effect"] not in named]
    if blind:
        L.append(
            "this flight cannot see an error of plausible size in: "
            + ", ".join(
                f"{c['effect']} (sigma {c['sigma_too_large']:.2g}x too large; shows in "
                f"{c['shows_in'].split(' (')[0]})"
                for c in blind
            )
        )
    if report["unexplained"]:
        L.append("UNEXPLAINED: " + "; ".join(report["unexplained_reasons"]))
    else:
        L.append("unexplained: no")
    if report_path:
        L.append(f"report: {report_path}")
    if config_out:
        L.append(
            f"fitted installation: {config_out}"
            + (f" (ambiguous, not written: {', '.join(withheld)})" if withheld else "")
        )
    return "\n".join(L)
