"""Uncertainty of the wind by white-noise propagation (Mallaun Sect. 6), the check of the analytic one.

White-noise propagation (Giez et al. 2005; Mallaun Sect. 6.1): white noise with each input's sigma
is added to the input time series (own seed per input; the static source error with one seed and
opposite signs on p_s and q_c), the estimator is run again, and the white-noise part of each
output is read off its autocovariance, sigma = sqrt(Psi(0) - Psi(dtau)) (Eq. 18), less the white
noise the unperturbed output already had. In-flight calibration errors (eps_b, eta_b, relative
alpha error, beta gain) depend on derived quantities, so they are injected in the flow-angle step
(Sect. 6.2): as the differential-pressure change that moves alpha/beta by the drawn error.

The analytic first-order propagation (the covariance of the output messages) is the estimator's
and lives in :mod:`wind_node.physics.covariance`.

Units: Pa, K, rad (attitude sigmas are given in degrees), m/s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from wind_node.analysis.calibration.common import dot
from wind_node.physics import estimator
from wind_node.physics.constants import DEG
from wind_node.physics.covariance import SOURCES, InputSigmas, _angle_jacobian, _sigma_of

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation

__all__ = ["autocovariance", "perturb", "white_noise_propagation", "white_noise_sigma"]


def white_noise_sigma(x: ArrayLike, lag: int = 2) -> float:
    """White-noise amplitude of a series from its autocovariance: sqrt(Psi(0) - Psi(lag)) (Eq. 18)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size <= lag + 2:
        return float("nan")
    x = x - x.mean()
    n = x.size
    psi0 = dot(x, x) / n
    psil = dot(x[:-lag], x[lag:]) / (n - lag)
    return math.sqrt(max(psi0 - psil, 0.0))


def autocovariance(x: ArrayLike, max_lag: int) -> np.ndarray:
    """Autocovariance Psi(tau) for tau = 0..max_lag samples (for Fig. 12)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    x = x - x.mean()
    n = x.size
    return np.array([dot(x[: n - k], x[k:]) / (n - k) for k in range(max_lag + 1)])


def _flight_frame(air, aligned):
    """Along- and cross-track wind (m/s) in the mean flight direction of the window."""
    h = np.asarray(aligned["heading"])
    hm = float(np.angle(np.nanmean(np.exp(1j * h))))
    s, c = math.sin(hm), math.cos(hm)
    u, v = np.asarray(air["u"]), np.asarray(air["v"])
    return u * s + v * c, u * c - v * s


def _outputs(air, aligned):
    uf, vf = _flight_frame(air, aligned)
    return {
        "u": air["u"],
        "v": air["v"],
        "w": air["w"],
        "u_f": uf,
        "v_f": vf,
        "tas": air["tas"],
        "alpha": np.asarray(air["alpha"]) / DEG,
        "beta": np.asarray(air["beta"]) / DEG,
    }


def perturb(
    aligned: dict[str, np.ndarray],
    air: dict[str, np.ndarray],
    inst: Installation,
    sig: InputSigmas,
    sources: Sequence[str],
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """A copy of the aligned inputs with white noise of the given sources added (Sect. 6.1 ii)."""
    a = dict(aligned)
    n = len(aligned["t"])

    def noise(name):
        return rng.standard_normal(n) * _sigma_of(sig, name)

    direct = {
        "p_si": "p_si",
        "q_ci": "q_ci",
        "dp_alpha": "dp_alpha",
        "dp_beta": "dp_beta",
        "T_total": "T_total",
        "rh": "rh",
        "roll": "roll",
        "pitch": "pitch",
        "heading": "heading",
        "v_n": "v_n",
        "v_e": "v_e",
        "v_d": "v_d",
    }
    for s in sources:
        if s in direct:
            a[direct[s]] = np.asarray(a[direct[s]], dtype=float) + noise(s)
    if "static_source" in sources:
        d = noise("static_source")  # one seed, opposite signs: p_s - d, q_c + d
        a["p_si"] = np.asarray(a["p_si"], dtype=float) - d
        a["q_ci"] = np.asarray(a["q_ci"], dtype=float) + d
    cal = [s for s in sources if s in ("alpha_offset", "alpha_rel", "beta_offset", "beta_rel")]
    if cal:
        d_alpha = np.zeros(n)
        d_beta = np.zeros(n)
        if "alpha_offset" in cal:
            d_alpha += noise("alpha_offset")
        if "alpha_rel" in cal:
            d_alpha += noise("alpha_rel") * np.asarray(air["alpha"]) / DEG
        if "beta_offset" in cal:
            d_beta += noise("beta_offset")
        if "beta_rel" in cal:
            d_beta += noise("beta_rel") * np.asarray(air["beta"]) / DEG
        # in the flow-angle step: the dp change that moves the corrected angles by the drawn error
        j11, j12, j21, j22 = _angle_jacobian(aligned, air, inst)
        ra, rb = d_alpha / inst.alpha_gain, d_beta / inst.beta_gain
        det = j11 * j22 - j12 * j21
        with np.errstate(invalid="ignore", divide="ignore"):
            a["dp_alpha"] = np.asarray(a["dp_alpha"], dtype=float) + (j22 * ra - j12 * rb) / det
            a["dp_beta"] = np.asarray(a["dp_beta"], dtype=float) + (-j21 * ra + j11 * rb) / det
    return a


def white_noise_propagation(
    aligned: dict[str, np.ndarray],
    inst: Installation,
    sigmas: InputSigmas = InputSigmas(),
    *,
    sources: Sequence[str] = SOURCES,
    per_input: bool = True,
    seed: int = 2015,
    lag: int = 2,
) -> dict[str, dict]:
    """Propagate the input sigmas through the estimator (Mallaun Sect. 6.1).

    aligned: estimator-aligned inputs of one stabilised stretch (a straight leg of a few minutes).
    Returns {"combined": {output: sigma}, "per_input": {source: {output: sigma}},
    "natural": {output: white-noise sigma already in the unperturbed output}}.
    """
    base = estimator.estimate_aligned(aligned, inst)
    good = (np.asarray(base["flags"]) & estimator.NAN_BITS) == 0
    if good.sum() < 200:
        raise ValueError("white-noise propagation needs a stretch of >= 200 valid samples")
    b_out = _outputs(base, aligned)
    natural = {k: white_noise_sigma(np.where(good, v, np.nan), lag) for k, v in b_out.items()}

    def run(srcs, seed_k):
        rng = np.random.default_rng(seed_k)
        pa = perturb(aligned, base, inst, sigmas, srcs, rng)
        out = _outputs(estimator.estimate_aligned(pa, inst), aligned)
        res = {}
        for k, v in out.items():
            tot = white_noise_sigma(np.where(good, v, np.nan), lag)
            res[k] = math.sqrt(max(tot**2 - natural[k] ** 2, 0.0))
        return res

    result = {"combined": run(tuple(sources), seed), "natural": natural, "per_input": {}}
    if per_input:
        for k, s in enumerate(sources):
            result["per_input"][s] = run((s,), seed + 1 + k)
    return result
