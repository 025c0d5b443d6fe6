"""The per-sample wind covariance is a promise (/wind's covariance, ``var_u``, ``var_v``,
``var_w``): how often the simulator's true wind lies within ±2σ of the estimate, measured.

1. White sensor noise only (the simulator's noise equal to the stated input σ, no calibration
   error stated or simulated): the linearised propagation must give z = (estimate − truth)/σ of
   unit rms and ±2σ coverage at the Gaussian 95.4 %, two-sided (an overstated σ fails too).
2. The calibration errors the default σ state (Mallaun et al. 2015 Sect. 4: static source 10 Pa,
   α offset 0.1°, β offset 0.2°, α 5 %, β gain 1 %) drawn once per flight as the simulator's true
   installation, the white noise beside them: the errors of u and v within ±2σ in about 95 % of
   the flights; w is conservative (the 5 % α term scales with α, a gain error only with α_i:
   measured rms z 0.63, coverage 40/40), so only its lower side is held.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from wind_node.analysis.sim import get_scenario, simulate
from wind_node.io.parsers.ins_assembly import RatesFromAttitude
from wind_node.physics import pipeline
from wind_node.physics.covariance import InputSigmas


def _z(res, air, c: str) -> np.ndarray:
    truth = np.interp(air["t"], res.truth["t"], res.truth[c])
    z = (air[c] - truth) / np.sqrt(air[f"var_{c}"])
    return z[np.isfinite(z)]


def _white(nz, **kw) -> InputSigmas:
    return InputSigmas(  # the simulator's own white noise, nothing else
        p_s=nz.p_si,
        q_c=nz.q_ci,
        static_source=0.0,
        dp_alpha=nz.dp,
        dp_beta=nz.dp,
        T_total=nz.T_total,
        rh=nz.rh,
        roll_deg=nz.roll_pitch_deg,
        pitch_deg=nz.roll_pitch_deg,
        heading_deg=nz.heading_deg,
        v_ne=nz.velocity,
        v_d=nz.velocity,
        alt=nz.position,
        alpha_offset_deg=0.0,
        beta_offset_deg=0.0,
        alpha_rel=0.0,
        beta_rel=0.0,
        **kw,
    )


def test_white_noise_propagates_to_unit_z() -> None:
    cfg = get_scenario("demo", seed=5, duration_scale=0.3)
    res = simulate(cfg)
    air = pipeline.estimate_streams(res.streams, res.installation, _white(cfg.noise))
    for c in "uvw":
        z = _z(res, air, c)
        assert z.size > 10_000
        # ~12 500 independent samples: the binomial 3-sigma band about 95.45 % is +-0.6 %
        inside = float(np.mean(np.abs(z) <= 2.0))
        assert 0.945 <= inside <= 0.965, (c, inside)
        assert 0.95 <= float(np.sqrt(np.mean(z * z))) <= 1.05, c


def test_rates_from_the_attitude_series_are_in_the_covariance() -> None:
    """An INS without body rates (the drivers' ``rates_from_attitude``): the rates of each step
    of the simulator's noisy attitude (white, Table 3's 0.004 deg / 0.01 deg at 100 Hz: ~0.01 and
    0.025 rad/s of rate noise, 0.04-0.08 m/s of wind through the 4-m lever arm) replace its
    gyro's, and ``uncertainty.rates_from_attitude_step_s`` states the term: z of unit rms again
    (a little below); left out, u and v are overconfident."""
    cfg = get_scenario("demo", seed=5, duration_scale=0.3)
    res = simulate(cfg)
    att = dict(res.streams["attitude"])
    step = float(np.median(np.diff(att["t"])))
    assert step == pytest.approx(0.01, rel=1e-6)
    derive = RatesFromAttitude({})
    rows = [
        derive.step(float(t), *(float(att[k][i]) for k in ("roll", "pitch", "heading")))
        for i, t in enumerate(att["t"])
    ]
    assert rows[:2] == [None, None] and all(r is not None for r in rows[2:])
    for j, k in enumerate("pqr"):
        att[k] = np.array([math.nan if r is None else r[j] for r in rows])
    streams = {**res.streams, "attitude": att}
    z_rms = {}
    for stated in (step, 0.0):
        air = pipeline.estimate_streams(
            streams, res.installation, _white(cfg.noise, rates_from_attitude_step_s=stated)
        )
        for c in "uvw":
            z = _z(res, air, c)
            assert z.size > 10_000
            z_rms[stated, c] = float(np.sqrt(np.mean(z * z)))
            if stated:
                # slightly conservative (the term's correlation with the attitude's own term is
                # left out): rms z 0.95-1.00 on seeds 5-7, +-2 sigma 95.6-96.5 %
                inside = float(np.mean(np.abs(z) <= 2.0))
                assert 0.945 <= inside <= 0.975, (c, inside)
                assert 0.92 <= z_rms[stated, c] <= 1.05, c
    assert z_rms[0.0, "v"] > 1.15 and z_rms[0.0, "w"] > 1.1, z_rms  # measured 1.32, 1.23


def test_stated_calibration_errors_cover_the_truth() -> None:
    s = InputSigmas()
    rng = np.random.default_rng(20261221)
    mid = {c: [] for c in "uvw"}
    flights = 40
    for k in range(flights):
        cfg = get_scenario("demo", seed=100 + k, duration_scale=0.1)
        nom = cfg.installation
        poly = list(nom.static_error_poly)
        poly[0] += rng.normal(0.0, s.static_source)
        truth = dataclasses.replace(
            nom,
            alpha_offset_deg=nom.alpha_offset_deg + rng.normal(0.0, s.alpha_offset_deg),
            beta_offset_deg=nom.beta_offset_deg + rng.normal(0.0, s.beta_offset_deg),
            alpha_gain=nom.alpha_gain * (1.0 + rng.normal(0.0, s.alpha_rel)),
            beta_gain=nom.beta_gain * (1.0 + rng.normal(0.0, s.beta_rel)),
            static_error_poly=tuple(poly),
        )
        # Table 3's p_s and q_c include the static source's 10 Pa: the white parts are the rest
        noise = dataclasses.replace(
            cfg.noise, p_si=s.p_si_independent, q_ci=math.sqrt(s.q_c**2 - s.static_source**2)
        )
        res = simulate(cfg.replace(installation=truth, noise=noise))
        air = pipeline.estimate_streams(res.streams, nom, s)
        for c in "uvw":
            z = _z(res, air, c)
            mid[c].append(z[z.size // 2])  # one sample a flight: the flights are independent
    cover = {c: float(np.mean(np.abs(np.array(mid[c])) <= 2.0)) for c in "uvw"}
    rms = {c: float(np.sqrt(np.mean(np.array(mid[c]) ** 2))) for c in "uvw"}
    # 40 flights: a 95 % coverage gives 34-40 inside (binomial 99.9 %); rms z near 1 both ways
    for c in "uv":
        assert cover[c] >= 34 / flights, (c, cover)
        assert 0.7 <= rms[c] <= 1.35, (c, rms)
    assert cover["w"] >= 34 / flights and rms["w"] <= 1.35, (cover, rms)
