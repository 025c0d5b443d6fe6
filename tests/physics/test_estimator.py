"""The estimator end to end on hand-made streams: alignment, delay, heading offset, bad input."""

import numpy as np
import pytest

from wind_node.physics import airdata
from wind_node.physics import estimator as est
from wind_node.physics.installation import Installation


def level_flight(n=200, dt=0.01, tas=80.0, heading=0.0, wind_en=(0.0, 0.0), t0=1.7e9):
    """Level, unaccelerated flight, alpha = beta = 0, K-factor probe with no installation errors."""
    t = t0 + np.arange(n) * dt
    p_s, T_s, rh = 80000.0, 280.0, 0.3
    R, kappa = airdata.moist_gas(rh, T_s, p_s)
    q_c = airdata.dynamic_pressure_from_tas(tas, p_s, T_s, R, kappa)
    ma = airdata.mach(q_c, p_s, kappa)
    T_total = T_s * (1 + 0.5 * (kappa - 1) * ma**2)
    ve = tas * np.sin(heading) + wind_en[0]
    vn = tas * np.cos(heading) + wind_en[1]
    one = np.ones(n)
    return {
        "probe": {"t": t, "p_si": p_s * one, "q_ci": q_c * one, "dp_alpha": 0 * one, "dp_beta": 0 * one},
        "temperature": {"t": t, "T_total": T_total * one},
        "humidity": {"t": t, "rh": rh * one},
        "attitude": {
            "t": t,
            "roll": 0 * one,
            "pitch": 0 * one,
            "heading": heading * one,
            "p": 0 * one,
            "q": 0 * one,
            "r": 0 * one,
        },
        "velocity": {"t": t, "v_n": vn * one, "v_e": ve * one, "v_d": 0 * one},
    }


def test_level_flight_wind_and_tas():
    s = level_flight(wind_en=(-7.0, 3.0), heading=np.radians(60))
    o = est.estimate(s, Installation())
    assert np.all(o["flags"] == 0)
    np.testing.assert_allclose(o["tas"], 80.0, atol=1e-9)
    np.testing.assert_allclose(o["u"], -7.0, atol=1e-9)
    np.testing.assert_allclose(o["v"], 3.0, atol=1e-9)
    np.testing.assert_allclose(o["w"], 0.0, atol=1e-9)
    np.testing.assert_allclose(o["T_s"], 280.0, atol=1e-9)


def test_ins_at_other_rate_is_interpolated():
    s = level_flight(n=400)
    # INS at 50 Hz with a steady turn rate: heading interpolated linearly, through 360 deg
    t = s["probe"]["t"][::2]
    hdg = np.mod(np.radians(359.5) + 0.2 * (t - t[0]), 2 * np.pi)
    s["attitude"] = {k: np.zeros(t.size) for k in ("roll", "pitch", "p", "q", "r")}
    s["attitude"].update(t=t, heading=hdg)
    s["velocity"] = {"t": t, "v_n": 80 * np.cos(hdg), "v_e": 80 * np.sin(hdg), "v_d": np.zeros(t.size)}
    a = est.align(s, Installation())
    mid = a["heading"][1::2][:-1]
    expected = np.mod(np.radians(359.5) + 0.2 * (s["probe"]["t"][1::2][:-1] - t[0]), 2 * np.pi)
    np.testing.assert_allclose(np.unwrap(mid), np.unwrap(expected), atol=1e-12)


def test_heading_offset_removed():
    s = level_flight(heading=np.radians(30), wind_en=(0.0, 0.0))
    s["attitude"]["heading"] = s["attitude"]["heading"] + np.radians(2.0)  # INS reads 2 deg high
    o = est.estimate(s, Installation(heading_offset_deg=2.0))
    np.testing.assert_allclose(np.hypot(o["u"], o["v"]), 0.0, atol=1e-9)
    o = est.estimate(s, Installation())
    assert np.hypot(o["u"], o["v"]).mean() == pytest.approx(80 * np.radians(2.0), rel=1e-3)


def test_pressure_delay_shifts_stamps_back():
    s = level_flight()
    s["probe"]["t_ns"] = np.round(s["probe"]["t"] * 1e9).astype(np.int64)
    o = est.estimate(s, Installation(pressure_delay_s=0.03))
    np.testing.assert_allclose(o["t"], s["probe"]["t"] - 0.03)
    assert np.all(o["t_ns"] == s["probe"]["t_ns"] - 30_000_000)
    assert np.all(o["flags"][3:] == 0)  # the first three have no INS before them
    assert np.all(o["flags"][:3] & est.NO_INS)


def test_gap_in_ins_gives_nan_not_stale_values():
    s = level_flight(n=300)
    keep = np.ones(300, bool)
    keep[100:150] = False  # half a second of INS missing
    for k in ("attitude", "velocity"):
        s[k] = {c: v[keep] for c, v in s[k].items()}
    o = est.estimate(s, Installation())
    bad = (o["flags"] & est.NO_INS) != 0
    assert bad[100:150].all() and not bad[:100].any() and not bad[150:].any()
    assert np.isnan(o["u"][100:150]).all() and np.isfinite(o["u"][150:]).all()
    assert len(o["u"]) == 300  # nothing dropped


def test_nan_inputs_and_duplicates_are_flagged_and_kept():
    s = level_flight(n=50)
    s["probe"]["q_ci"][10] = np.nan
    s["probe"]["t"][21] = s["probe"]["t"][20]  # duplicate stamp
    s["probe"]["t"][31] = s["probe"]["t"][29]  # clock jumps back
    o = est.estimate(s, Installation())
    assert o["flags"][10] & est.NAN_INPUT and np.isnan(o["u"][10])
    assert o["flags"][21] & est.DUPLICATE_STAMP and np.isfinite(o["u"][21])
    assert o["flags"][31] & est.OUT_OF_ORDER
    assert len(o["t"]) == 50


def test_low_airspeed_is_flagged():
    s = level_flight(tas=20.0)
    o = est.estimate(s, Installation(min_tas=30.0))
    assert np.all(o["flags"] & est.LOW_TAS) and np.all(np.isnan(o["u"]))


def test_missing_streams():
    s = level_flight()
    del s["humidity"]
    o = est.estimate(s, Installation())
    assert np.all(o["flags"] == est.HUMIDITY_ASSUMED)  # computed with RH 0.5, flagged
    del s["temperature"]
    o = est.estimate(s, Installation())
    assert np.all(o["flags"] & est.NO_TEMPERATURE) and np.all(np.isnan(o["tas"]))
    with pytest.raises(ValueError, match="no probe stream"):
        est.estimate({"attitude": s["attitude"]}, Installation())


def test_one_sample_equals_batch():
    s = level_flight(n=64, wind_en=(3.0, -4.0))
    batch = est.estimate(s, Installation())
    a = est.align(s, Installation())
    for i in (0, 17, 63):
        one = est.estimate_aligned({k: v[i : i + 1] for k, v in a.items()}, Installation())
        for k in ("u", "v", "w", "tas", "alpha", "beta"):
            assert one[k][0] == batch[k][i]


def test_installation_rejects_nonsense():
    with pytest.raises(ValueError, match="flow_angle_model"):
        Installation(flow_angle_model="magic").validate()
    with pytest.raises(ValueError, match="lever_arm needs 3"):
        Installation.from_dict({"lever_arm": [1.0, 2.0]})
    with pytest.raises(ValueError, match="alpha_gain"):
        Installation.from_dict({"alpha_gain": 0.0})
    with pytest.raises(ValueError, match="must be a number"):
        Installation.from_dict({"pressure_delay_s": "soon"})


def test_flag_counts_by_hand():
    """Bits counted per name, for a live scan's few samples and for a batch alike."""
    few = [est.NO_INS | est.LOW_TAS, est.LOW_TAS, 0]
    assert est.flag_counts(few) == {'no_ins': 1, 'low_tas': 2}
    assert est.flag_counts(few * 10) == {'no_ins': 10, 'low_tas': 20}
    assert est.flag_counts([0, 0]) == {} and est.flag_counts(np.zeros(50, np.uint32)) == {}
