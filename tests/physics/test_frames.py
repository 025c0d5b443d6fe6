"""ENU/FLU quaternions against scipy's rotations and REP-103 hand cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wind_node.physics import frames

R_ENU_NED = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
R_FRD_FLU = np.diag([1, -1, -1])


def test_quaternion_matches_scipy_composition():
    rng = np.random.default_rng(1)
    roll, pitch, heading = rng.uniform(-1.5, 1.5, 100), rng.uniform(-1.4, 1.4, 100), rng.uniform(0, 6.28, 100)
    qx, qy, qz, qw = frames.quat_enu_flu_from_euler(roll, pitch, heading)
    for i in range(100):
        r_nb = Rotation.from_euler("ZYX", [heading[i], pitch[i], roll[i]]).as_matrix()
        expected = R_ENU_NED @ r_nb @ R_FRD_FLU
        got = Rotation.from_quat([qx[i], qy[i], qz[i], qw[i]]).as_matrix()
        np.testing.assert_allclose(got, expected, atol=1e-12)
    r, p, h = frames.euler_from_quat_enu_flu(qx, qy, qz, qw)
    np.testing.assert_allclose(r, roll, atol=1e-10)
    np.testing.assert_allclose(p, pitch, atol=1e-10)
    np.testing.assert_allclose(h, heading, atol=1e-10)


def test_rep103_hand_cases():
    # heading north, level: base_link x (forward) points along enu y (north); ENU yaw = +90 deg
    q = frames.quat_enu_flu_from_euler(0.0, 0.0, 0.0)
    m = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(m @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # heading east: forward is enu x, identity quaternion
    np.testing.assert_allclose(frames.quat_enu_flu_from_euler(0.0, 0.0, np.pi / 2), [0, 0, 0, 1], atol=1e-12)
    # nose up 10 deg heading east: forward has a positive z (up) component
    m = Rotation.from_quat(frames.quat_enu_flu_from_euler(0.0, np.radians(10), np.pi / 2)).as_matrix()
    assert (m @ [1, 0, 0])[2] == pytest.approx(np.sin(np.radians(10)))
    # right wing down 20 deg heading east: base_link y (left wing) points up
    m = Rotation.from_quat(frames.quat_enu_flu_from_euler(np.radians(20), 0.0, np.pi / 2)).as_matrix()
    assert (m @ [0, 1, 0])[2] == pytest.approx(np.sin(np.radians(20)))


def test_body_ned_round_trip_and_scipy():
    rng = np.random.default_rng(2)
    ang = rng.uniform(-1, 1, (3, 50))
    v = rng.normal(size=(3, 50))
    n, e, d = frames.body_to_ned(*v, *ang)
    for i in range(50):
        expected = Rotation.from_euler("ZYX", [ang[2, i], ang[1, i], ang[0, i]]).apply(v[:, i])
        np.testing.assert_allclose([n[i], e[i], d[i]], expected, atol=1e-12)
    back = frames.ned_to_body(n, e, d, *ang)
    np.testing.assert_allclose(np.array(back), v, atol=1e-12)


def test_sincos_accuracy():
    x = np.linspace(-7, 7, 100001)
    s, c = frames.sincos(x)
    np.testing.assert_allclose(s, np.sin(x), atol=1e-15)
    np.testing.assert_allclose(c, np.cos(x), atol=1e-15)
    s, c = frames.sincos(np.array([np.pi, -np.pi, 0.0]))
    np.testing.assert_allclose(c, [-1, -1, 1], atol=1e-15)


def test_zero_quaternion_gives_nan():
    r, p, h = frames.euler_from_quat_enu_flu(0.0, 0.0, 0.0, 0.0)
    assert np.isnan(r) and np.isnan(p) and np.isnan(h)


def test_body_rates_over_step_recover_constant_body_rates():
    """An attitude turned by constant body rates (scipy: C1 = C0 exp([w]x dt), any angles, steps
    across north and roll past +-180 deg) gives those rates back, to rounding; the Euler-rate
    relation agrees on a small step; signs: roll right wing down p > 0, nose up q > 0, turn
    right r > 0."""
    rng = np.random.default_rng(7)
    n = 2000
    e0 = np.c_[rng.uniform(-3.1, 3.1, n), rng.uniform(-1.5, 1.5, n), rng.uniform(0, 2 * np.pi, n)]
    omega = rng.normal(0.0, 0.6, (n, 3))
    dt = rng.uniform(0.002, 0.25, n)
    r0 = Rotation.from_euler("ZYX", e0[:, ::-1])
    e1 = (r0 * Rotation.from_rotvec(omega * dt[:, None])).as_euler("ZYX")[:, ::-1]
    got = np.column_stack(frames.body_rates_over_step(dt, *e0.T, *e1.T))
    np.testing.assert_allclose(got, omega, atol=1e-11)
    # a small step from the Euler-angle rates (rad/s) at pitch 0.3, roll 0.5
    d = 1e-6
    rates = frames.euler_rates_to_body(0.5, 0.3, 0.02, -0.01, 0.05)
    step = frames.body_rates_over_step(d, 0.5, 0.3, 1.0, 0.5 + 0.02 * d, 0.3 - 0.01 * d, 1.0 + 0.05 * d)
    np.testing.assert_allclose(step, rates, atol=1e-7)
    p, _, _ = frames.body_rates_over_step(0.1, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0)
    _, q, _ = frames.body_rates_over_step(0.1, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0)
    _, _, r = frames.body_rates_over_step(0.1, 0.0, 0.0, 6.28, 0.0, 0.0, 6.28 + 0.01)
    assert p == pytest.approx(0.1) and q == pytest.approx(0.1) and r == pytest.approx(0.1)
    # heading 359.9 -> 0.1 deg in 0.1 s: 2 deg/s, not -3598 deg/s
    _, _, r = frames.body_rates_over_step(0.1, 0.0, 0.0, np.radians(359.9), 0.0, 0.0, np.radians(0.1))
    assert r == pytest.approx(np.radians(2.0))
    assert np.isnan(frames.body_rates_over_step(0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0)).all()
    assert np.isnan(frames.body_rates_over_step(0.1, np.nan, 0.0, 0.0, 0.1, 0.0, 0.0)).all()
