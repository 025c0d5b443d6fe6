"""Air data of the simulator against analytic cases and published tables."""

import math

import numpy as np
import pytest
from sim_helpers import in_window, make_config, run

from wind_node.analysis.sim import Atmosphere, Rates, e_sat, level, moist_air, turn
from wind_node.physics.installation import Installation

R_D, CP_D = 287.05, 1004.67


def independent_moist(p, T, rh):
    """R and κ of moist air written out here (Bolton e_s; nimbus gas_const.c form)."""
    e = rh * 611.2 * np.exp(17.67 * (T - 273.15) / (T - 29.65))
    x = e / p
    fr = 1.0 / (1.0 + (18.01528 / 28.9645 - 1.0) * x)
    R = R_D * fr
    cv = (CP_D - R_D) * fr * (1 + x / 5)
    cp = CP_D * fr * (1 + x / 7)
    return R, cp / cv


def mallaun_eq2(q_c, p_s, T_s, R, k):
    """TAS, Mallaun et al. (2015) Eq. 2."""
    return np.sqrt(2.0 * k / (k - 1.0) * R * T_s * ((1.0 + q_c / p_s) ** ((k - 1.0) / k) - 1.0))


def test_isa_table_values():
    atm = Atmosphere()  # p0 101325 Pa, T0 288.15 K, -6.5 K/km at sea level
    # ICAO standard atmosphere table: 1000 m 89874.6 Pa / 281.65 K; 3000 m 70108.5 Pa / 268.65 K
    assert atm.pressure(1000.0) == pytest.approx(89874.6, abs=5.0)
    assert atm.pressure(3000.0) == pytest.approx(70108.5, abs=5.0)
    assert atm.temperature(3000.0) == pytest.approx(268.65, abs=1e-9)
    # hydrostatic: dp/dh = -rho g
    h = 2000.0
    dpdh = atm.pressure(h + 0.5) - atm.pressure(h - 0.5)
    assert dpdh == pytest.approx(-atm.density(h) * 9.80665, rel=1e-6)


def test_saturation_vapour_pressure_table():
    # WMO / Buck tables: 0 °C 611.2 Pa, 20 °C 2339 Pa, 30 °C 4246 Pa
    assert e_sat(273.15) == pytest.approx(611.2, rel=1e-9)
    assert e_sat(293.15) == pytest.approx(2339.0, rel=3e-3)
    assert e_sat(303.15) == pytest.approx(4246.0, rel=3e-3)


def test_moist_gas_constants():
    R, k, cp, cv = moist_air(90000.0, 300.0, 0.0)
    assert R == pytest.approx(R_D) and k == pytest.approx(CP_D / (CP_D - R_D))
    R1, k1, _, _ = moist_air(90000.0, 300.0, 1.0)
    assert R1 > R and k1 < k  # water vapour is lighter and has more degrees of freedom
    R2, k2 = independent_moist(90000.0, 300.0, 1.0)
    assert R1 == pytest.approx(R2, rel=1e-12) and k1 == pytest.approx(k2, rel=1e-12)


def test_qc_round_trip_mallaun_eq2():
    atm = Atmosphere(rh=0.8, T0=298.15)
    res = run(make_config([level(5), turn(90, 25), level(5)], atm=atm, alt=800.0))
    tr = res.truth
    R, k = independent_moist(tr["p_s"], tr["T_s"], tr["rh"])
    assert np.allclose(mallaun_eq2(tr["q_c"], tr["p_s"], tr["T_s"], R, k), tr["tas"], rtol=1e-12, atol=0)
    # Mach from the same gas: Ma = TAS / sqrt(κ R T)
    assert np.allclose(tr["mach"], tr["tas"] / np.sqrt(k * R * tr["T_s"]), rtol=1e-12)
    # with a neutral installation the probe reads exactly p_s and q_c
    pr = res.streams["probe"]
    assert np.allclose(pr["p_si"], tr["p_s"], rtol=0, atol=1e-9)
    assert np.allclose(pr["q_ci"], tr["q_c"], rtol=0, atol=1e-9)
    # a dry-air TAS from the same pressures would be wrong by a measurable amount
    tas_dry = mallaun_eq2(tr["q_c"], tr["p_s"], tr["T_s"], R_D, CP_D / (CP_D - R_D))
    assert np.mean(tr["tas"] - tas_dry) > 0.1


def test_pure_headwind_adds_to_ground_speed():
    atm = Atmosphere(wind_profile=((0.0, 12.0, 0.0),))  # 12 m/s from the north
    res = run(
        make_config(
            [level(10)], atm=atm, heading_deg=0.0, follow=False, inst=Installation(lever_arm=(3.2, -2.5, 0.6))
        )
    )
    tr = res.truth
    gs = np.hypot(tr["v_n"], tr["v_e"])
    assert np.allclose(tr["tas"], gs + 12.0, atol=1e-9)
    assert np.allclose(tr["v"], -12.0) and np.allclose(tr["u"], 0.0, atol=1e-12)
    assert np.max(np.abs(tr["beta"])) < 1e-12


def test_crosswind_from_the_right_gives_positive_beta():
    atm = Atmosphere(wind_profile=((0.0, 8.0, 90.0),))  # from the east = from the right
    res = run(make_config([level(10)], atm=atm, heading_deg=0.0, follow=False))
    tr = res.truth
    V = np.hypot(tr["v_n"], tr["v_e"])
    # body axes pitched by θ: u_b = V cosθ, v_b = 8 → tanβ = 8/(V cosθ)
    assert np.allclose(np.tan(tr["beta"]), 8.0 / (V * np.cos(tr["pitch"])), rtol=1e-12)
    assert np.all(tr["beta"] > 0)
    assert np.all(res.streams["probe"]["dp_beta"] > 0)  # positive for positive β (contract)
    # flying relative to the wind instead, the aircraft crabs and β stays zero
    res2 = run(make_config([level(10)], atm=atm, heading_deg=0.0, follow=True))
    assert np.max(np.abs(res2.truth["beta"])) < 1e-12
    track = np.degrees(np.arctan2(res2.truth["v_e"], res2.truth["v_n"]))
    # the nose keeps the programme heading; the wind drifts the track by atan(8/70)
    assert np.allclose(np.degrees(res2.truth["heading"]), 0.0, atol=1e-9)
    assert np.allclose(track, -math.degrees(math.atan(8.0 / 70.0)), atol=1e-6)


def test_updraft_increases_alpha():
    base = run(make_config([level(10)]))
    up = run(make_config([level(10)], atm=Atmosphere(w_mean=2.0)))
    tr = up.truth
    assert np.allclose(tr["w"], 2.0)
    assert np.allclose(tr["pitch"], base.truth["pitch"], atol=0)  # the aircraft does not follow
    d = tr["alpha"] - tr["pitch"]
    assert np.allclose(d, np.arctan2(2.0, 70.0), atol=1e-12)
    assert np.all(up.streams["probe"]["dp_alpha"] > base.streams["probe"]["dp_alpha"])


def test_total_and_static_temperature():
    inst = Installation(temperature_recovery=0.97, lever_arm=(0.0, 0.0, 1.0))
    atm = Atmosphere(T0=290.0, lapse_rate=-0.0065, ground_alt=200.0, rh=0.4)
    res = run(
        make_config([level(4), turn(60, 25)], inst=inst, atm=atm, alt=1200.0, rates=Rates(temperature=20.0))
    )
    tr, temp = res.truth, res.streams["temperature"]
    # the temperature grid is every 5th probe sample
    idx = np.searchsorted(tr["t"], temp["t"])
    assert np.allclose(tr["t"][idx], temp["t"], atol=1e-6)
    Ts, M, k = tr["T_s"][idx], tr["mach"][idx], tr["kappa"][idx]
    assert np.allclose(temp["T_total"], Ts * (1 + 0.97 * (k - 1) / 2 * M**2), rtol=1e-12)
    assert np.allclose(tr["T_s"], 290.0 - 0.0065 * (tr["alt_probe"] - 200.0), rtol=1e-12)
    # the probe 1 m below the INS point sees the air 1 m lower in level flight
    lv = in_window(res, "level")
    assert np.allclose(tr["alt"][lv] - tr["alt_probe"][lv], np.cos(tr["pitch"][lv]), atol=1e-9)
