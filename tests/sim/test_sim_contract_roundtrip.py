"""Round trip readings → truth through an inversion of INTERFACE.md written here (independent
of both the simulator and the estimator): Mallaun Eqs. 1–3, 13–14, the contract's static-error
and stagnation definitions, Lenschow's matrix as printed by Delene & Kruse. If the simulator
applied a parameter with the wrong sign or sense, the wind would not come back."""

import math

import numpy as np
import pytest

from wind_node.analysis.sim import CARAVAN_INSTALLATION, Rates, get_scenario, simulate

R_D, CP_D, EPS = 287.05, 1004.67, 18.01528 / 28.9645


def gas(p, T, rh):
    x = rh * 611.2 * np.exp(17.67 * (T - 273.15) / (T - 29.65)) / p
    fr = 1.0 / (1.0 + (EPS - 1.0) * x)
    cv = (CP_D - R_D) * fr * (1 + x / 5)
    cp = CP_D * fr * (1 + x / 7)
    return R_D * fr, cp / cv


def poly(c, x):
    return sum(ci * x**i for i, ci in enumerate(c))


def invert(streams, inst):
    pr, at, ve = streams["probe"], streams["attitude"], streams["velocity"]
    Tt, rh = streams["temperature"]["T_total"], streams["humidity"]["rh"]
    p_si, q_ci, dpa, dpb = pr["p_si"], pr["q_ci"], pr["dp_alpha"], pr["dp_beta"]
    k0, k1 = inst.k_factor
    dps = np.zeros_like(p_si)
    T_s = Tt.copy()
    mach = np.full_like(p_si, 0.2)
    for _ in range(30):
        K = k0 + k1 * mach
        a_i = dpa / (K * q_ci)
        b_i = dpb / (K * q_ci)
        f = 1.0 - inst.stagnation_loss * (np.radians(a_i) ** 2 + np.radians(b_i) ** 2)
        p_s = p_si - dps
        q_c = q_ci / f + dps
        R, k = gas(p_s, T_s, rh)
        mach = np.sqrt(2 / (k - 1) * ((1 + q_c / p_s) ** ((k - 1) / k) - 1))
        T_s = Tt / (1 + inst.temperature_recovery * (k - 1) / 2 * mach**2)
        q_c_new = q_c
        dps = (
            poly(inst.static_error_poly, q_c_new)
            + poly(inst.static_error_beta_poly, b_i)
            + poly(inst.static_error_alpha_poly, a_i)
        )
    alpha = np.radians(inst.alpha_gain * a_i + inst.alpha_offset_deg)
    beta = np.radians(inst.beta_gain * b_i + inst.beta_offset_deg)
    tas = np.sqrt(2 * k / (k - 1) * R * T_s * ((1 + q_c / p_s) ** ((k - 1) / k) - 1))  # Eq. 2
    D = np.sqrt(1 + np.tan(alpha) ** 2 + np.tan(beta) ** 2)
    tas_f = tas / D * np.stack([np.ones_like(tas), np.tan(beta), np.tan(alpha)])  # Eq. 3
    phi, th = at["roll"], at["pitch"]
    psi = at["heading"] - math.radians(inst.heading_offset_deg)
    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th)
    cp, sp = np.cos(psi), np.sin(psi)
    T = np.array(
        [
            [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * st * cf],
            [sp * ct, cp * cf + sp * st * sf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )
    om = np.stack([at["p"], at["q"], at["r"]])
    L = np.array(inst.lever_arm)[:, None]
    oxl = np.stack([om[1] * L[2] - om[2] * L[1], om[2] * L[0] - om[0] * L[2], om[0] * L[1] - om[1] * L[0]])
    gs = np.stack([ve["v_n"], ve["v_e"], ve["v_d"]])
    wind = gs - np.einsum("ijn,jn->in", T, tas_f) + np.einsum("ijn,jn->in", T, oxl)  # Eq. 1
    return {
        "u": wind[1],
        "v": wind[0],
        "w": -wind[2],
        "tas": tas,
        "alpha": alpha,
        "beta": beta,
        "p_s": p_s,
        "q_c": q_c,
        "T_s": T_s,
        "mach": mach,
    }


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"heading_offset_deg": 0.8, "stagnation_loss": 1.5, "static_error_alpha_poly": (3.0, 8.0, 0.5)},
    ],
)
def test_readings_invert_to_truth(changes):
    inst = CARAVAN_INSTALLATION.replace(**changes)
    cfg = get_scenario(
        "demo",
        seed=2,
        duration_scale=0.5,
        noise=False,
        installation=inst,
        rates=Rates(probe=100, ins=100, fix=10, temperature=100, humidity=100),
    )
    res = simulate(cfg)
    out = invert(res.streams, inst)
    tr = res.truth
    for k, tol in (
        ("u", 1e-6),
        ("v", 1e-6),
        ("w", 1e-6),
        ("tas", 1e-7),
        ("alpha", 1e-9),
        ("beta", 1e-9),
        ("p_s", 1e-6),
        ("q_c", 1e-6),
        ("T_s", 1e-8),
        ("mach", 1e-9),
    ):
        assert np.max(np.abs(out[k] - tr[k])) < tol, k
    # the flight had manoeuvres, turbulence and a real static error to undo
    assert np.ptp(tr["w"]) > 1.0 and np.abs(np.degrees(tr["roll"])).max() > 20
    assert (res.streams["probe"]["p_si"] - tr["p_s"]).mean() > 100.0


def test_wrong_installation_gives_wrong_wind():
    """The inversion is sensitive: a 0.5° alpha offset error shows as ~0.6 m/s in w."""
    inst = CARAVAN_INSTALLATION
    cfg = get_scenario(
        "level",
        seed=2,
        duration_scale=0.1,
        noise=False,
        rates=Rates(probe=100, ins=100, fix=10, temperature=100, humidity=100),
    )
    res = simulate(cfg)
    out = invert(res.streams, inst.replace(alpha_offset_deg=inst.alpha_offset_deg + 0.5))
    dw = out["w"] - res.truth["w"]
    # Mallaun Eq. 4: w ≈ −TAS·sin(θ − α) + v_v, so dw = +TAS·dα
    assert dw.mean() == pytest.approx(res.truth["tas"].mean() * math.radians(0.5), rel=0.05)
