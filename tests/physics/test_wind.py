"""The wind equation: signs by hand, an independent rotation, peers' published equations."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wind_node.physics import frames, wind

DEG = np.pi / 180


def run(tas, alpha, beta, roll=0.0, pitch=0.0, heading=0.0, vg=(0, 0, 0), pqr=(0, 0, 0), L=(0, 0, 0)):
    return np.array(
        wind.wind_met(tas, alpha, beta, roll, pitch, heading, vg[0], vg[1], vg[2], pqr[0], pqr[1], pqr[2], L)
    )


def test_headwind():
    # heading north at TAS 100 making 90 m/s over ground: 10 m/s blowing toward the south
    u, v, w = run(100.0, 0.0, 0.0, vg=(90.0, 0.0, 0.0))
    assert (u, v, w) == pytest.approx((0.0, -10.0, 0.0), abs=1e-12)
    assert wind.wind_direction_from_deg(u, v) == pytest.approx(0.0, abs=1e-9)  # from the north


def test_crosswind_from_the_right_gives_positive_beta():
    # heading and track north, a 10 m/s gust from the east (right): the aircraft moves to the right
    # relative to the air, beta = atan(10/100) > 0 by the contract; the wind blows toward the west.
    beta = np.arctan(0.1)
    u, v, w = run(np.hypot(100, 10), 0.0, beta, vg=(100.0, 0.0, 0.0))
    assert (u, v, w) == pytest.approx((-10.0, 0.0, 0.0), abs=1e-9)
    assert wind.wind_direction_from_deg(u, v) == pytest.approx(90.0)


def test_updraft_gives_positive_alpha():
    # level flight, 2 m/s updraft: flow from below, alpha = atan(2/100) > 0, w = +2
    alpha = np.arctan(0.02)
    u, v, w = run(np.hypot(100, 2), alpha, 0.0, vg=(100.0, 0.0, 0.0))
    assert (u, v, w) == pytest.approx((0.0, 0.0, 2.0), abs=1e-9)


def test_probe_on_left_wing_rolling_left():
    # probe 5 m out on the left wing (y = -5 FRD), rolling left at 0.2 rad/s: the wing tip moves
    # down at 1 m/s, the probe sees flow from below (alpha = atan(1/100)). With the lever arm the
    # wind stays calm; without it a false 1 m/s updraft appears.
    L = (0.0, -5.0, 0.0)
    alpha = np.arctan(0.01)
    tas = np.hypot(100, 1)
    with_arm = run(tas, alpha, 0.0, vg=(100, 0, 0), pqr=(-0.2, 0, 0), L=L)
    assert with_arm == pytest.approx((0, 0, 0), abs=1e-9)
    without = run(tas, alpha, 0.0, vg=(100, 0, 0), pqr=(-0.2, 0, 0))
    assert without[2] == pytest.approx(1.0, abs=1e-9)


def scipy_truth(rng):
    """A random climbing turn with wind, built with scipy's rotations (independent of frames.py)."""
    roll, pitch, heading = rng.uniform(-0.6, 0.6), rng.uniform(0.0, 0.2), rng.uniform(0, 2 * np.pi)
    rot = Rotation.from_euler("ZYX", [heading, pitch, roll])  # body FRD -> NED
    wind_ned = np.array([rng.normal(0, 8), rng.normal(0, 8), rng.normal(0, 2)])
    tas_b = np.array([rng.uniform(60, 120), rng.normal(0, 3), rng.normal(0, 5)])
    omega = rng.normal(0, 0.2, 3)
    L = rng.normal(0, 3, 3)
    # probe air velocity = INS ground velocity + R (omega x L) - wind
    vg = rot.apply(tas_b) + wind_ned - rot.apply(np.cross(omega, L))
    tas = np.linalg.norm(tas_b)
    alpha = np.arctan2(tas_b[2], tas_b[0])
    beta = np.arctan2(tas_b[1], tas_b[0])
    return dict(
        tas=tas,
        alpha=alpha,
        beta=beta,
        roll=roll,
        pitch=pitch,
        heading=heading,
        vg=vg,
        omega=omega,
        L=L,
        wind=(wind_ned[1], wind_ned[0], -wind_ned[2]),
    )


def test_climbing_turn_with_lever_arm_against_scipy_rotation():
    rng = np.random.default_rng(3)
    for _ in range(50):
        c = scipy_truth(rng)
        got = run(
            c["tas"], c["alpha"], c["beta"], c["roll"], c["pitch"], c["heading"], c["vg"], c["omega"], c["L"]
        )
        np.testing.assert_allclose(got, c["wind"], atol=1e-9)


def test_vectorised_matches_scalar():
    rng = np.random.default_rng(4)
    cs = [scipy_truth(rng) for _ in range(20)]

    def arr(k):
        return np.array([c[k] for c in cs])

    vg, om = arr("vg"), arr("omega")
    L = cs[0]["L"]
    # one lever arm for the batch: rebuild vg for it
    u, v, w = wind.wind_met(
        arr("tas"),
        arr("alpha"),
        arr("beta"),
        arr("roll"),
        arr("pitch"),
        arr("heading"),
        vg[:, 0],
        vg[:, 1],
        vg[:, 2],
        om[:, 0],
        om[:, 1],
        om[:, 2],
        L,
    )
    for i, c in enumerate(cs):
        one = run(
            c["tas"], c["alpha"], c["beta"], c["roll"], c["pitch"], c["heading"], c["vg"], c["omega"], L
        )
        assert (u[i], v[i], w[i]) == pytest.approx(tuple(one), abs=1e-12)


def test_euler_rate_form_agrees_with_body_rate_form():
    rng = np.random.default_rng(5)
    n = 200
    roll, pitch, heading = rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n), rng.uniform(0, 6.28, n)
    dphi, dthe, dpsi = rng.normal(0, 0.3, (3, n))
    # body rates from Euler rates, formula of the peer-equations reference (section 4), inverted
    p = dphi - dpsi * np.sin(pitch)
    q = dthe * np.cos(roll) + dpsi * np.cos(pitch) * np.sin(roll)
    r = dpsi * np.cos(pitch) * np.cos(roll) - dthe * np.sin(roll)
    L = (1.2, 5.918, -0.4)
    tas, alpha, beta = rng.uniform(60, 130, n), rng.normal(0, 0.05, n), rng.normal(0, 0.05, n)
    vn, ve, vd = rng.normal(0, 50, (3, n))
    a = wind.wind_met(tas, alpha, beta, roll, pitch, heading, vn, ve, vd, p, q, r, L)
    b = wind.wind_met_euler_rates(tas, alpha, beta, roll, pitch, heading, vn, ve, vd, dphi, dthe, dpsi, L)
    np.testing.assert_allclose(np.array(a), np.array(b), atol=1e-9)
    # and the reference's inverse formulas give the Euler rates back
    back = frames.body_to_euler_rates(roll, pitch, p, q, r)
    np.testing.assert_allclose(np.array(back), np.array([dphi, dthe, dpsi]), atol=1e-12)


def test_delene_kruse_printed_lever_arm_term_at_level_attitude():
    # D&K line 217: Omega_i x R_i for R = (0, L, 0); at pitch 0 their Omega_z typo drops out
    rng = np.random.default_rng(6)
    L = 5.918
    for _ in range(20):
        phi, psi = rng.uniform(-0.5, 0.5), rng.uniform(0, 6.28)
        th = 0.0
        dphi, dthe, dpsi = rng.normal(0, 0.3, 3)
        s, c = np.sin, np.cos
        printed = L * np.array(
            [
                dthe * (c(psi) * c(th) * s(phi) + c(psi) * s(th) * c(phi) + s(psi) * s(th) ** 2 * s(phi))
                + dphi * s(psi) * c(th) ** 2 * s(phi)
                - dpsi * (c(psi) * c(phi) + s(psi) * s(th) * s(phi)),
                dthe * (s(psi) * c(th) * s(phi) + s(psi) * s(th) * c(phi) - c(psi) * s(th) ** 2 * s(phi))
                - dphi * c(psi) * c(th) ** 2 * s(phi)
                + dpsi * (c(psi) * s(th) * s(phi) - s(psi) * c(phi)),
                dphi * c(th) * c(phi) - dthe * s(th) * s(phi),
            ]
        )  # NED (north, east, down)
        # our lever-arm velocity: R (omega_b x L) with body rates consistent with the Euler rates
        p = dphi - dpsi * s(th)
        q = dthe * c(phi) + dpsi * c(th) * s(phi)
        r = dpsi * c(th) * c(phi) - dthe * s(phi)
        bx, by, bz = wind.lever_arm_velocity_body(p, q, r, (0, L, 0))
        ours = np.array(frames.body_to_ned(bx, by, bz, phi, th, psi))
        np.testing.assert_allclose(ours, printed, atol=1e-9)


def nimbus_swi(U, alpha, beta, phi, theta, psi, vew, vns, vspd, dtheta, dpsi, L):
    """NCAR nimbus gust.c swi(), as written out in the peer-equations reference, section 2."""
    s, c, tan = np.sin, np.cos, np.tan
    D = np.sqrt(1 + tan(alpha) ** 2 + tan(beta) ** 2)
    t = -U / D
    e = -tan(beta) * (s(psi) * c(phi) - c(psi) * s(theta) * s(phi))
    f = c(psi) * s(theta) * c(phi) + s(psi) * s(phi)
    h = tan(beta) * (c(psi) * c(phi) + s(psi) * s(theta) * s(phi))
    p = s(psi) * s(theta) * c(phi) - c(psi) * s(phi)
    ab = s(theta) - tan(beta) * c(theta) * s(phi) - tan(alpha) * c(theta) * c(phi)
    bN = L * (dpsi * s(psi) * c(theta) + dtheta * c(psi) * s(theta))
    bE = L * (dtheta * s(theta) * s(psi) - dpsi * c(psi) * c(theta))
    UI = t * (s(psi) * c(theta) + h + tan(alpha) * p) + vew - bE
    VI = t * (c(psi) * c(theta) + e + tan(alpha) * f) + vns - bN
    WI = t * ab + vspd + L * dtheta * c(theta)
    return UI, VI, WI


def test_matches_ncar_nimbus_swi_for_a_nose_probe():
    # nimbus ignores roll rate: compare with roll rate 0, body rates from its Euler rates
    rng = np.random.default_rng(7)
    n = 500
    U, al, be = rng.uniform(150, 240, n), rng.normal(0.05, 0.02, n), rng.normal(0, 0.02, n)
    phi, th, psi = rng.uniform(-0.5, 0.5, n), rng.uniform(-0.1, 0.2, n), rng.uniform(0, 6.28, n)
    vew, vns, vspd = rng.normal(0, 200, (3, n))
    dth, dpsi = rng.normal(0, 0.05, (2, n))
    L = 4.42
    p, q, r = frames.euler_rates_to_body(phi, th, 0.0, dth, dpsi)
    ours = wind.wind_met(U, al, be, phi, th, psi, vns, vew, -vspd, p, q, r, (L, 0, 0))
    np.testing.assert_allclose(
        np.array(ours), np.array(nimbus_swi(U, al, be, phi, th, psi, vew, vns, vspd, dth, dpsi, L)), atol=1e-9
    )


def test_matches_faam_p_winds_with_its_beta_sign():
    # FAAM p_turbwinds: R = A3(psi - 90) A2 A1, V = [E, N, Up], T = [-U/D, -(U/D) tan(b), (U/D) tan(a)],
    # beta_FAAM = -beta_NCAR (the reference's section 4). No lever arm.
    rng = np.random.default_rng(8)
    for _ in range(50):
        U, al, be = rng.uniform(100, 200), rng.normal(0.05, 0.03), rng.normal(0, 0.03)
        phi, th, psi = rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 0.2), rng.uniform(0, 6.28)
        V = rng.normal(0, 100, 3)
        c, s = np.cos, np.sin
        A1 = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
        A2 = np.array([[c(th), 0, -s(th)], [0, 1, 0], [s(th), 0, c(th)]])
        ps = psi - np.pi / 2
        A3 = np.array([[c(ps), s(ps), 0], [-s(ps), c(ps), 0], [0, 0, 1]])
        D = np.sqrt(1 + np.tan(al) ** 2 + np.tan(be) ** 2)
        b_faam = -be
        T = np.array([-U / D, -(U / D) * np.tan(b_faam), (U / D) * np.tan(al)])
        faam = V + A3 @ A2 @ A1 @ T
        ours = run(U, al, be, phi, th, psi, vg=(V[1], V[0], -V[2]))
        np.testing.assert_allclose(ours, faam, atol=1e-9)


def test_wind_direction_known_cases_and_calm():
    # the contract's FROM direction: a wind toward the south-west blows from the north-east (45),
    # toward the east from the west (270); a calm has no direction (NaN), as a NaN input
    got = wind.wind_direction_from_deg(
        np.array([-1.0, 1.0, 0.0, 0.0, np.nan, -1e-300]), np.array([-1.0, 0.0, 0.0, -0.0, 1.0, 5.0])
    )
    np.testing.assert_allclose(got[:2], [45.0, 270.0], atol=1e-12)
    assert np.isnan(got[2:5]).all()
    assert 0.0 <= got[5] < 360.0  # a tiny negative u: 180, never 360
    assert float(wind.wind_direction_from_deg(0.0, -10.0)) == 0.0  # from the north, not 360
