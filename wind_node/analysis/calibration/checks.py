"""Quality checks of a calibrated wind (Mallaun Sect. 5; Delene & Kruse Tables 3-4).

- :func:`oscillation_checks`: in harmonic yaw oscillations the horizontal wind must not follow the
  induced cross-wind TAS sin(beta), in pitch oscillations the vertical wind must not follow the
  aircraft's vertical speed: the residual coherent with the manoeuvre must stay under 10 % of it
  (Lenschow & Spyers-Duran 1989; Mallaun Figs. 9-10). The residual is regressed on the induced
  signal and its quadrature, so a wrong gain (in phase) and a wrong delay (quadrature) both show.
- :func:`reverse_heading_consistency`: the mean wind of reverse-heading legs must agree.
- :func:`correlations`: w against pitch, u, v against beta (should be uncorrelated).
- :func:`leg_statistics`: box-plot statistics per leg at 1 Hz and the Table 3-4 summary.
- :func:`spectra`: wind spectra of the straight legs against the -5/3 law (Fig. 11), fitted only
  where the spectrum stands above the white-noise floor (:func:`slope_test`).

A check passes (``passed`` True), fails (False) or cannot be made (None, ``status`` INCONCLUSIVE).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from wind_node.analysis.calibration.common import cov2, index_range, running_mean, runs
from wind_node.analysis.calibration.flight import Flight, valid
from wind_node.analysis.spectra import welch_linear

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation

COMPONENT_HINT = {
    "cross-wind v_f": "sideslip gain, eta_b or the pressure delay",
    "along-wind u_f": "dynamic pressure / TAS (static source error, dps_beta) or the pressure delay",
    "vertical wind w": "attack-angle gain, eps_b or the pressure delay",
}


@dataclass
class CheckResult:
    """One check: ``passed`` True (pass), False (fail) or None (inconclusive: could not be tested)."""

    name: str
    passed: bool | None
    detail: str
    values: dict = field(default_factory=dict)
    series: dict = field(default_factory=dict)

    @property
    def status(self) -> str:
        return "INCONCLUSIVE" if self.passed is None else ("PASS" if self.passed else "FAIL")

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "passed": None if self.passed is None else bool(self.passed),
            "status": self.status,
            "detail": self.detail,
            "values": {
                k: (
                    bool(v)
                    if isinstance(v, (bool, np.bool_))
                    else float(v)
                    if isinstance(v, (int, float, np.floating, np.integer))
                    else v
                )
                for k, v in self.values.items()
            },
        }


def _flight_frame(
    u: np.ndarray | float, v: np.ndarray | float, heading_mean: float
) -> tuple[np.ndarray | float, np.ndarray | float]:
    s, c = math.sin(heading_mean), math.cos(heading_mean)
    return u * s + v * c, u * c - v * s


def _dominant_period(x: np.ndarray, dt: float) -> float:
    x = np.asarray(x) - np.mean(x)
    f = np.fft.rfftfreq(x.size, dt)
    P = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    band = (f > 1 / 60.0) & (f < 2.0)
    if not band.any():
        return float("nan")
    return 1.0 / f[band][np.argmax(P[band])]


def coherent_ratio(resid: np.ndarray, induced: np.ndarray, dt: float) -> tuple[float, float, float, float]:
    """Amplitude of the part of `resid` coherent with `induced` (in phase and quadrature) / amplitude
    of `induced`; returns (ratio, in-phase gain, quadrature gain, period s)."""
    per = _dominant_period(induced, dt)
    w = 2 * math.pi / per
    x = induced - induced.mean()
    xq = np.gradient(x, dt) / w
    X = np.column_stack([x, xq, np.ones_like(x)])
    c = np.linalg.solve(np.einsum("ni,nj->ij", X, X), np.einsum("ni,n->i", X, resid))  # 3x3 normal equations
    return float(math.hypot(c[0], c[1])), float(c[0]), float(c[1]), float(per)


def oscillation_checks(
    flight: Flight,
    inst: Installation,
    air: dict[str, np.ndarray] | None = None,
    limit: float = 0.10,
    highpass_s: float = 20.0,
) -> list[CheckResult]:
    """The harmonic-oscillation criterion for every yaw and pitch oscillation of the flight."""
    air = flight.run(inst) if air is None else air
    good = valid(air)
    out = []
    n_hp = flight.n(highpass_s)
    a = flight.aligned
    for iv in flight.of("yaw_oscillation", "pitch_oscillation"):
        i0, i1 = index_range(flight.t, iv)
        # the wave's first and last period fade in and out: skip 5 s at each end
        pad = flight.n(3.0)
        j0, j1 = max(i0 - n_hp, 0), min(i1 + n_hp, flight.t.size)
        sl = slice(j0, j1)
        inner = slice(i0 + pad - j0, i1 - pad - j0)
        if inner.stop - inner.start < flight.n(10.0) or not good[i0:i1].all():
            continue

        def hp(x: npt.ArrayLike) -> np.ndarray:
            x = np.asarray(x, dtype=float)[sl]
            return (x - running_mean(x, n_hp))[inner]

        tas = np.asarray(air["tas"])
        if iv.label == "yaw_oscillation":
            hm = float(np.angle(np.mean(np.exp(1j * np.asarray(a["heading"])[i0:i1]))))
            uf, vf = _flight_frame(np.asarray(air["u"]), np.asarray(air["v"]), hm)
            induced = hp(tas * np.sin(np.asarray(air["beta"])))
            comps = {"cross-wind v_f": hp(vf), "along-wind u_f": hp(uf)}
            amp_name = "TAS sin(beta)"
        else:
            induced = hp(-np.asarray(a["v_d"]))
            comps = {"vertical wind w": hp(air["w"])}
            amp_name = "aircraft vertical speed"
        amp = math.sqrt(2.0) * float(np.std(induced))
        worst = None
        vals = {"induced_amplitude": amp, "limit": limit}
        for cname, r in comps.items():
            ratio, g_in, g_q, per = coherent_ratio(r, induced, flight.dt)
            vals[f"{cname} ratio"] = ratio
            vals[f"{cname} in_phase"] = g_in
            vals[f"{cname} quadrature"] = g_q
            vals[f"{cname} residual_peak"] = float(np.max(np.abs(r)))
            vals["period_s"] = per
            if worst is None or ratio > worst[1]:
                worst = (cname, ratio, g_in, g_q)
        passed = worst[1] < limit
        cname, ratio, g_in, g_q = worst
        kind = "yaw" if iv.label == "yaw_oscillation" else "pitch"
        t0 = flight.t[0]
        detail = (
            f"{kind} oscillation {iv.t_start - t0:.0f}-{iv.t_end - t0:.0f} s: {cname} follows {amp_name} "
            f"(amplitude {amp:.2f} m/s) by {100 * ratio:.1f} % (limit {100 * limit:.0f} %)"
        )
        if not passed:
            what = "a gain" if abs(g_in) >= abs(g_q) else "a delay"
            detail += f" - FAILED in {cname}: looks like {what} error ({COMPONENT_HINT[cname]})"
        t_loc = flight.t[sl][inner]
        out.append(
            CheckResult(
                f"{kind}_oscillation",
                passed,
                detail,
                dict(vals, component=cname),
                {"t": t_loc, "induced": induced, **comps},
            )
        )
    return out


def reverse_heading_consistency(
    flight: Flight, inst: Installation, air: dict[str, np.ndarray] | None = None, limit: float = 0.5
) -> list[CheckResult]:
    """Mean wind difference of each reverse-heading pair (m/s): along and across the legs."""
    air = flight.run(inst) if air is None else air
    good = valid(air)
    out = []
    for a_iv, b_iv in flight.pairs:
        means = []
        for iv in (a_iv, b_iv):
            i0, i1 = index_range(flight.t, iv)
            g = good[i0:i1]
            means.append(
                (
                    float(np.mean(np.asarray(air["u"])[i0:i1][g])),
                    float(np.mean(np.asarray(air["v"])[i0:i1][g])),
                )
            )
        du = means[1][0] - means[0][0]
        dv = means[1][1] - means[0][1]
        hm = math.radians(a_iv.info["heading_deg"])
        d_along, d_cross = _flight_frame(du, dv, hm)
        mag = math.hypot(du, dv)
        passed = mag < limit
        out.append(
            CheckResult(
                "reverse_heading",
                passed,
                f"legs at {a_iv.t_start - flight.t[0]:.0f} s and {b_iv.t_start - flight.t[0]:.0f} s "
                f"(TAS {a_iv.info['tas']:.0f} m/s): mean wind differs by {mag:.2f} m/s "
                f"(along {d_along:+.2f}, across {d_cross:+.2f}; limit {limit})",
                {
                    "du": du,
                    "dv": dv,
                    "along": d_along,
                    "across": d_cross,
                    "tas": a_iv.info["tas"],
                    "u_a": means[0][0],
                    "v_a": means[0][1],
                    "u_b": means[1][0],
                    "v_b": means[1][1],
                },
            )
        )
    return out


def correlations(
    flight: Flight,
    inst: Installation,
    air: dict[str, np.ndarray] | None = None,
    limit: float = 0.3,
    highpass_s: float = 20.0,
) -> list[CheckResult]:
    """Correlation coefficients of w with pitch (pitch oscillations) and of u, v with beta (yaw
    oscillations and sideslip steps), after removing a 20-s running mean."""
    air = flight.run(inst) if air is None else air
    good = valid(air)
    n_hp = flight.n(highpass_s)
    out = []

    def hp(x: npt.ArrayLike) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return x - running_mean(x, n_hp)

    sets = {
        "w-pitch": (("pitch_oscillation",), hp(air["w"]), hp(flight.aligned["pitch"])),
        "u-beta": (("yaw_oscillation", "sideslip_step"), hp(air["u"]), hp(air["beta"])),
        "v-beta": (("yaw_oscillation", "sideslip_step"), hp(air["v"]), hp(air["beta"])),
    }
    for name, (labels, x, y) in sets.items():
        m = flight.mask(*labels) & good
        if m.sum() < flight.n(20.0):
            continue
        xm, ym = x[m], y[m]
        r = cov2(xm, ym) / math.sqrt(cov2(xm, xm) * cov2(ym, ym))
        out.append(
            CheckResult(
                f"correlation {name}",
                abs(r) < limit,
                f"{name}: r = {r:+.2f} over {m.sum() * flight.dt:.0f} s of "
                f"{'/'.join(labels)} (limit |r| < {limit})",
                {"r": r},
            )
        )
    return out


def leg_statistics(flight: Flight, inst: Installation, air: dict[str, np.ndarray] | None = None) -> dict:
    """Box-plot statistics of u, v, w at 1 Hz per leg, and the Delene & Kruse Table 3-4 summary.

    Returns {"legs": [ {label, t_start, t_end, u: {mean, median, std, p5, p25, p75, p95}, ...} ],
             "summary": {category: {component: {mean_of_means, std_of_means, mean_std, std_std}}},
             "std_difference": {component: manoeuvre mean STDEV - level mean STDEV}}.
    """
    air = flight.run(inst) if air is None else air
    good = valid(air)
    n1 = flight.n(1.0)
    legs = []
    cats = {
        "level": ("straight_level",),
        "porpoise": ("pitch_oscillation",),
        "sideslip": ("yaw_oscillation", "sideslip_step"),
    }
    for iv in flight.of("straight_level", "pitch_oscillation", "yaw_oscillation", "sideslip_step"):
        i0, i1 = index_range(flight.t, iv)
        nb = (i1 - i0) // n1
        if nb < 5:
            continue
        row = {"label": iv.label, "t_start": iv.t_start, "t_end": iv.t_end}
        for c in ("u", "v", "w"):
            x = np.asarray(air[c])[i0 : i0 + nb * n1]
            g = good[i0 : i0 + nb * n1]
            x1 = np.where(g, x, np.nan).reshape(nb, n1)
            x1 = np.nanmean(x1, axis=1)
            x1 = x1[np.isfinite(x1)]
            if x1.size < 2:  # no valid wind in this leg (a sensor dropout): no statistics of it
                break
            p = np.percentile(x1, [5, 25, 50, 75, 95])
            row[c] = {
                "mean": float(x1.mean()),
                "median": float(p[2]),
                "std": float(x1.std(ddof=1)),
                "p5": float(p[0]),
                "p25": float(p[1]),
                "p75": float(p[3]),
                "p95": float(p[4]),
            }
        else:
            legs.append(row)
    summary = {}
    for cat, labs in cats.items():
        rows = [r for r in legs if r["label"] in labs]
        if not rows:
            continue
        summary[cat] = {}
        for c in ("u", "v", "w"):
            means = np.array([r[c]["mean"] for r in rows])
            stds = np.array([r[c]["std"] for r in rows])
            summary[cat][c] = {
                "mean_of_means": float(means.mean()),
                "std_of_means": float(means.std(ddof=1)) if means.size > 1 else 0.0,
                "mean_std": float(stds.mean()),
                "std_std": float(stds.std(ddof=1)) if stds.size > 1 else 0.0,
                "n_legs": len(rows),
            }
    diff = {}
    if "level" in summary:
        if "porpoise" in summary:
            diff["w"] = summary["porpoise"]["w"]["mean_std"] - summary["level"]["w"]["mean_std"]
        if "sideslip" in summary:
            diff["u"] = summary["sideslip"]["u"]["mean_std"] - summary["level"]["u"]["mean_std"]
            diff["v"] = summary["sideslip"]["v"]["mean_std"] - summary["level"]["v"]["mean_std"]
    return {"legs": legs, "summary": summary, "std_difference": diff}


def spectra(
    flight: Flight,
    inst: Installation,
    air: dict[str, np.ndarray] | None = None,
    band: tuple[float, float] = (0.1, 5.0),
    min_leg_s: float = 30.0,
    tol: float = 0.35,
    floor_factor: float = 3.0,
) -> tuple[dict | None, list[CheckResult]]:
    """Welch spectra of the wind in flight axes over the straight legs, and the -5/3 test of each
    component where turbulence stands above the white noise (Mallaun Fig. 11).

    The inputs' white noise (Table 3: q_c 15 Pa ...) flattens the wind spectra above some
    frequency; fitted over a fixed band the slope would say more about the sensors than about the
    turbulence. So :func:`slope_test` fits the slope only where the spectrum is more than
    `floor_factor` times the noise floor, within the inertial-subrange limits `band` (Hz), and calls
    the test inconclusive where that leaves too narrow a band. Returns (spectra dict or None,
    [CheckResult]); the dict holds ``f``, each component's PSD (m^2/s^2/Hz) and its test's values.
    """
    air = flight.run(inst) if air is None else air
    good = valid(air)
    legs = [iv for iv in flight.of("straight_level", "tower_flyby") if iv.duration >= min_leg_s]
    if not legs:
        return None, [
            CheckResult(
                "spectra", None, f"no straight leg of >= {min_leg_s:.0f} s for spectra: " "not tested"
            )
        ]
    fs = 1.0 / flight.dt
    nper = int(2 ** math.floor(math.log2(min(flight.n(min_leg_s), flight.n(120.0)))))
    acc = {}
    count = 0
    n_seg = 0
    pieces = []  # stretches of valid samples of the legs (a flagged sample splits a leg)
    for iv in legs:
        i0, i1 = index_range(flight.t, iv)
        pieces += [(i0 + a, i0 + b) for a, b in runs(good[i0:i1], flight.n(min_leg_s))]
    for i0, i1 in pieces:
        hm = float(np.angle(np.mean(np.exp(1j * np.asarray(flight.aligned["heading"])[i0:i1]))))
        uf, vf = _flight_frame(np.asarray(air["u"])[i0:i1], np.asarray(air["v"])[i0:i1], hm)
        # the three components as rows of one call
        f, P = welch_linear(np.vstack([uf, vf, np.asarray(air["w"])[i0:i1]]), fs, nper)
        for k, name in enumerate(("u_f", "v_f", "w")):
            acc[name] = acc.get(name, 0.0) + P[k]
        n_seg += (i1 - i0 - nper) // (nper // 2) + 1
        count += 1
    if count == 0:
        return None, [
            CheckResult(
                "spectra",
                None,
                f"no straight leg with {min_leg_s:.0f} s of valid " "samples for spectra: not tested",
            )
        ]
    res = {"f": f, "n_legs": count, "n_segments": n_seg}
    checks = []
    for name in ("u_f", "v_f", "w"):
        P = acc[name] / count
        res[name] = P
        c = slope_test(f, P, n_seg, fs, band=band, tol=tol, floor_factor=floor_factor, name=name)
        for k, v in c.values.items():
            res[f"{name}_{k}"] = v
        checks.append(c)
    return res, checks


def slope_test(
    f: npt.ArrayLike,
    P: npt.ArrayLike,
    n_segments: int,
    fs: float,
    *,
    band: tuple[float, float] = (0.1, 5.0),
    tol: float = 0.35,
    floor_factor: float = 3.0,
    floor_band: tuple[float, float] = (0.25, 0.45),
    bins_per_decade: int = 10,
    min_ratio: float = 3.0,
    min_bins: int = 4,
    name: str = "w",
) -> CheckResult:
    """The -5/3 test of one averaged spectrum P(f) (one-sided PSD, f in Hz).

    1. White-noise floor: the mean PSD over ``floor_band`` (fractions of the sampling rate fs),
       the spectrum's high-frequency plateau. If the spectrum still falls there (local slope
       < -0.5) the "floor" is turbulence, an upper bound of the noise, and it is not subtracted.
    2. Band: log-spaced bins (``bins_per_decade``) within ``band`` (and below 0.4 fs), from the
       lowest one up to the first whose PSD is below ``floor_factor`` times the floor.
    3. Fit: weighted least squares of log(P - floor) on log f over the band (Welch statistics:
       var(ln P) ~ 1.5 / (segments x frequencies in the bin)); the slope's sigma is the larger of
       that a-priori value and the one from the fit's residuals.
    Passes when |slope + 5/3| < tol, fails otherwise; inconclusive (``passed`` None) when the
    band spans less than ``min_ratio`` in frequency or fewer than ``min_bins`` bins, or when the
    slope's 2-sigma exceeds tol (too few data to tell).
    """
    f = np.asarray(f, dtype=float)
    P = np.asarray(P, dtype=float)
    vals = {
        "slope": float("nan"),
        "slope_sigma": float("nan"),
        "f_lo": float("nan"),
        "f_hi": float("nan"),
        "noise_floor": float("nan"),
        "floor_is_plateau": False,
        "n_bins": 0,
    }
    label = f"spectrum {name}"
    fb = (f >= floor_band[0] * fs) & (f <= floor_band[1] * fs) & (P > 0)
    if fb.sum() < 3:
        return CheckResult(label, None, f"{name}: spectrum too short for a noise floor: not tested", vals)
    floor = float(np.mean(P[fb]))
    floor_slope = float(np.polyfit(np.log(f[fb]), np.log(P[fb]), 1)[0])
    plateau = floor_slope > -0.5
    # the white noise (m/s) that gives this one-sided floor: sigma^2 = floor * fs / 2
    vals.update(
        noise_floor=floor,
        floor_is_plateau=bool(plateau),
        floor_slope=floor_slope,
        noise_sigma=math.sqrt(floor * fs / 2.0),
    )
    lo, hi = band[0], min(band[1], 0.4 * fs)
    k = np.arange(
        math.floor(math.log10(lo) * bins_per_decade), math.ceil(math.log10(hi) * bins_per_decade) + 1
    )
    edges = np.unique(np.clip(10.0 ** (k / bins_per_decade), lo, hi))
    fc, pc, nc = [], [], []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (f >= a) & (f < b) & (P > 0)
        if not m.any():
            continue
        pm = float(np.mean(P[m]))
        if pm <= floor_factor * floor:
            break  # the band ends where the noise begins
        fc.append(float(np.exp(np.mean(np.log(f[m])))))
        pc.append(pm)
        nc.append(int(m.sum()))
    fl_txt = f"{floor:.2g} m^2/s^2/Hz" + (
        "" if plateau else " (spectrum still falling there: an upper bound)"
    )
    if len(fc) < min_bins or fc[-1] / fc[0] < min_ratio:
        where = f"{fc[0]:.2f}-{fc[-1]:.2f} Hz" if fc else "nowhere"
        vals.update(n_bins=len(fc), f_lo=fc[0] if fc else float("nan"), f_hi=fc[-1] if fc else float("nan"))
        return CheckResult(
            label,
            None,
            f"{name}: not enough turbulence above the noise floor to test the -5/3 law "
            f"(spectrum > {floor_factor:g}x the white-noise floor {fl_txt} {where} "
            f"within {lo:g}-{hi:g} Hz; need a factor {min_ratio:g} in frequency)",
            vals,
        )
    fc, pc, nc = np.array(fc), np.array(pc), np.array(nc)
    sub = floor if plateau else 0.0
    y = np.log(pc - sub)
    x = np.log(fc)
    var = 1.5 / (max(n_segments, 1) * nc) * (pc / (pc - sub)) ** 2
    w = 1.0 / var
    X = np.column_stack([x, np.ones_like(x)])
    A = X.T @ (X * w[:, None])
    cov = np.linalg.inv(A)
    coef = cov @ (X.T @ (w * y))
    resid = y - X @ coef
    chi2 = float(np.sum(w * resid**2) / max(len(x) - 2, 1))
    slope = float(coef[0])
    sig = float(math.sqrt(cov[0, 0] * max(chi2, 1.0)))
    vals.update(
        slope=slope,
        slope_sigma=sig,
        f_lo=float(fc[0]),
        f_hi=float(fc[-1]),
        n_bins=int(len(fc)),
        intercept=float(coef[1]),
    )
    band_txt = (
        f"log-log slope {slope:.2f} +- {sig:.2f} over {fc[0]:.2f}-{fc[-1]:.2f} Hz, where the "
        f"spectrum is > {floor_factor:g}x the white-noise floor {fl_txt}"
    )
    if 2.0 * sig > tol:
        return CheckResult(
            label,
            None,
            f"{name}: not enough turbulence above the noise floor to test "
            f"the -5/3 law: {band_txt}, too uncertain (2 sigma > tolerance {tol})",
            vals,
        )
    passed = abs(slope + 5.0 / 3.0) < tol
    return CheckResult(label, passed, f"{name}: {band_txt} (-5/3 = -1.67, tolerance {tol})", vals)


def run_all(
    flight: Flight, inst: Installation, air: dict[str, np.ndarray] | None = None
) -> tuple[list[CheckResult], dict, dict | None]:
    """Every check; returns (list of CheckResult, leg statistics dict, spectra dict or None)."""
    air = flight.run(inst) if air is None else air
    checks = []
    checks += oscillation_checks(flight, inst, air)
    checks += reverse_heading_consistency(flight, inst, air)
    checks += correlations(flight, inst, air)
    spec, sc = spectra(flight, inst, air)
    checks += sc
    return checks, leg_statistics(flight, inst, air), spec
