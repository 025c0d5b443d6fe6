"""Evidence for each explanation: numbers from the data, in the words an engineer uses.

Everything here is computed from the diagnosis: the effect's raw size (the recording processed
with and without the fitted parameter, block by block), its driver (sideslip, dynamic pressure,
heading, pitch rate, ...), where it acts (share of its whitened signature per manoeuvre kind) and
how it did out of sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.diagnosis.reference import UNITS, WORDS
from wind_node.analysis.diagnosis.segments import WORDS as MWORDS
from wind_node.physics.constants import DEG, T0_C

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation


# (driver key in the block drivers, words, unit, factor to the unit)
DRIVER = {
    "q_c": ("q_c", "dynamic pressure", "Pa", 1.0),
    "beta_i": ("beta_i", "indicated sideslip", "deg", 1.0),
    "alpha_i": ("alpha_i", "indicated angle of attack", "deg", 1.0),
    "heading": ("heading", "heading", "deg", 1.0 / DEG),
    "sin_roll": ("sin_roll", "sin(roll)", "-", 1.0),
    "q": ("q", "pitch rate", "deg/s", 1.0 / DEG),
    "r": ("r", "yaw rate", "deg/s", 1.0 / DEG),
    "d_alpha_i": ("d_alpha_i", "rate of change of alpha_i", "deg/s", 1.0),
    "d_beta_i": ("d_beta_i", "rate of change of beta_i", "deg/s", 1.0),
    "d_tas": ("d_tas", "acceleration", "m/s^2", 1.0),
    "flow2": ("flow2", "alpha_i^2 + beta_i^2", "deg^2", 1.0),
    "mach2": ("mach2", "Mach^2", "-", 1.0),
    "rh": ("rh", "relative humidity", "-", 1.0),
    "time": ("t", "time", "s", 1.0),
}


def driver_for(effect: str, channel: str) -> str:
    if effect == "static_source_error":
        return "q_c"
    if effect in ("static_pressure_sideslip", "sidewash"):
        return "beta_i"
    if effect in ("static_pressure_attack", "upwash", "alpha_offset"):
        return "alpha_i"
    if effect == "beta_offset":
        return "sin_roll" if channel == "wind_up" else "heading"
    if effect in ("heading_offset", "humidity"):
        return "heading"
    if effect == "lever_arm":
        return "q" if channel in ("wind_up", "alpha") else "r"
    if effect == "pressure_delay":
        return {
            "wind_up": "d_alpha_i",
            "alpha": "d_alpha_i",
            "wind_cross": "d_beta_i",
            "beta": "d_beta_i",
        }.get(channel, "d_tas")
    if effect == "stagnation_loss":
        return "flow2"
    if effect == "temperature_recovery":
        return "mach2"
    return "time"


def driver_values(drv: dict[str, np.ndarray], key: str) -> np.ndarray:
    k = DRIVER[key][0]
    if k == "sin_roll":
        return np.sin(drv["roll"])
    if k == "heading":  # continuous around the flight's mean heading (no jump at 360)
        h = np.asarray(drv["heading"], dtype=float)
        good = np.isfinite(h)
        c = math.atan2(np.mean(np.sin(h[good])), np.mean(np.cos(h[good]))) if good.any() else 0.0
        return np.degrees(c + np.mod(h - c + math.pi, 2.0 * math.pi) - math.pi)
    return np.asarray(drv[k], dtype=float) * DRIVER[key][3]


def raw_effect(
    bm_before: dict[str, np.ndarray], bm_after: dict[str, np.ndarray], heading: np.ndarray
) -> dict[str, np.ndarray]:
    """The residual the effect accounts for, per raw channel: (before - after) estimates."""
    d = {k: np.asarray(bm_before[k]) - np.asarray(bm_after[k]) for k in bm_before}
    sh, ch = np.sin(heading), np.cos(heading)
    out = {
        "wind_along": d["u"] * sh + d["v"] * ch,
        "wind_cross": d["u"] * ch - d["v"] * sh,
        "wind_up": d["w"],
        "p_s": d["p_s"],
        "T_s": d["T_s"],
        "tas": d["tas"],
        "alpha": d["alpha"] / DEG,
        "beta": d["beta"] / DEG,
    }
    return out


def _ends(x, y, valid, q=0.01):
    """Mean y where x is at its low and high ends, with the mean x there."""
    m = valid & np.isfinite(x) & np.isfinite(y)
    if np.count_nonzero(m) < 10:
        return None
    xs, ys = x[m], y[m]
    lo, hi = np.quantile(xs, [q, 1.0 - q])
    a = xs <= lo
    b = xs >= hi
    return float(xs[a].mean()), float(ys[a].mean()), float(xs[b].mean()), float(ys[b].mean())


def _slope(x, y, valid):
    m = valid & np.isfinite(x) & np.isfinite(y)
    if np.count_nonzero(m) < 10 or np.std(x[m]) == 0:
        return 0.0
    return float(np.polyfit(x[m], y[m], 1)[0])


def _f(v, unit, digits=None):
    a = abs(v)
    if digits is None:
        digits = 0 if a >= 100 else (1 if a >= 10 else (2 if a >= 0.1 else 3))
    return f"{v:+.{digits}f} {unit}".replace("+-", "-")


def where_text(shares: dict[str, float], time_shares: dict[str, float] | None = None) -> str:
    """'only in the sideslip steps' / 'mostly in ... and ...' / 'evenly over the flight'."""
    items = sorted(shares.items(), key=lambda kv: -kv[1])
    if not items:
        return ""
    if (
        time_shares
        and len(time_shares) >= 3
        and all(
            0.6 * time_shares[k] <= shares.get(k, 0.0) <= 1.5 * time_shares[k] + 0.01
            for k in time_shares
            if time_shares[k] >= 0.05
        )
    ):
        return "evenly over the flight, in every kind of manoeuvre"
    top, s0 = items[0]
    if s0 >= 0.8:
        return f"only in the {MWORDS.get(top, top)} ({100 * s0:.0f} % of its signature)"
    acc, names = 0.0, []
    for k, s in items:
        names.append(MWORDS.get(k, k))
        acc += s
        if acc >= 0.8:
            break
    if len(names) >= 4:
        return "across most manoeuvres"
    return "mostly in the " + " and ".join(names) + f" ({100 * acc:.0f} %)"


def shape_text(
    effect: str,
    eff_raw: dict[str, np.ndarray],
    drv: dict[str, np.ndarray],
    valid: np.ndarray,
    params: Sequence,
    inst_before: Installation,
    inst_after: Installation,
    channels: Sequence[str] | None = None,
) -> str:
    """The effect-specific part of the sentence (``channels``: the residual channels compared;
    against a stored solution there is no vertical wind or static pressure, but flow angles)."""
    beta, alpha = drv["beta_i"], drv["alpha_i"]
    channels = tuple(channels or ("wind_along", "wind_cross", "wind_up", "p_s", "T_s"))
    if "wind_up" not in channels and effect in ("alpha_offset", "upwash", "beta_offset", "sidewash"):
        ang = "alpha" if effect in ("alpha_offset", "upwash") else "beta"
        x = alpha if ang == "alpha" else beta
        sym = "alpha_i" if ang == "alpha" else "beta_i"
        y = eff_raw[ang]
        m = float(np.nanmean(y[valid]))
        k = _slope(x, y, valid)
        txt = f"{WORDS[ang]} residual {_f(m, 'deg')} on average"
        if effect in ("upwash", "sidewash"):
            txt += f", changing by {_f(k, 'deg')} per degree of {sym}"
        if ang == "beta" or effect == "beta_offset":
            txt += (
                f"; cross-heading wind residual {_f(float(np.nanmean(eff_raw['wind_cross'][valid])), 'm/s')}"
            )
        return txt
    if "wind_up" not in channels and effect == "heading_offset":
        cr = float(np.nanmean(eff_raw["wind_cross"][valid]))
        bm = float(np.nanmean(eff_raw["beta"][valid])) if "beta" in eff_raw else 0.0
        return (
            f"cross-heading wind residual {_f(cr, 'm/s')} against the reference while the "
            f"sideslip agrees ({_f(bm, 'deg')}): the air vector is right in the body axes, "
            f"the body axes are turned in heading"
        )
    if effect in ("static_pressure_sideslip", "static_pressure_attack"):
        x = beta if effect == "static_pressure_sideslip" else alpha
        sym = "beta_i" if effect == "static_pressure_sideslip" else "alpha_i"
        field = (
            "static_error_beta_poly" if effect == "static_pressure_sideslip" else "static_error_alpha_poly"
        )
        d1 = getattr(inst_after, field)[1] - getattr(inst_before, field)[1]
        d2 = getattr(inst_after, field)[2] - getattr(inst_before, field)[2]
        e = _ends(x, eff_raw["p_s"], valid)
        if e is None:
            return f"static pressure residual changes with {sym}"
        xl, yl, xh, yh = e
        # the effect itself, from the fitted change (the window means remove nothing here)
        vl = d1 * xl + d2 * xl * xl
        vh = d1 * xh + d2 * xh * xh
        quad = abs(d2) * max(xl * xl, xh * xh) > abs(d1) * max(abs(xl), abs(xh))
        grow = f"grows with {sym}^2" if quad else f"grows linearly with {sym}"
        asym = "asymmetric" if abs(abs(vh) - abs(vl)) > 0.3 * max(abs(vh), abs(vl), 1e-9) else "symmetric"
        if xl > -0.5 or xh < 0.5:
            asym = f"{sym} only from {xl:.1f} to {xh:.1f} deg"
        return (
            f"static pressure residual {grow}, {_f(vh, 'Pa')} at {xh:+.1f} deg and "
            f"{_f(vl, 'Pa')} at {xl:+.1f} deg of {sym}, {asym}"
        )
    if effect == "static_source_error":
        e = _ends(drv["q_c"], eff_raw["p_s"], valid)
        c0 = inst_after.static_error_poly[0] - inst_before.static_error_poly[0]
        c1 = inst_after.static_error_poly[1] - inst_before.static_error_poly[1]
        tas = eff_raw["tas"]
        tmean = float(np.nanmean(tas[valid])) if np.any(valid) else 0.0
        if e is None:
            return "static pressure residual changes with dynamic pressure"
        ql, _, qh, _ = e
        vl, vh = c0 + c1 * ql, c0 + c1 * qh
        return (
            f"static pressure residual rises with dynamic pressure: {_f(vl, 'Pa')} at "
            f"q_c = {ql:.0f} Pa, {_f(vh, 'Pa')} at {qh:.0f} Pa (what the pressure reference sees "
            f"is the change, {_f(vh - vl, 'Pa')}); TAS off by {_f(tmean, 'm/s')} on average"
        )
    if effect in ("upwash", "sidewash"):
        x = alpha if effect == "upwash" else beta
        ch = "wind_up" if effect == "upwash" else "wind_cross"
        k = _slope(x, eff_raw[ch], valid)
        e = _ends(x, eff_raw[ch], valid)
        ang = "angle of attack" if effect == "upwash" else "sideslip"
        sym = "alpha_i" if effect == "upwash" else "beta_i"
        txt = f"{WORDS[ch]} residual follows the {ang}: {_f(k, 'm/s')} per degree of {sym}"
        if e is not None:
            txt += f" ({_f(e[1], 'm/s')} at {e[0]:+.1f} deg, {_f(e[3], 'm/s')} at {e[2]:+.1f} deg)"
        return txt
    if effect == "alpha_offset":
        m = float(np.nanmean(eff_raw["wind_up"][valid]))
        return f"mean vertical wind {_f(m, 'm/s')} where it should be zero"
    if effect in ("beta_offset", "heading_offset"):
        cr = float(np.nanmean(eff_raw["wind_cross"][valid]))
        sr = np.sin(drv["roll"])
        turn = valid & (np.abs(sr) > math.sin(15 * DEG))
        txt = (
            f"cross-heading wind residual {_f(cr, 'm/s')}, which turns with the heading "
            f"(a steady wind cannot absorb it across turns and reverse legs)"
        )
        if np.count_nonzero(turn) >= 5:
            k = _slope(sr, eff_raw["wind_up"], turn)
            bank = float(np.degrees(np.arcsin(np.nanmedian(np.abs(sr[turn])))))
            if effect == "beta_offset":
                txt += (
                    f"; in the turns the vertical wind follows sin(roll): "
                    f"{_f(k * math.sin(bank * DEG), 'm/s')} at {bank:.0f} deg of bank"
                )
            else:
                txt += f"; no vertical-wind signature in the turns ({_f(k * math.sin(bank * DEG), 'm/s')} at {bank:.0f} deg of bank)"
        return txt
    if effect == "lever_arm":
        kq = _slope(drv["q"] / DEG, eff_raw["wind_up"], valid)
        kr = _slope(drv["r"] / DEG, eff_raw["wind_cross"], valid)
        kp = _slope(drv["p"] / DEG, eff_raw["wind_up"], valid)
        return (
            f"wind residual follows the body rates: vertical {_f(kq, 'm/s')} per deg/s of "
            f"pitch rate and {_f(kp, 'm/s')} per deg/s of roll rate, cross-heading "
            f"{_f(kr, 'm/s')} per deg/s of yaw rate"
        )
    if effect == "pressure_delay":
        ka = _slope(drv["d_alpha_i"], eff_raw["wind_up"], valid)
        kb = _slope(drv["d_beta_i"], eff_raw["wind_cross"], valid)
        return (
            f"wind residual follows the rate of change of the flow angles (the pressures lag): "
            f"vertical {_f(ka, 'm/s')} per deg/s of d(alpha_i)/dt, cross-heading "
            f"{_f(kb, 'm/s')} per deg/s of d(beta_i)/dt"
        )
    if effect == "stagnation_loss":
        e = _ends(drv["flow2"], eff_raw["tas"], valid)
        if e is None:
            return "TAS residual grows with alpha_i^2 + beta_i^2"
        bmax = float(np.sqrt(max(e[2], 0.0)))
        return (
            f"TAS residual grows with alpha_i^2 + beta_i^2, the same for both signs: "
            f"{_f(e[3], 'm/s')} at {bmax:.1f} deg off axis, {_f(e[1], 'm/s')} near the axis"
        )
    if effect == "temperature_recovery":
        e = _ends(drv["mach2"], eff_raw["T_s"], valid)
        if e is None:
            return "static temperature residual grows with Mach^2"
        return (
            f"static temperature residual grows with Mach^2: {_f(e[1], 'K')} at Ma "
            f"{math.sqrt(max(e[0], 0)):.3f}, {_f(e[3], 'K')} at Ma {math.sqrt(max(e[2], 0)):.3f}"
        )
    if effect == "humidity":
        t = eff_raw["tas"]
        tas = drv["tas"]
        rel = float(np.nanmean((t / tas)[valid])) * 100.0
        rh = float(np.nanmean(drv["rh"][valid])) * 100.0
        return (
            f"TAS residual {_f(float(np.nanmean(t[valid])), 'm/s')} ({rel:+.2f} %) at "
            f"{rh:.0f} % relative humidity and {float(np.nanmean(drv['T_s'][valid])) - T0_C:.0f} degC: "
            f"dry-air gas constant and kappa in a moist atmosphere, seen as an along-heading "
            f"wind that turns with the heading"
        )
    return "systematic residual"


def sentence(
    effect: str,
    shape: str,
    where: str,
    params: Sequence,
    sigma: Sequence[float],
    before: dict[str, float],
    after: dict[str, float],
    units: dict[str, str],
    cv_pct: float,
    wins: int,
    nfolds: int,
    alone: dict[str, float] | None = None,
) -> str:
    ps = []
    for p, s in zip(params, sigma):
        if p.field == "moist_air":
            ps.append("moist_air false -> true")
            continue
        txt = f"{p.name} {before[p.name]:.4g} -> {after[p.name]:.4g} +- {s:.2g} {p.unit}".rstrip()
        if alone and abs(alone[p.name] - after[p.name]) > max(2.0 * s, 1e-12):
            txt += f" ({alone[p.name]:.4g} when fitted before the effects ranked below)"
        ps.append(txt)
    txt = f"{shape}; {where}" if where else shape
    txt += f"; fitted {', '.join(ps)}"
    txt += (
        f"; out of sample it removes {cv_pct:.0f} % of the held-out residual "
        f"({wins} of {nfolds} manoeuvre folds improve)"
    )
    return txt


def units_of(channel: str) -> str:
    return UNITS.get(channel, "")
