"""The Aventech form (Delene & Kruse Eqs. 1-3) fitted by linear regression.

alpha = a0 + a_alpha r_a + a_beta r_b,  beta = b0 + b_alpha r_a + b_beta r_b,
C_p = c0 + c_alpha r_a + c_beta r_b,  dps = C_p q_ci,  with r_a = dp_alpha/q_ci, r_b = dp_beta/q_ci.

References, per 1-s block of the non-turning flight:
- dps: the pressure reference (tower fly-by absolute, hydrostatic per stabilised sequence relative:
  C_p q_ci = c0 q_ci + c_alpha dp_alpha + c_beta dp_beta is linear, one constant per sequence);
- alpha_ref: the angle that makes w = 0; beta_ref: Eq. 17 with the mean wind of the nearby level
  flight (the aircraft velocity relative to that wind, in body axes).
Angles in degrees. The regression runs after the pressure fit, so TAS in the references is the
fitted one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.calibration.common import (
    Blocks,
    StepResult,
    fixed_blocks,
    index_range,
    replace_inst,
)
from wind_node.analysis.calibration.dlr import (
    _absolute_dps,
    _absolute_here,
    _body_air_slice,
    _iv_lstsq,
    _lstsq,
    _reduced_pressure,
    _sequence_index,
    reference_wind,
    widen_for_mean_w,
)
from wind_node.analysis.calibration.flight import Flight, dw_d_offsets, valid
from wind_node.physics.constants import DEG

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation

LABELS = (
    "straight_level",
    "tower_flyby",
    "speed_change",
    "pitch_oscillation",
    "yaw_oscillation",
    "sideslip_step",
)


def _cross_held(
    X: np.ndarray, Z: np.ndarray, y: np.ndarray, groups: np.ndarray, cross: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """IV fit of y on X (columns [1, r_a, r_b], instruments Z); column `cross` is fitted only when
    it differs from 0 by more than 3 sigma, else held at 0. Returns (coef, cov, resid, s) with
    3 coefficients (a held one 0, its sigma that of the full fit)."""
    c, cov, r, s, _ = _iv_lstsq(X, Z, y, groups)
    if abs(c[cross]) > 3.0 * np.sqrt(max(cov[cross, cross], 0.0)):
        return c, cov, r, s
    keep = [j for j in range(X.shape[1]) if j != cross]
    c2, cov2, r2, s2, _ = _iv_lstsq(X[:, keep], Z[:, keep], y, groups)
    cf = np.zeros(X.shape[1])
    cf[keep] = c2
    cv = np.array(cov)
    cv[np.ix_(keep, keep)] = cov2
    return cf, cv, r2, s2


def calibrate(
    flight: Flight, inst: Installation, progress: Callable[[str], object] | None = None, block_s: float = 1.0
) -> tuple[Installation, list[StepResult]]:
    """Fit the nine Aventech coefficients; returns (installation in aventech form, [StepResult]).

    Two passes of Eq. 3 then Eqs. 1-2: the second pass adds the terms Eq. 3 cannot hold and the
    installation can (applied on top of C_p): dps ~ q_c^2 (``static_error_poly`` c2) and ~ beta_i^2
    (``static_error_beta_poly`` b2; a probe under one wing: -150 Pa at +7 deg, -10 Pa at -7 deg),
    and, with an absolute reference, a constant (c0). Without one the level is not observable:
    c0 is set so that the level flight keeps the start file's mean dps (as the DLR step does).
    Then the flow angle offsets of Mallaun Sect. 2.2 on top (the beta reference wind carries the
    start's sideslip error into b0).
    """
    say = progress or (lambda m: None)
    res = StepResult("aventech", "aventech", "Aventech form by regression (D&K Eqs. 1-3)")
    res.before = {"aventech_coefficients": list(inst.aventech_coefficients)}
    ivs = flight.of(*LABELS)
    if not ivs:
        res.refuse("no straight (non-turning) flight found")
        return inst, [res]
    from wind_node.analysis.calibration.und import to_aventech

    cur = replace_inst(
        to_aventech(inst),
        static_error_poly=(0.0, 0.0, 0.0, 0.0),
        static_error_beta_poly=(0.0, 0.0, 0.0),
        static_error_alpha_poly=(0.0, 0.0, 0.0),
    )
    a = flight.aligned
    q_ci = np.asarray(a["q_ci"], dtype=float)
    dpa, dpb = np.asarray(a["dp_alpha"], dtype=float), np.asarray(a["dp_beta"], dtype=float)
    nb = flight.n(block_s)
    seq_of = _sequence_index(flight)
    blocks = [(iv, sl) for iv in ivs for sl in fixed_blocks(*index_range(flight.t, iv), nb)]
    B = Blocks([sl for _, sl in blocks])
    start_air = flight.run(inst)
    dps_start = B.plain_mean(start_air["dps"])
    level = np.array([iv.label in ("straight_level", "tower_flyby") for iv, _ in blocks])
    for pas in (1, 2):
        say(f"Aventech {pas}/2: static pressure coefficient (Eq. 3)")
        air = flight.run(cur)
        good = valid(air)
        y_rel, _ = _reduced_pressure(flight, cur, air)
        y_abs = _absolute_dps(flight, cur, air)
        ok = B.all_good(good)
        mq, ma, mb, mrel, mqc, mbi = (
            B.plain_mean(x) for x in (q_ci, dpa, dpb, y_rel, air["q_c"], air["beta_i"])
        )
        mabs = B.plain_mean(y_abs) if y_abs is not None else None
        rows, keep = [], []
        for k, (iv, _sl) in enumerate(blocks):
            if not ok[k]:
                continue
            if y_abs is not None and np.isfinite(mabs[k]) and _absolute_here(flight, iv):
                rows.append((mq[k], ma[k], mb[k], mqc[k], mbi[k], mabs[k], -1))
            elif id(iv) in seq_of:
                rows.append((mq[k], ma[k], mb[k], mqc[k], mbi[k], mrel[k], seq_of[id(iv)]))
            else:
                continue
            keep.append(k)
        if len(rows) < 4:  # no block with a pressure reference or in a reverse-heading sequence
            res.refuse(
                f"{len(rows)} blocks with a static pressure reference or in a level sequence (need >= 4)"
            )
            return inst, [res]
        R = np.array(rows)
        keep = np.array(keep, dtype=int)
        groups = sorted({int(g) for g in R[:, 6] if g >= 0})
        has_abs = bool(np.any(R[:, 6] < 0))
        base = [R[:, 0], R[:, 1], R[:, 2]]
        if pas == 2:
            base += [(R[:, 3] / 1000.0) ** 2, R[:, 4] ** 2]
        if has_abs:
            base.append((R[:, 6] < 0).astype(float))
        X = np.column_stack(base + [(R[:, 6] == g).astype(float) for g in groups])
        cp, covp, resp, sp = _lstsq(X, R[:, 5])
        c = (float(cp[0]), float(cp[1]), float(cp[2]))
        co = list(cur.aventech_coefficients)
        co[6:9] = c
        c2 = float(cp[3]) / 1e6 if pas == 2 else 0.0
        b2 = float(cp[4]) if pas == 2 else 0.0
        npoly = len(base)
        pred = X[:, :npoly] @ cp[:npoly]
        if has_abs:
            c0 = float(cp[npoly - 1])
        else:
            # the level is the start file's, on average over the level flight
            lv = level[keep]
            c0 = float(np.mean((dps_start[keep] - pred)[lv])) if lv.any() else 0.0
        cur = replace_inst(
            cur,
            aventech_coefficients=tuple(co),
            static_error_poly=(c0, 0.0, c2, 0.0),
            static_error_beta_poly=(0.0, 0.0, b2),
        )
        # Eqs. 1-2: flow angles
        say(f"Aventech {pas}/2: flow-angle coefficients (Eqs. 1-2)")
        air = flight.run(cur)
        good = valid(air)
        dwe, _ = dw_d_offsets(air, a)
        a_ref = (np.asarray(air["alpha"]) - np.asarray(air["w"]) / dwe) / DEG
        ra, rb = dpa / q_ci, dpb / q_ci
        b_ref = []  # per block, with the reference wind of its own interval
        for iv in ivs:
            i0, i1 = index_range(flight.t, iv)
            nblk = (i1 - i0) // nb
            if nblk == 0:
                continue
            wn, we, wd, _ = reference_wind(flight, air, 0.5 * (iv.t_start + iv.t_end))
            ux, uy, _ = _body_air_slice(flight, air, slice(i0, i0 + nblk * nb), (wn, we, wd))
            b_ref.append(np.degrees(np.arctan2(uy, ux)).reshape(nblk, nb).mean(axis=1))
        b_ref = np.concatenate(b_ref) if b_ref else np.zeros(0)
        okb = B.all_good(good)
        leg = np.array([flight.leg_id(iv) for iv, _ in blocks])
        P = np.column_stack([B.plain_mean(x) for x in (ra, rb, a_ref)] + [b_ref])[okb]
        Xa = np.column_stack([np.ones(len(P)), P[:, 0], P[:, 1]])
        # the references hold no gust (w = 0; the mean wind), the ratios r_a, r_b do: least
        # squares on them is attenuated in turbulence (errors in the regressors); the references
        # themselves are the instruments
        Za = np.column_stack([np.ones(len(P)), P[:, 2], P[:, 3]])
        # a cross term (a_beta, b_alpha) only where the manoeuvres determine it (3 sigma, as the
        # UND steps): fitted anyway its error tilts the angle with every change of the other one
        # (b_alpha -0.8 +- 0.6, truth 0, cost 0.1-0.3 deg of beta over the speed range)
        ca, cova, resa, sa = _cross_held(Xa, Za, P[:, 2], leg[okb], 2)
        cb, covb, resb, sb = _cross_held(Xa, Za, P[:, 3], leg[okb], 1)
        co[0:3] = [float(x) for x in ca]
        co[3:6] = [float(x) for x in cb]
        cur = replace_inst(cur, aventech_coefficients=tuple(co))
    for k, nm in ((2, "a_beta"), (4, "b_alpha")):
        if co[k] == 0.0:
            res.notes.append(f"{nm} not determined by these manoeuvres (within 3 sigma of 0): held at 0")
    names = ("a0", "a_alpha", "a_beta", "b0", "b_alpha", "b_beta", "c0", "c_alpha", "c_beta")
    sig = list(np.sqrt(np.diag(cova))) + list(np.sqrt(np.diag(covb))) + list(np.sqrt(np.diag(covp)[:3]))
    res.ok = True
    res.applied = True
    res.found = {"aventech_coefficients": co}
    res.info = {
        "static_error_poly": list(cur.static_error_poly),
        "static_error_beta_poly": list(cur.static_error_beta_poly),
        "level_determined": has_abs,
    }
    res.sigma = {n: float(s) for n, s in zip(names, sig)}
    # alpha_ref takes w = 0: a mean vertical wind W moves it, and so a0, by -W / (dw/d alpha)
    widen_for_mean_w(res, {"a0": float(np.nanmean(1.0 / dwe[good])) / DEG})
    res.sigma.update(alpha_residual_deg=sa, beta_residual_deg=sb, pressure_residual_pa=sp)
    res.n_points = len(P)
    res.intervals = ivs
    if not has_abs:
        res.notes.append(
            "ABSOLUTE LEVEL NOT DETERMINED: no absolute pressure reference; the level "
            "flight keeps the start file's mean static source error"
        )
    if np.ptp(P[:, 1]) < 0.05:
        res.notes.append("r_beta hardly varies (no sideslip manoeuvres): a_beta, b_beta poorly determined")
    res.notes.append(
        f"{len(P)} one-second blocks; residuals alpha {sa:.3f} deg, beta {sb:.3f} deg, "
        f"pressure {sp:.1f} Pa; beyond Eq. 3: c2 {c2:.3g} Pa/Pa^2, b2 {b2:.3g} Pa/deg^2"
    )
    res.points = {"alpha_ref": P[:, 2], "alpha_fit": Xa @ ca, "beta_ref": P[:, 3], "beta_fit": Xa @ cb}
    # beta_ref rests on a reference wind whose own error (the start's sideslip offset) goes into
    # b0: the offsets of Mallaun Sect. 2.2 on top of Eqs. 1-2 (alpha/beta_offset_deg) remove it
    from wind_node.analysis.calibration.dlr import flow_angle_offsets

    say("Aventech: flow angle offsets (Mallaun Sect. 2.2)")
    r5, cur5 = flow_angle_offsets(flight, cur)
    r5.method, r5.name = "aventech", "aventech_flow_angle_offsets"
    r5.applied = r5.ok
    if r5.ok:
        cur = cur5
    return cur, [res, r5]
