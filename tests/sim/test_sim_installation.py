"""Each installation parameter, switched on alone, changes exactly the readings it should and
nothing else; the changed readings obey the contract's definition of the parameter."""

import math

import numpy as np
import pytest
from sim_helpers import make_config, run

from wind_node.analysis.sim import Atmosphere, Turbulence, level, pitch_osc, sideslip, turn, yaw_osc
from wind_node.physics.installation import Installation

SEGS = [
    level(5),
    turn(90, 25),
    pitch_osc(3),
    yaw_osc(3),
    sideslip((6.0, -6.0), hold_s=8, between_s=4),
    level(3),
]
ATM = Atmosphere(rh=0.6, wind_profile=((0.0, 7.0, 230.0),), turbulence=Turbulence.isotropic(0.8, 200.0))
STREAM_COLS = {s: None for s in ("probe", "temperature", "humidity", "attitude", "velocity", "fix")}


def sim(**inst):
    return run(make_config(SEGS, inst=Installation(**inst), atm=ATM, seed=11))


@pytest.fixture(scope="module")
def base():
    return sim()


def changed(a, b):
    """Set of 'stream.column' that differ between two results."""
    out = set()
    for s, cols in a.streams.items():
        for c, v in cols.items():
            if not np.array_equal(v, b.streams[s][c]):
                out.add(f"{s}.{c}")
    return out


def K(res):
    return 0.0789 + 0.0001 * res.truth["mach"]


def test_base_is_neutral(base):
    pr, tr = base.streams["probe"], base.truth
    assert np.allclose(pr["p_si"], tr["p_s"], atol=1e-9)
    assert np.allclose(pr["q_ci"], tr["q_c"], atol=1e-9)
    assert np.allclose(pr["dp_alpha"] / (K(base) * pr["q_ci"]), np.degrees(tr["alpha"]), atol=1e-9)
    assert np.allclose(pr["dp_beta"] / (K(base) * pr["q_ci"]), np.degrees(tr["beta"]), atol=1e-9)


def test_k_factor(base):
    r = sim(k_factor=(0.09, 0.002))
    assert changed(base, r) == {"probe.dp_alpha", "probe.dp_beta"}
    ratio = (0.09 + 0.002 * base.truth["mach"]) / K(base)
    assert np.allclose(r.streams["probe"]["dp_alpha"], base.streams["probe"]["dp_alpha"] * ratio, rtol=1e-12)


def test_alpha_gain_and_offset(base):
    r = sim(alpha_gain=0.78, alpha_offset_deg=2.5)
    assert changed(base, r) == {"probe.dp_alpha"}
    pr = r.streams["probe"]
    a_i = pr["dp_alpha"] / (K(r) * pr["q_ci"])
    assert np.allclose(0.78 * a_i + 2.5, np.degrees(r.truth["alpha"]), atol=1e-9)


def test_beta_gain_and_offset(base):
    r = sim(beta_gain=1.04, beta_offset_deg=-0.7)
    assert changed(base, r) == {"probe.dp_beta"}
    pr = r.streams["probe"]
    b_i = pr["dp_beta"] / (K(r) * pr["q_ci"])
    assert np.allclose(1.04 * b_i - 0.7, np.degrees(r.truth["beta"]), atol=1e-9)


def test_static_error_poly_conserves_total_pressure(base):
    c = (30.0, 0.09, -4e-6, 1e-10)
    r = sim(static_error_poly=c)
    assert changed(base, r) == {"probe.p_si", "probe.q_ci", "probe.dp_alpha", "probe.dp_beta"}
    pr, tr = r.streams["probe"], r.truth
    q = tr["q_c"]
    dps = c[0] + c[1] * q + c[2] * q**2 + c[3] * q**3
    assert np.allclose(pr["p_si"] - tr["p_s"], dps, atol=1e-9)
    assert 150.0 < dps.mean() < 400.0
    # p_t = p_si + q_ci is conserved; the flow-angle ratios dp/q_ci do not change
    bp = base.streams["probe"]
    assert np.allclose(pr["p_si"] + pr["q_ci"], bp["p_si"] + bp["q_ci"], rtol=0, atol=1e-8)
    assert np.allclose(pr["dp_alpha"] / pr["q_ci"], bp["dp_alpha"] / bp["q_ci"], rtol=1e-12)


def test_static_error_beta_poly(base):
    b = (0.0, -10.0, -1.63)
    r = sim(static_error_beta_poly=b)
    assert changed(base, r) == {"probe.p_si", "probe.q_ci", "probe.dp_alpha", "probe.dp_beta"}
    pr, tr = r.streams["probe"], r.truth
    bi = np.degrees(tr["beta"])  # unit gain, zero offset: beta_i = beta
    assert np.allclose(pr["p_si"] - tr["p_s"], b[1] * bi + b[2] * bi**2, atol=1e-9)
    # asymmetric, Mallaun Fig. 6b: large negative for +7°, small for -7°
    assert (pr["p_si"] - tr["p_s"]).min() < -80.0


def test_static_error_alpha_poly(base):
    a = (5.0, 12.0, 0.0)
    r = sim(static_error_alpha_poly=a)
    pr, tr = r.streams["probe"], r.truth
    assert np.allclose(pr["p_si"] - tr["p_s"], 5.0 + 12.0 * np.degrees(tr["alpha"]), atol=1e-9)
    assert changed(base, r) == {"probe.p_si", "probe.q_ci", "probe.dp_alpha", "probe.dp_beta"}


def test_stagnation_loss(base):
    r = sim(stagnation_loss=2.0)
    assert changed(base, r) == {"probe.q_ci", "probe.dp_alpha", "probe.dp_beta"}
    pr, tr = r.streams["probe"], r.truth
    f = 1.0 - 2.0 * (tr["alpha"] ** 2 + tr["beta"] ** 2)  # angles in radians
    assert np.allclose(pr["q_ci"], tr["q_c"] * f, rtol=1e-12)
    assert np.allclose(
        pr["dp_beta"] / pr["q_ci"],
        base.streams["probe"]["dp_beta"] / base.streams["probe"]["q_ci"],
        rtol=1e-12,
    )


def test_temperature_recovery(base):
    r = sim(temperature_recovery=0.9)
    assert changed(base, r) == {"temperature.T_total"}
    Tb = base.streams["temperature"]["T_total"]
    Tr = r.streams["temperature"]["T_total"]
    idx = np.searchsorted(base.truth["t"], base.streams["temperature"]["t"])
    Ts = base.truth["T_s"][idx]
    assert np.allclose((Tr - Ts) / (Tb - Ts), 0.9, rtol=1e-9)  # base recovery is 1


def test_heading_offset(base):
    r = sim(heading_offset_deg=1.5)
    assert changed(base, r) == {"attitude.heading"}
    d = (
        np.mod(r.streams["attitude"]["heading"] - base.streams["attitude"]["heading"] + math.pi, 2 * math.pi)
        - math.pi
    )
    assert np.allclose(d, math.radians(1.5), atol=1e-12)
    assert np.all((r.streams["attitude"]["heading"] >= 0) & (r.streams["attitude"]["heading"] < 2 * math.pi))


def test_pressure_delay_shifts_probe_only(base):
    d = 0.05  # 5 probe samples
    r = sim(pressure_delay_s=d)
    assert changed(base, r) == {"probe.p_si", "probe.q_ci", "probe.dp_alpha", "probe.dp_beta"}
    for c in ("p_si", "q_ci", "dp_alpha", "dp_beta"):
        assert np.allclose(r.streams["probe"][c][5:], base.streams["probe"][c][:-5], rtol=1e-12, atol=1e-9), c
    assert np.array_equal(r.streams["probe"]["t"], base.streams["probe"]["t"])
    assert np.allclose(r.truth["t"], base.truth["t"] - d, atol=1e-6)


def test_lever_arm(base):
    L = (3.2, -2.5, 0.6)
    r = sim(lever_arm=L)
    ch = changed(base, r)
    # (RH is uniform with height here, so the humidity reading does not change)
    assert ch == {"probe.p_si", "probe.q_ci", "probe.dp_alpha", "probe.dp_beta", "temperature.T_total"}
    # INS streams are those of the reference point and do not change
    assert not any(c.startswith(("attitude", "velocity", "fix")) for c in ch)
    tr = r.truth
    # probe below the INS point in level flight: rho*g*dz more static pressure
    lv = slice(0, 400)
    dp = r.streams["probe"]["p_si"][lv] - base.streams["probe"]["p_si"][lv]
    rho = tr["p_s"][lv] / (287.05 * tr["T_s"][lv])  # the sim's hydrostatics use dry R
    th = tr["pitch"][0]
    dz = -3.2 * math.sin(th) + 0.6 * math.cos(th)  # down component of L (3rd row of T)
    assert np.allclose(dp, rho * 9.80665 * dz, rtol=1e-3)
    # in a right turn (laminar air) the probe under the left, outer wing moves faster:
    # TAS at the probe rises by (ω × L)·ua/|ua|, mostly (ω × L)_x = q·L_z − r·L_y
    lam = Atmosphere(rh=0.6)
    a = run(make_config([level(2), turn(90, 25)], atm=lam))
    b = run(make_config([level(2), turn(90, 25)], atm=lam, inst=Installation(lever_arm=L)))
    m = np.abs(np.degrees(a.truth["roll"])) > 24.9
    d_tas = b.truth["tas"][m] - a.truth["tas"][m]
    assert np.all(d_tas > 0.1)
    ta = a.truth
    w = np.stack([ta["p"], ta["q"], ta["r"]], axis=1)[m]
    ua = np.stack([ta["ua_x"], ta["ua_y"], ta["ua_z"]], axis=1)[m]
    expect = np.sum(np.cross(w, np.array(L)) * ua, axis=1) / ta["tas"][m]
    assert np.allclose(d_tas, expect, rtol=3e-3)


def test_moist_air_flag_is_processing_only(base):
    r = sim(moist_air=False)
    assert changed(base, r) == set()


def test_aventech_model_obeys_delene_kruse_eqs():
    # Delene & Kruse Table 1, 21 March 2009
    co = (0.525, 7.569, -1.347, 1.447, 2.085, 11.571, 0.132, -0.0436, 0.0463)
    r = sim(flow_angle_model="aventech", aventech_coefficients=co)
    pr, tr = r.streams["probe"], r.truth
    ra, rb = pr["dp_alpha"] / pr["q_ci"], pr["dp_beta"] / pr["q_ci"]
    a0, aa, ab, b0, ba, bb, c0, ca, cb = co
    assert np.allclose(a0 + ra * aa + rb * ab, np.degrees(tr["alpha"]), atol=1e-9)  # Eq. 1
    assert np.allclose(b0 + ra * ba + rb * bb, np.degrees(tr["beta"]), atol=1e-9)  # Eq. 2
    cp = c0 + ra * ca + rb * cb  # Eq. 3
    assert np.allclose(pr["p_si"] - tr["p_s"], cp * pr["q_ci"], atol=1e-8)
    assert np.allclose(pr["p_si"] + pr["q_ci"], tr["p_s"] + tr["q_c"], atol=1e-8)


def test_radome_model():
    ra_c, rb_c = (4.6049, 18.4376, 6.7646), (-0.05288, 21.155, 0.0)  # NCAR GV (peer notes)
    r = sim(flow_angle_model="radome", radome_alpha=ra_c, radome_beta=rb_c)
    pr, tr = r.streams["probe"], r.truth
    M = tr["mach"]
    a = ra_c[0] + pr["dp_alpha"] / pr["q_ci"] * (ra_c[1] + ra_c[2] * M)
    b = rb_c[0] + pr["dp_beta"] / pr["q_ci"] * (rb_c[1] + rb_c[2] * M)
    assert np.allclose(a, np.degrees(tr["alpha"]), atol=1e-9)
    assert np.allclose(b, np.degrees(tr["beta"]), atol=1e-9)
