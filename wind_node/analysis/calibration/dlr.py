"""The DLR in-flight calibration (Mallaun et al. 2015, Sects. 2.2 and 4), step by step.

In the paper's order, each step starting from the installation the previous steps produced:

1. :func:`static_source_error` - dps = sum c_i q_c^i from a pressure reference: the tower fly-by
   (ground pressure and DGPS height, Eq. 12, absolute) and hydrostatic references taken at the start
   of each stabilised sequence (relative: one unknown constant per sequence).
2. :func:`attack_gain` - upwash: alpha_ref (alpha that makes w = 0, i.e. Theta in stabilised level
   flight) against alpha_i over level test points at several speeds; linear fit (Fig. 5).
3. :func:`pressure_flow_angle_terms` - dps_beta (steady sideslip steps, Fig. 6) and dps_alpha (pitch
   oscillations) against the hydrostatic reference, second-order polynomials in beta_i, alpha_i.
4. :func:`sideslip_gain` - sidewash: beta_ref from Eq. 17 (mean wind of the nearby level flight)
   over >= 4 s of constant beta_i in the sideslip steps; linear fit (Fig. 7).
5. :func:`flow_angle_offsets` - eps_b from <w> = 0 on straight legs and eta_b from
   Cov(w, sin phi) = 0 in turns, iterated (Eqs. 7-10, Appendix A).

Every step returns a :class:`StepResult` (what it used, what it found, sigma, or why it refused).
Angles in the installation are degrees (indicated angles alpha_i, beta_i in degrees); pressures Pa.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from wind_node.analysis.calibration.common import (
    Blocks,
    StepResult,
    block_slices,
    cov2,
    index_range,
    replace_inst,
)
from wind_node.analysis.calibration.flight import Flight, attitude_trig, dw_d_offsets, valid
from wind_node.analysis.calibration.manoeuvres import STRAIGHT_LABELS
from wind_node.analysis.diagnosis.nuisance import W_PRIOR as MEAN_W_PRIOR
from wind_node.physics.constants import DEG, G0, R_DRY
from wind_node.physics.estimator import NAN_BITS
from wind_node.physics.static_error import polyval

if TYPE_CHECKING:
    from wind_node.analysis.calibration.common import Interval
    from wind_node.physics.installation import Installation

Q_SCALE = 1000.0  # Pa: q_c is scaled for a well-conditioned polynomial fit


# --- helpers -------------------------------------------------------------------------------------


def _blocks(
    flight: Flight, intervals: Iterable[Interval], seconds: float | None, trim_s: float = 0.0
) -> list[tuple[Interval, slice]]:
    """(interval, slice) pairs of `seconds`-long blocks inside the intervals (edges trimmed);
    seconds=None: one block per interval."""
    out = []
    nt = flight.n(trim_s) if trim_s > 0 else 0
    for iv in intervals:
        a, b = index_range(flight.t, iv)
        a, b = a + nt, b - nt
        nb = (b - a) if seconds is None else flight.n(seconds)
        if b - a < max(nb // 2, 2):
            continue
        for sl in block_slices(a, b, nb):
            out.append((iv, sl))
    return out


def _sequence_index(flight: Flight) -> dict[int, int]:
    """Map id(interval) -> sequence number."""
    m = {}
    for k, seq in enumerate(flight.sequences):
        for iv in seq:
            m[id(iv)] = k
    return m


def _reduced_pressure(
    flight: Flight, inst: Installation, air: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """p_si reduced hydrostatically to a fixed height h_ref per stabilised sequence (Eq. 12).

    Returns (y, h): y = p_si * exp(g (h - h_ref) / (R T_v)) = p(h_ref) + dps, so that within one
    sequence y - dps is constant; h the probe height (m).
    """
    h = flight.probe_height(inst)
    Tv = flight.virtual_temperature(air)
    y = np.full_like(flight.t, np.nan)
    p_si = np.asarray(flight.aligned["p_si"], dtype=float)
    for seq in flight.sequences:
        a = index_range(flight.t, seq[0])[0]
        b = index_range(flight.t, seq[-1])[1]
        b = max(b, max(index_range(flight.t, iv)[1] for iv in seq))
        sl = slice(a, b)
        first = [iv for iv in seq if iv.label in ("straight_level", "tower_flyby")]
        i0, i1 = index_range(flight.t, first[0] if first else seq[0])
        i1 = min(i1, i0 + flight.n(5.0))
        h_ref = np.nanmean(h[i0:i1])
        tv = np.nanmean(Tv[sl])
        y[sl] = p_si[sl] * np.exp(G0 * (h[sl] - h_ref) / (R_DRY * tv))
    return y, h


def _absolute_dps(flight: Flight, inst: Installation, air: dict[str, np.ndarray]) -> np.ndarray | None:
    """dps measured against the flight's absolute reference: p_si - p_ref at the probe (Pa), or
    None without one (the ground pressure of a tower fly-by, Eq. 12, or a reference series)."""
    ref = flight.reference
    if ref is None:
        return None
    h = flight.probe_height(inst)
    Tv = flight.virtual_temperature(air)
    return np.asarray(flight.aligned["p_si"], dtype=float) - ref.at_probe(flight.t, h, Tv)


def _lstsq(
    X: np.ndarray, y: np.ndarray, w: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Weighted least squares: (coefficients, covariance, residuals, residual sigma)."""
    if w is None:
        w = np.ones_like(y)
    sw = np.sqrt(w)
    A = X * sw[:, None]
    coef, *_ = np.linalg.lstsq(A, y * sw, rcond=None)
    res = y - X @ coef
    dof = max(len(y) - X.shape[1], 1)
    s2 = float(np.sum(w * res**2) / dof)
    try:
        cov = np.linalg.inv(A.T @ A) * s2
    except np.linalg.LinAlgError:
        cov = np.full((X.shape[1], X.shape[1]), np.nan)
    return coef, cov, res, math.sqrt(s2)


def _cross_validate(
    X: np.ndarray,
    y: np.ndarray,
    groups: npt.ArrayLike,
    fit_cols: Sequence[int] | None = None,
    k: int | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Leave-one-group-out prediction residuals of a linear model (Wilks 2006 cross-validation).

    Each fold solves the normal equations of the training rows (the full Gram matrix minus the
    group's part); a fold whose training rows do not determine every coefficient is skipped.
    """
    groups = np.asarray(groups)
    ug = np.unique(groups)
    if ug.size < 3:
        return np.array([])
    # scale the columns so that the Gram matrices are well conditioned
    scale = np.sqrt(np.einsum("ij,ij->j", X, X))
    scale[scale == 0] = 1.0
    Xs = X / scale
    G = Xs.T @ Xs
    b = Xs.T @ y
    out = []
    for g in ug:
        test = groups == g
        Xt = Xs[test]
        Gt = G - Xt.T @ Xt
        w, V = np.linalg.eigh(Gt)
        if w.min() <= w.max() * 1e-12:  # rank deficient without this group
            continue
        c = V @ ((V.T @ (b - Xt.T @ y[test])) / w)
        out.append(y[test] - Xt @ c)
    return np.concatenate(out) if out else np.array([])


# --- step 1: static source error -----------------------------------------------------------------


def static_source_error(
    flight: Flight,
    inst: Installation,
    *,
    max_degree: int = 3,
    block_s: float = 2.0,
    level_from: Installation | None = None,
) -> StepResult:
    """Fit static_error_poly from the pressure references; the degree chosen by cross-validation.

    Points: `block_s` means in straight-and-level legs, tower fly-bys and speed changes (beta_i ~ 0).
    Model: y = sum c_i q_c^i + [k_s per relative sequence]; the beta/alpha terms of the current
    installation are subtracted first. Absolute points (tower fly-by against the ground pressure,
    or a reference static pressure such as a trailing cone, see ``flight.reference``) fix the
    level; hydrostatic sequences only tell the differences between speeds.

    Without an absolute point the level is not observable: it is kept from the installation file
    at the anchor ``q_a`` (the median q_c of the points, inside the flown range) and only the
    shape relative to it is fitted, so no level is ever made by extrapolating the polynomial to
    q_c = 0. The degree (1..max_degree) is the smallest whose leave-one-leg-out prediction error
    is within one standard error of the best; the curve holds for the flown q_c range only
    (``found['valid_q_c_pa']``). Sigmas are clustered by leg (the turbulence and the slow
    pressure drift make the blocks of one leg correlated) and widened by Student's t for the
    number of legs. ``level_from``: the installation whose level is kept (default `inst`; a refit
    passes the start file's, so that the anchor's small move does not carry the first fit's level).
    """
    level_inst = inst if level_from is None else level_from
    res = StepResult("static_source_error", "dlr", "Static source error dps(q_c) (Mallaun Sect. 4.1)")
    res.before = {"static_error_poly": list(inst.static_error_poly)}
    ivs = flight.of(*STRAIGHT_LABELS)
    if not ivs:
        return res.refuse("no straight-and-level legs, tower fly-bys or speed changes found")
    cur = inst
    blocks = _blocks(flight, ivs, block_s)
    B = Blocks([sl for _, sl in blocks])
    seq_of = _sequence_index(flight)
    for _pass in range(2):
        air = flight.run(cur)
        good = valid(air)
        y_rel, _ = _reduced_pressure(flight, cur, air)
        y_abs = _absolute_dps(flight, cur, air)
        extra = polyval(cur.static_error_beta_poly, np.asarray(air["beta_i"])) + polyval(
            cur.static_error_alpha_poly, np.asarray(air["alpha_i"])
        )
        q_pitot = np.asarray(air["q_c"]) - np.asarray(air["dps"])
        rows = []  # (q_c, y, group, is_absolute, interval)
        if y_abs is not None:
            m_abs, m_qp, m_ex = (B.mean(x, good) for x in (y_abs - extra, q_pitot, extra))
        m_rel, m_q = B.mean(y_rel - extra, good), B.mean(air["q_c"], good)
        for k, (iv, _sl) in enumerate(blocks):
            if y_abs is not None and np.isfinite(m_abs[k]) and _absolute_here(flight, iv):
                dps = m_abs[k]
                rows.append((m_qp[k] + dps + m_ex[k], dps, -1, True, iv))
            elif id(iv) in seq_of:
                rows.append((m_q[k], m_rel[k], seq_of[id(iv)], False, iv))
        rows = [r for r in rows if np.isfinite(r[0]) and np.isfinite(r[1])]
        n_abs = sum(1 for r in rows if r[3])
        rel_groups = sorted({r[2] for r in rows if not r[3]})
        q_all = np.array([r[0] for r in rows]) if rows else np.array([])
        if q_all.size < 3:
            return res.refuse(f"only {q_all.size} usable test points (need >= 3)")
        span = q_all.max() - q_all.min()
        levels = _speed_levels(rows, max(0.04 * q_all.mean(), 20.0))
        # polynomial terms c1..cd are identifiable from absolute points or multi-speed sequences
        informative = n_abs + sum(
            1 for g in rel_groups if np.ptp([r[0] for r in rows if r[2] == g]) > 0.1 * span
        )
        if informative == 0:
            return res.refuse(
                f"test points cover {levels} speed level(s) and none is absolute: "
                "need an absolute reference or level legs at >= 2 speeds in one sequence"
            )
        if levels < 2:
            # an absolute reference at one speed gives dps there, not the curve's shape in q_c
            return res.refuse(
                f"test points cover 1 speed level ({n_abs} absolute points): the curve needs "
                "level test points at >= 2 speeds"
            )
        absolute = n_abs > 0
        yv = np.array([r[1] for r in rows])
        legs = np.array([flight.leg_id(r[4]) for r in rows])
        q_a = float(np.round(np.median(q_all), -1))
        designs = {}
        for d in range(1, int(min(max_degree, levels - 1)) + 1):
            designs[d] = _static_design(rows, rel_groups, d, absolute, q_a)
        cv = _cv_by_group({d: X for d, (X, _) in designs.items()}, yv, legs)
        degree = _choose_degree(cv) if cv else min(designs)
        X, names = designs[degree]
        coef, cov, resid, s = _lstsq(X, yv)
        cov, dof = _clustered_cov(X, resid, legs, cov)
        if absolute:
            # the reduction of the reference to the probe's height assumes the aircraft's
            # temperature: 1 K of error in the layer between them moves the level everywhere
            cov[0, 0] += _reduction_sigma(flight, cur, air, blocks, B, good, rows) ** 2
        jpoly = [j for j, nm in enumerate(names) if nm.startswith("c")]
        c = [0.0] * 4
        for j in jpoly:
            i = int(names[j][1:])
            c[i] = float(coef[j]) / Q_SCALE**i
        if not absolute:
            # the level at q_a stays the installation file's; the fit gives the shape around it
            level = float(polyval(level_inst.static_error_poly, q_a))
            c[0] = level - float(polyval([0.0] + c[1:], q_a))
        cur = replace_inst(cur, static_error_poly=tuple(c))
    # sigma of the fitted curve over the speed range flown (relative to q_a without a reference)
    qgrid = np.linspace(q_all.min(), q_all.max(), 25)
    cpp = cov[np.ix_(jpoly, jpoly)]
    G = _poly_rows(qgrid, [names[j] for j in jpoly], None if absolute else q_a)
    curve_sigma = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", G, cpp, G), 0.0))
    sig = [float("nan")] * 4
    for k, j in enumerate(jpoly):
        i = int(names[j][1:])
        sig[i] = float(math.sqrt(max(cpp[k, k], 0.0))) / Q_SCALE**i
    res.ok = True
    res.applied = True
    res.found = {"static_error_poly": c, "dps_at_anchor_pa": float(polyval(c, q_a))}
    res.info = {
        "degree": degree,
        "valid_q_c_pa": [float(q_all.min()), float(q_all.max())],
        "level_determined": bool(absolute),
        "anchor_q_c_pa": q_a,
    }
    g_a = _poly_rows(np.array([q_a]), [names[j] for j in jpoly], None if absolute else q_a)[0]
    res.sigma = {
        "static_error_poly": sig,
        "point_residual_pa": s,
        "curve_max_pa": float(np.nanmax(curve_sigma)),
        # without a reference the level is not known at all: no sigma can be given
        "dps_at_anchor_pa": float(math.sqrt(max(float(g_a @ cpp @ g_a), 0.0))) if absolute else float("nan"),
        "cross_validation_pa": {int(d): float(v[0]) for d, v in cv.items()},
        "dof": dof,
    }
    res.points = {
        "q_c": q_all,
        "q_grid": qgrid,
        "curve_sigma": curve_sigma,
        "absolute": np.array([r[3] for r in rows]),
        "cov_poly": cpp,
        "poly_names": [names[j] for j in jpoly],
        "c0_held": not absolute,
    }
    res.n_points = len(rows)
    res.intervals = sorted({id(r[4]): r[4] for r in rows}.values(), key=lambda iv: iv.t_start)
    res.n_samples = int(
        sum(index_range(flight.t, iv)[1] - index_range(flight.t, iv)[0] for iv in res.intervals)
    )
    src = flight.reference.describe() if absolute and flight.reference is not None else ""
    res.notes.append(
        f"polynomial degree {degree} (leave-one-leg-out cross-validation of degrees "
        f"{', '.join(str(d) for d in sorted(designs))}) over q_c {q_all.min():.0f}..{q_all.max():.0f} Pa "
        f"({levels} speed levels); {n_abs} absolute points{' (' + src + ')' if src else ''}, "
        f"{len(rel_groups)} hydrostatic sequences"
    )
    res.notes.append(
        f"valid for q_c {q_all.min():.0f}..{q_all.max():.0f} Pa only (the flown range): "
        "outside it the polynomial is an extrapolation"
    )
    if not absolute:
        ground = flight.reference is not None and getattr(flight.reference, "kind", "ground") == "ground"
        # why: in short (the terminal and the fitted file's header, Outcome.validity_lines), and
        # for the step's note
        res.info["level_missing"], why = (
            (
                "a ground pressure was given, but no tower fly-by was found",
                "a ground pressure was given, but no tower fly-by (a straight-and-level leg near "
                "its height) was found",
            )
            if ground
            else (
                "no pressure reference",
                "no absolute pressure reference (tower fly-by with ground pressure, or a reference "
                "static pressure)",
            )
        )
        res.notes.append(
            f"ABSOLUTE LEVEL NOT DETERMINED: {why}; the level dps = "
            f"{res.found['dps_at_anchor_pa']:.1f} Pa at q_c = {q_a:.0f} Pa is kept from the "
            f"installation file and only the shape relative to it is fitted "
            f"(+-{res.sigma['curve_max_pa']:.1f} Pa over the range, relative to that level)"
        )
    # every point on the fitted curve's level: the curve plus the point's residual
    fitted = polyval(c, q_all)
    res.points.update(dps=fitted + resid, fit=fitted, residual=resid)
    return res


def _reduction_sigma(
    flight: Flight,
    inst: Installation,
    air: dict[str, np.ndarray],
    blocks: list[tuple[Interval, slice]],
    B: Blocks,
    good: np.ndarray,
    rows: list,
    sigma_T: float = 1.0,
) -> float:
    """Level sigma (Pa) from the hydrostatic reduction of the absolute reference to the probe:
    dp = p g |dz| sigma_T / (R T^2), dz the mean height between reference and probe."""
    ref = flight.reference
    abs_blocks = [k for k, (iv, _) in enumerate(blocks) if _absolute_here(flight, iv)]
    if not abs_blocks:
        return 0.0
    h = B.mean(flight.probe_height(inst), good)[abs_blocks]
    T = B.mean(flight.virtual_temperature(air), good)[abs_blocks]
    p = B.mean(flight.aligned["p_si"], good)[abs_blocks]
    dz = np.abs(h - ref.h0) if getattr(ref, "kind", "ground") == "ground" else abs(ref.dz_m) + 0 * h
    v = p * G0 * dz * sigma_T / (R_DRY * T**2)
    return float(np.nanmean(v)) if np.isfinite(v).any() else 0.0


def _absolute_here(flight: Flight, iv: Interval) -> bool:
    """Whether a block of this interval gets an absolute point from the flight's reference."""
    ref = flight.reference
    if ref is None:
        return False
    return iv.label == "tower_flyby" if getattr(ref, "kind", "ground") == "ground" else True


def _poly_rows(q: np.ndarray, names: Sequence[str], q_anchor: float | None) -> np.ndarray:
    """Design rows of the polynomial terms `names` (c0, c1, ...) at q (Pa, scaled by Q_SCALE);
    with q_anchor: each term minus its value at the anchor (the shape relative to it)."""
    cols = []
    for nm in names:
        i = int(nm[1:])
        v = np.ones_like(q) if i == 0 else (q / Q_SCALE) ** i
        if q_anchor is not None:
            v = v - (1.0 if i == 0 else (q_anchor / Q_SCALE) ** i)
        cols.append(v)
    return np.column_stack(cols)


def _static_design(
    rows: Sequence[tuple], rel_groups: Iterable[int], degree: int, absolute: bool, q_a: float
) -> tuple[np.ndarray, list[str]]:
    """(X, names) of the static-error model of one degree: [c0 for absolute points] + c1..cd +
    one constant per relative sequence. Without absolute points the powers are taken relative to
    q_a (the same fit, better conditioned, and the constant then is the level at q_a)."""
    q = np.array([r[0] for r in rows])
    names = [f"c{i}" for i in range(1, degree + 1)]
    cols = [_poly_rows(q, names, None if absolute else q_a)[:, k] for k in range(degree)]
    if absolute:
        cols.insert(0, np.array([1.0 if r[3] else 0.0 for r in rows]))
        names.insert(0, "c0")
    for g in rel_groups:
        cols.append(np.array([1.0 if (not r[3] and r[2] == g) else 0.0 for r in rows]))
        names.append(f"k{g}")
    return np.column_stack(cols), names


def _cv_by_group(
    designs: dict[int, np.ndarray], y: np.ndarray, groups: np.ndarray
) -> dict[int, tuple[float, float]]:
    """Leave-one-group-out prediction error of several designs on the same folds.

    Returns {key: (rms, standard error of the rms)} over the folds every design can be fitted
    without (a fold that leaves a coefficient undetermined in any design is skipped for all).
    """
    ug = np.unique(groups)
    if ug.size < 3:
        return {}
    per = {k: {} for k in designs}
    for k, X in designs.items():
        scale = np.sqrt(np.einsum("ij,ij->j", X, X))
        scale[scale == 0] = 1.0
        Xs = X / scale
        G = Xs.T @ Xs
        b = Xs.T @ y
        for g in ug:
            test = groups == g
            Xt = Xs[test]
            Gt = G - Xt.T @ Xt
            w, V = np.linalg.eigh(Gt)
            if w.min() <= w.max() * 1e-10:
                continue
            c = V @ ((V.T @ (b - Xt.T @ y[test])) / w)
            e = y[test] - Xt @ c
            per[k][int(g)] = (float(np.sum(e**2)), int(e.size))
    common = set.intersection(*(set(v) for v in per.values()))
    if len(common) < 3:
        return {}
    out = {}
    for k, v in per.items():
        sse = np.array([v[g][0] for g in sorted(common)])
        n = np.array([v[g][1] for g in sorted(common)])
        mse = sse.sum() / n.sum()
        fold = sse / n
        se_mse = float(np.std(fold, ddof=1) / math.sqrt(fold.size))
        rms = math.sqrt(mse)
        out[k] = (rms, se_mse / (2.0 * rms) if rms > 0 else 0.0)
    return out


def _choose_degree(cv: dict[int, tuple[float, float]]) -> int:
    """The smallest degree whose CV rms is within one standard error of the best (Wilks 2006)."""
    best = min(cv, key=lambda d: cv[d][0])
    lim = cv[best][0] + cv[best][1]
    return min(d for d in cv if cv[d][0] <= lim)


def t_widen(dof: float, level: float = 0.95) -> float:
    """Factor t_level(dof) / z_level: a sigma estimated from `dof` degrees of freedom (may be
    fractional), widened so that +-2 sigma keeps its coverage with few independent pieces."""
    # scipy.stats' t.ppf and norm.ppf are these two (the same numbers); importing scipy.stats
    # costs ~1-2.5 s of CPU, scipy.special comes with scipy.optimize
    from scipy import special

    dof = max(float(dof), 1.0)
    return float(special.stdtrit(dof, 0.5 + level / 2)) / float(special.ndtri(0.5 + level / 2))


def cluster_dof(Ai: np.ndarray, W: np.ndarray, groups: npt.ArrayLike) -> np.ndarray:
    """Effective degrees of freedom of each coefficient's cluster-robust variance (Satterthwaite;
    the design-based form of Bell & McCaffrey 2002, Imbens & Kolesar 2016).

    A linear fit b = Ai W^T y (least squares: W = X, Ai = (X^T X)^-1; instrumental variables:
    W = Z, Ai = (Z^T X)^-1). Cluster g adds d_g = Ai W_g^T r_g to b; with independent residuals
    of one variance its part of Var(b_j) is a_gj = (Ai W_g^T W_g Ai^T)_jj, and the variance
    estimated from the clusters' d_g has (sum_g a_gj)^2 / sum_g a_gj^2 degrees of freedom: G - 1
    only when every cluster weighs alike. A gain is decided by the few legs at the extreme
    speeds (the scenario's upwash gain: ~8 of 25 legs), and its jackknife sigma scatters from
    flight to flight as from ~8 pieces, not 24: t-widened for 24 it covered the truth in 18 of 20
    flights. Returns an array (one per coefficient), at most G - 1.
    """
    groups = np.asarray(groups)
    ug = np.unique(groups)
    a = np.zeros((ug.size, Ai.shape[0]))
    for k, g in enumerate(ug):
        Wg = W[groups == g]
        M = Ai @ (Wg.T @ Wg) @ Ai.T
        a[k] = np.diag(M)
    tot = a.sum(axis=0)
    sq = np.sum(a * a, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        nu = np.where(sq > 0, tot * tot / sq, 1.0)
    return np.clip(nu, 1.0, max(ug.size - 1, 1))


def _clustered_cov(
    X: np.ndarray, resid: np.ndarray, groups: npt.ArrayLike, cov_ols: np.ndarray, level: float = 0.95
) -> tuple[np.ndarray, float]:
    """Covariance of least-squares coefficients with the residuals correlated within groups.

    The leave-one-group-out jackknife (the CR3 cluster-robust covariance), grouped by leg: it
    carries any correlation of the residuals inside a leg (turbulence over many seconds, pressure
    drift), which the OLS covariance of independent points does not, and, unlike the plain
    sandwich (CR1), does not shrink when a few legs decide a coefficient (the extreme speeds).
    A fold whose removal leaves a coefficient undetermined is skipped; with fewer than 3 usable
    folds the CR1 sandwich is used. Scaled per coefficient by t_{level}(nu) / z_{level}, nu its
    effective degrees of freedom (:func:`cluster_dof`, <= G - 1), so that +-2 sigma keeps its
    coverage with few legs, and never below the OLS covariance.
    Returns (covariance, the smallest nu).
    """
    groups = np.asarray(groups)
    ug = np.unique(groups)
    n, p = X.shape
    A = X.T @ X
    try:
        Ai = np.linalg.pinv(A)
    except np.linalg.LinAlgError:
        return cov_ols, 0
    full_rank = np.linalg.matrix_rank(A)
    meat = np.zeros((p, p))
    g_eff = 0
    for g in ug:
        m = groups == g
        sgv = X[m].T @ resid[m]
        if np.any(np.abs(resid[m]) > 1e-9 * (np.abs(resid).max() + 1e-300)):
            g_eff += 1
        meat += np.outer(sgv, sgv)
    G = max(g_eff, 2)
    c = G / (G - 1.0) * (n - 1.0) / max(n - p, 1.0)
    cov = c * Ai @ meat @ Ai
    # jackknife: the fit without group g is coef - A_g^-1 X_g^T r_g (normal equations, linear);
    # a column that only group g has (its sequence constant) does not move (pinv) and keeps the
    # sandwich's variance
    reps, vanish = [], np.zeros(p, dtype=bool)
    for g in ug:
        m = groups == g
        Xg = X[m]
        Ag = A - Xg.T @ Xg
        gone = np.all(X[~m] == 0.0, axis=0)
        if np.linalg.matrix_rank(Ag) < full_rank - int(gone.sum()):
            continue
        vanish |= gone
        reps.append(-(np.linalg.pinv(Ag) @ (Xg.T @ resid[m])))
    if len(reps) >= 3:
        R = np.array(reps)
        R = R - R.mean(axis=0)
        cov_j = (len(reps) - 1.0) / len(reps) * (R.T @ R)
        keep = ~vanish
        cov = np.where(np.outer(keep, keep), cov_j, cov)
    # never claim more than the independent-points estimate
    cov = _floored(cov, cov_ols)
    # then widened per coefficient by Student's t of its effective degrees of freedom (<= G - 1):
    # both estimates rest on the same few legs that decide the coefficient
    nu = np.minimum(cluster_dof(Ai, X, groups), G - 1)
    t = np.array([t_widen(v, level) for v in nu])
    cov = cov * np.outer(t, t)
    # reported: the smallest of the coefficients that more than one group determines (a
    # sequence's own constant has nu = 1 and is a nuisance)
    spread = np.array([np.unique(groups[X[:, j] != 0.0]).size > 1 for j in range(p)])
    dof = float(np.min(nu[spread])) if spread.any() else float(np.min(nu))
    return cov, dof


def _floored(cov: np.ndarray, cov0: np.ndarray) -> np.ndarray:
    """cov scaled per coefficient so that no sigma is below cov0's (correlations kept)."""
    d = np.sqrt(np.maximum(np.diag(cov), 0.0))
    d0 = np.sqrt(np.maximum(np.diag(cov0), 0.0))
    f = np.where(d > 0, np.maximum(d0 / np.where(d > 0, d, 1.0), 1.0), 1.0)
    return cov * np.outer(f, f)


def _iv_lstsq(
    X: np.ndarray, Z: np.ndarray, y: np.ndarray, groups: npt.ArrayLike, level: float = 0.95
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Instrumental-variables fit y = X b (instruments Z, as many as X's columns).

    b = (Z^T X)^-1 Z^T y. Its covariance: the leave-one-group-out jackknife (groups = legs: it
    carries the correlation inside a leg), t-widened per coefficient for its effective degrees
    of freedom (:func:`cluster_dof`), and never below
    the classic s^2 (Z^T X)^-1 Z^T Z (X^T Z)^-1. Returns (b, cov, residuals, s, dof).
    """
    groups = np.asarray(groups)
    ZX = Z.T @ X
    b = np.linalg.solve(ZX, Z.T @ y)
    r = y - X @ b
    n, p = X.shape
    s2 = float(r @ r / max(n - p, 1))
    ZXi = np.linalg.inv(ZX)
    cov0 = s2 * ZXi @ (Z.T @ Z) @ ZXi.T
    ug = np.unique(groups)
    reps = []
    for g in ug:
        m = groups != g
        A = Z[m].T @ X[m]
        if np.linalg.matrix_rank(A) < p:
            continue
        reps.append(np.linalg.solve(A, Z[m].T @ y[m]))
    cov = cov0
    dof = float(max(len(reps) - 1, 1))
    if len(reps) >= 3:
        R = np.array(reps) - np.mean(reps, axis=0)
        cov = _floored((len(reps) - 1.0) / len(reps) * (R.T @ R), cov0)
        # per coefficient: Student's t of its effective degrees of freedom (cluster_dof)
        nu = np.minimum(cluster_dof(ZXi, Z, groups), len(reps) - 1)
        cov = cov * np.outer(*[np.array([t_widen(v, level) for v in nu])] * 2)
        dof = float(np.min(nu))
    return b, cov, r, math.sqrt(s2), dof


def _leg_id(flight: Flight, iv: Interval) -> int:
    return flight.leg_id(iv)


def _speed_levels(rows: Sequence[tuple], tol: float) -> int:
    """Distinct q_c levels (Pa, ``tol`` apart) of the static step's test points ``rows`` ((q_c, y,
    group, absolute, interval)), counted on the level legs' points: the points of the speed
    changes between them would chain the levels into one (every gap under ``tol``) however wide
    the flown range (a strong-turbulence flight over 1500..4300 Pa was refused as one level).
    All points when there are no level legs."""
    q = [r[0] for r in rows if r[4].label != "speed_change"] or [r[0] for r in rows]
    return _distinct_levels(q, tol)


def _distinct_levels(x: npt.ArrayLike, tol: float) -> int:
    xs = np.sort(np.asarray(x))
    if xs.size == 0:
        return 0
    return int(1 + np.count_nonzero(np.diff(xs) > tol))


# --- step 2: attack angle gain (upwash) ----------------------------------------------------------


def _gain_offset_found(
    res: StepResult, angle: str, coef: np.ndarray, cov: np.ndarray, s: float, dof: float
) -> None:
    """Record a fit ``angle_ref = gain * angle_i + offset`` (deg) in ``res``: found, applied, the
    standard errors (from ``cov``'s diagonal), the point residual ``s`` (deg) and ``dof``."""
    res.ok = True
    res.applied = True
    res.found = {f"{angle}_gain": float(coef[0]), f"{angle}_offset_deg": float(coef[1])}
    res.sigma = {
        f"{angle}_gain": float(math.sqrt(cov[0, 0])),
        f"{angle}_offset_deg": float(math.sqrt(cov[1, 1])),
        "point_residual_deg": s,
        "dof": dof,
    }


def attack_gain(flight: Flight, inst: Installation, *, block_s: float = 10.0) -> StepResult:
    """Fit alpha = gain * alpha_i + offset from alpha_ref = Theta (w = 0) in stabilised level flight."""
    res = StepResult("attack_gain", "dlr", "Attack angle: upwash gain (Mallaun Sect. 4.2.1)")
    res.before = {"alpha_gain": inst.alpha_gain, "alpha_offset_deg": inst.alpha_offset_deg}
    ivs = flight.of("straight_level", "tower_flyby")
    if not ivs:
        return res.refuse("no stabilised straight-and-level legs found")
    air = flight.run(inst)
    good = valid(air)
    dwe, _ = dw_d_offsets(air, flight.aligned)
    # the angle of attack that would make the vertical wind vanish (one Newton step, exact to 1e-6)
    a_ref = (np.asarray(air["alpha"]) - np.asarray(air["w"]) / dwe) / DEG
    pts = []
    blocks = _blocks(flight, ivs, block_s)
    B = Blocks([sl for _, sl in blocks])
    m_ai, m_ar = B.mean(air["alpha_i"], good), B.mean(a_ref, good)
    m_dwe = B.mean(dwe, good)  # dw/d(alpha) per block, m/s per rad
    # the instrument: the angle of attack of the aircraft's motion, pitch minus the air-relative
    # flight-path angle (INS only, no gust in it)
    with np.errstate(invalid="ignore"):
        gam = np.arcsin(np.clip(-np.asarray(flight.aligned["v_d"]) / np.asarray(air["tas"]), -1.0, 1.0))
    m_z = B.mean((np.asarray(flight.aligned["pitch"]) - gam) / DEG, good)
    for k, (iv, _sl) in enumerate(blocks):
        ai, ar, z, de = m_ai[k], m_ar[k], m_z[k], m_dwe[k]
        if np.isfinite(ai) and np.isfinite(ar) and np.isfinite(z) and np.isfinite(de) and de != 0.0:
            pts.append((float(ai), float(ar), flight.leg_id(iv), iv, float(z), float(de)))
    if len(pts) < 4:
        return res.refuse(f"only {len(pts)} level test points (need >= 4)")
    ai = np.array([p[0] for p in pts])
    ar = np.array([p[1] for p in pts])
    if np.ptp(ai) < 1.5:
        return res.refuse(
            f"level legs span only {np.ptp(ai):.2f} deg of alpha_i (need >= 1.5 deg: "
            "fly level legs over the speed range)"
        )
    X = np.column_stack([ai, np.ones_like(ai)])
    legs = np.array([p[2] for p in pts])
    # alpha_ref (w = 0) holds no gust, alpha_i does (a block's mean vertical gust / TAS): least
    # squares of alpha_ref on alpha_i would be attenuated (errors in the regressor; 5 % low at
    # sigma_w 0.5 m/s, L 500 m); instrumental variables with the motion's angle are not
    Z = np.column_stack([np.array([p[4] for p in pts]), np.ones_like(ai)])
    coef, cov, resid, s, dof = _iv_lstsq(X, Z, ar, legs)
    cv = _cross_validate(X, ar, legs)
    _gain_offset_found(res, "alpha", coef, cov, s, dof)
    # alpha_ref assumes w = 0: a mean vertical wind W moves each point by W / (dw/d alpha); the
    # flight cannot tell it (it is the same for every point), so its prior is in the sigmas
    dg, do = np.linalg.solve(Z.T @ X, Z.T @ (1.0 / np.array([p[5] for p in pts]) / DEG))
    widen_for_mean_w(res, {"alpha_gain": dg, "alpha_offset_deg": do})
    res.sigma["cross_validation_deg"] = float(np.sqrt(np.mean(cv**2))) if cv.size else float("nan")
    res.n_points = len(pts)
    res.intervals = sorted({id(p[3]): p[3] for p in pts}.values(), key=lambda iv: iv.t_start)
    res.notes.append(
        f"alpha_i {ai.min():.2f}..{ai.max():.2f} deg; the offset is refined by the " "eps_b step (Sect. 2.2)"
    )
    res.points = {"alpha_i": ai, "alpha_ref": ar, "residual": resid}
    return res


# --- step 3: flow-angle terms of the static pressure --------------------------------------------


def pressure_flow_angle_terms(
    flight: Flight, inst: Installation, *, significance: float = 3.0, kinds: Sequence[str] = ("beta", "alpha")
) -> tuple[StepResult, StepResult, Installation]:
    """dps_beta from the sideslip steps and dps_alpha from the pitch oscillations (Sect. 4.2.2).

    y = p_si reduced to the sequence's reference height - c-polynomial(q_c) = b1 beta_i + b2 beta_i^2
    (+ a1 alpha_i + a2 alpha_i^2) + k_s; b0 = a0 = 0 (they are not separable from c0). The alpha
    terms are applied only when significant (t > `significance`); Mallaun found them negligible.
    """
    rb = StepResult(
        "static_pressure_sideslip",
        "dlr",
        "Static pressure vs sideslip dps_beta (Mallaun Sect. 4.2.2, Fig. 6)",
    )
    ra = StepResult(
        "static_pressure_attack", "dlr", "Static pressure vs attack angle dps_alpha (Mallaun Sect. 4.2.2)"
    )
    rb.before = {"static_error_beta_poly": list(inst.static_error_beta_poly)}
    ra.before = {"static_error_alpha_poly": list(inst.static_error_alpha_poly)}
    steps = flight.of("sideslip_step")
    posc = flight.of("pitch_oscillation")
    cur = inst
    seq_of = _sequence_index(flight)
    for kind, ivs, r, col, key in (
        ("beta", steps, rb, "beta_i", "static_error_beta_poly"),
        ("alpha", posc, ra, "alpha_i", "static_error_alpha_poly"),
    ):
        if kind not in kinds:
            r.refuse("not asked for")
            continue
        if not ivs:
            r.refuse(f"no {'steady sideslip steps' if kind == 'beta' else 'pitch oscillations'} found")
            continue
        prev = None
        # q_c carries the term being fitted (q_c = q_pitot + dps): the fixed point converges by
        # a factor ~c1 (0.1) a pass; 2 passes left ~1 Pa at 7 deg of a start without the term
        for _pass in range(5):
            air = flight.run(cur)
            good = valid(air)
            y_rel, _ = _reduced_pressure(flight, cur, air)
            other = "static_error_alpha_poly" if kind == "beta" else "static_error_beta_poly"
            ocol = "alpha_i" if kind == "beta" else "beta_i"
            y = (
                y_rel
                - polyval(cur.static_error_poly, np.asarray(air["q_c"]))
                - polyval(getattr(cur, other), np.asarray(air[ocol]))
            )
            x = np.asarray(air[col])
            pts = []
            # steps: one point per step (>= 4 s means); pitch oscillation: 0.5-s means
            blocks = [
                (iv, sl)
                for iv, sl in (
                    _blocks(flight, ivs, None, trim_s=0.5) if kind == "beta" else _blocks(flight, ivs, 0.5)
                )
                if id(iv) in seq_of
            ]
            seqs = {seq_of[id(iv)] for iv, _ in blocks}
            # level flight of the same sequences anchors x ~ 0
            blocks += [
                (iv, sl)
                for iv, sl in _blocks(flight, flight.of("straight_level"), 5.0)
                if seq_of.get(id(iv)) in seqs
            ]
            B = Blocks([sl for _, sl in blocks])
            mx, my = B.mean(x, good), B.mean(y, good)
            pts = [(float(mx[k]), float(my[k]), seq_of[id(iv)], iv) for k, (iv, _) in enumerate(blocks)]
            pts = [p for p in pts if np.isfinite(p[0]) and np.isfinite(p[1])]
            if len(pts) < 4:
                r.refuse(f"only {len(pts)} usable points")
                break
            xv = np.array([p[0] for p in pts])
            yv = np.array([p[1] for p in pts])
            g = np.array([p[2] for p in pts])
            if kind == "beta" and (xv.max() < 2.0 or xv.min() > -2.0):
                r.refuse(
                    f"sideslip steps cover beta_i {xv.min():.1f}..{xv.max():.1f} deg: need steps to "
                    "both sides (|beta_i| >= 2 deg)"
                )
                break
            # for alpha: the mean alpha_i of each sequence is absorbed by k_s, so centre the regressor
            ug = sorted(set(g))
            X = np.column_stack([xv, xv**2] + [(g == s).astype(float) for s in ug])
            coef, cov, resid, s = _lstsq(X, yv)
            # clustered by interval (a sideslip step, a level leg): the sequences' shared constant
            # is fitted, and with 2-4 sequences a covariance clustered by them would be erratic
            cov, _dof = _clustered_cov(X, resid, np.array([flight.leg_id(p[3]) for p in pts]), cov)
            b = (0.0, float(coef[0]), float(coef[1]))
            sig = (0.0, float(math.sqrt(cov[0, 0])), float(math.sqrt(cov[1, 1])))
            r.ok = True
            r.found = {key: list(b)}
            r.sigma = {key: list(sig), "point_residual_pa": s}
            r.n_points = len(pts)
            r.intervals = sorted(
                {id(p[3]): p[3] for p in pts if p[3].label != "straight_level"}.values(),
                key=lambda iv: iv.t_start,
            )
            shift = X[:, 2:] @ coef[2:]
            r.points = {
                "x": xv,
                "dps": yv - shift,
                "fit": polyval(b, xv),
                "residual": resid,
                "cov_b12": cov[:2, :2],
                "is_level": np.array([p[3].label == "straight_level" for p in pts]),
            }
            tstat = max(abs(coef[0]) / max(sig[1], 1e-12), abs(coef[1]) / max(sig[2], 1e-12))
            span = max(abs(xv.min()), abs(xv.max()))
            effect = max(abs(polyval(b, span)), abs(polyval(b, -span)))
            if kind == "alpha" and tstat < significance:
                r.applied = False
                r.notes.append(
                    f"not significant (t = {tstat:.1f} < {significance}; largest effect "
                    f"{effect:.1f} Pa): not applied, as in Mallaun Sect. 4.2.2"
                )
                break
            r.applied = True
            r.notes[:] = [
                f"{col} {xv.min():.1f}..{xv.max():.1f} deg; effect up to {effect:.1f} Pa; t = {tstat:.1f}"
            ]
            cur = replace_inst(cur, **{key: b})
            ends = np.array([polyval(b, -span), polyval(b, span)])
            if prev is not None and np.max(np.abs(ends - prev)) < 0.05:
                break
            prev = ends
    return rb, ra, cur


# --- step 4: sideslip gain (sidewash) ------------------------------------------------------------


def reference_wind(
    flight: Flight,
    air: dict[str, np.ndarray],
    t_centre: float,
    half_window_s: float = 150.0,
    heading: float | None = None,
    tol_deg: float = 30.0,
) -> tuple[float, float, float, int]:
    """Mean wind (NED, m/s) of the straight-and-level flight within +-half_window_s (5-min mean),
    on the same heading (within tol_deg) when `heading` (rad) is given, so that a heading-dependent
    error of the not yet calibrated wind cancels. Returns (n, e, d, number of samples)."""
    # the window is contiguous in time: work on its slice only
    a = int(np.searchsorted(flight.t, t_centre - half_window_s, side="left"))
    b = int(np.searchsorted(flight.t, t_centre + half_window_s, side="right"))
    sl = slice(a, b)
    good = (np.asarray(air["flags"])[sl] & NAN_BITS) == 0
    lev = flight.mask("straight_level", "tower_flyby")[sl] & good
    near = np.ones(b - a, dtype=bool)
    if heading is not None:
        dh = np.abs(np.angle(np.exp(1j * (np.asarray(flight.aligned["heading"])[sl] - heading))))
        near &= dh < math.radians(tol_deg)
    m = lev & near
    if m.sum() < flight.n(10.0):
        m = near & good & ~flight.mask("turn_left", "turn_right", "sideslip_step", "yaw_oscillation")[sl]
    if m.sum() < flight.n(10.0):
        m = near & good
    n, e = np.asarray(air["v"])[sl][m], np.asarray(air["u"])[sl][m]
    d = -np.asarray(air["w"])[sl][m]
    return float(np.mean(n)), float(np.mean(e)), float(np.mean(d)), int(m.sum())


def sideslip_gain(flight: Flight, inst: Installation) -> StepResult:
    """Fit beta = gain * beta_i + offset from beta_ref (Eq. 17) in steady sideslip steps."""
    res = StepResult("sideslip_gain", "dlr", "Sideslip: sidewash gain (Mallaun Sect. 4.2.3, Eq. 17)")
    res.before = {"beta_gain": inst.beta_gain, "beta_offset_deg": inst.beta_offset_deg}
    steps = [iv for iv in flight.of("sideslip_step") if iv.duration >= 4.0]
    if len(steps) < 3:
        return res.refuse(f"{len(steps)} steady sideslip steps of >= 4 s found (need >= 3)")
    air = flight.run(inst)
    good = valid(air)
    hdg = np.asarray(flight.aligned["heading"])

    def head(a: int, b: int) -> float:
        return float(np.angle(np.mean(np.exp(1j * hdg[a:b]))))

    pts = []
    for iv in steps:
        a, b = index_range(flight.t, iv)
        nt = flight.n(0.5)
        sl = slice(a + nt, b - nt)
        if sl.stop - sl.start < flight.n(3.0):
            continue
        wn, we, wd, _ = reference_wind(flight, air, 0.5 * (iv.t_start + iv.t_end), heading=head(a, b))
        ux, uy, _uz = _body_air_slice(flight, air, sl, (wn, we, wd))
        g = good[sl]
        bref = math.degrees(math.atan2(float(np.mean(uy[g])), float(np.mean(ux[g]))))
        pts.append((float(np.mean(np.asarray(air["beta_i"])[sl][g])), bref, iv))
    # level legs near the steps anchor beta ~ 0
    for iv in flight.of("straight_level"):
        if not any(abs(iv.t_start - s.t_end) < 300 or abs(s.t_start - iv.t_end) < 300 for s in steps):
            continue
        a, b = index_range(flight.t, iv)
        sl = slice(a, b)
        wn, we, wd, _ = reference_wind(flight, air, 0.5 * (iv.t_start + iv.t_end), heading=head(a, b))
        ux, uy, _ = _body_air_slice(flight, air, sl, (wn, we, wd))
        g = good[sl]
        pts.append(
            (
                float(np.mean(np.asarray(air["beta_i"])[sl][g])),
                math.degrees(math.atan2(float(np.mean(uy[g])), float(np.mean(ux[g])))),
                iv,
            )
        )
    bi = np.array([p[0] for p in pts])
    br = np.array([p[1] for p in pts])
    if np.ptp(bi) < 4.0:
        return res.refuse(f"sideslip steps span only {np.ptp(bi):.1f} deg of beta_i (need >= 4 deg)")
    X = np.column_stack([bi, np.ones_like(bi)])
    coef, cov, resid, s = _lstsq(X, br)
    # the points of one sequence share the reference wind of its level flight: clustered by it
    seq_of = _sequence_index(flight)
    clusters = np.array([seq_of.get(id(p[2]), 10000 + flight.leg_id(p[2])) for p in pts])
    cov, dof = _clustered_cov(X, resid, clusters, cov)
    _gain_offset_found(res, "beta", coef, cov, s, dof)
    # the reference wind is the level flight's, computed with the offset being fitted: the fit
    # returns that offset (the start value, +-0.06 deg: an audit found it 1.5 deg from the truth
    # with sigma 0.1); only the gain is this step's, the offset the eta_b step's (turns)
    res.info["fit_intercept_deg"] = res.found.pop("beta_offset_deg")  # the plotted line's, no finding
    res.sigma.pop("beta_offset_deg")
    res.n_points = len(pts)
    res.intervals = steps
    res.notes.append(
        f"beta_i {bi.min():.1f}..{bi.max():.1f} deg; reference wind: mean of the level "
        "flight within +-150 s on the same heading; the offset is not determined here (the "
        "reference wind is computed with it) but by the eta_b step (turns, Sect. 2.2)"
    )
    res.points = {
        "beta_i": bi,
        "beta_ref": br,
        "residual": resid,
        "is_level": np.array([p[2].label == "straight_level" for p in pts]),
    }
    return res


def _body_air_slice(
    flight: Flight, air: dict[str, np.ndarray], sl: slice, wind_ref: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = flight.aligned
    from wind_node.physics.frames import ned_to_body

    dn = np.asarray(air["v"])[sl] - wind_ref[0]
    de = np.asarray(air["u"])[sl] - wind_ref[1]
    dd = -np.asarray(air["w"])[sl] - wind_ref[2]
    x, y, z = ned_to_body(dn, de, dd, a["roll"][sl], a["pitch"][sl], a["heading"][sl])
    return np.asarray(air["ua_x"])[sl] + x, np.asarray(air["ua_y"])[sl] + y, np.asarray(air["ua_z"])[sl] + z


# --- step 5: flow angle offsets eps_b, eta_b ------------------------------------------------------


def flow_angle_offsets(
    flight: Flight,
    inst: Installation,
    *,
    iterations: int = 4,
    turn_roll_deg: float = 10.0,
    tol_deg: float = 1e-4,
) -> tuple[StepResult, Installation]:
    """eps_b from <w> = 0 on straight legs, eta_b from Cov(w, sin phi) = 0 in turns (Eqs. 7-10)."""
    res = StepResult(
        "flow_angle_offsets", "dlr", "Flow angle offsets eps_b, eta_b (Mallaun Sect. 2.2, Eqs. 7-10)"
    )
    res.before = {"alpha_offset_deg": inst.alpha_offset_deg, "beta_offset_deg": inst.beta_offset_deg}
    straight = flight.mask(*STRAIGHT_LABELS)
    roll = np.asarray(flight.aligned["roll"])
    turns = flight.mask("turn_left", "turn_right") & (np.abs(roll) > turn_roll_deg * DEG)
    legs = flight.of(*STRAIGHT_LABELS)
    tlist = flight.of("turn_left", "turn_right")
    if straight.sum() < flight.n(30.0):
        return res.refuse("less than 30 s of straight flight for <w> = 0"), inst
    have_l = any(iv.label == "turn_left" for iv in tlist)
    have_r = any(iv.label == "turn_right" for iv in tlist)
    do_eta = turns.sum() >= flight.n(10.0) and have_l and have_r
    if not do_eta:
        res.notes.append("no turns to both sides (|roll| > 10 deg): eta_b kept, only eps_b fitted")
    # the estimator runs only on the straight and turning samples this step uses
    idx = np.flatnonzero(straight | turns)
    sub = flight.subset(idx)
    st_s, tu_s, roll_s = straight[idx], turns[idx], roll[idx]
    sin_s = np.sin(roll_s)
    trig = attitude_trig(sub)
    last = {}

    def run(inst_: Installation) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        air = last["air"] = flight.run_subset(inst_, idx, "offsets", cache=False)  # every trial is new
        dwe, dwh = dw_d_offsets(air, sub, trig)
        return valid(air), np.asarray(air["w"]), dwe, dwh

    cur = inst
    history = []
    for _it in range(iterations):
        good, w, dwe, dwh = run(cur)
        d_eta = 0.0
        if do_eta:
            m = tu_s & good
            if m.sum() < flight.n(10.0):  # turns flown, but without a valid wind (an INS gap)
                do_eta = False
                res.notes.append("less than 10 s of valid wind in the turns: eta_b kept, only eps_b fitted")
            else:
                d_eta = -cov2(w[m], sin_s[m]) / cov2(dwh[m], sin_s[m]) / DEG
                cur = replace_inst(cur, beta_offset_deg=cur.beta_offset_deg + d_eta)
                good, w, dwe, dwh = run(cur)
        m = st_s & good
        if m.sum() < flight.n(30.0):
            return res.refuse("less than 30 s of valid wind on the straight legs for <w> = 0"), inst
        d_eps = -float(np.mean(w[m])) / float(np.mean(dwe[m])) / DEG
        cur = replace_inst(cur, alpha_offset_deg=cur.alpha_offset_deg + d_eps)
        history.append((cur.alpha_offset_deg, cur.beta_offset_deg, d_eps, d_eta))
        if abs(d_eps) < tol_deg and abs(d_eta) < tol_deg:
            break
    good, w, dwe, dwh = run(cur)

    def pos(iv: Interval) -> slice:  # the interval's samples in the subset
        a, b = index_range(flight.t, iv)
        return slice(*np.searchsorted(idx, [a, b]))

    # sigma of eps_b: scatter of the per-leg estimates over the number of legs
    eps_legs = []
    for iv in legs:
        sl = pos(iv)
        g = good[sl]
        if g.sum() > flight.n(5.0):
            eps_legs.append(cur.alpha_offset_deg - np.mean(w[sl][g]) / np.mean(dwe[sl][g]) / DEG)
    eps_legs = np.array(eps_legs)
    sig_eps = (
        float(np.std(eps_legs, ddof=1) / math.sqrt(eps_legs.size)) * t_widen(eps_legs.size - 1)
        if eps_legs.size > 2
        else float("nan")
    )
    if eps_legs.size <= 2:
        res.notes.append(
            f"sigma of eps_b not determined: {eps_legs.size} straight leg(s), no scatter between "
            "legs to measure it by (the attack-gain step's offset carries one)"
        )
    sig_eta = float("nan")
    eta_jack = []
    if do_eta:
        # jackknife over the turns
        m_all = tu_s & good
        # a turn's weight in eta: its share of sum (dw/d eta (sin phi - <sin phi>))^2; a flight
        # with 9 right turns and 2 left ones has eta decided by the left ones, and the jackknife
        # sigma scatters as from ~3 pieces, not 10 (Satterthwaite, as cluster_dof)
        xw = np.where(m_all, dwh * (sin_s - np.mean(sin_s[m_all])), 0.0) if m_all.any() else np.zeros(0)
        weights = []
        for iv in tlist:
            m = m_all.copy()
            m[pos(iv)] = False
            if m.sum() < flight.n(5.0):
                continue
            lab = [x.label for x in tlist if x is not iv]
            if "turn_left" not in lab or "turn_right" not in lab:
                continue
            eta_jack.append(cur.beta_offset_deg - cov2(w[m], sin_s[m]) / cov2(dwh[m], sin_s[m]) / DEG)
            weights.append(float(np.sum(xw[pos(iv)] ** 2)))
        if len(eta_jack) >= 3:
            ej = np.array(eta_jack)
            a = np.array(weights)
            nu = min(float(a.sum() ** 2 / np.sum(a * a)) if np.sum(a * a) > 0 else 1.0, ej.size - 1.0)
            sig_eta = float(math.sqrt((ej.size - 1) / ej.size * np.sum((ej - ej.mean()) ** 2))) * t_widen(nu)
            res.info["eta_dof"] = nu
    res.ok = True
    res.applied = True
    res.found = {"alpha_offset_deg": cur.alpha_offset_deg}
    res.sigma = {"alpha_offset_deg": sig_eps}
    # <w> = 0 on the straight legs is the assumption itself: a mean vertical wind W over them
    # moves eps_b by W / <dw/d eps>, the same on every leg (not in their scatter)
    m_st = st_s & good
    widen_for_mean_w(res, {"alpha_offset_deg": 1.0 / float(np.mean(dwe[m_st])) / DEG})
    if do_eta:
        res.found["beta_offset_deg"] = cur.beta_offset_deg
        res.sigma["beta_offset_deg"] = sig_eta
    res.n_points = int((st_s & good).sum() + (tu_s & good).sum())
    res.n_samples = res.n_points
    res.intervals = legs + tlist
    res.notes.append(
        f"{len(history)} iterations; last changes d_eps {history[-1][2]:+.5f} deg, "
        f"d_eta {history[-1][3]:+.5f} deg; {len(legs)} straight legs, {len(tlist)} turns"
    )
    m = tu_s & good
    step = max(1, int(m.sum() // 4000))
    # the indicated angles do not depend on the offsets: their means carry a gain's error into
    # the offset (alpha = g alpha_i + eps: d eps = -d g <alpha_i>), see calibrate()
    ind = last["air"]  # the estimator's outputs for cur, from the last run
    ms, mt = st_s & good, tu_s & good
    res.points = {
        "mean_alpha_i_straight": float(np.mean(np.asarray(ind["alpha_i"])[ms])),
        "mean_beta_i_turns": float(np.mean(np.asarray(ind["beta_i"])[mt])) if mt.any() else 0.0,
        "eps_legs": eps_legs,
        "eta_jackknife": np.array(eta_jack),
        "turn_sin_roll": sin_s[m][::step],
        "turn_w": w[m][::step],
        "history": np.array(history),
    }
    return res, cur


# --- the whole DLR sequence -----------------------------------------------------------------------


def calibrate(
    flight: Flight, inst: Installation, progress: Callable[[str], object] | None = None
) -> tuple[Installation, list[StepResult]]:
    """Run the DLR steps in order; returns (fitted installation, [StepResult, ...]).

    A refused step leaves its parameters as they were; later steps go on with them.
    """
    say = progress or (lambda msg: None)
    results = []
    cur = inst
    say("DLR 1/5: static source error")
    r1 = static_source_error(flight, cur)
    results.append(r1)
    if r1.ok:
        cur = replace_inst(cur, static_error_poly=tuple(r1.found["static_error_poly"]))
    say("DLR 2/5: attack angle gain")
    r2 = attack_gain(flight, cur)
    results.append(r2)
    if r2.ok:
        cur = replace_inst(
            cur, alpha_gain=r2.found["alpha_gain"], alpha_offset_deg=r2.found["alpha_offset_deg"]
        )
    say("DLR 3/5: flow-angle dependence of the static pressure")
    rb, ra, cur3 = pressure_flow_angle_terms(flight, cur)
    results += [rb, ra]
    if (rb.ok and rb.applied) or (ra.ok and ra.applied):
        cur = cur3
        # the q_c polynomial absorbed part of the angle terms at level flight: fit it again
        r1b = static_source_error(flight, cur, level_from=inst)
        if r1b.ok:
            r1b.name = "static_source_error"
            r1b.notes.append("refitted after the flow-angle terms")
            results[0] = r1b
            cur = replace_inst(cur, static_error_poly=tuple(r1b.found["static_error_poly"]))
    say("DLR 4/5: sideslip gain")
    r4 = sideslip_gain(flight, cur)
    results.append(r4)
    if r4.ok:
        cur = replace_inst(cur, beta_gain=r4.found["beta_gain"])
    say("DLR 5/5: flow angle offsets")
    r5, cur5 = flow_angle_offsets(flight, cur)
    results.append(r5)
    if r5.ok:
        cur = cur5
        add_gain_sigma(r5, r2 if r2.ok else None, r4 if r4.ok else None)
    st = results[0]
    if st.ok and not st.info.get("level_determined", True):
        reverse_heading_level(flight, cur, st)
    elif st.ok:
        reference_against_pairs(flight, cur, st)
    return cur, results


# a pressure reference whose level the reverse-heading pairs contradict by more than this
# (beyond 3 of their sigma): the pairs assume a steady wind, worth tens of Pa in drifting air
REFERENCE_CONFLICT_PA = 50.0


def reference_against_pairs(flight: Flight, inst: Installation, step: StepResult) -> None:
    """A level set by a pressure reference, checked by the reverse-heading pairs (which the
    reference does not use): a tower's pressure or height in another datum, or a wrong value,
    moved the level by hundreds of Pa with a sigma of 1 Pa while the pairs said otherwise (an
    audit: 279 Pa, 230 sigma). Where they disagree by more than ``REFERENCE_CONFLICT_PA`` and 3
    of the pairs' sigma, ``info['reference_conflict_pa']`` and a warning say so."""
    got = _pairs_level(flight, inst)
    if got is None:
        return
    corr, sig, n = got
    step.info["reverse_heading_check_pa"] = [corr, sig, n]
    if abs(corr) > REFERENCE_CONFLICT_PA + 3.0 * sig:
        step.info["reference_conflict_pa"] = [corr, sig, n]
        step.notes.append(
            f"WARNING: {n} reverse-heading pairs say the level set by the pressure reference is "
            f"{-corr:+.0f} +- {sig:.0f} Pa off: check the reference (its pressure, its height in "
            "the datum of /ins/fix, a trailing cone's offset)"
        )


def reverse_heading_level(flight: Flight, inst: Installation, step: StepResult) -> None:
    """What the reverse-heading pairs say about the static level the flight could not determine.

    A TAS too high by dV lowers the wind along the heading on one leg and raises it on the
    reverse leg: the pair's along-heading difference is 2 dV. A level of the static source error
    too high by d raises q_c by d, and TAS by dV = V d / (2 q_c). Under a steady wind over each
    pair (an assumption, not a reference) the level is off by -2 q_c dV / V; given as a check in
    the step's notes and ``info['reverse_heading_level_pa']`` [correction, sigma, pairs], never
    applied.
    """
    got = _pairs_level(flight, inst)
    if got is None:
        return
    corr, sig, n = got
    step.info["reverse_heading_level_pa"] = [corr, sig, n]
    step.notes.append(
        f"check, not applied: {n} reverse-heading pairs say the kept level is "
        f"{-corr:+.0f} +- {sig:.0f} Pa off (a correction of {corr:+.0f} Pa), if "
        "the wind was steady over each pair; a pressure reference would determine it"
    )


def _pairs_level(flight: Flight, inst: Installation) -> tuple[float, float, int] | None:
    """(correction of the static level, Pa; its sigma; pairs) the reverse-heading pairs give
    (``reverse_heading_level``), or None with fewer than two pairs."""
    from wind_node.analysis.calibration.checks import reverse_heading_consistency

    air = flight.run(inst)
    # TAS per Pa of level, by the estimator itself (q_c, p_s, Mach and T_s all move with it)
    c = list(inst.static_error_poly)
    c[0] += 10.0
    legs = [iv for p in flight.pairs for iv in p]
    idx = np.concatenate([np.arange(*index_range(flight.t, iv)) for iv in legs]) if legs else np.zeros(0, int)
    if idx.size == 0:
        return None
    moved = flight.run_subset(replace_inst(inst, static_error_poly=tuple(c)), idx, "level", cache=False)
    dtas = np.full(flight.t.size, np.nan)
    dtas[idx] = (np.asarray(moved["tas"]) - np.asarray(air["tas"])[idx]) / 10.0
    d = []
    for (iv, _b), ch in zip(flight.pairs, reverse_heading_consistency(flight, inst, air)):
        i0, i1 = index_range(flight.t, iv)
        k = float(np.nanmean(dtas[i0:i1]))  # m/s per Pa
        if k > 0:
            d.append(-(ch.values["along"] / 2.0) / k)
    if len(d) < 2:
        return None
    d = np.array(d)
    sig = float(np.std(d, ddof=1) / math.sqrt(d.size)) * t_widen(d.size - 1)
    return float(d.mean()), sig, int(d.size)


def widen_for_mean_w(res: StepResult, per_mps: dict[str, float]) -> None:
    """Add to each parameter's sigma (in quadrature) what a mean vertical wind of the prior's
    size (``MEAN_W_PRIOR``, m/s, the diagnosis' too) would move it by: ``per_mps`` {name: change
    per m/s}. A calibration flight without a vertical-wind reference cannot tell that wind from
    an angle-of-attack offset (Mallaun's <w> = 0); the parts are kept in ``res.sigma`` as
    ``<name>_noise`` and ``<name>_mean_w``, and a note says so."""
    parts = []
    for name, d in per_mps.items():
        s0 = res.sigma.get(name)
        if s0 is None or not math.isfinite(d):
            continue
        sw = abs(d) * MEAN_W_PRIOR
        res.sigma[f"{name}_noise"] = s0
        res.sigma[f"{name}_mean_w"] = sw
        res.sigma[name] = float(math.hypot(s0, sw)) if math.isfinite(s0) else float("nan")
        parts.append(f"{name} by {abs(d) * 0.1:.3g} per 0.1 m/s")
    if parts:
        res.notes.append(
            "assumes no mean vertical wind (w = 0 on average, not observable from this flight): "
            f"one would move {', '.join(parts)}; a {MEAN_W_PRIOR:g} m/s prior is in the sigma"
        )


def add_gain_sigma(r5: StepResult, r_alpha_gain: StepResult | None, r_beta_gain: StepResult | None) -> None:
    """Widen the offsets' sigmas by what the gains' errors do to them.

    The offsets are fitted with the gains held: alpha = g alpha_i + eps makes <w> = 0 with
    eps - eps_true = -(g - g_true) <alpha_i> over the straight legs (likewise eta with <beta_i>
    in the turns); the scatter of the legs alone does not contain this common error.
    """
    p = r5.points
    for key, r, gk, mk in (
        ("alpha_offset_deg", r_alpha_gain, "alpha_gain", "mean_alpha_i_straight"),
        ("beta_offset_deg", r_beta_gain, "beta_gain", "mean_beta_i_turns"),
    ):
        if r is None or not math.isfinite(r.sigma.get(gk, float("nan"))):
            continue
        # the total, and its part without the mean vertical wind (from the gain's such part)
        for k, gsig in ((key, r.sigma[gk]), (f"{key}_noise", r.sigma.get(f"{gk}_noise", r.sigma[gk]))):
            s0 = r5.sigma.get(k)
            if s0 is not None:
                # a scatter that the legs cannot give (two or fewer) stays unknown: the gain's
                # part alone would drop the scatter and the mean vertical wind's part (an audit:
                # 2.376 +- 0.060 against 2.5)
                sg = gsig * abs(p.get(mk, 0.0))
                r5.sigma[k] = float(math.hypot(s0, sg)) if math.isfinite(s0) else float("nan")
