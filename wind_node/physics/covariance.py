"""The estimator's first-order covariance: the analytic propagation of the input sigmas.

The chain of the estimator differentiated by hand - TAS (Mallaun et al. 2015 Eq. 2 with the
recovery correction), the flow angles (Eqs. 5, 13), the air velocity (Eq. 3) and the wind equation
(Eq. 1) with the rotation derivatives as cross products - and sigma_k^2 J_k J_k^T summed over the
sources: the per-sample covariance of the wind (ENU) and of the air velocity (body FLU) that fills
the output messages. ``kernel.jacobians_one``/``covariance_one`` compute the same for one sample
(the live node), ``covariance_elements_fast`` in closed form (`windcomp process`);
tests/test_twins.py holds the three equal. The white-noise propagation that checks it (Mallaun
Sect. 6.1) is calibration.uncertainty.

Units: Pa, K, rad (attitude sigmas are given in degrees), m/s.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wind_node.physics import airdata, estimator, flow_angles, kernel_cache
from wind_node.physics.constants import DEG
from wind_node.physics.estimator import kernel  # imported on first use (numba)
from wind_node.physics.frames import body_to_ned_matrix, rotate
from wind_node.physics.static_error import polyder_val

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from wind_node.physics.installation import Installation

Elements = dict[tuple[int, int], np.ndarray]  # {(i, j): element per sample} for i <= j


@dataclass(frozen=True)
class InputSigmas:
    """1-sigma uncertainty of each input (defaults: Mallaun Table 3 and Sect. 4).

    p_s and q_c of Table 3 (25 and 15 Pa) include the 10 Pa static-source calibration error
    (Sect. 4.1), which acts with opposite signs on both; the independent parts are the remainder.
    The flow-angle calibration errors are Sect. 4.2-4.3: eps_b 0.1 deg, eta_b 0.2 deg, beta gain 1 %,
    and the alpha calibration's relative error (0.2 deg cross-validation at the Caravan's ~4 deg).
    """

    p_s: float = 25.0  # Pa, static pressure, total
    q_c: float = 15.0  # Pa, dynamic pressure, total
    static_source: float = 10.0  # Pa, correlated part (p_s - d, q_c + d)
    dp_alpha: float = 10.0  # Pa
    dp_beta: float = 10.0  # Pa
    T_total: float = 0.15  # K
    rh: float = 0.03  # 0..1
    roll_deg: float = 0.004
    pitch_deg: float = 0.004
    heading_deg: float = 0.01
    v_ne: float = 0.005  # m/s, each horizontal component
    v_d: float = 0.005  # m/s
    alt: float = 0.05  # m
    alpha_offset_deg: float = 0.1  # eps_b
    beta_offset_deg: float = 0.2  # eta_b
    alpha_rel: float = 0.05  # relative error of alpha
    beta_rel: float = 0.01  # relative error of beta (gain)
    # s: the step of the attitude series when the body rates come from it (a source without
    # rates, ins_assembly.RatesFromAttitude): the attitude noise above, differenced over that
    # step, enters the wind through the lever arm (rate_error_covariance); 0: the INS gives rates
    # (a gyro's ~1e-4 rad/s: < 1 mm/s of wind at a 5-m lever arm, left out)
    rates_from_attitude_step_s: float = 0.0

    @property
    def p_si_independent(self) -> float:
        return math.sqrt(max(self.p_s**2 - self.static_source**2, 0.0))

    @property
    def q_ci_independent(self) -> float:
        return math.sqrt(max(self.q_c**2 - self.static_source**2, 0.0))

    def replace(self, **kw: float) -> InputSigmas:
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, float]) -> InputSigmas:
        known = {f.name for f in dataclasses.fields(cls)}
        bad = [k for k in d if k not in known]
        if bad:
            raise ValueError(f"unknown uncertainty parameter {bad[0]!r}")
        return cls(**{k: float(v) for k, v in d.items()})


def rate_error_covariance(
    sigmas: InputSigmas,
    lever_arm: Sequence[float],
    roll: ArrayLike,
    pitch: ArrayLike,
    heading: ArrayLike,
) -> tuple[np.ndarray, ...]:
    """(var_u, var_v, var_w, cov_uv, cov_uw, cov_vw), ENU m^2/s^2, that body rates taken from an
    attitude series (``ins_assembly.RatesFromAttitude``: the rotation of one step of
    ``sigmas.rates_from_attitude_step_s``) add to the wind through omega x L, for white attitude
    noise of the sigmas' roll, pitch and heading and ``lever_arm`` (FRD m; attitude rad, true
    heading). A step's angle errors
    (variance 2 sigma^2 each) turn the body about the roll axis (body x), the pitch axis (the
    heading's y) and the vertical; the wind moves by (axis x l) / step_s per radian, l = R_nb L.
    The rates enter nothing else, so this term adds to the rest of the covariance (its
    correlation with the attitude's own term, ~ L / (TAS step) of it, is left out)."""
    step_s = sigmas.rates_from_attitude_step_s
    table = _sigma_table(sigmas)
    sigmas_rad = (table["roll"], table["pitch"], table["heading"])
    m = body_to_ned_matrix(roll, pitch, heading)
    ln, le, ld = rotate(m, *(float(x) for x in lever_arm))
    sh, ch = np.sin(heading), np.cos(heading)
    zero, one = np.zeros_like(sh), np.ones_like(sh)
    axes = ((m[0], m[3], m[6]), (-sh, ch, zero), (zero, zero, one))  # NED
    out = [np.zeros_like(ln) for _ in range(6)]
    for sigma, (an, ae, ad) in zip(sigmas_rad, axes):
        k = 2.0 * float(sigma) ** 2 / float(step_s) ** 2
        gn, ge, gd = ae * ld - ad * le, ad * ln - an * ld, an * le - ae * ln
        gu = -gd
        for idx, val in enumerate((ge * ge, gn * gn, gu * gu, ge * gn, ge * gu, gn * gu)):
            out[idx] = out[idx] + k * val
    return tuple(out)


# Sources of the white-noise propagation: name -> function(sigmas) giving the noise description.
SOURCES = (
    "p_si",
    "q_ci",
    "static_source",
    "dp_alpha",
    "dp_beta",
    "T_total",
    "rh",
    "roll",
    "pitch",
    "heading",
    "v_n",
    "v_e",
    "v_d",
    "alpha_offset",
    "alpha_rel",
    "beta_offset",
    "beta_rel",
)

OUTPUTS = ("u", "v", "w", "u_f", "v_f", "tas", "alpha", "beta")


def _sigma_of(sig: InputSigmas, name):
    return _sigma_table(sig)[name]


@functools.lru_cache(maxsize=64)
def _sigma_table(sig: InputSigmas) -> dict:
    """{source: sigma} of a (frozen, hashable) InputSigmas, built once per distinct sigmas."""
    return {
        "p_si": sig.p_si_independent,
        "q_ci": sig.q_ci_independent,
        "static_source": sig.static_source,
        "dp_alpha": sig.dp_alpha,
        "dp_beta": sig.dp_beta,
        "T_total": sig.T_total,
        "rh": sig.rh,
        "roll": sig.roll_deg * DEG,
        "pitch": sig.pitch_deg * DEG,
        "heading": sig.heading_deg * DEG,
        "v_n": sig.v_ne,
        "v_e": sig.v_ne,
        "v_d": sig.v_d,
        "alpha_offset": sig.alpha_offset_deg,
        "alpha_rel": sig.alpha_rel,
        "beta_offset": sig.beta_offset_deg,
        "beta_rel": sig.beta_rel,
    }


def _angle_jacobian(aligned, air, inst):
    """d(alpha_i, beta_i)/d(dp_alpha, dp_beta) in deg/Pa (2x2 per sample) of the flow-angle model."""
    q = np.asarray(aligned["q_ci"])
    ma = np.asarray(air["mach"])
    da, db = np.asarray(aligned["dp_alpha"]), np.asarray(aligned["dp_beta"])
    h = 1.0
    a0, b0 = flow_angles.indicated_angles(da, db, q, ma, inst)
    a1, b1 = flow_angles.indicated_angles(da + h, db, q, ma, inst)
    a2, b2 = flow_angles.indicated_angles(da, db + h, q, ma, inst)
    return (a1 - a0) / h, (a2 - a0) / h, (b1 - b0) / h, (b2 - b0) / h


def _tas_partials(q_c, p_s, T_total, rh, inst):
    """TAS and dTAS/dq_c, dTAS/dp_s, dTAS/dT_total, dTAS/drh (analytic in q, p, T; numeric in rh)."""
    ma = airdata.mach(q_c, p_s)
    T_s = airdata.static_temperature(T_total, ma, airdata.KAPPA_DRY, inst.temperature_recovery)
    if inst.moist_air:
        R, kappa = airdata.moist_gas(rh, T_s, p_s)
    else:
        R, kappa = np.full_like(q_c, airdata.R_DRY), np.full_like(q_c, airdata.KAPPA_DRY)
    m = (kappa - 1.0) / kappa
    r = inst.temperature_recovery
    ratio = 1.0 + q_c / p_s
    X = ratio**m - 1.0
    c = 2.0 * kappa / (kappa - 1.0) * R
    tas2 = c * T_total * X / (1.0 + r * X)  # T_s = T_t / (1 + r X): Eq. 2 with the recovery
    tas = np.sqrt(tas2)
    dlnt_dX = 0.5 / (X * (1.0 + r * X))
    dX_dq = m * ratio ** (m - 1.0) / p_s
    dX_dp = -m * ratio ** (m - 1.0) * q_c / p_s**2
    d_q = tas * dlnt_dX * dX_dq
    d_p = tas * dlnt_dX * dX_dp
    d_T = 0.5 * tas / T_total
    if inst.moist_air:
        h = 0.01
        R2, k2 = airdata.moist_gas(rh + h, T_s, p_s)
        m2 = (k2 - 1.0) / k2
        X2 = ratio**m2 - 1.0
        tas_2 = np.sqrt(2.0 * k2 / (k2 - 1.0) * R2 * T_total * X2 / (1.0 + r * X2))
        d_rh = (tas_2 - tas) / h
    else:
        d_rh = np.zeros_like(tas)
    return tas, d_q, d_p, d_T, d_rh


# Sources that act through the body air velocity (TAS, alpha, beta); their wind Jacobian is -R dUa
UA_SOURCES = (
    "p_si",
    "q_ci",
    "dp_alpha",
    "dp_beta",
    "T_total",
    "rh",
    "alpha_offset",
    "alpha_rel",
    "beta_offset",
    "beta_rel",
    "static_source",
)
# Sources that move the wind only (attitude through R, the INS velocity directly)
WIND_SOURCES = ("heading", "pitch", "roll", "v_n", "v_e", "v_d")
JACOBIAN_SOURCES = UA_SOURCES + WIND_SOURCES


def _chain_partials(a, air, inst):
    """The partial derivatives along the estimator's chain that the covariance needs, per sample:
    (n, alpha, beta, roll, pitch, heading, dq_c/dq_ci, dp_s/dq_ci, TAS and its partials (q_c, p_s,
    T_total, rh), the flow-angle Jacobian (deg/Pa), the gains (rad/deg), d alpha_i/d q_ci and
    d beta_i/d q_ci (deg/Pa))."""
    q_ci = np.asarray(a["q_ci"], dtype=float)
    q_c = np.asarray(air["q_c"])
    p_s = np.asarray(air["p_s"])
    alpha, beta = np.asarray(air["alpha"]), np.asarray(air["beta"])
    roll, pitch, hdg = (np.asarray(a[k], dtype=float) for k in ("roll", "pitch", "heading"))
    # static-source slope: q_c = q_pitot + P(q_c)  ->  dq_c/dq_ci = 1/(1 - P')
    sl = polyder_val(tuple(inst.static_error_poly), q_c)
    dqc_dqci = 1.0 / (1.0 - sl)
    dps_dqci = sl * dqc_dqci
    tas, t_q, t_p, t_T, t_rh = _tas_partials(
        q_c, p_s, np.asarray(a["T_total"], dtype=float), np.asarray(a["rh"], dtype=float), inst
    )
    # flow angles (rad) w.r.t. dp and q_ci through the indicated angles (deg)
    jac = _angle_jacobian(a, air, inst)
    ga, gb = inst.alpha_gain * DEG, inst.beta_gain * DEG
    ai, bi = np.asarray(air["alpha_i"]), np.asarray(air["beta_i"])
    with np.errstate(invalid="ignore", divide="ignore"):
        # indicated angles scale with 1/q_ci at fixed dp (all three models are linear in dp/q_ci)
        ai0, bi0 = flow_angles.indicated_angles(
            np.zeros_like(q_ci), np.zeros_like(q_ci), q_ci, np.asarray(air["mach"]), inst
        )
        dai_dq = -(ai - ai0) / q_ci
        dbi_dq = -(bi - bi0) / q_ci
    return (
        q_c.shape[0],
        alpha,
        beta,
        roll,
        pitch,
        hdg,
        dqc_dqci,
        dps_dqci,
        tas,
        t_q,
        t_p,
        t_T,
        t_rh,
        jac,
        ga,
        gb,
        dai_dq,
        dbi_dq,
    )


def _air_direction(alpha, beta):
    """e = ua / TAS (body FRD, Eq. 3) and its derivatives by alpha and beta: three 3-tuples."""
    ta, tb = np.tan(alpha), np.tan(beta)
    D = np.sqrt(1.0 + ta * ta + tb * tb)
    sa2, sb2 = 1.0 + ta * ta, 1.0 + tb * tb
    e = (1.0 / D, tb / D, ta / D)  # ua / TAS
    de_da = (-ta * sa2 / D**3, -tb * ta * sa2 / D**3, sa2 / D - ta * ta * sa2 / D**3)
    de_db = (-tb * sb2 / D**3, sb2 / D - tb * tb * sb2 / D**3, -ta * tb * sb2 / D**3)
    return e, de_da, de_db


def _attitude_columns(a, air, inst, m, roll, pitch, hdg):
    """The wind's derivatives (NED) by heading, pitch and roll (rad): derivatives of R_nb b with
    b = -ua + omega x L (body), as cross products; the heading's has no down component (None)."""
    lx, ly, lz = (float(c) for c in inst.lever_arm)
    pr, qr, rr = (np.asarray(a[k_], dtype=float) for k_ in ("p", "q", "r"))
    ua = (np.asarray(air["ua_x"]), np.asarray(air["ua_y"]), np.asarray(air["ua_z"]))
    lev = (qr * lz - rr * ly, rr * lx - pr * lz, pr * ly - qr * lx)
    b = tuple(lev[i] - ua[i] for i in range(3))
    Rb = rotate(m, *b)
    # pitch: Rz (e_y x (Ry Rx b)); roll: R (e_x x b)
    sp, cp = np.sin(roll), np.cos(roll)
    bx, bz = b[0], sp * b[1] + cp * b[2]  # Rx b (its y component does not enter)
    st, ct = np.sin(pitch), np.cos(pitch)
    yx, yz = ct * bx + st * bz, -st * bx + ct * bz  # Ry Rx b (y component by)
    cx, cz = yz, -yx  # e_y x (.), y component 0
    ss, cs = np.sin(hdg), np.cos(hdg)
    return (-Rb[1], Rb[0], None), (cs * cx, ss * cx, cz), rotate(m, 0.0, -b[2], b[1])


def stacked_jacobians(
    aligned: dict[str, np.ndarray], air: dict[str, np.ndarray], inst: Installation
) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample Jacobians of every source (``JACOBIAN_SOURCES`` order) as two (3, S, N) arrays:
    the wind in NED and the body air velocity in FRD, per unit of the source (Pa, K, rad, m/s;
    angle-calibration sources per degree of alpha/beta error or per unit relative error).

    All sources are handled as rows of one array, so the cost is a fixed number of array
    operations whatever the number of sources (one live sample: ~0.2 ms, not ~2 ms).
    """
    a = aligned
    (
        n,
        alpha,
        beta,
        roll,
        pitch,
        hdg,
        dqc_dqci,
        dps_dqci,
        tas,
        t_q,
        t_p,
        t_T,
        t_rh,
        (j11, j12, j21, j22),
        ga,
        gb,
        dai_dq,
        dbi_dq,
    ) = _chain_partials(a, air, inst)
    # (d TAS, d alpha, d beta) per unit of each air-velocity source (rows: UA_SOURCES[:-1])
    nu = len(UA_SOURCES) - 1
    d_tas, d_al, d_be = np.zeros((nu, n)), np.zeros((nu, n)), np.zeros((nu, n))
    d_tas[0] = t_p  # p_si
    d_tas[1] = t_q * dqc_dqci - t_p * dps_dqci  # q_ci moves q_c by dqc_dqci, p_s by -dps_dqci
    d_al[1], d_be[1] = ga * dai_dq, gb * dbi_dq
    d_al[2], d_be[2] = ga * j11, gb * j21  # dp_alpha
    d_al[3], d_be[3] = ga * j12, gb * j22  # dp_beta
    d_tas[4], d_tas[5] = t_T, t_rh
    d_al[6] = DEG  # alpha_offset
    d_al[7] = alpha  # alpha_rel
    d_be[8] = DEG  # beta_offset
    d_be[9] = beta  # beta_rel
    # body air velocity derivatives (Eq. 3): ua = TAS e(alpha, beta)
    e, de_da, de_db = _air_direction(alpha, beta)
    S = len(JACOBIAN_SOURCES)
    Jw = np.zeros((3, S, n))
    Ja = np.zeros((3, S, n))
    for i in range(3):
        Ja[i, :nu] = d_tas * e[i] + tas * (d_al * de_da[i] + d_be * de_db[i])
    m = body_to_ned_matrix(roll, pitch, hdg)
    Jw[:, :nu] = [-c for c in rotate(m, Ja[0, :nu], Ja[1, :nu], Ja[2, :nu])]
    # static source: p_si - d, q_ci + d
    Jw[:, nu] = Jw[:, 1] - Jw[:, 0]
    Ja[:, nu] = Ja[:, 1] - Ja[:, 0]
    # attitude: heading e_z x (R b), pitch, roll (_attitude_columns)
    k = nu + 1
    h, p_, r_ = _attitude_columns(a, air, inst, m, roll, pitch, hdg)
    Jw[0, k], Jw[1, k] = h[0], h[1]
    Jw[0, k + 1], Jw[1, k + 1], Jw[2, k + 1] = p_
    Jw[:, k + 2] = r_
    Jw[0, k + 3] = Jw[1, k + 4] = Jw[2, k + 5] = 1.0  # v_n, v_e, v_d
    return Jw, Ja


def analytic_jacobians(
    aligned: dict[str, np.ndarray], air: dict[str, np.ndarray], inst: Installation
) -> dict[str, tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]]:
    """Per-sample Jacobians of the wind (NED) and body air velocity (FRD) with respect to each source.

    Returns {source: (dW_ned (3 arrays), dUa_frd (3 arrays))} per unit of the source (Pa, K, rad,
    m/s; angle-calibration sources per degree of alpha/beta error or per unit relative error):
    views of :func:`stacked_jacobians`.
    """
    Jw, Ja = stacked_jacobians(aligned, air, inst)
    return {s: (tuple(Jw[:, k]), tuple(Ja[:, k])) for k, s in enumerate(JACOBIAN_SOURCES)}


def analytic_covariance(
    aligned: dict[str, np.ndarray],
    air: dict[str, np.ndarray],
    inst: Installation,
    sigmas: InputSigmas = InputSigmas(),
    sources: Sequence[str] = SOURCES,
) -> dict[str, np.ndarray | dict[str, np.ndarray]]:
    """First-order covariance, per sample, of the wind (ENU, m^2/s^2) and air velocity (FLU).

    Returns {"wind": (N, 3, 3) array in ENU (east, north, up), "air_velocity": (N, 3, 3) in FLU,
    "per_input": {source: (N, 3) variances of (u, v, w)}}.
    """
    J = analytic_jacobians(aligned, air, inst)
    n = len(aligned["t"])
    Cw = np.zeros((n, 3, 3))
    Ca = np.zeros((n, 3, 3))
    per = {}
    # NED -> ENU and FRD -> FLU as index/sign maps
    enu = ((1, 1.0), (0, 1.0), (2, -1.0))
    flu = ((0, 1.0), (1, -1.0), (2, -1.0))
    for s in sources:
        sig = _sigma_of(sigmas, s)
        jw, ja = J[s]
        vw = np.stack([jw[i] * sg for i, sg in enu], axis=1) * sig
        va = np.stack([ja[i] * sg for i, sg in flu], axis=1) * sig
        if s == "alpha_rel" or s == "beta_rel":
            pass  # per unit relative error already times the angle
        elif s in ("alpha_offset", "beta_offset"):
            pass  # per degree
        Cw += vw[:, :, None] * vw[:, None, :]
        Ca += va[:, :, None] * va[:, None, :]
        per[s] = vw**2
    return {"wind": Cw, "air_velocity": Ca, "per_input": per}


def analytic_sigmas(
    aligned: dict[str, np.ndarray],
    air: dict[str, np.ndarray],
    inst: Installation,
    sigmas: InputSigmas = InputSigmas(),
    sources: Sequence[str] = SOURCES,
) -> dict[str, dict]:
    """RMS over the samples of the analytic sigmas of the outputs (same keys as the white-noise run)."""
    J = analytic_jacobians(aligned, air, inst)
    good = (np.asarray(air["flags"]) & estimator.NAN_BITS) == 0
    hm = float(np.angle(np.nanmean(np.exp(1j * np.asarray(aligned["heading"])))))
    s_, c_ = math.sin(hm), math.cos(hm)

    def comps(jw):
        n, e, d = jw
        return {"u": e, "v": n, "w": -d, "u_f": e * s_ + n * c_, "v_f": e * c_ - n * s_}

    tot = {k: 0.0 for k in ("u", "v", "w", "u_f", "v_f")}
    per = {}
    for s in sources:
        sig = _sigma_of(sigmas, s)
        c = comps(J[s][0])
        per[s] = {k: float(np.sqrt(np.mean((v[good] * sig) ** 2))) for k, v in c.items()}
        for k in tot:
            tot[k] += per[s][k] ** 2
    return {"combined": {k: math.sqrt(v) for k, v in tot.items()}, "per_input": per}


_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


COV_BLOCK = 16384  # samples a block: the (3, S, block) Jacobian arrays stay ~7 MB each


def covariance_elements(
    aligned: dict[str, np.ndarray],
    air: dict[str, np.ndarray],
    inst: Installation,
    sigmas: InputSigmas = InputSigmas(),
    sources: Sequence[str] = SOURCES,
) -> tuple[Elements, Elements]:
    """The six distinct elements of the first-order covariances, per sample, without (N, 3, 3) arrays.

    Returns ({(i, j): wind ENU element}, {(i, j): air velocity FLU element}) for i <= j, m^2/s^2,
    NaN where the sample is invalid. Same propagation as :func:`analytic_covariance`, cheaper: this
    is what the live node and `windcomp process` run for every published wind.
    """
    if len(aligned["t"]) == 1 and kernel_cache.warm("covariance_warm"):
        one = _covariance_one(aligned, air, inst, sigmas, sources)
        if one is not None:
            return one
    return _covariance_elements_array(aligned, air, inst, sigmas, sources)


def _covariance_elements_array(aligned, air, inst, sigmas, sources):
    """:func:`covariance_elements` by the (3, S, block) Jacobian arrays: the reference of its twins
    (tests/test_twins.py)."""
    n = len(aligned["t"])
    cw = {ij: np.empty(n) for ij in _PAIRS}
    ca = {ij: np.empty(n) for ij in _PAIRS}
    table = _sigma_table(sigmas)
    rows = [JACOBIAN_SOURCES.index(s) for s in sources]
    sig = np.array([table[s] for s in sources])[:, None]
    for lo in range(0, max(n, 1), COV_BLOCK):
        hi = min(n, lo + COV_BLOCK)
        if hi == lo:
            break
        if lo == 0 and hi == n:
            al, ai = aligned, air
        else:
            al, ai = _rows(aligned, n, lo, hi), _rows(air, n, lo, hi)
        Jw, Ja = stacked_jacobians(al, ai, inst)
        Jw, Ja = Jw[:, rows] * sig, Ja[:, rows] * sig
        w = (Jw[1], Jw[0], -Jw[2])  # NED -> ENU
        u = (Ja[0], -Ja[1], -Ja[2])  # FRD -> FLU
        for i, j in _PAIRS:  # sum over the sources in their order
            cw[i, j][lo:hi] = (w[i] * w[j]).sum(axis=0)
            ca[i, j][lo:hi] = (u[i] * u[j]).sum(axis=0)
    return _nan_where_invalid(air, cw, ca)


def _nan_where_invalid(air, cw, ca):
    """The covariance elements (cw, ca) with NaN at the samples flagged invalid."""
    bad = (np.asarray(air["flags"]) & estimator.NAN_BITS) != 0
    if bad.any():
        for d in (cw, ca):
            for v in d.values():
                v[bad] = np.nan
    return cw, ca


def _sym_product(A, G):
    """A G A^T for per-sample 3x3 matrices: A as 9 arrays (row by row), G symmetric as its six
    elements {(i, j): array, i <= j}; returns the six elements of the result."""

    def g(i, j):
        return G[(i, j) if i <= j else (j, i)]

    AG = [
        [A[3 * i] * g(0, j) + A[3 * i + 1] * g(1, j) + A[3 * i + 2] * g(2, j) for j in range(3)]
        for i in range(3)
    ]
    return {
        (i, j): AG[i][0] * A[3 * j] + AG[i][1] * A[3 * j + 1] + AG[i][2] * A[3 * j + 2] for i, j in _PAIRS
    }


def covariance_elements_fast(
    aligned: dict[str, np.ndarray],
    air: dict[str, np.ndarray],
    inst: Installation,
    sigmas: InputSigmas = InputSigmas(),
) -> tuple[Elements, Elements]:
    """:func:`covariance_elements` over all ``SOURCES`` by the same first-order propagation,
    summed in closed form: the air-velocity sources act through (TAS, alpha, beta), so their
    covariance is B G B^T with G the 3x3 covariance of (TAS, alpha, beta) (a few terms each) and
    B = d ua / d(TAS, alpha, beta); the wind adds R (.) R^T of it and the attitude and velocity
    sources. A few dozen array operations a sample instead of the (3, 17, N) Jacobians: what
    `windcomp process` runs. Equal to the reference to rounding (tests/test_twins.py)."""
    n = len(aligned["t"])
    if n == 0:
        return covariance_elements(aligned, air, inst, sigmas)
    cw = {ij: np.empty(n) for ij in _PAIRS}
    ca = {ij: np.empty(n) for ij in _PAIRS}
    for lo in range(0, n, COV_BLOCK):
        hi = min(n, lo + COV_BLOCK)
        al, ai = (
            (aligned, air) if (lo == 0 and hi == n) else (_rows(aligned, n, lo, hi), _rows(air, n, lo, hi))
        )
        w, u = _covariance_block(al, ai, inst, _sigma_table(sigmas))
        for ij in _PAIRS:
            cw[ij][lo:hi] = w[ij]
            ca[ij][lo:hi] = u[ij]
    return _nan_where_invalid(air, cw, ca)


def _covariance_block(a, air, inst, sg):
    """(wind ENU, air velocity FLU) covariance elements of one block (see covariance_elements_fast)."""
    (
        _n,
        alpha,
        beta,
        roll,
        pitch,
        hdg,
        dqc_dqci,
        dps_dqci,
        tas,
        t_q,
        t_p,
        t_T,
        t_rh,
        (j11, j12, j21, j22),
        ga,
        gb,
        dai_dq,
        dbi_dq,
    ) = _chain_partials(a, air, inst)
    a_q, b_q = ga * dai_dq, gb * dbi_dq  # d alpha / d q_ci, d beta / d q_ci (rad/Pa)
    t_q1 = t_q * dqc_dqci - t_p * dps_dqci  # d TAS / d q_ci
    # G: covariance of (TAS, alpha, beta) from the sources acting through them; q_ci and the
    # static source (p_si - d, q_ci + d) share the angle terms
    v = lambda k: sg[k] ** 2  # noqa: E731
    vq, vs = v("q_ci"), v("static_source")
    t_s = t_q1 - t_p
    G = {
        (0, 0): v("p_si") * t_p * t_p
        + vq * t_q1 * t_q1
        + vs * t_s * t_s
        + v("T_total") * t_T * t_T
        + v("rh") * t_rh * t_rh,
        (1, 1): (vq + vs) * a_q * a_q
        + v("dp_alpha") * (ga * j11) ** 2
        + v("dp_beta") * (ga * j12) ** 2
        + v("alpha_offset") * DEG * DEG
        + v("alpha_rel") * alpha * alpha,
        (2, 2): (vq + vs) * b_q * b_q
        + v("dp_alpha") * (gb * j21) ** 2
        + v("dp_beta") * (gb * j22) ** 2
        + v("beta_offset") * DEG * DEG
        + v("beta_rel") * beta * beta,
        (0, 1): (vq * t_q1 + vs * t_s) * a_q,
        (0, 2): (vq * t_q1 + vs * t_s) * b_q,
        (1, 2): (vq + vs) * a_q * b_q
        + v("dp_alpha") * (ga * j11) * (gb * j21)
        + v("dp_beta") * (ga * j12) * (gb * j22),
    }
    # B = d ua_FRD / d(TAS, alpha, beta) (Eq. 3: ua = TAS e(alpha, beta))
    e, de_da, de_db = _air_direction(alpha, beta)
    B = [x for i in range(3) for x in (e[i], tas * de_da[i], tas * de_db[i])]
    Ca = _sym_product(B, G)  # body FRD
    m = body_to_ned_matrix(roll, pitch, hdg)
    Cw = _sym_product(m, Ca)  # NED: the wind moves by -R dua
    # attitude and INS velocity sources (as in stacked_jacobians)
    h, p_, r_ = _attitude_columns(a, air, inst, m, roll, pitch, hdg)
    for comp, var in ((h, v("heading")), (p_, v("pitch")), (r_, v("roll"))):
        for i, j in _PAIRS:
            if comp[i] is not None and comp[j] is not None:
                Cw[i, j] = Cw[i, j] + var * comp[i] * comp[j]
    Cw[0, 0] = Cw[0, 0] + v("v_n")
    Cw[1, 1] = Cw[1, 1] + v("v_e")
    Cw[2, 2] = Cw[2, 2] + v("v_d")
    # NED -> ENU (east = NED y, north = NED x, up = -NED z); FRD -> FLU (y, z flip)
    enu = {
        (0, 0): Cw[1, 1],
        (1, 1): Cw[0, 0],
        (2, 2): Cw[2, 2],
        (0, 1): Cw[0, 1],
        (0, 2): -Cw[1, 2],
        (1, 2): -Cw[0, 2],
    }
    flu = {
        (0, 0): Ca[0, 0],
        (1, 1): Ca[1, 1],
        (2, 2): Ca[2, 2],
        (0, 1): -Ca[0, 1],
        (0, 2): -Ca[0, 2],
        (1, 2): Ca[1, 2],
    }
    return enu, flu


def _covariance_one(aligned, air, inst, sigmas, sources):
    """covariance_elements of one sample with the compiled scalar code (``kernel.covariance_one``,
    the same formulas): the live node's refresh. None when the kernel fails (numpy takes over)."""
    X = np.array([float(aligned[k][0]) for k in kernel.COV_ALIGNED])
    Y = np.array([float(air[k][0]) for k in kernel.COV_AIR])
    rows, sig = _source_rows(sigmas, tuple(sources))
    F, I = estimator.kernel_parameters(inst)  # noqa: E741
    CV = np.empty(12)
    try:
        kernel.covariance_one(X, Y, F, I, rows, sig, CV)
    except Exception as exc:  # noqa: BLE001 - a compile failure: the numpy path takes over
        kernel.disable(f"{type(exc).__name__}: {exc}".splitlines()[0])
        return None
    if int(np.asarray(air["flags"]).ravel()[0]) & estimator.NAN_BITS:
        CV[:] = np.nan
    cw = {ij: CV[k : k + 1] for k, ij in enumerate(_PAIRS)}
    ca = {ij: CV[6 + k : 7 + k] for k, ij in enumerate(_PAIRS)}
    return cw, ca


@functools.lru_cache(maxsize=64)
def _source_rows(sigmas: InputSigmas, sources: tuple):
    """(Jacobian rows of ``sources``, their sigmas) as the arrays kernel.covariance_one takes."""
    table = _sigma_table(sigmas)
    return (
        np.array([JACOBIAN_SOURCES.index(s) for s in sources], dtype=np.int64),
        np.array([table[s] for s in sources], dtype=float),
    )


def _rows(cols: dict, n: int, lo: int, hi: int) -> dict:
    """Samples lo:hi of every length-n column (other entries as they are)."""
    return {
        k: (v[lo:hi] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == n else v)
        for k, v in cols.items()
    }


def wind_covariance(
    aligned: dict[str, np.ndarray],
    air: dict[str, np.ndarray],
    inst: Installation,
    sigmas: InputSigmas = InputSigmas(),
) -> tuple[np.ndarray, np.ndarray]:
    """Covariances for the output messages: (wind ENU (N,3,3), air velocity FLU (N,3,3)), m^2/s^2.

    NaN where the sample is invalid. This is what fills /wind and /air_data/velocity covariance.
    """
    cw, ca = covariance_elements(aligned, air, inst, sigmas)
    n = len(aligned["t"])
    out = []
    for d in (cw, ca):
        m = np.empty((n, 3, 3))
        for (i, j), v in d.items():
            m[:, i, j] = m[:, j, i] = v
        out.append(m)
    return out[0], out[1]
