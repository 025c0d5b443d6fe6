"""HTML calibration report with PNG figures (matplotlib, Agg backend).

Figures follow the papers: the flight with its manoeuvres marked; static source error (Mallaun
Fig. 4), upwash (Fig. 5), dps_beta (Fig. 6b), sidewash (Fig. 7), flow-angle offsets (Figs. 2, 8),
the oscillation checks (Figs. 9-10), spectra (Fig. 11), the white-noise autocovariance (Fig. 12),
and box plots per leg (Delene & Kruse Fig. 9). Tables: parameters before/after with sigma, every
step's what-used/what-found/refusal, the checks, the leg statistics and the uncertainty budget.
"""

from __future__ import annotations

import html
import json
import os
from collections.abc import Iterable
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
import numpy.typing as npt

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from wind_node.analysis.calibration.common import (  # noqa: E402
    PARALLEL_MIN_SAMPLES,
    _plain,
)
from wind_node.analysis.children import can_fork, start_in_child  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from wind_node.analysis.calibration.checks import CheckResult
    from wind_node.analysis.calibration.common import StepResult
    from wind_node.analysis.calibration.flight import Flight
    from wind_node.analysis.calibration.pipeline import Outcome

COLORS = {
    "straight_level": "#9ecae1",
    "tower_flyby": "#3182bd",
    "turn_left": "#fdae6b",
    "turn_right": "#e6550d",
    "pitch_oscillation": "#a1d99b",
    "yaw_oscillation": "#31a354",
    "sideslip_step": "#bcbddc",
    "speed_change": "#fdd0a2",
}
PARAMS = (
    "static_error_poly",
    "static_error_beta_poly",
    "static_error_alpha_poly",
    "alpha_gain",
    "alpha_offset_deg",
    "beta_gain",
    "beta_offset_deg",
    "flow_angle_model",
    "aventech_coefficients",
)


def _save(fig: Figure, d: str, name: str, **margins: float) -> str:
    # fixed margins: tight_layout would draw every figure twice (a third of the report's time)
    w, h = fig.get_size_inches()  # margins in inches: room for tick labels, axis labels, title
    m = dict(left=0.85 / w, right=1.0 - 0.2 / w, bottom=0.6 / h, top=1.0 - 0.4 / h, hspace=0.35, wspace=0.25)
    m.update(margins)
    fig.subplots_adjust(**m)
    fig.savefig(os.path.join(d, name), dpi=90)
    plt.close(fig)
    return name


def envelope(x: npt.ArrayLike, y: npt.ArrayLike, n_bins: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) reduced for plotting to the minimum and maximum of y in each of ~n_bins bins, in
    time order, so that a line drawn at a few pixels per bin keeps every peak (NaN bins stay gaps)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.size
    k = n // n_bins
    if k < 3:
        return x, y
    m = (n // k) * k
    yb = y[:m].reshape(-1, k)
    lo = np.argmin(np.where(np.isnan(yb), np.inf, yb), axis=1)
    hi = np.argmax(np.where(np.isnan(yb), -np.inf, yb), axis=1)
    base = np.arange(yb.shape[0]) * k
    idx = np.sort(np.column_stack([base + np.minimum(lo, hi), base + np.maximum(lo, hi)]), axis=1).ravel()
    idx = np.concatenate([idx, np.arange(m, n)])
    return x[idx], y[idx]


def _spans(fl: Flight, ax: Iterable[Axes]) -> set[str]:
    """Shade the manoeuvre intervals (one collection per label and axes); returns the labels seen."""
    by = {}
    for iv in fl.intervals:
        by.setdefault(iv.label, []).append(
            (_tmin(fl, iv.t_start), _tmin(fl, iv.t_end) - _tmin(fl, iv.t_start))
        )
    for axx in ax:
        tr = axx.get_xaxis_transform()
        for lab, xr in by.items():
            axx.broken_barh(xr, (0.0, 1.0), transform=tr, facecolors=COLORS.get(lab, "#ddd"), alpha=0.5, lw=0)
    return set(by)


def _tmin(flight: Flight, t: npt.ArrayLike) -> np.ndarray:
    return (np.asarray(t) - flight.t[0]) / 60.0


def fig_overview(out: Outcome, d: str) -> str:
    fl = out.flight
    air = fl.run(out.fitted)
    a = fl.aligned
    tm = _tmin(fl, fl.t)
    fig, ax = plt.subplots(4, 1, figsize=(11, 8), sharex=True)
    ax[0].plot(*envelope(tm, a["alt"]), "k", lw=0.8)
    ax[0].set_ylabel("altitude (m)")
    ax[1].plot(*envelope(tm, air["tas"]), "k", lw=0.8)
    ax[1].set_ylabel("TAS (m/s)")
    ax[2].plot(*envelope(tm, np.degrees(np.asarray(a["roll"]))), "k", lw=0.8, label="roll")
    ax[2].plot(*envelope(tm, np.degrees(np.asarray(a["pitch"])) * 3), "g", lw=0.8, label="pitch x3")
    ax[2].set_ylabel("deg")
    ax[2].legend(loc="upper right", fontsize=7)
    ax[3].plot(*envelope(tm, air["beta_i"]), "k", lw=0.8)
    ax[3].set_ylabel("beta_i (deg)")
    seen = _spans(fl, ax)
    handles = [plt.Rectangle((0, 0), 1, 1, color=COLORS[k]) for k in COLORS if k in seen]
    ax[0].legend(handles, [k for k in COLORS if k in seen], ncol=4, fontsize=7, loc="upper right")
    ax[-1].set_xlabel("time (min)")
    ax[0].set_title("Calibration flight and detected manoeuvres")
    return _save(fig, d, "overview.png", hspace=0.1)


def _fit_fig(
    x: np.ndarray,
    y: np.ndarray,
    fitx: npt.ArrayLike,
    fity: npt.ArrayLike,
    resid: np.ndarray,
    xl: str,
    yl: str,
    title: str,
    d: str,
    name: str,
    oneone: bool = False,
    marks: np.ndarray | None = None,
) -> str:
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    if marks is not None and np.any(marks):
        ax[0].plot(x[~marks], y[~marks], "o", ms=4, color="#3182bd", label="test points")
        ax[0].plot(x[marks], y[marks], "s", ms=4, color="#e6550d", label="reference/absolute")
    else:
        ax[0].plot(x, y, "o", ms=4, color="#3182bd", label="test points")
    o = np.argsort(fitx)
    ax[0].plot(np.asarray(fitx)[o], np.asarray(fity)[o], "k-", lw=1.5, label="fit")
    if oneone:
        lim = [min(np.min(x), np.min(y)), max(np.max(x), np.max(y))]
        ax[0].plot(lim, lim, color="grey", lw=0.8, label="1:1")
    ax[0].set_xlabel(xl)
    ax[0].set_ylabel(yl)
    ax[0].legend(fontsize=8)
    ax[0].set_title(title)
    ax[1].plot(x, resid, "o", ms=4, color="#31a354")
    ax[1].axhline(0, color="k", lw=0.8)
    s = float(np.std(resid)) if len(resid) > 1 else 0.0
    for k in (-1, 1):
        ax[1].axhline(k * s, color="grey", ls="--", lw=0.8)
    ax[1].set_xlabel(xl)
    ax[1].set_ylabel("residual")
    ax[1].set_title(f"residuals (sigma {s:.3g})")
    return _save(fig, d, name)


def step_figures(out: Outcome, d: str) -> dict[str, str]:
    figs = {}
    for s in out.steps.get("dlr", []):
        p = s.points
        if not s.ok or not p:
            continue
        if s.name == "static_source_error":
            figs[s.name] = _fit_fig(
                p["q_c"],
                p["dps"],
                p["q_c"],
                p["fit"],
                p["residual"],
                "q_c (Pa)",
                "dps = p_si - p_ref (Pa)",
                "Static source error (Mallaun Fig. 4)",
                d,
                "static_error.png",
                marks=np.asarray(p["absolute"], bool),
            )
        elif s.name == "attack_gain":
            g, e = s.found["alpha_gain"], s.found["alpha_offset_deg"]
            figs[s.name] = _fit_fig(
                p["alpha_i"],
                p["alpha_ref"],
                p["alpha_i"],
                g * p["alpha_i"] + e,
                p["residual"],
                "alpha_i (deg)",
                "alpha_ref = Theta (deg)",
                "Upwash (Mallaun Fig. 5)",
                d,
                "alpha_gain.png",
                oneone=True,
            )
        elif s.name in ("static_pressure_sideslip", "static_pressure_attack"):
            col = "beta_i" if "sideslip" in s.name else "alpha_i"
            figs[s.name] = _fit_fig(
                p["x"],
                p["dps"],
                p["x"],
                p["fit"],
                p["residual"],
                f"{col} (deg)",
                "p_si - p_ref - dps(q_c) (Pa)",
                f"Static pressure vs {col} (Mallaun Fig. 6b)",
                d,
                f"{s.name}.png",
                marks=np.asarray(p["is_level"], bool),
            )
        elif s.name == "sideslip_gain":
            g, e = s.found["beta_gain"], s.info["fit_intercept_deg"]
            figs[s.name] = _fit_fig(
                p["beta_i"],
                p["beta_ref"],
                p["beta_i"],
                g * p["beta_i"] + e,
                p["residual"],
                "beta_i (deg)",
                "beta_ref, Eq. 17 (deg)",
                "Sidewash (Mallaun Fig. 7)",
                d,
                "beta_gain.png",
                oneone=True,
                marks=np.asarray(p["is_level"], bool),
            )
        elif s.name == "flow_angle_offsets":
            fig, ax = plt.subplots(1, 2, figsize=(11, 4))
            if len(p["turn_w"]):
                ax[0].plot(p["turn_sin_roll"], p["turn_w"], ".", ms=1, color="#e6550d")
                ax[0].set_xlabel("sin(roll) in turns")
                ax[0].set_ylabel("w (m/s)")
                ax[0].set_title("Cov(w, sin roll) = 0 after eta_b (Eq. 9)")
            el = p["eps_legs"]
            ax[1].plot(np.arange(len(el)), el, "o", color="#3182bd")
            ax[1].axhline(s.found["alpha_offset_deg"], color="k")
            ax[1].set_xlabel("straight leg")
            ax[1].set_ylabel("eps_b from the leg alone (deg)")
            ax[1].set_title("<w> = 0 per leg (Eq. 8)")
            figs[s.name] = _save(fig, d, "offsets.png")
    return figs


def fig_oscillations(
    out: Outcome,
    d: str,
    checks: Iterable[CheckResult],
    name: str = "oscillations.png",
    title: str = "after calibration",
) -> str | None:
    osc = [c for c in checks if c.name.endswith("_oscillation")][:4]
    if not osc:
        return None
    fig, ax = plt.subplots(len(osc), 1, figsize=(11, 2.6 * len(osc)), squeeze=False)
    for k, c in enumerate(osc):
        s = c.series
        t = s["t"] - s["t"][0]
        a = ax[k, 0]
        a.plot(*envelope(t, s["induced"]), color="grey", lw=1, label="induced (TAS sin beta / aircraft v_z)")
        for cname in [x for x in s if x not in ("t", "induced")]:
            a.plot(*envelope(t, s[cname]), lw=1, label=cname)
        amp = c.values["induced_amplitude"]
        a.axhline(0.1 * amp, color="r", ls=":", lw=1)
        a.axhline(-0.1 * amp, color="r", ls=":", lw=1, label="10 % of the induced amplitude")
        a.set_ylabel("m/s")
        a.set_title(f"{c.status}: {c.detail}", fontsize=8)
        a.legend(fontsize=7, loc="upper right")
    ax[-1, 0].set_xlabel("s")
    fig.suptitle(f"Harmonic oscillation checks, {title} (Mallaun Figs. 9-10)", fontsize=10)
    return _save(fig, d, name, top=1.0 - 0.75 / fig.get_figheight(), hspace=0.45)


def fig_spectra(out: Outcome, d: str) -> str | None:
    sp = out.spectra
    if not sp:
        return None
    fig, ax = plt.subplots(figsize=(8, 5.5))
    f = sp["f"]
    m = f > 0
    for name, shift, col in (("w", 10.0, "#e6550d"), ("v_f", 1.0, "#31a354"), ("u_f", 0.1, "#3182bd")):
        slope, sig = sp.get(name + "_slope", np.nan), sp.get(name + "_slope_sigma", np.nan)
        txt = f"slope {slope:.2f} +- {sig:.2f}" if np.isfinite(slope) else "not testable"
        ax.loglog(f[m], sp[name][m] * shift, color=col, lw=0.8, label=f"{name} (x{shift:g}), {txt}")
        floor = sp.get(name + "_noise_floor", np.nan)
        if np.isfinite(floor):
            ax.axhline(floor * shift, color=col, ls=":", lw=0.8)
        lo, hi = sp.get(name + "_f_lo", np.nan), sp.get(name + "_f_hi", np.nan)
        if np.isfinite(slope) and np.isfinite(lo):
            ff = np.array([lo, hi])
            fit = np.exp(sp[name + "_intercept"]) * ff**slope
            if sp.get(name + "_floor_is_plateau"):
                fit = fit + floor
            ax.loglog(ff, fit * shift, color="k", lw=2.0, alpha=0.6)
    ref = sp["v_f"][m]
    i = np.searchsorted(f[m], 1.0)
    if 0 < i < ref.size:
        ax.loglog(f[m], ref[i] * f[m] ** (-5 / 3), "k--", lw=1, label="-5/3")
    ax.plot([], [], color="k", lw=2.0, alpha=0.6, label="fit over the band above the noise")
    ax.plot([], [], color="grey", ls=":", lw=0.8, label="white-noise floor")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD (m^2/s^2/Hz)")
    ax.set_title("Wind spectra, straight legs, flight axes (Mallaun Fig. 11)")
    ax.legend(fontsize=7)
    return _save(fig, d, "spectra.png")


def fig_autocov(out: Outcome, d: str) -> str | None:
    u = out.uncertainty
    if not u:
        return None
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    s = u["series"]
    t = s["t"] - s["t"][0]
    ax[0].plot(*envelope(t, s["w_noisy"]), color="k", lw=0.4, label="with added white noise")
    ax[0].plot(*envelope(t, s["w"]), color="r", lw=0.6, label="original")
    ax[0].set_xlabel("s")
    ax[0].set_ylabel("w (m/s)")
    ax[0].legend(fontsize=8)
    lags = np.arange(u["autocov_w"].size)
    ax[1].plot(lags, u["autocov_w_noisy"], "k.-", label="with noise")
    ax[1].plot(lags, u["autocov_w"], "r.-", label="original")
    ax[1].set_xlabel("lag (samples)")
    ax[1].set_ylabel("autocovariance of w (m^2/s^2)")
    ax[1].set_title("white-noise peak at lag 0 (Mallaun Fig. 12, Eq. 18)")
    ax[1].legend(fontsize=8)
    return _save(fig, d, "autocovariance.png")


def fig_boxes(out: Outcome, d: str) -> str | None:
    legs = out.legs_after.get("legs", [])
    if not legs:
        return None
    fig, ax = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    x = np.arange(1, len(legs) + 1)
    for k, c in enumerate("uvw"):
        st = {q: np.array([r[c][q] for r in legs]) for q in ("p5", "p25", "median", "p75", "p95", "mean")}
        # drawn as collections (a few artists per axes, not six per box): whiskers 5-95 %, box 25-75 %
        ax[k].vlines(x, st["p5"], st["p95"], color="k", lw=0.8)
        ax[k].bar(
            x, st["p75"] - st["p25"], bottom=st["p25"], width=0.6, facecolor="white", edgecolor="k", lw=0.8
        )
        ax[k].hlines(st["median"], x - 0.3, x + 0.3, color="#e6550d", lw=1.2)
        ax[k].plot(x, st["mean"], "^", ms=4, color="#31a354")
        ax[k].set_ylabel(f"{c} (m/s)")
    ax[-1].set_xticks(x, [r["label"][:6] for r in legs])
    ax[-1].tick_params(axis="x", rotation=90, labelsize=6)
    ax[-1].set_xlim(0.3, len(legs) + 0.7)
    ax[0].set_title(
        "1-Hz wind per leg: 5/25/50/75/95 % (median red) and mean (triangle) (Delene & Kruse Fig. 9)"
    )
    return _save(fig, d, "legs_box.png", hspace=0.08, bottom=0.8 / fig.get_figheight())


def _fmt(v: object) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        return f"{v:.5g}"
    return html.escape(str(v))


def _param_table(out: Outcome) -> str:
    rows = []
    sig = {}
    for s in out.steps.get(out.method, []):
        for k, v in s.sigma.items():
            sig.setdefault(k, v)
    for p in PARAMS:
        b, a = getattr(out.initial, p), getattr(out.fitted, p)
        ch = " class='changed'" if b != a else ""
        rows.append(
            f"<tr{ch}><td>{p}</td><td>{_fmt(b)}</td><td>{_fmt(a)}</td><td>{_fmt(sig.get(p, ''))}</td></tr>"
        )
    return (
        "<table><tr><th>parameter</th><th>before</th><th>after</th><th>sigma</th></tr>"
        + "".join(rows)
        + "</table>"
    )


def _steps_table(steps: Iterable[StepResult]) -> str:
    rows = []
    for s in steps:
        used = f"{len(s.intervals)} intervals, {s.n_points} points"
        if s.ok:
            found = "<br>".join(f"{html.escape(k)} = {_fmt(v)}" for k, v in s.found.items())
            sg = "<br>".join(f"{html.escape(k)} = {_fmt(v)}" for k, v in s.sigma.items())
            state = "applied" if s.applied else "not applied"
        else:
            found, sg, state = "", "", "<b>refused</b>: " + html.escape(s.reason)
        notes = "<br>".join(html.escape(n) for n in s.notes)
        rows.append(
            f"<tr><td>{html.escape(s.title)}</td><td>{used}</td><td>{found}</td><td>{sg}</td>"
            f"<td>{state}<br><small>{notes}</small></td></tr>"
        )
    return (
        "<table><tr><th>step</th><th>used</th><th>found</th><th>sigma</th><th>result</th></tr>"
        + "".join(rows)
        + "</table>"
    )


def _checks_table(before: list[CheckResult], after: list[CheckResult]) -> str:
    rows = []
    for c in after:
        b = next(
            (x for x in before if x.name == c.name and x.detail.split(":")[0] == c.detail.split(":")[0]), None
        )
        bs = b.status if b else ""
        cls = c.status.lower()
        rows.append(
            f"<tr><td>{html.escape(c.name)}</td><td>{bs}</td><td class='{cls}'>"
            f"{c.status}</td><td>{html.escape(c.detail)}</td></tr>"
        )
    return (
        "<table><tr><th>check</th><th>before</th><th>after</th><th>detail (after)</th></tr>"
        + "".join(rows)
        + "</table>"
    )


def _legs_table(legs: dict) -> str:
    summ = legs.get("summary", {})
    rows = []
    for cat, comps in summ.items():
        for c, s in comps.items():
            rows.append(
                f"<tr><td>{cat}</td><td>{c}</td><td>{s['n_legs']}</td><td>{s['mean_of_means']:+.3f} "
                f"&plusmn; {s['std_of_means']:.3f}</td><td>{s['mean_std']:.3f} &plusmn; {s['std_std']:.3f}</td></tr>"
            )
    diff = legs.get("std_difference", {})
    d = ", ".join(f"{k}: {v:+.3f} m/s" for k, v in diff.items())
    return (
        "<table><tr><th>legs</th><th>comp.</th><th>n</th><th>average of leg means (m/s)</th>"
        "<th>average of leg STDEV (m/s)</th></tr>"
        + "".join(rows)
        + "</table>"
        + f"<p>STDEV difference manoeuvre - level (D&amp;K Tables 3-4): {d or 'n/a'}</p>"
    )


def _unc_table(out: Outcome) -> str:
    u = out.uncertainty
    if not u:
        return "<p>No straight leg for the error propagation.</p>"
    wn, an = u["white_noise"], u["analytic"]
    keys = ("u_f", "v_f", "w", "u", "v")
    head = "".join(f"<th>{k} white noise</th><th>{k} analytic</th>" for k in keys[:3])
    rows = []
    for s in list(wn["per_input"].keys()):
        cells = "".join(
            f"<td>{wn['per_input'][s][k]:.4f}</td><td>{an['per_input'][s][k]:.4f}</td>" for k in keys[:3]
        )
        rows.append(f"<tr><td>{s}</td>{cells}</tr>")
    cells = "".join(
        f"<td><b>{wn['combined'][k]:.3f}</b></td><td><b>{an['combined'][k]:.3f}</b></td>" for k in keys[:3]
    )
    rows.append(f"<tr><td><b>combined</b></td>{cells}</tr>")
    extra = ", ".join(f"{k} {wn['combined'][k]:.3f}" for k in ("tas", "alpha", "beta"))
    return (
        f"<p>Leg {u['t_start'] - out.flight.t[0]:.0f}-{u['t_end'] - out.flight.t[0]:.0f} s. "
        f"Sigma (m/s) of the along-wind u_f, cross-wind v_f and vertical wind w; white noise "
        f"(Mallaun Sect. 6, Eq. 18) and first-order analytic. Also: {extra} (m/s, deg, deg). "
        f"Mallaun Table 5: 0.3, 0.3, 0.25 m/s.</p><table><tr><th>input</th>{head}</tr>"
        + "".join(rows)
        + "</table><p>Input sigmas: "
        + html.escape(json.dumps(out.sigmas.to_dict()))
        + "</p>"
    )


def _limits_html(out: Outcome) -> str:
    """What the flight could not determine and where the fit holds (above everything else)."""
    lines = out.validity_lines()
    if not lines:
        return ""
    return (
        "<h2>What this flight can and cannot tell</h2><ul>"
        + "".join(
            f"<li>{'<b>' if 'NOT' in x else ''}{html.escape(x)}{'</b>' if 'NOT' in x else ''}</li>"
            for x in lines
        )
        + "</ul>"
    )


def write_report(out: Outcome, directory: str, config_path: str | None = None) -> str:
    """Write index.html, the PNG figures and report.json into `directory`; returns the html path."""
    import time

    w0, c0 = time.perf_counter(), time.process_time()
    os.makedirs(directory, exist_ok=True)

    def first() -> dict[str, str | None]:  # about half of the drawing time
        f = dict(step_figures(out, directory))
        f["osc_before"] = fig_oscillations(
            out, directory, out.checks_before, "oscillations_before.png", "before calibration"
        )
        f["osc_after"] = fig_oscillations(out, directory, out.checks_after)
        return f

    def second() -> dict[str, str | None]:
        return {
            "overview": fig_overview(out, directory),
            "spectra": fig_spectra(out, directory),
            "autocov": fig_autocov(out, directory),
            "boxes": fig_boxes(out, directory),
        }

    # the figures are independent files: half drawn in a forked child on the second core
    # (a 2-h flight: 8 s of the command's time), when the flight is long enough to pay for it
    child = start_in_child(first) if out.flight.t.size >= PARALLEL_MIN_SAMPLES and can_fork() else None
    figs = second()
    got = child() if child is not None else None
    figs.update(got if got is not None else first())

    def img(k: str) -> str:
        return f"<img src='{figs[k]}'>" if figs.get(k) else ""

    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>windcomp calibration</title><style>"
        "body{font-family:sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #ccc;padding:3px 6px;font-size:13px;vertical-align:top}"
        ".changed td{background:#fff6d5}.pass{color:#080}.fail{color:#c00;font-weight:bold}"
        ".inconclusive{color:#777}"
        "img{max-width:100%;display:block;margin:0.5em 0}</style></head><body>",
        f"<h1>In-flight calibration ({out.method.upper()})</h1>",
        f"<p>Fitted installation: {html.escape(str(config_path or ''))}. Recording of "
        f"{(out.flight.t[-1] - out.flight.t[0]) / 60:.1f} min, {out.flight.t.size} probe samples; "
        f"{len(out.flight.intervals)} manoeuvre intervals ({'detected' if out.flight.detected else 'given'}), "
        f"{len(out.flight.pairs)} reverse-heading pairs. Computed in {out.timings.get('total', 0):.1f} s.</p>",
        "<h2>Parameters before and after</h2>",
        _param_table(out),
        _limits_html(out),
        "<h2>The flight</h2>",
        img("overview"),
        "<h2>DLR steps (Mallaun et al. 2015)</h2>",
        _steps_table(out.steps.get("dlr", [])),
    ]
    for k in (
        "static_source_error",
        "attack_gain",
        "static_pressure_sideslip",
        "static_pressure_attack",
        "sideslip_gain",
        "flow_angle_offsets",
    ):
        parts.append(img(k))
    for m, title in (
        ("und", "UND/ADPAA steps (Delene & Kruse Sect. 3)"),
        ("aventech", "Aventech form (Delene & Kruse Eqs. 1-3)"),
    ):
        if m in out.steps:
            parts += [f"<h2>{title}</h2>", _steps_table(out.steps[m])]
    parts += [
        "<h2>Quality checks</h2>",
        _checks_table(out.checks_before, out.checks_after),
        img("osc_after"),
        img("osc_before"),
        img("spectra"),
        "<h2>Wind per leg</h2>",
        _legs_table(out.legs_after),
        img("boxes"),
        "<h2>Uncertainty</h2>",
        _unc_table(out),
        img("autocov"),
        "</body></html>",
    ]
    out.timings["report"] = time.perf_counter() - w0
    out.cpu_timings["report"] = time.process_time() - c0
    path = os.path.join(directory, "index.html")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(parts))
    with open(os.path.join(directory, "report.json"), "w", encoding="utf-8") as f:
        json.dump(report_dict(out), f, indent=1)
    return path


def report_dict(out: Outcome) -> dict:
    """The report's numbers as plain JSON-able data."""
    u = out.uncertainty
    return _plain(
        {
            "method": out.method,
            "validity": out.validity_lines(),
            "before": out.initial.to_dict(),
            "after": out.fitted.to_dict(),
            "steps": {m: [s.to_dict() for s in steps] for m, steps in out.steps.items()},
            "fitted_by": {m: i.to_dict() for m, i in out.fitted_by.items()},
            "intervals": [iv.to_dict() for iv in out.flight.intervals],
            "checks_before": [c.to_dict() for c in out.checks_before],
            "checks_after": [c.to_dict() for c in out.checks_after],
            "leg_summary": out.legs_after.get("summary", {}),
            "uncertainty": None
            if not u
            else {
                "white_noise": u["white_noise"],
                "analytic": u["analytic"],
                "t_start": u["t_start"],
                "t_end": u["t_end"],
            },
            "sigmas": out.sigmas.to_dict() if out.sigmas else None,
            "timings_s": out.timings,
            "cpu_s": out.cpu_timings,
        }
    )
