"""The UND/ADPAA calibration (Delene & Kruse Sect. 3) as an alternative to the DLR steps.

1. :func:`dynamic_pressure` - q_c = I + S q_ci (Eq. 8), I and S minimising the mean-wind
   difference between reverse-heading legs (and, where the flight has a pressure reference, the
   misfit of the legs against it). In the installation's terms (total pressure conserved):
   dps = q_c - q_ci = I/S + (1 - 1/S) q_c, i.e. static_error_poly = [I/S, 1 - 1/S, 0, 0].
2. :func:`attack_coefficients` - alpha = a0 + a_alpha r_a + a_beta r_b (Eq. 1, r = dp/q_ci): the
   vertical wind of the porpoise (and level) manoeuvres of zero mean and uncorrelated with the
   aircraft's motion (instrumental variables) instead of D&K's minimum variance.
3. :func:`sideslip_coefficients` - beta = b0 + b_alpha r_a + b_beta r_b (Eq. 2): the wind of the
   yawing manoeuvres steady about mu_u, mu_v, their mean wind computed with beta = 0 (Eq. 9's
   terms), solved by instrumental variables (the motion's sideslip) instead of minimum variance.

The result is an installation in the ``aventech`` flow-angle form with C_p = 0 (the UND method has
no flow-angle term in the static pressure) and unit gains, zero offsets.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from scipy import optimize

from wind_node.analysis.calibration.common import StepResult, index_range, replace_inst
from wind_node.analysis.calibration.flight import Flight
from wind_node.physics import estimator
from wind_node.physics.constants import R_DRY

if TYPE_CHECKING:
    from wind_node.analysis.calibration.common import Interval
    from wind_node.physics.installation import Installation


def _subset(
    flight: Flight, intervals: Sequence[Interval], step_s: float = 0.1
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Aligned inputs restricted to the intervals, decimated to `step_s`; plus per-sample group ids."""
    k = max(1, flight.n(step_s))
    idx, grp = [], []
    for g, iv in enumerate(intervals):
        a, b = index_range(flight.t, iv)
        ii = np.arange(a, b, k)
        idx.append(ii)
        grp.append(np.full(ii.size, g))
    idx = np.concatenate(idx) if idx else np.array([], int)
    sub = {
        key: (
            np.asarray(v)[idx]
            if isinstance(v, np.ndarray) and np.ndim(v) == 1 and len(v) == flight.t.size
            else v
        )
        for key, v in flight.aligned.items()
    }
    return sub, np.concatenate(grp) if grp else np.array([], int)


def _good(air: dict[str, np.ndarray]) -> np.ndarray:
    return (np.asarray(air["flags"]) & estimator.NAN_BITS) == 0


def to_aventech(inst: Installation) -> Installation:
    """Start values of the aventech form from a k_factor installation (mean Mach 0.2)."""
    if inst.flow_angle_model == "aventech":
        return inst
    k0, k1 = inst.k_factor
    K = k0 + k1 * 0.2
    co = (
        inst.alpha_offset_deg,
        inst.alpha_gain / K,
        0.0,
        inst.beta_offset_deg,
        0.0,
        inst.beta_gain / K,
        0.0,
        0.0,
        0.0,
    )
    return replace_inst(
        inst,
        flow_angle_model="aventech",
        aventech_coefficients=co,
        alpha_gain=1.0,
        alpha_offset_deg=0.0,
        beta_gain=1.0,
        beta_offset_deg=0.0,
    )


def dynamic_pressure(flight: Flight, inst: Installation) -> tuple[StepResult, Installation]:
    """I, S of Eq. 8 from the reverse-heading pairs (and the pressure reference, if any)."""
    res = StepResult("und_dynamic_pressure", "und", "UND dynamic pressure q_c = I + S q_ci (D&K Eq. 8)")
    res.before = {"static_error_poly": list(inst.static_error_poly)}
    pairs = flight.pairs
    if not pairs:
        return res.refuse("no reverse-heading pairs of straight-and-level legs found"), inst
    legs = [iv for p in pairs for iv in p]
    sub, grp = _subset(flight, legs)
    speeds = sorted(p[0].info["tas"] for p in pairs)
    n_speeds = 1 + sum(1 for a, b in zip(speeds, speeds[1:]) if b - a > 5.0)
    base = replace_inst(inst, static_error_alpha_poly=(0.0, 0.0, 0.0))
    ref = _reference_rows(flight, base)
    fit_I = n_speeds >= 2 or ref.shape[0] >= 2

    def inst_of(x: Sequence[float] | np.ndarray) -> Installation:
        I, S = (x[0], x[1]) if fit_I else (0.0, x[0])
        return replace_inst(base, static_error_poly=(I / S, 1.0 - 1.0 / S, 0.0, 0.0))

    def resid(x: Sequence[float] | np.ndarray) -> np.ndarray:
        air = estimator.estimate_aligned(sub, inst_of(x))
        g = _good(air)
        r = []
        for k in range(len(pairs)):
            ma = (grp == 2 * k) & g
            mb = (grp == 2 * k + 1) & g
            r += [
                np.mean(air["u"][mb]) - np.mean(air["u"][ma]),
                np.mean(air["v"][mb]) - np.mean(air["v"][ma]),
            ]
        if ref.shape[0]:
            # dps = q_c - q_ci = I + (S - 1) q_ci against the reference, in m/s of TAS
            I, S = (x[0], x[1]) if fit_I else (0.0, x[0])
            r += list(w_ref[0] * (ref[:, 1] - I - (S - 1.0) * ref[:, 0]) / ref[:, 2])
        return np.array(r)

    x0 = [0.0, 1.0] if fit_I else [1.0]
    npr = 2 * len(pairs)
    w_ref = [1.0]
    x_start = x0
    for _ in range(3 if ref.shape[0] else 1):
        sol = optimize.least_squares(
            resid,
            x_start,
            x_scale=[100.0, 0.01] if fit_I else [0.01],
            diff_step=[1e-3, 1e-4] if fit_I else [1e-4],
        )
        if ref.shape[0]:
            # weights: the pairs by their own scatter, a leg against the reference by its
            # uncertainty (REFERENCE_SIGMA_PA in m/s of TAS): 20-40x tighter than a pair in
            # turbulence. (Each by its own scatter would let the pairs pull the line off the
            # reference and then trust the reference less for it.)
            s_pair = math.sqrt(np.mean(sol.fun[:npr] ** 2))
            w_ref[0] = s_pair / float(np.mean(REFERENCE_SIGMA_PA / ref[:, 2]))
        x_start = sol.x
    J = sol.jac
    dof = max(sol.fun.size - len(x0), 1)
    s2 = float(np.sum(sol.fun**2) / dof)
    try:
        cov = np.linalg.inv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        cov = np.full((len(x0), len(x0)), np.nan)
    I, S = (sol.x[0], sol.x[1]) if fit_I else (0.0, sol.x[0])
    res.ok = True
    res.found = {"I_pa": float(I), "S": float(S), "static_error_poly": [I / S, 1.0 - 1.0 / S, 0.0, 0.0]}
    res.sigma = {"S": float(math.sqrt(cov[-1, -1]))}
    if fit_I:
        res.sigma["I_pa"] = float(math.sqrt(cov[0, 0]))
    else:
        res.notes.append("reverse-heading pairs at one speed only: I held at 0, only S fitted")
    res.n_points = len(pairs) + ref.shape[0]
    res.intervals = legs
    res.notes.append(
        f"{len(pairs)} reverse-heading pairs at {n_speeds} speed level(s); "
        f"residual mean-wind difference rms {math.sqrt(np.mean(sol.fun[:npr] ** 2)):.3f} m/s"
    )
    if ref.shape[0]:
        res.notes.append(
            f"with {ref.shape[0]} legs against the pressure reference "
            f"({flight.reference.describe()}): residual rms "
            f"{math.sqrt(np.mean((sol.fun[npr:] / w_ref[0] * ref[:, 2]) ** 2)):.1f} Pa "
            f"(weighted as {REFERENCE_SIGMA_PA:.0f} Pa against the pairs' scatter)"
        )
    res.points = {"diff_after": sol.fun[:npr], "diff_before": resid(x0)[:npr]}
    return res, inst_of(sol.x)


# uncertainty of one leg's dps against the reference: p_si noise over the leg, 1 K in the
# hydrostatic reduction, and what a line in q_ci (Eq. 8) cannot hold of a curved static error
REFERENCE_SIGMA_PA = 3.0


def _reference_rows(flight: Flight, inst: Installation) -> np.ndarray:
    """Level legs the flight's absolute pressure reference covers: rows (mean q_ci Pa, mean
    dps = p_si - p_ref at the probe Pa, rho * TAS kg/m^2/s: Pa of q_c per m/s of TAS).

    D&K's Eq. 8 rests on reverse headings only, i.e. on a steady wind over each pair; in
    turbulence (sigma 0.5 m/s, L 500 m) the pairs leave TAS ~0.13 m/s off. Where the flight has a
    reference (a tower fly-by, a trailing cone) its points enter the same fit.
    """
    from wind_node.analysis.calibration.dlr import _absolute_dps, _absolute_here

    if flight.reference is None:
        return np.zeros((0, 3))
    air = flight.run(inst)
    y = _absolute_dps(flight, inst, air)
    good = _good(air) & np.isfinite(y)
    q_ci = np.asarray(flight.aligned["q_ci"], dtype=float)
    rho_v = np.asarray(air["p_s"]) / (R_DRY * np.asarray(air["T_s"])) * np.asarray(air["tas"])
    rows = []
    for iv in flight.of("straight_level", "tower_flyby"):
        if not _absolute_here(flight, iv):
            continue
        a, b = index_range(flight.t, iv)
        g = good[a:b]
        if g.sum() < flight.n(5.0):
            continue
        rows.append((float(np.mean(q_ci[a:b][g])), float(np.mean(y[a:b][g])), float(np.mean(rho_v[a:b][g]))))
    return np.array(rows) if rows else np.zeros((0, 3))


def attack_coefficients(
    flight: Flight, inst: Installation, iterations: int = 3
) -> tuple[StepResult, Installation]:
    """a0, a_alpha, a_beta of Eq. 1: w uncorrelated with the aircraft's own motion, zero mean.

    D&K minimise the vertical wind's variance over the porpoises. In turbulence that is biased:
    a vertical gust changes alpha_i too, and lowering a_alpha removes part of the real gust from
    w (on the simulator's truth: a_alpha 1.6 % low, 0.1 m/s of vertical wind in the porpoises). So
    the normal equations of the variance, J^T w = 0, are replaced by instrumental ones, Z^T w = 0,
    with the instruments Z = [1, theta - gamma_a, r_beta]: the angle of attack the aircraft's
    motion makes (pitch minus the air-relative flight-path angle, asin(-v_d / TAS)), which moves
    with the manoeuvre and not with the gusts. Solved by Gauss-Newton (w is nearly linear in the
    coefficients); sigma by a jackknife over the intervals, t-widened.
    """
    from wind_node.analysis.calibration.dlr import t_widen, widen_for_mean_w

    res = StepResult("und_attack", "und", "UND attack angle coefficients (D&K Sect. 3c, Eq. 1)")
    cur = to_aventech(inst)
    res.before = {"aventech_coefficients": list(cur.aventech_coefficients[:3])}
    ivs = flight.of("pitch_oscillation")
    if not ivs:
        return res.refuse("no porpoise (pitch oscillation) manoeuvres found"), cur
    ivs = ivs + flight.of("straight_level")
    sub, grp = _subset(flight, ivs)
    rb = np.asarray(sub["dp_beta"]) / np.asarray(sub["q_ci"])
    use_ab = float(np.nanstd(rb)) > 0.01
    co0 = list(cur.aventech_coefficients)

    def inst_of(x: np.ndarray, use_b: bool = True) -> Installation:
        co = list(co0)
        co[0], co[1] = x[0], x[1]
        if use_b and len(x) > 2:
            co[2] = x[2]
        return replace_inst(cur, aventech_coefficients=tuple(co))

    air0 = estimator.estimate_aligned(sub, inst_of(np.array(co0[:3])))
    with np.errstate(invalid="ignore"):
        gam = np.arcsin(np.clip(-np.asarray(sub["v_d"]) / np.asarray(air0["tas"]), -1, 1))
    motion = np.degrees(np.asarray(sub["pitch"]) - gam)

    def solve(use_b: bool) -> tuple[np.ndarray, list[float], np.ndarray]:
        x = np.array(co0[:3] if use_b else co0[:2], dtype=float)

        def w_of(x: np.ndarray) -> np.ndarray:
            return np.asarray(estimator.estimate_aligned(sub, inst_of(x, use_b))["w"], dtype=float)

        Z = np.column_stack([np.ones_like(motion), motion] + ([rb] if use_b else []))
        steps = np.array([1e-3, 1e-2, 1e-2][: x.size])
        for _ in range(iterations):
            w = w_of(x)
            J = np.column_stack(
                [(w_of(x + np.eye(x.size)[j] * steps[j]) - w) / steps[j] for j in range(x.size)]
            )
            g = np.isfinite(w) & np.all(np.isfinite(J), axis=1) & np.all(np.isfinite(Z), axis=1)
            dx = np.linalg.solve(Z[g].T @ J[g], Z[g].T @ w[g])
            x = x - dx
            if np.all(np.abs(dx) < steps * 1e-3):
                break
        w = w_of(x)
        g = np.isfinite(w) & np.all(np.isfinite(J), axis=1) & np.all(np.isfinite(Z), axis=1)
        ZJ, Zr = _cluster_sums(
            grp, np.where(g[:, None], Z, 0.0), np.where(g[:, None], J, 0.0), np.where(g, w, 0.0)
        )
        sig = _jack_sums(ZJ, Zr, x)
        return x, [s_ * t_widen(len(ivs) - 1) for s_ in sig], w, float(np.mean(J[g, 0]))

    x, sig, w, dw_da0 = solve(use_ab)
    if use_ab and not abs(x[2] - co0[2]) > 3.0 * sig[2]:
        # a_beta not determined by these manoeuvres (beta hardly varies in porpoises): fitted
        # anyway it would tilt alpha in every sideslip by its error
        use_ab = False
        x, sig, w, dw_da0 = solve(False)
    fitted = inst_of(x)
    res.ok = True
    names = ["a0", "a_alpha", "a_beta"]
    res.found = {names[i]: float(v) for i, v in enumerate(x)}
    res.sigma = {names[i]: float(s_) for i, s_ in enumerate(sig)}
    # "zero mean" w is the assumption: a mean vertical wind W moves a0 by W / (dw/da0)
    widen_for_mean_w(res, {"a0": 1.0 / dw_da0})
    if not use_ab:
        res.notes.append(
            "a_beta not determined by the porpoises (beta hardly varies, or its fit "
            "within 3 sigma of the start): held"
        )
    res.notes.append(
        f"vertical wind over {len(ivs)} intervals: mean {np.nanmean(w):+.3f} m/s, "
        f"std {np.nanstd(w):.3f} m/s; w made uncorrelated with the aircraft's motion "
        "(instrumental variables), not of minimum variance"
    )
    res.n_points = int(sub["t"].size)
    res.intervals = ivs
    return res, fitted


def sideslip_coefficients(
    flight: Flight, inst: Installation, iterations: int = 4
) -> tuple[StepResult, Installation]:
    """b0, b_beta, b_alpha of Eq. 2: the horizontal wind of the yawing manoeuvres steady (Eq. 9).

    D&K minimise Eq. 9, (mu_u,beta - mu_u)^2 + s_u,beta + (mu_v,beta - mu_v)^2 + s_v,beta, mu the
    manoeuvre's mean wind computed with beta = 0. In turbulence the variance terms are biased: a
    lateral gust changes beta_i too, and a larger b_beta removes part of the real gust from the
    wind (on the simulator's truth b_beta 1.8 % high in sigma 0.15 m/s air, 0.46 m/s of horizontal
    wind error after it in sigma 0.5 m/s). So, as in the attack step, the normal equations of the
    least squares of (u - mu_u, v - mu_v), J^T r = 0, are replaced by instrumental ones, Z^T r = 0:
    Z = dr/db0 * [1, beta_m, r_a], beta_m the sideslip the aircraft's motion makes against the
    manoeuvre's mean wind mu (INS velocity and attitude only, no gust in it). beta is linear in the
    coefficients (dr/db_beta = dr/db0 * r_b), so one finite difference gives J; Gauss-Newton; sigma
    by a jackknife over the manoeuvres (the linearised refit without each), t-widened.
    """
    from wind_node.analysis.calibration.dlr import t_widen
    from wind_node.physics.frames import ned_to_body

    res = StepResult("und_sideslip", "und", "UND sideslip coefficients (D&K Sect. 3c, Eq. 9)")
    cur = to_aventech(inst)
    res.before = {"aventech_coefficients": list(cur.aventech_coefficients[3:6])}
    ivs = flight.of("yaw_oscillation")
    if not ivs:
        return res.refuse("no yawing (yaw oscillation) manoeuvres found"), cur
    sub, grp = _subset(flight, ivs)
    co0 = list(cur.aventech_coefficients)
    nob = list(co0)
    nob[3] = nob[4] = nob[5] = 0.0
    air0 = estimator.estimate_aligned(sub, replace_inst(cur, aventech_coefficients=tuple(nob)))
    g0 = _good(air0)
    ng = len(ivs)
    mu_u = np.array(
        [np.mean(air0["u"][(grp == g) & g0]) if np.any((grp == g) & g0) else np.nan for g in range(ng)]
    )
    mu_v = np.array(
        [np.mean(air0["v"][(grp == g) & g0]) if np.any((grp == g) & g0) else np.nan for g in range(ng)]
    )
    mu_d = np.array(
        [np.mean(-air0["w"][(grp == g) & g0]) if np.any((grp == g) & g0) else np.nan for g in range(ng)]
    )
    # the motion's sideslip against the mean wind (deg): body-axis air velocity of Eq. 15 with
    # the wind replaced by mu
    x_, y_, _z = ned_to_body(
        np.asarray(air0["v"]) - mu_v[grp],
        np.asarray(air0["u"]) - mu_u[grp],
        -np.asarray(air0["w"]) - mu_d[grp],
        sub["roll"],
        sub["pitch"],
        sub["heading"],
    )
    beta_m = np.degrees(np.arctan2(np.asarray(air0["ua_y"]) + y_, np.asarray(air0["ua_x"]) + x_))
    ra = np.asarray(sub["dp_alpha"]) / np.asarray(sub["q_ci"])
    rb = np.asarray(sub["dp_beta"]) / np.asarray(sub["q_ci"])
    # jackknife clusters: 10-s pieces (about one yaw period, longer than the gusts' time scale)
    # of the manoeuvres: a flight has only a few yawing manoeuvres
    t_rel = np.asarray(sub["t"]) - np.array([iv.t_start for iv in ivs])[grp]
    clus = grp * 100_000 + np.floor(t_rel / 10.0).astype(int)
    g2 = np.concatenate([grp, grp])
    c2 = np.concatenate([clus, clus])

    def inst_of(x: np.ndarray, use_ba: bool) -> Installation:
        co = list(co0)
        co[3], co[5] = x[0], x[1]
        if use_ba:
            co[4] = x[2]
        return replace_inst(cur, aventech_coefficients=tuple(co))

    def solve(use_ba: bool) -> tuple[np.ndarray, list[float], np.ndarray]:
        def wind(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            air = estimator.estimate_aligned(sub, inst_of(x, use_ba))
            r = np.concatenate([np.asarray(air["u"]) - mu_u[grp], np.asarray(air["v"]) - mu_v[grp]])
            return r, np.concatenate([_good(air)] * 2)

        cols = [np.ones_like(rb), rb] + ([ra] if use_ba else [])
        icols = [np.ones_like(rb), beta_m] + ([ra] if use_ba else [])
        x = np.array([co0[3], co0[5]] + ([co0[4]] if use_ba else []), dtype=float)
        h = 1e-2  # deg of b0: the wind is linear in beta to 1e-6 over this step
        for _ in range(iterations):
            r, good = wind(x)
            xb = x.copy()
            xb[0] += h
            j0 = (wind(xb)[0] - r) / h
            J = np.column_stack([j0 * np.concatenate([c, c]) for c in cols])
            Z = np.column_stack([j0 * np.concatenate([c, c]) for c in icols])
            g = good & np.isfinite(r) & np.all(np.isfinite(J), axis=1) & np.all(np.isfinite(Z), axis=1)
            dx = np.linalg.solve(Z[g].T @ J[g], Z[g].T @ r[g])
            x = x - dx
            if np.all(np.abs(dx) < 1e-6 * np.maximum(np.abs(x), 1.0)):
                break
        r, good = wind(x)
        g = good & np.isfinite(r) & np.all(np.isfinite(J), axis=1) & np.all(np.isfinite(Z), axis=1)
        Zg, Jg, rg = (np.where(g[:, None], Z, 0.0), np.where(g[:, None], J, 0.0), np.where(g, r, 0.0))
        ZJ, Zr = _cluster_sums(c2, Zg, Jg, rg)
        sig = _jack_sums(ZJ, Zr, x)
        return x, [s_ * t_widen(ZJ.shape[0] - 1) for s_ in sig], r

    obj0 = _eq9(
        np.concatenate([np.asarray(air0["u"]) - mu_u[grp], np.asarray(air0["v"]) - mu_v[grp]]), g2, ng
    )
    use_ba = float(np.nanstd(ra)) > 0.01
    x, sig, r = solve(use_ba)
    if use_ba and not abs(x[2] - co0[4]) > 3.0 * sig[2]:
        # b_alpha not determined (yawing manoeuvres at one speed: r_a is nearly constant and b_alpha
        # collinear with b0): fitted anyway it would tilt beta with every change of alpha
        use_ba = False
        x, sig, r = solve(False)
    fitted = inst_of(x, use_ba)
    res.ok = True
    names = ["b0", "b_beta", "b_alpha"]
    res.found = {names[i]: float(v) for i, v in enumerate(x)}
    res.sigma = {names[i]: float(s_) for i, s_ in enumerate(sig)}
    res.notes.append(
        f"Eq. 9 objective {obj0:.3f} -> {_eq9(r, g2, ng):.3f} over {ng} yawing manoeuvres; "
        "the wind made uncorrelated with the motion's sideslip (instrumental variables), "
        "not of minimum variance"
    )
    if not use_ba:
        res.notes.append(
            "b_alpha not determined by the yawing manoeuvres (alpha hardly varies, or its "
            "fit within 3 sigma of the start): held"
        )
    res.n_points = int(sub["t"].size)
    res.intervals = ivs
    return res, fitted


def _cluster_sums(
    clusters: np.ndarray, Z: np.ndarray, J: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per cluster: sum of Z^T J (k, p, p) and of Z^T r (k, p); rows of Z, J, r per sample."""
    _, inv = np.unique(clusters, return_inverse=True)
    k, p = int(inv.max()) + 1, Z.shape[1]
    ZJ = np.zeros((k, p, p))
    np.add.at(ZJ, inv, np.einsum("ni,nj->nij", Z, J))
    Zr = np.zeros((k, p))
    np.add.at(Zr, inv, Z * r[:, None])
    return ZJ, Zr


def _jack_sums(ZJ: np.ndarray, Zr: np.ndarray, x: np.ndarray) -> list[float]:
    """Leave-one-cluster-out jackknife sigma of a linearised (instrumental) fit at x from the
    clusters' sums: the refit without cluster c is x - (sum ZJ - ZJ_c)^-1 (sum Zr - Zr_c)."""
    k = ZJ.shape[0]
    if k < 3:
        return [float("nan")] * len(x)
    A = ZJ.sum(0)[None] - ZJ
    b = Zr.sum(0)[None] - Zr
    out = x[None, :] - np.linalg.solve(A, b[..., None])[..., 0]
    return list(np.sqrt((k - 1) / k * np.sum((out - out.mean(0)) ** 2, axis=0)))


def _eq9(r: np.ndarray, g2: np.ndarray, ng: int) -> float:
    """D&K's Eq. 9 over the manoeuvres, from the stacked (u - mu_u, v - mu_v) deviations (m/s)."""
    n = r.size // 2
    tot = 0.0
    for g in range(ng):
        for part in (r[:n], r[n:]):
            x = part[(g2[:n] == g) & np.isfinite(part)]
            if x.size:
                tot += float(np.mean(x)) ** 2 + float(np.std(x))
    return tot


def calibrate(
    flight: Flight, inst: Installation, progress: Callable[[str], object] | None = None
) -> tuple[Installation, list[StepResult]]:
    """UND steps in order; returns (installation in aventech form, [StepResult, ...]).

    After D&K's three steps two more, both needed on the simulator's truth to reach the DLR's
    wind accuracy on an independent flight: the static pressure defect against sideslip that D&K
    found with the hydrostatic reference (their Fig. 7; a left-wing probe: -150 Pa at +7 deg, which
    Eq. 8 cannot hold) fitted as ``static_error_beta_poly`` with the DLR's step, and the flow
    angle offsets of Mallaun Sect. 2.2 (<w> = 0 on straight legs, Cov(w, sin phi) = 0 in turns) on
    top of Eqs. 1-2, which Eq. 9 leaves to the steadiness of the wind in a yawing manoeuvre.
    """
    from wind_node.analysis.calibration import dlr

    say = progress or (lambda m: None)
    say("UND 1/5: dynamic pressure from reverse headings")
    r1, cur = dynamic_pressure(flight, inst)
    say("UND 2/5: attack angle coefficients")
    r2, cur = attack_coefficients(flight, cur)
    say("UND 3/5: sideslip coefficients")
    r3, cur = sideslip_coefficients(flight, cur)
    steps = [r1, r2, r3]
    for r in steps:
        r.applied = r.ok
    if r3.ok:
        # Eq. 8 was fitted with the start's sideslip: once more with the fitted one
        r1b, cur1 = dynamic_pressure(flight, cur)
        if r1b.ok:
            r1b.notes.append("fitted again with the sideslip coefficients of step 3")
            r1b.applied = True
            steps[0], cur = r1b, cur1
    say("UND 4/5: static pressure defect against sideslip (D&K Fig. 7)")
    rb, _ra, cur4 = dlr.pressure_flow_angle_terms(flight, cur, kinds=("beta",))
    rb.method = "und"
    rb.name = "und_static_pressure_sideslip"
    steps.append(rb)
    if rb.ok and rb.applied:
        cur = replace_inst(cur, static_error_beta_poly=cur4.static_error_beta_poly)
    say("UND 5/5: flow angle offsets (Mallaun Sect. 2.2)")
    r5, cur5 = dlr.flow_angle_offsets(flight, cur)
    r5.method = "und"
    r5.name = "und_flow_angle_offsets"
    steps.append(r5)
    if r5.ok:
        cur = cur5
    return cur, steps
