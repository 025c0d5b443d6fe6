"""Scenarios, the default truth installation, truth files and the simulate command."""

import argparse
import json

import numpy as np
import pytest

from wind_node.analysis.sim import (
    CARAVAN_INSTALLATION,
    get_scenario,
    list_scenarios,
    load_streams,
    load_truth,
    save_truth,
    simulate,
)
from wind_node.analysis.sim.atmosphere import Atmosphere
from wind_node.analysis.sim.overrides import parse_overrides
from wind_node.analysis.sim.programme import build
from wind_node.commands import simulate as simulate_command

NAMES = ["demo", "calibration", "level", "turns", "sideslip", "oscillations", "tower", "turbulence"]


def test_list_scenarios():
    names = [n for n, _ in list_scenarios()]
    assert names == NAMES
    assert all(d for _, d in list_scenarios())


def test_full_length_durations():
    """Built, not simulated: demo about 3 min, calibration 30–45 min."""

    def dur(name):
        cfg = get_scenario(name)
        return build(cfg.programme, cfg.atmosphere.ground_alt).duration

    assert 150 <= dur("demo") <= 220
    assert 30 * 60 <= dur("calibration") <= 45 * 60


def test_calibration_flight_contents():
    res = simulate(get_scenario("calibration", seed=1, duration_scale=0.05, noise=False))
    labels = set(res.segment_labels)
    assert labels == {
        "level",
        "reverse_a",
        "reverse_b",
        "turn",
        "sideslip",
        "pitch_osc",
        "yaw_osc",
        "speed",
        "tower",
        "climb",
        "descent",
    }
    info = res.segment_info
    # reverse pairs at three speeds
    speeds = sorted({round(w["info"]["tas"]) for w in info if w["label"] == "reverse_a"})
    assert speeds == [60, 70, 80]
    # sideslip steps ±3, ±5, ±7 on two headings
    steps = sorted(w["info"]["beta_deg"] for w in info if w["label"] == "sideslip")
    assert steps == sorted([3.0, -3.0, 5.0, -5.0, 7.0, -7.0] * 2)
    for w in info:
        if w["label"] == "sideslip":
            assert w["info"]["t_steady"][1] - w["info"]["t_steady"][0] >= 8.0
    # turns both ways with 20–30° bank
    tr = res.truth
    lab = np.array(res.segment_labels)[tr["segment"]]
    roll = np.degrees(tr["roll"][lab == "turn"])
    assert roll.max() > 24.5 and roll.min() < -24.5 and np.abs(roll).max() < 30.5
    # tower passes at 30 m above the 580 m ground, across the speed range
    tw = lab == "tower"
    assert np.allclose(tr["alt"][tw], 610.0, atol=1e-6)
    assert tr["tas"][tw].min() < 62 and tr["tas"][tw].max() > 82
    assert tr["tas"].min() < 57 and tr["tas"].max() > 83


@pytest.mark.parametrize("name", [n for n in NAMES if n != "calibration"])
def test_short_scenarios_run(name):
    res = simulate(get_scenario(name, seed=3, duration_scale=0.1))
    tr = res.truth
    assert np.all(np.isfinite(np.stack([tr[k] for k in ("u", "v", "w", "tas", "alpha")])))
    assert 45 < tr["tas"].min() and tr["tas"].max() < 95
    assert np.degrees(np.abs(tr["alpha"])).max() < 10
    assert res.installation == CARAVAN_INSTALLATION
    for s, cols in res.streams.items():
        n = cols["t"].size
        assert all(v.shape == (n,) and v.dtype == np.float64 for v in cols.values()), s


def test_caravan_installation_magnitudes():
    inst = CARAVAN_INSTALLATION
    assert inst.lever_arm[1] < 0 and inst.lever_arm[2] > 0  # under the left wing, below the INS
    atm = Atmosphere(p0=95200.0, T0=283.15, ground_alt=580.0)
    for V, _lo, _hi in ((40.0, 80.0, 130.0), (80.0, 250.0, 330.0)):
        for h in (610.0, 2580.0):
            rho = atm.density(h)
            p = atm.pressure(h)
            q = p * ((1 + V * V / (7 * 287.05 * atm.temperature(h))) ** 3.5 - 1)
            c = inst.static_error_poly
            dps = sum(ci * q**i for i, ci in enumerate(c))
            assert 80.0 < dps < 340.0, (V, h, dps, rho)
    b = inst.static_error_beta_poly
    dps_b = lambda x: b[0] + b[1] * x + b[2] * x * x  # noqa: E731
    assert dps_b(7.0) == pytest.approx(-150.0, abs=5.0)
    assert abs(dps_b(-7.0)) < 20.0


def test_get_scenario_overrides_and_errors():
    cfg = get_scenario(
        "level",
        seed=4,
        installation={"pressure_delay_s": 0.05},
        noise=False,
        atmosphere={"turbulence": {"sigma": (0.0, 0.0, 0.0)}},
        rates={"ins": 200.0},
    )
    assert cfg.installation.pressure_delay_s == 0.05
    assert cfg.installation.alpha_gain == CARAVAN_INSTALLATION.alpha_gain
    assert not cfg.noise.enabled and not cfg.atmosphere.turbulence.active
    assert cfg.rates.ins == 200.0 and cfg.seed == 4
    ex = get_scenario(
        "level", extras={"boom_vibration": {"alpha_amp_deg": 0.3}, "tube_resonance": True}
    ).extras
    assert ex.boom_vibration.alpha_amp_deg == 0.3 and ex.boom_vibration.freq_hz == 17.3
    assert ex.tube_resonance.freq_hz == 17.0
    with pytest.raises(ValueError, match="unknown extra"):
        get_scenario("level", extras={"flutter": True})
    with pytest.raises(ValueError, match="unknown scenario"):
        get_scenario("loop")
    with pytest.raises(ValueError, match="unknown parameter"):
        get_scenario("level", installation={"lever": 1})
    with pytest.raises(ValueError, match="unknown SimConfig field"):
        get_scenario("level", colour="red")
    with pytest.raises(ValueError, match="seed"):
        get_scenario("level", seed=-1)


def test_truth_round_trip(tmp_path):
    res = simulate(get_scenario("oscillations", seed=8, duration_scale=0.1))
    save_truth(res, tmp_path / "out")
    meta = json.loads((tmp_path / "out" / "truth.json").read_text())
    assert meta["installation"]["alpha_gain"] == 0.78
    rec = load_truth(tmp_path / "out")
    for k, v in res.truth.items():
        assert np.array_equal(rec.truth[k], v), k
    assert rec.segments == res.segments and rec.segment_labels == res.segment_labels
    assert rec.installation == res.installation and rec.epoch == res.epoch
    assert rec.config == res.config
    # the stored config reproduces the flight
    again = simulate(rec.config)
    assert np.array_equal(again.streams["probe"]["p_si"], res.streams["probe"]["p_si"])
    with pytest.raises(ValueError, match="no simulation truth"):
        load_truth(tmp_path / "nothing")


def _args(argv):
    p = argparse.ArgumentParser()
    simulate_command.add_arguments(p)
    return p.parse_args(argv)


def main_simulate(args, write_recording=None):
    """``windcomp simulate`` with the recording written by ``write_recording(streams, path)``."""
    if write_recording is None:
        return simulate_command.main(args)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(
            simulate_command,
            "write_recording",
            lambda streams, path, compression: write_recording(streams, path),
        )
        return simulate_command.main(args)


def test_main_simulate_writes_truth_and_calls_writer(tmp_path, capsys):
    calls = []

    def writer(streams, path):
        calls.append((set(streams), path))

    out = tmp_path / "sim"
    rc = main_simulate(
        _args(
            [
                "--scenario",
                "demo",
                "--seed",
                "3",
                "--out",
                str(out),
                "--duration-scale",
                "0.1",
                "--save-streams",
                "--no-noise",
                "--set",
                "installation.pressure_delay_s=0.02",
                "--set",
                "extras.boom_vibration={freq_hz: 17.3}",
            ]
        ),
        writer,
    )
    assert rc == 0
    assert calls == [({"probe", "temperature", "humidity", "attitude", "velocity", "fix"}, out / "recording")]
    rec = load_truth(out)
    assert rec.config.installation.pressure_delay_s == 0.02 and not rec.config.noise.enabled
    assert rec.config.extras.boom_vibration.freq_hz == 17.3
    st = load_streams(out / "streams.npz")
    assert st["probe"]["t"].size == rec.truth["t"].size
    assert "simulating demo" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--scenario", "demo"], "required"),
        (["--scenario", "demo", "--out", "X", "--set", "installation.alpha_gain=50"], "alpha_gain"),
        (["--scenario", "demo", "--out", "X", "--set", "rates.probe=nope"], "rate"),
        (["--scenario", "demo", "--out", "X", "--set", "extras.wobble={}"], "unknown extra"),
        (["--scenario", "demo", "--out", "X", "--set", "bad"], "SECTION.FIELD=VALUE"),
    ],
)
def test_main_simulate_bad_input(tmp_path, capsys, argv, msg):
    argv = [a.replace("X", str(tmp_path / "o")) for a in argv]
    assert main_simulate(_args(argv)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("windcomp simulate: error:") and msg in err[-1]


def test_parse_overrides():
    assert parse_overrides(["a.b=1", "a.c.d=[1, 2]", "e=true"]) == {
        "a": {"b": 1, "c": {"d": [1, 2]}},
        "e": True,
    }


def test_scaled_durations_and_counts_keep_their_floor():
    # the scenarios' and the diagnosis's concealed-error programmes share these two rules
    from wind_node.analysis.sim.scenarios import scaled_count, scaled_s

    assert scaled_s(30, 1.0, 5) == 30.0 and scaled_s(30, 0.1, 5) == 5 and scaled_s(30, 0.5, 5) == 15.0
    assert (
        scaled_count(10, 1.0, 4) == 10 and scaled_count(10, 0.25, 4) == 4 and scaled_count(10, 0.62, 4) == 6
    )
    assert scaled_s(2.0, 0.1) == 1.0 and scaled_count(2, 0.1) == 1  # the default floors
