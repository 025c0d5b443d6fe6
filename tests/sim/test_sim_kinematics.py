"""Kinematic consistency of the simulated aircraft, checked with formulas written here
(Lenschow's direction-cosine matrix as printed by Delene & Kruse, the Euler-rate relations),
not with the simulator's quaternion code."""

import math

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson
from sim_helpers import in_window, make_config, mixed_segments, run, sheared_atm

from wind_node.analysis.sim import level, pitch_osc, sideslip, turn, yaw_osc
from wind_node.physics.installation import Installation

G = 9.80665


def lenschow_T(phi, theta, psi):
    """Body (FRD) → NED matrix of Lenschow (1972), Delene & Kruse: [T] (N, 3, 3)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    T = np.empty(phi.shape + (3, 3))
    T[..., 0, 0] = cp * ct
    T[..., 0, 1] = -sp * cf + cp * st * sf
    T[..., 0, 2] = sp * sf + cp * st * cf
    T[..., 1, 0] = sp * ct
    T[..., 1, 1] = cp * cf + sp * st * sf
    T[..., 1, 2] = sp * st * cf - cp * sf
    T[..., 2, 0] = -st
    T[..., 2, 1] = ct * sf
    T[..., 2, 2] = ct * cf
    return T


@pytest.fixture(scope="module")
def mixed():
    inst = Installation(lever_arm=(3.2, -2.5, 0.6))
    return run(make_config(mixed_segments(), atm=sheared_atm(), inst=inst, heading_deg=40.0))


def test_position_is_integrated_velocity(mixed):
    tr = mixed.truth
    t = tr["t"] - tr["t"][0]
    for pos, vel, sign in (("north", "v_n", 1), ("east", "v_e", 1), ("alt", "v_d", -1)):
        integ = cumulative_simpson(sign * tr[vel], x=t, initial=0.0)
        err = (tr[pos] - tr[pos][0]) - integ
        assert np.max(np.abs(err)) < 2e-3, pos
    # the fix stream (lat/lon/alt) against a spherical-Earth conversion written here
    fx = mixed.streams["fix"]
    R = 6371000.0
    lat0, lon0 = fx["lat"][0], fx["lon"][0]
    north = np.radians(fx["lat"] - lat0) * R
    east = np.radians(fx["lon"] - lon0) * R * math.cos(math.radians(lat0))
    t_f = fx["t"]
    n_tr = np.interp(t_f, tr["t"], tr["north"]) - np.interp(t_f[0], tr["t"], tr["north"])
    e_tr = np.interp(t_f, tr["t"], tr["east"]) - np.interp(t_f[0], tr["t"], tr["east"])
    dist = np.hypot(n_tr, e_tr)
    assert dist.max() > 10000
    # WGS-84 radii differ from the sphere by < 0.5 %
    assert np.max(np.hypot(north - n_tr, east - e_tr) / np.maximum(dist, 1.0)) < 5e-3


def test_body_rates_match_euler_angle_rates(mixed):
    tr = mixed.truth
    dt = 0.01
    phi, th = tr["roll"], tr["pitch"]
    psi = np.unwrap(tr["heading"])
    fd, td, pd = (np.gradient(x, dt) for x in (phi, th, psi))
    p = fd - pd * np.sin(th)
    q = td * np.cos(phi) + pd * np.cos(th) * np.sin(phi)
    r = pd * np.cos(th) * np.cos(phi) - td * np.sin(phi)
    sl = slice(2, -2)
    for name, ref in (("p", p), ("q", q), ("r", r)):
        assert np.max(np.abs(tr[name][sl] - ref[sl])) < 2e-4, name
    # the manoeuvres really exercise all three axes
    assert np.abs(tr["p"]).max() > 0.1 and np.abs(tr["q"]).max() > 0.03
    assert np.abs(tr["r"]).max() > 0.08
    # the attitude stream carries the same rates
    att = mixed.streams["attitude"]
    assert np.allclose(att["p"], tr["p"]) and np.allclose(att["r"], tr["r"])


def test_body_rates_integrate_to_attitude(mixed):
    """Integrate ω_b with the DCM kinematics Ṫ = T[ω]× from the first sample: the attitude of
    the end of the flight must be reproduced."""
    tr = mixed.truth
    dt = 0.01
    T = lenschow_T(tr["roll"][:1], tr["pitch"][:1], tr["heading"][:1])[0]
    w = np.stack([tr["p"], tr["q"], tr["r"]], axis=1)
    for k in range(w.shape[0] - 1):
        wm = 0.5 * (w[k] + w[k + 1]) * dt
        ang = np.linalg.norm(wm)
        K = np.array([[0, -wm[2], wm[1]], [wm[2], 0, -wm[0]], [-wm[1], wm[0], 0]])
        if ang > 0:
            K1 = K / ang
            T = T @ (np.eye(3) + math.sin(ang) * K1 + (1 - math.cos(ang)) * K1 @ K1)
    T_end = lenschow_T(tr["roll"][-1:], tr["pitch"][-1:], tr["heading"][-1:])[0]
    # rotation angle between the integrated and the true final attitude
    c = (np.trace(T.T @ T_end) - 1.0) / 2.0
    assert math.degrees(math.acos(min(1.0, c))) < 0.01


def test_specific_force_matches_velocity_derivative(mixed):
    st_a = mixed.streams["attitude"]
    st_v = mixed.streams["velocity"]
    dt = 0.01
    a = np.stack([np.gradient(st_v[c], dt) for c in ("v_n", "v_e", "v_d")], axis=1)
    a[:, 2] -= G
    T = lenschow_T(st_a["roll"], st_a["pitch"], st_a["heading"])
    f_b = np.einsum("nji,nj->ni", T, a)  # Tᵀ (a − g)
    sl = slice(2, -2)
    for i, c in enumerate(("a_x", "a_y", "a_z")):
        assert np.max(np.abs(st_a[c][sl] - f_b[sl, i])) < 3e-3, c
    assert st_a["a_z"].min() < -1.3 * G  # the 30° turn and the porpoise pull g


def test_alpha_equals_pitch_in_unaccelerated_level_flight():
    res = run(make_config([level(20)], alt=2000.0))
    tr = res.truth
    assert np.max(np.abs(tr["alpha"] - tr["pitch"])) < 1e-12
    assert np.max(np.abs(tr["beta"])) < 1e-12 and np.max(np.abs(tr["roll"])) < 1e-12
    assert 0.5 < math.degrees(tr["alpha"][0]) < 5.0
    # the readings say so too: with zero offsets and unit gains alpha_i = dp/(K q_ci) = pitch
    pr = res.streams["probe"]
    K = 0.0789 + 0.0001 * tr["mach"]
    alpha_i = pr["dp_alpha"] / (K * pr["q_ci"])
    assert np.max(np.abs(alpha_i - np.degrees(res.streams["attitude"]["pitch"]))) < 1e-9


def test_trim_alpha_follows_lift_balance():
    """α − α₀ ∝ 1/(ρV²): 60 → 80 m/s divides it by (80/60)²."""
    from wind_node.analysis.sim import speed

    res = run(make_config([level(10), speed(80.0, 30), level(10)], tas=60.0, alt=3000.0))
    tr = res.truth
    a0 = math.radians(-2.0)  # the default airframe's zero-lift angle
    a_slow = tr["alpha"][100] - a0
    a_fast = tr["alpha"][-100] - a0
    assert a_slow / a_fast == pytest.approx((80.0 / 60.0) ** 2, rel=1e-3)
    assert 2.0 < math.degrees(tr["alpha"][-100]) < 4.0


def test_coordinated_turn_roll_rate_and_load_factor():
    res = run(make_config([level(10), turn(360.0, 25.0), level(10)], tas=70.0, alt=3000.0))
    tr = res.truth
    lv = in_window(res, "level")
    tu = in_window(res, "turn")
    roll = np.degrees(tr["roll"][tu])
    assert np.allclose(roll, 25.0, atol=0.3)
    # heading rate of a level coordinated turn: g·tanφ/V
    rate = np.gradient(np.unwrap(tr["heading"]), 0.01)[tu]
    assert np.allclose(rate, G * math.tan(math.radians(25.0)) / 70.0, rtol=3e-3)
    a0 = math.radians(-2.0)
    a_lvl = tr["alpha"][lv].mean() - a0
    a_turn = tr["alpha"][tu].mean() - a0
    assert a_turn / a_lvl == pytest.approx(1.0 / math.cos(math.radians(25.0)), rel=5e-3)
    # the load factor is felt by the accelerometer
    az = res.streams["attitude"]["a_z"][tu]
    assert np.allclose(-az, G / math.cos(math.radians(25.0)), rtol=5e-3)
    # a full circle comes back to the start heading
    assert math.degrees(tr["heading"][-1]) == pytest.approx(0.0, abs=1e-6) or math.degrees(
        tr["heading"][-1]
    ) == pytest.approx(360.0, abs=1e-6)


def test_porpoise_amplitudes_and_altitude():
    res = run(make_config([level(5), pitch_osc(6, 7.0, 3.0), level(5)], tas=70.0, alt=3000.0))
    tr = res.truth
    m = in_window(res, "pitch_osc")
    vz = -tr["v_d"][m]
    assert 2.6 < vz.max() < 3.8 and -3.8 < vz.min() < -2.6
    pitch = np.degrees(tr["pitch"][m])
    amp = 0.5 * (pitch.max() - pitch.min())
    assert amp == pytest.approx(3.0, rel=0.05)
    # period 7 s: upward zero crossings of the vertical speed
    up = np.flatnonzero((vz[:-1] < 0) & (vz[1:] >= 0))
    assert np.allclose(np.diff(up) * 0.01, 7.0, atol=0.02)
    # altitude oscillates a few metres about the entry height and returns to it
    assert abs(tr["alt"][-1] - 3000.0) < 1e-6
    assert 2.0 < tr["alt"].max() - 3000.0 < 6.0
    # the angle of attack oscillates with the load factor
    assert np.ptp(tr["alpha"][m]) > math.radians(0.5)


def test_yaw_oscillation_keeps_track_and_wings_level():
    res = run(make_config([level(5), yaw_osc(5, 10.0, 4.0), level(5)], heading_deg=80.0))
    tr = res.truth
    m = in_window(res, "yaw_osc")
    beta = np.degrees(tr["beta"][m])
    assert beta.max() == pytest.approx(4.0, abs=0.05)
    assert beta.min() == pytest.approx(-4.0, abs=0.05)
    track = np.degrees(np.arctan2(tr["v_e"], tr["v_n"]))
    assert np.ptp(track) < 1e-6
    assert np.abs(np.degrees(tr["roll"])).max() < 1.5
    assert np.ptp(np.degrees(tr["heading"][m])) > 7.0  # the nose swings ±4°


def test_steady_sideslip_step():
    res = run(make_config([level(5), sideslip((7.0,), hold_s=10, between_s=5)], heading_deg=10.0))
    tr = res.truth
    m = in_window(res, "sideslip")
    assert np.allclose(np.degrees(tr["beta"][m]), 7.0, atol=1e-6)
    track = np.degrees(np.arctan2(tr["v_e"], tr["v_n"]))
    # nose left of the track for flow from the right
    assert np.allclose(track[m] - np.degrees(tr["heading"][m]), 7.0, atol=0.3)
    assert 1.0 < np.degrees(tr["roll"][m]).mean() < 2.5  # small bank to hold the track
    assert np.ptp(tr["alt"]) < 1e-9


def test_segments_join_smoothly(mixed):
    """Attitude, speed and rates have no jumps: sample-to-sample changes stay small."""
    tr = mixed.truth
    for name, lim in (
        ("roll", math.radians(0.15)),
        ("pitch", math.radians(0.05)),
        ("tas", 0.01),
        ("p", 0.003),
        ("q", 0.003),
        ("r", 0.003),
    ):
        assert np.max(np.abs(np.diff(tr[name]))) < lim, name
    hd = np.diff(np.unwrap(tr["heading"]))
    assert np.max(np.abs(hd)) < math.radians(0.1)
