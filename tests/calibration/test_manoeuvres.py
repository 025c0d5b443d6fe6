"""Manoeuvre detection against the simulator's truth segment labels."""

import numpy as np

# truth segment kind -> detected label(s)
EXPECT = {
    "level": ("straight_level", "tower_flyby"),
    "tower": ("tower_flyby",),
    "pitch_osc": ("pitch_oscillation",),
    "yaw_osc": ("yaw_oscillation",),
    "sideslip": ("sideslip_step",),
    "turn": ("turn_left", "turn_right"),
    "speed": ("speed_change",),
}


def test_detection_matches_truth_segments(cal_sim, cal_reference, cal_outcome):
    fl = cal_outcome.flight
    t = fl.t
    found = {}
    for (_label, t0, t1), info in zip(cal_sim.segments, cal_sim.segment_info):
        kind = info["kind"]
        if kind not in EXPECT:
            continue
        a, b = (
            info.get("t_steady", [t0 - cal_sim.epoch, t1 - cal_sim.epoch])
            if isinstance(info.get("t_steady"), list)
            else (t0, t1)
        )
        a, b = (a + cal_sim.epoch, b + cal_sim.epoch) if a < 1e8 else (a, b)
        # the 8-s pauses between sideslip steps are too short for a stabilised level test point
        if b - a < (12.0 if kind == "level" else 8.0):
            continue
        m = (t >= a) & (t <= b)
        cov = fl.mask(*EXPECT[kind])[m].mean()
        found.setdefault(kind, []).append(cov)
    for kind, covs in found.items():
        covs = np.array(covs)
        # most of each truth manoeuvre is found with the right label
        assert np.median(covs) > 0.6, (kind, covs)
        assert np.mean(covs > 0.3) > 0.8, (kind, covs)
    assert {"level", "tower", "pitch_osc", "yaw_osc", "sideslip", "turn", "speed"} <= set(found)


def test_turn_direction_and_pairs(cal_outcome):
    fl = cal_outcome.flight
    for iv in fl.of("turn_left", "turn_right"):
        a, b = np.searchsorted(fl.t, [iv.t_start, iv.t_end])
        roll = np.mean(fl.aligned["roll"][a:b])
        assert (roll > 0) == (iv.label == "turn_right")
    assert len(fl.pairs) >= 3
    for x, y in fl.pairs:
        d = (y.info["heading_deg"] - x.info["heading_deg"]) % 360.0
        assert abs(d - 180.0) < 20.0
