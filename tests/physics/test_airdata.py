"""Air data against textbook formulas and the NCAR nimbus peer equations."""

import numpy as np
import pytest

from wind_node.physics import airdata


def test_dry_tas_matches_isentropic_mach_formula():
    # ISA sea level, 100 m/s: q_c from the textbook isentropic relation with gamma = 1.4
    gamma, R, T, p = 1.4, 287.05, 288.15, 101325.0
    M = 100.0 / np.sqrt(gamma * R * T)
    q_c = p * ((1 + 0.5 * (gamma - 1) * M**2) ** (gamma / (gamma - 1)) - 1)
    tas = airdata.true_airspeed(q_c, p, T, R, gamma)
    assert tas == pytest.approx(100.0, abs=1e-9)
    assert airdata.mach(q_c, p, gamma) == pytest.approx(M, rel=1e-12)
    assert airdata.dynamic_pressure_from_tas(100.0, p, T, R, gamma) == pytest.approx(q_c, rel=1e-12)


def test_incompressible_limit():
    # at low speed the impact pressure is rho V^2 / 2 (1 + M^2 / 4 + ...)
    p, T = 100000.0, 290.0
    rho = p / (airdata.R_DRY * T)
    M2 = 10.0**2 / (airdata.KAPPA_DRY * airdata.R_DRY * T)
    q = 0.5 * rho * 10.0**2 * (1 + M2 / 4)
    assert airdata.true_airspeed(q, p, T) == pytest.approx(10.0, rel=1e-8)


def test_moist_tas_matches_nimbus_form():
    # nimbus tas.c / gas_const.c, written out here from the peer-equations reference
    p, q, T_total, e = 35000.0, 9000.0, 260.0, 30.0
    eop = e / p
    Fr = 1 / (1 + (18.01528 / 28.9645 - 1) * eop)
    R = 287.05 * Fr
    cv = (1004.67 - 287.05) * Fr * (1 + eop / 5)
    cp = 1004.67 * Fr * (1 + eop / 7)
    M = np.sqrt((2 * cv / R) * (((p + q) / p) ** (R / cp) - 1))
    T = T_total / (1 + 1.0 * M**2 * R / (2 * cv))
    tas_ncar = M * np.sqrt(cp / cv * R * T)
    rh = e / airdata.saturation_vapour_pressure(T)
    Rm, kappa = airdata.moist_gas(rh, T, p)
    assert Rm == pytest.approx(R, rel=1e-12)
    assert kappa == pytest.approx(cp / cv, rel=1e-12)
    ma = airdata.mach(q, p, kappa)
    Ts = airdata.static_temperature(T_total, ma, kappa, 1.0)
    assert Ts == pytest.approx(T, rel=1e-9)
    # nimbus's c_p, c_v of moist air satisfy c_p - c_v = R only to ~1e-6 of the vapour term
    assert airdata.true_airspeed(q, p, Ts, Rm, kappa) == pytest.approx(tas_ncar, rel=1e-9)


def test_moist_gas_constant_matches_virtual_temperature():
    # R_moist = R_d (1 + 0.608 q) to first order in the specific humidity q
    T, p, rh = 300.0, 100000.0, 0.8
    e = rh * airdata.saturation_vapour_pressure(T)
    qv = 0.622 * e / (p - 0.378 * e)
    R, _ = airdata.moist_gas(rh, T, p)
    assert R == pytest.approx(287.05 * (1 + 0.608 * qv), rel=2e-4)


def test_saturation_vapour_pressure_table():
    # WMO table values over water: 611.2 Pa at 0 degC, 2339 Pa at 20 degC, 7384 Pa at 40 degC
    es = airdata.saturation_vapour_pressure(np.array([273.15, 293.15, 313.15]))
    np.testing.assert_allclose(es, [611.2, 2339.0, 7384.0], rtol=4e-3)


def test_recovery_factor():
    # T_total = T_s (1 + r (kappa-1)/2 Ma^2): Ma 0.5, r 1 -> factor 1.05 for dry air
    Ts = airdata.static_temperature(1.05 * 250.0, 0.5, 1.4, 1.0)
    assert Ts == pytest.approx(250.0, rel=1e-12)


def test_hydrostatic_reference():
    # Mallaun: at sea level 0.8 m of height is about 10 Pa
    dp = 101325.0 - airdata.hydrostatic_pressure(101325.0, 0.8, 288.15)
    assert dp == pytest.approx(9.6, abs=0.3)
