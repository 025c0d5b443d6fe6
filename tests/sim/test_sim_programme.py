"""Flight programme: segments labelled where expected, manoeuvres where the labels say, bad
programmes rejected with a clear reason."""

import numpy as np
import pytest
from sim_helpers import in_window, make_config, run

from wind_node.analysis.sim import (
    Atmosphere,
    Programme,
    Segment,
    climb,
    descent,
    level,
    pitch_osc,
    reverse,
    sideslip,
    speed,
    tower,
    turn,
    yaw_osc,
)
from wind_node.analysis.sim.programme import Channel, build


def test_smooth_primitives_derivatives_and_integrals():
    ch = Channel(3.0)
    ch.add_step(1.0, 2.0, 5.0)
    ch.add_plateau(4.0, 9.0, 1.5, -2.0)
    ch.add_wave(10.0, 12.0, 3.0, 0.7, 3.0, deriv=True)
    t = np.linspace(-1.0, 25.0, 26001)
    dt = t[1] - t[0]
    v, d1, F = ch.eval(t, 0), ch.eval(t, 1), ch.eval(t, -1)
    assert np.max(np.abs(np.gradient(v, dt) - d1)[1:-1]) < 1e-4
    assert np.max(np.abs(np.gradient(F, dt) - v)[1:-1]) < 1e-4
    assert F[np.searchsorted(t, 0.0)] == pytest.approx(0.0, abs=1e-12)
    assert v[0] == 3.0 and v[-1] == pytest.approx(8.0)
    # plateau integral A·(b − a − ramp); the wave integrates to zero over its support
    ch2 = Channel()
    ch2.add_plateau(0.0, 10.0, 2.0, 1.5)
    assert ch2.eval(np.array([20.0]), -1)[0] == pytest.approx(1.5 * 8.0)
    # unsorted times give the same values
    perm = np.random.default_rng(0).permutation(t.size)
    assert np.array_equal(ch.eval(t[perm], 0), v[perm])


def test_reverse_expands_to_labelled_pair():
    res = run(make_config([level(5), reverse(20.0, 25.0), reverse(15.0, 30.0, "left")], heading_deg=100.0))
    labels = res.segment_labels
    assert labels == ["level", "reverse_a", "turn", "reverse_b", "reverse_a", "turn", "reverse_b"]
    info = res.segment_info
    assert info[1]["info"]["pair"] == info[3]["info"]["pair"] == 0
    assert info[4]["info"]["pair"] == info[6]["info"]["pair"] == 1
    tr = res.truth
    h_a = np.degrees(tr["heading"][in_window(res, "reverse_a", index=0)])
    h_b = np.degrees(tr["heading"][in_window(res, "reverse_b", index=0)])
    assert np.allclose(h_a, 100.0, atol=1e-6) and np.allclose(h_b, 280.0, atol=1e-6)
    h_b2 = np.degrees(tr["heading"][in_window(res, "reverse_b", index=1)])
    assert np.allclose(h_b2, 100.0, atol=1e-6)
    # the left turn banks left
    assert np.degrees(tr["roll"][in_window(res, "turn", index=1)]).min() < -29.5


def test_truth_segment_index_and_windows():
    segs = [
        level(5),
        turn(90, 25),
        pitch_osc(3),
        yaw_osc(3),
        sideslip((3.0, -7.0)),
        speed(80, 15),
        climb(dh_m=50),
        descent(dh_m=50),
        level(3),
    ]
    res = run(make_config(segs))
    tr = res.truth
    ends = [s[2] for s in res.segments]
    starts = [s[1] for s in res.segments]
    assert np.allclose(starts[1:], ends[:-1])  # contiguous
    assert starts[0] == res.epoch
    assert res.segment_labels == [
        "level",
        "turn",
        "pitch_osc",
        "yaw_osc",
        "sideslip",
        "level",
        "sideslip",
        "level",
        "speed",
        "climb",
        "descent",
        "level",
    ]
    lab = np.array(res.segment_labels)[tr["segment"]]
    t = tr["t"]
    for _i, (name, a, b) in enumerate(res.segments):
        inside = (t >= a) & (t < b)
        assert np.all(lab[inside] == name)
    # the labels are where the manoeuvres are
    roll = np.degrees(np.abs(tr["roll"]))
    assert roll[lab == "turn"].max() > 24.9 and roll[lab == "level"].max() < 2.0
    assert np.ptp(np.degrees(tr["pitch"][lab == "pitch_osc"])) > 5.0
    assert np.abs(np.degrees(tr["beta"][lab == "yaw_osc"])).max() > 3.9
    ss = [w for w in res.segment_info if w["label"] == "sideslip"]
    assert [w["info"]["beta_deg"] for w in ss] == [3.0, -7.0]
    for k, w in enumerate(ss):
        m = in_window(res, "sideslip", index=k)
        assert np.allclose(np.degrees(tr["beta"][m]), w["info"]["beta_deg"], atol=1e-6)
    assert tr["tas"][lab == "climb"].mean() == pytest.approx(80.0, abs=0.01)
    assert (-tr["v_d"][in_window(res, "climb")]).mean() == pytest.approx(4.0, abs=0.01)
    assert tr["alt"][-1] == pytest.approx(1500.0, abs=1e-6)


def test_tower_needs_low_altitude_and_descent_to_agl():
    atm = Atmosphere(ground_alt=500.0, p0=95500.0)
    res = run(
        make_config(
            [level(3), descent(to_agl_m=30.0, rate_ms=6.0), tower(10.0), climb(dh_m=100.0)],
            alt=800.0,
            atm=atm,
        )
    )
    m = in_window(res, "tower")
    assert np.allclose(res.truth["alt"][m], 530.0, atol=1e-6)
    assert res.segment_info[2]["info"]["agl"] == pytest.approx(30.0)
    with pytest.raises(ValueError, match="descend first"):
        run(make_config([level(3), tower(10.0)], alt=800.0, atm=atm))


@pytest.mark.parametrize(
    "segs, msg",
    [
        ([Segment("loop", {})], "unknown segment kind"),
        ([pitch_osc(2)], "at least 3 cycles"),
        ([yaw_osc(2)], "yaw_osc needs at least 3 cycles"),
        ([descent(dh_m=2000.0)], "above the ground"),
        ([climb(to_alt_m=100.0)], "wrong way"),
        ([speed(500.0)], "outside 20..300"),
        ([level(-1.0)], "must be > 0"),
        ([sideslip((45.0,))], "within"),
        ([turn(90, 75)], "bank"),
        ([], "no segments"),
    ],
)
def test_bad_programmes_rejected(segs, msg):
    with pytest.raises(ValueError, match=msg):
        build(Programme(segments=tuple(segs), alt=1500.0))


def test_programme_round_trips_through_dict():
    p = Programme(segments=(level(5), reverse(10.0), sideslip((2.0,))), tas=65.0, alt=900.0)
    q = Programme.from_dict(p.to_dict())
    assert q == p


def test_oscillation_windows_steady_without_the_first_and_last_cycle():
    # both oscillations (one rule since issue 14): n cycles of period P from t0 give the window
    # [t0, t0 + n P], steady [t0 + P, t0 + (n - 1) P], the amplitude in degrees as asked
    model = build(Programme(segments=(level(5.0), pitch_osc(4, 6.0, 2.5), yaw_osc(5, 8.0, 3.5)), alt=1500.0))
    osc = {w.kind: w for w in model.windows if w.kind in ("pitch_osc", "yaw_osc")}
    p, y = osc["pitch_osc"], osc["yaw_osc"]
    assert p.t_end - p.t_start == pytest.approx(24.0) and y.t_end - y.t_start == pytest.approx(40.0)
    assert p.info["t_steady"] == pytest.approx([p.t_start + 6.0, p.t_start + 18.0])
    assert y.info["t_steady"] == pytest.approx([y.t_start + 8.0, y.t_start + 32.0])
    assert (p.info["period_s"], y.info["period_s"]) == (6.0, 8.0)
    assert p.info["pitch_amp_deg"] == pytest.approx(2.5) and y.info["beta_amp_deg"] == pytest.approx(3.5)
    assert list(p.info)[-4:] == ["period_s", "pitch_amp_deg", "vz_amp", "t_steady"]
    assert list(y.info)[-3:] == ["period_s", "beta_amp_deg", "t_steady"]
