"""Static source error, flow angles and their coupled solution: hand cases and Eq. 11."""

import numpy as np
import pytest

from wind_node.physics import airdata, flow_angles, static_error
from wind_node.physics.installation import Installation


def test_k_factor_indicated_angle_mallaun_eq13():
    inst = Installation()
    # dp_alpha 100 Pa over q 2000 Pa at Ma 0.2: alpha_i = 0.05 / (0.0789 + 0.0001*0.2) deg
    a, b = flow_angles.indicated_angles(100.0, -50.0, 2000.0, 0.2, inst)
    assert a == pytest.approx(0.05 / 0.07892)
    assert b == pytest.approx(-0.025 / 0.07892)


def test_gain_and_offset_eq5():
    inst = Installation(alpha_gain=0.78, alpha_offset_deg=2.5, beta_gain=1.04, beta_offset_deg=-0.3)
    a, b = flow_angles.corrected_angles(4.0, 2.0, inst)
    assert np.degrees(a) == pytest.approx(0.78 * 4 + 2.5)
    assert np.degrees(b) == pytest.approx(1.04 * 2 - 0.3)


def test_aventech_model_table1():
    # Delene & Kruse Eqs. 1-3 with the 21 March constants, ratios 0.1 and -0.05
    c = (0.525, 7.569, -1.347, 1.447, 2.085, 11.571, 0.132, -0.0436, 0.0463)
    inst = Installation(flow_angle_model="aventech", aventech_coefficients=c)
    q = 4000.0
    a, b = flow_angles.indicated_angles(0.1 * q, -0.05 * q, q, 0.3, inst)
    assert a == pytest.approx(0.525 + 7.569 * 0.1 - 1.347 * -0.05)
    assert b == pytest.approx(1.447 + 2.085 * 0.1 + 11.571 * -0.05)
    cp = flow_angles.aventech_pressure_coefficient(0.1 * q, -0.05 * q, q, inst)
    assert cp == pytest.approx(0.132 - 0.0436 * 0.1 + 0.0463 * -0.05)


def test_radome_model_ncar_akrd_form():
    # NCAR akrd.c GV radome: alpha = 4.6049 + (ADIFR/QC)(18.4376 + 6.7646 M)
    inst = Installation(
        flow_angle_model="radome", radome_alpha=(4.6049, 18.4376, 6.7646), radome_beta=(-0.05288, 21.155, 0.0)
    )
    a, b = flow_angles.indicated_angles(-20.0, 3.0, 100.0, 0.75, inst)
    assert a == pytest.approx(4.6049 - 0.2 * (18.4376 + 6.7646 * 0.75))
    assert b == pytest.approx(-0.05288 + 0.03 * 21.155)


def forward(inst, p_s, q_c, alpha_i, beta_i, T_s, rh):
    """Readings of the contract's forward relations, written out independently of the solver."""
    R, kappa = airdata.moist_gas(rh, T_s, p_s)
    ma = np.sqrt(2 / (kappa - 1) * ((1 + q_c / p_s) ** ((kappa - 1) / kappa) - 1))
    dps = (
        sum(c * q_c**i for i, c in enumerate(inst.static_error_poly))
        + sum(c * beta_i**i for i, c in enumerate(inst.static_error_beta_poly))
        + sum(c * alpha_i**i for i, c in enumerate(inst.static_error_alpha_poly))
    )
    s = inst.stagnation_loss
    f = 1 - s * (np.radians(alpha_i) ** 2 + np.radians(beta_i) ** 2)
    if inst.flow_angle_model == "aventech":
        # D&K Eqs. 1-2 solved for the ratios dp/q_ci; Eq. 3's C_p q_ci adds to the static error,
        # so q_ci = (q_c - dps - C_p q_ci) f
        a0, aa, ab, b0, ba, bb, c0, ca, cb = inst.aventech_coefficients
        det = aa * bb - ab * ba
        r_a = ((alpha_i - a0) * bb - ab * (beta_i - b0)) / det
        r_b = (aa * (beta_i - b0) - ba * (alpha_i - a0)) / det
        cp = c0 + ca * r_a + cb * r_b
        q_ci = (q_c - dps) * f / (1 + cp * f)
        dps = dps + cp * q_ci
    else:
        q_ci = (q_c - dps) * f
        if inst.flow_angle_model == "radome":  # NCAR akrd form: angle = c0 + (dp/q_ci)(c1 + c2 M)
            (a0, a1, a2), (b0, b1, b2) = inst.radome_alpha, inst.radome_beta
            r_a, r_b = (alpha_i - a0) / (a1 + a2 * ma), (beta_i - b0) / (b1 + b2 * ma)
        else:
            K = inst.k_factor[0] + inst.k_factor[1] * ma
            r_a, r_b = alpha_i * K, beta_i * K
    T_total = T_s * (1 + inst.temperature_recovery * (kappa - 1) / 2 * ma**2)
    return dict(
        p_si=p_s + dps,
        q_ci=q_ci,
        dp_alpha=r_a * q_ci,
        dp_beta=r_b * q_ci,
        T_total=T_total,
        tas=np.sqrt(2 * kappa / (kappa - 1) * R * T_s * ((1 + q_c / p_s) ** ((kappa - 1) / kappa) - 1)),
    )


@pytest.mark.parametrize(
    "inst",
    [
        Installation(),
        Installation(
            static_error_poly=(40.0, 0.06, 0.0, 0.0),
            static_error_beta_poly=(11.25, -9.29, -1.96),
            temperature_recovery=0.98,
        ),
        Installation(
            static_error_poly=(-30.0, 0.08, 2e-6, -1e-10),
            static_error_alpha_poly=(5.0, -3.0, 0.5),
            static_error_beta_poly=(0.0, 2.0, -3.0),
            stagnation_loss=0.8,
            temperature_recovery=0.95,
            k_factor=(0.08, -0.002),
        ),
        Installation(  # Delene & Kruse's form (its 21 March coefficients) with every effect on
            flow_angle_model="aventech",
            aventech_coefficients=(0.525, 7.569, -1.347, 1.447, 2.085, 11.571, 0.132, -0.0436, 0.0463),
            static_error_poly=(-30.0, 0.08, 2e-6, -1e-10),
            static_error_alpha_poly=(5.0, -3.0, 0.5),
            static_error_beta_poly=(0.0, 2.0, -3.0),
            stagnation_loss=0.8,
            temperature_recovery=0.95,
        ),
        Installation(  # NCAR's GV radome form with every effect on
            flow_angle_model="radome",
            radome_alpha=(4.6049, 18.4376, 6.7646),
            radome_beta=(-0.05288, 21.155, 0.0),
            static_error_poly=(40.0, 0.06, 0.0, 0.0),
            static_error_alpha_poly=(5.0, -3.0, 0.5),
            static_error_beta_poly=(11.25, -9.29, -1.96),
            stagnation_loss=0.8,
            temperature_recovery=0.95,
        ),
    ],
    ids=["plain", "k_factor_polys", "k_factor_all", "aventech_all", "radome_all"],
)
def test_coupled_solution_inverts_the_forward_relations(inst):
    rng = np.random.default_rng(11)
    n = 1000
    p_s = rng.uniform(50000, 101000, n)
    q_c = rng.uniform(800, 6000, n)
    alpha_i, beta_i = rng.uniform(-8, 10, n), rng.uniform(-9, 9, n)
    T_s, rh = rng.uniform(240, 305, n), rng.uniform(0, 1, n)
    r = forward(inst, p_s, q_c, alpha_i, beta_i, T_s, rh)
    out = static_error.solve_air_data(
        r["p_si"], r["q_ci"], r["dp_alpha"], r["dp_beta"], r["T_total"], rh, inst
    )
    np.testing.assert_allclose(out["p_s"], p_s, atol=1e-4)
    np.testing.assert_allclose(out["q_c"], q_c, atol=1e-4)
    np.testing.assert_allclose(out["alpha_i"], alpha_i, atol=1e-7)
    np.testing.assert_allclose(out["beta_i"], beta_i, atol=1e-7)
    np.testing.assert_allclose(out["T_s"], T_s, atol=1e-6)
    np.testing.assert_allclose(out["tas"], r["tas"], atol=1e-5)


def test_total_pressure_conserved_eq11():
    inst = Installation(
        static_error_poly=(40.0, 0.06, 0.0, 0.0), static_error_beta_poly=(11.25, -9.29, -1.96)
    )
    out = static_error.solve_air_data(
        np.array([70000.0]),
        np.array([3000.0]),
        np.array([300.0]),
        np.array([-150.0]),
        np.array([285.0]),
        np.array([0.4]),
        inst,
    )
    assert out["p_s"][0] + out["q_c"][0] == pytest.approx(73000.0, abs=1e-9)
    assert out["dps"][0] == pytest.approx(70000.0 - out["p_s"][0])


def test_moist_air_switch():
    # dry processing is the textbook isentropic formula with gamma = c_pd/c_vd; moist air is lighter,
    # so the same pressures mean a faster aircraft (the humidity effect of the contract)
    args = [np.array([x]) for x in (90000.0, 4000.0, 0.0, 0.0, 303.0, 0.9)]
    moist = static_error.solve_air_data(*args, Installation())["tas"][0]
    dry = static_error.solve_air_data(*args, Installation(moist_air=False))["tas"][0]
    g = 1004.67 / (1004.67 - 287.05)
    M2 = 2 / (g - 1) * ((1 + 4000 / 90000) ** ((g - 1) / g) - 1)
    T = 303.0 / (1 + (g - 1) / 2 * M2)
    assert dry == pytest.approx(np.sqrt(M2 * g * 287.05 * T), rel=1e-12)
    assert 0.004 < (moist - dry) / dry < 0.009
