"""Simulator -> recording -> `windcomp process` -> the truth, and the CLI's handling of bad input."""

import os
import subprocess
import sys

import numpy as np
import pytest

from msgs_adapters.convert import columns_to_air
from wind_node.analysis.processing import process_recording
from wind_node.analysis.sim import get_scenario, load_truth, simulate
from wind_node.analysis.sim.recording import write_simulation
from wind_node.io.bag import BagWriter, read_bag
from wind_node.io.config import load_config

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))

EVERY_EFFECT = dict(
    pressure_delay_s=0.04,
    heading_offset_deg=0.8,
    stagnation_loss=0.4,
    static_error_alpha_poly=(3.0, -2.0, 0.4),
    temperature_recovery=0.95,
)


@pytest.fixture(scope="module")
def noiseless(tmp_path_factory):
    """A noiseless demo flight with every installation effect switched on, through the files."""
    d = tmp_path_factory.mktemp("sim")
    cfg = get_scenario(
        "demo",
        seed=5,
        duration_scale=0.4,
        noise=False,
        installation=EVERY_EFFECT,
        rates={"temperature": 100.0, "humidity": 100.0},
    )
    res = simulate(cfg)
    write_simulation(res, str(d / "flight"))
    inst = load_config(str(d / "flight" / "installation.yaml"))
    out = str(d / "processed")
    summary = process_recording(str(d / "flight" / "recording"), inst, out, window_s=30.0)
    air = columns_to_air(read_bag(out))
    return res, load_truth(str(d / "flight")), air, summary


def test_every_effect_is_in_the_truth_installation(noiseless):
    res = noiseless[0]
    inst = res.installation
    assert inst.pressure_delay_s == 0.04 and inst.heading_offset_deg == 0.8 and inst.stagnation_loss == 0.4
    assert any(inst.static_error_poly) and any(inst.static_error_beta_poly) and inst.alpha_gain != 1
    assert any(inst.lever_arm) and inst.beta_offset_deg != 0 and inst.moist_air


def test_noiseless_round_trip_returns_the_truth(noiseless):
    res, truth, air, summary = noiseless
    tr = truth.truth
    assert summary["samples"] == len(tr["t"])  # nothing lost
    assert (
        np.array_equal(air["t_ns"], np.round(tr["t"] * 1e9).astype(np.int64))
        or np.max(np.abs(air["t"] - tr["t"])) < 1e-6
    )
    ok = np.isfinite(air["u"])
    assert ok.mean() > 0.99  # only the edges lack a bracketing INS/temperature sample
    for k, tol in (
        ("u", 1e-3),
        ("v", 1e-3),
        ("w", 1e-3),
        ("tas", 1e-3),
        ("alpha", 1e-5),
        ("beta", 1e-5),
        ("p_s", 0.01),
        ("q_c", 0.01),
        ("T_s", 1e-3),
    ):
        err = np.max(np.abs(air[k][ok] - tr[k][ok]))
        assert err < tol, (k, err)


def test_published_wind_carries_its_covariance(noiseless):
    # Mallaun Table 5: about 0.3 m/s horizontal, 0.25 m/s vertical for Table-3 inputs; the /wind
    # covariance must be filled (not the "unknown" zero) and be a valid covariance matrix
    air = noiseless[2]
    ok = np.isfinite(air["u"])
    for k in ("var_u", "var_v", "var_w"):
        sd = np.sqrt(np.median(air[k][ok]))
        assert 0.1 < sd < 0.5, (k, sd)
    assert np.all(np.isnan(air["var_u"][~ok]))


def test_process_window_size_does_not_change_results(noiseless, tmp_path):
    # windows with margins: one long window and many short ones give the same samples
    res = noiseless[0]
    write_simulation(res, str(tmp_path / "f"))
    inst = res.installation
    process_recording(str(tmp_path / "f" / "recording"), inst, str(tmp_path / "a"), window_s=7.0)
    a = columns_to_air(read_bag(str(tmp_path / "a")))
    b = noiseless[2]
    assert np.array_equal(a["t_ns"], b["t_ns"])
    np.testing.assert_array_equal(a["u"], b["u"])


def windcomp(*args):
    return subprocess.run(
        [sys.executable, "-m", "wind_node", *args], capture_output=True, text=True, cwd=ROOT
    )


def test_cli_missing_topics(tmp_path):
    res = simulate(get_scenario("level", seed=1, duration_scale=0.05))
    from msgs_adapters.convert import streams_to_columns

    cols = streams_to_columns(res.streams)
    with BagWriter(str(tmp_path / "partial")) as w:
        for topic, c in cols.items():
            if topic != "/ins/imu":
                w.write_columns(topic, c)
    r = windcomp(
        "process",
        str(tmp_path / "partial"),
        "--config",
        "config/caravan-boom.yaml",
        "--out",
        str(tmp_path / "o"),
        "--quiet",
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "/ins/imu" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "text, words",
    [
        (
            "wind_node:\n  ros__parameters:\n    flow_angle_model: k_factor\n",
            "missing parameter wind_node.lever_arm",
        ),
        (
            "wind_node:\n  ros__parameters:\n    lever_arm: [1.0, 2.0]\n    flow_angle_model: k_factor\n"
            "    k_factor: [0.0789, 0.0001]\n",
            "lever_arm needs 3",
        ),
        (
            "wind_node:\n  ros__parameters:\n    lever_arm: [1.0, 2.0, 0.0]\n    flow_angle_model: k_factor\n"
            "    k_factor: [0.0789, 0.0001]\n    alpha_gain: -3.0\n",
            "alpha_gain",
        ),
        (
            "wind_node:\n  ros__parameters:\n    lever_arm: [1.0, 2.0, 0.0]\n    flow_angle_model: k_factor\n",
            "needs parameter wind_node.k_factor",
        ),
        ("wind_node: [1, 2\n", "not valid YAML"),
        ("other_node:\n  ros__parameters: {}\n", "no 'wind_node: ros__parameters:' section"),
    ],
)
def test_cli_bad_installation_file(tmp_path, text, words):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    r = windcomp("process", "nowhere", "--config", str(cfg), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and words in r.stderr and r.stderr.strip().count("\n") == 0


def test_cli_missing_recording(tmp_path):
    r = windcomp(
        "process",
        str(tmp_path / "none"),
        "--config",
        "config/caravan-boom.yaml",
        "--out",
        str(tmp_path / "o"),
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0


def test_cli_simulate_and_import_end_to_end(tmp_path):
    r = windcomp(
        "simulate",
        "--scenario",
        "level",
        "--seed",
        "3",
        "--duration-scale",
        "0.05",
        "--out",
        str(tmp_path / "s"),
        "--set",
        "installation.pressure_delay_s=0.03",
    )
    assert r.returncode == 0, r.stderr
    assert load_config(str(tmp_path / "s" / "installation.yaml")).pressure_delay_s == 0.03
    r = windcomp(
        "process",
        str(tmp_path / "s" / "recording"),
        "--config",
        str(tmp_path / "s" / "installation.yaml"),
        "--out",
        str(tmp_path / "p"),
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    air = columns_to_air(read_bag(str(tmp_path / "p")))
    tr = load_truth(str(tmp_path / "s")).truth
    ok = np.isfinite(air["u"])
    # with turbulence and Table-3 noise the estimate scatters about the truth by a few cm/s
    assert np.sqrt(np.mean((air["u"][ok] - tr["u"][ok]) ** 2)) < 0.3
    r = windcomp(
        "import",
        "ncar-netcdf",
        os.path.join(ROOT, "..", "shared", "data", "ncar-gv-rafdata.nc"),
        "--out",
        str(tmp_path / "ncar"),
    )
    assert r.returncode == 0, r.stderr
    cols = read_bag(str(tmp_path / "ncar"))
    assert (
        len(cols["/ncar/wind"]["stamp_ns"]) == 301 and len(cols["/probe/static_pressure"]["stamp_ns"]) == 301
    )
    r = windcomp(
        "process",
        str(tmp_path / "ncar"),
        "--config",
        "config/ncar-gv.yaml",
        "--out",
        str(tmp_path / "np"),
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    ours = columns_to_air(read_bag(str(tmp_path / "np")))
    theirs = columns_to_air({"/wind": cols["/ncar/wind"], "/air_data/flow": cols["/ncar/air_data/flow"]})
    assert np.sqrt(np.mean((ours["u"] - theirs["u"]) ** 2)) < 0.1
    assert np.sqrt(np.mean((ours["tas"] - theirs["tas"]) ** 2)) < 0.03
