"""windcomp calibrate end to end: bag in, fitted installation file and HTML report out."""

import argparse
import os

import numpy as np
import pytest
from conftest import wrong_installation

from wind_node.analysis.calibration import recording as cal_recording
from wind_node.analysis.calibration.common import CalibrationError
from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate
from wind_node.commands import calibrate as cli
from wind_node.io.config import load_config, save_config


def _args(**kw):
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    argv = [str(kw.pop("bag"))]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    return p.parse_args(argv)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from wind_node.analysis.sim.recording import write_simulation

    d = tmp_path_factory.mktemp("calrec")
    r = simulate(get_scenario("calibration", seed=9, duration_scale=0.3))
    write_simulation(r, str(d / "sim"))
    cfg = d / "wrong.yaml"
    save_config(wrong_installation(r.installation), str(cfg))
    return r, d, cfg


def test_calibrate_writes_config_and_report(recording, monkeypatch):
    r, d, cfg = recording
    # this 12-min recording is read by two processes as a long one is (the INS attitude in a
    # child), and its methods and report figures go to a child too (>= PARALLEL_MIN_SAMPLES)
    monkeypatch.setattr(cal_recording, "BAG_PARALLEL_BYTES", 0)
    atm = r.config.atmosphere
    out = d / "fitted.yaml"
    rc = cli.main(
        _args(
            bag=d / "sim" / "recording",
            config=cfg,
            out=out,
            quiet=True,
            ground_pressure=atm.p0,
            ground_altitude=atm.ground_alt,
            ground_temperature=atm.T0,
        )
    )
    assert rc == 0
    fit = load_config(str(out))
    t = r.installation
    assert abs(fit.alpha_offset_deg - t.alpha_offset_deg) < 0.1
    assert abs(fit.beta_gain / t.beta_gain - 1) < 0.03
    rep = d / "fitted_report"
    html = (rep / "index.html").read_text()
    for png in ("overview.png", "static_error.png", "alpha_gain.png", "beta_gain.png", "oscillations.png"):
        assert os.path.getsize(rep / png) > 10000 and png in html
    assert (rep / "report.json").exists()


def _same_streams(here, got):
    """The same streams, columns, shapes and values (NaN where NaN)."""
    for k in here:
        assert sorted(got[k]) == sorted(here[k])
        for c in here[k]:
            a, b = np.asarray(here[k][c]), np.asarray(got[k][c])
            assert a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), (k, c)


def test_bag_read_in_a_child_equals_read_here(recording):
    from msgs_adapters.convert import columns_to_streams
    from wind_node.analysis.children import can_fork, start_in_child
    from wind_node.io.bag.reader import BagReader

    if not can_fork():
        pytest.skip("no fork on this machine")
    _r, d, _cfg = recording
    path = str(d / "sim" / "recording")
    with BagReader(path) as reader:
        here = columns_to_streams(reader.read(["/ins/imu"]))
        child = start_in_child(
            lambda: cal_recording._read_groups(BagReader, path, [["/ins/imu"]], columns_to_streams)
        )
        got = child()
    assert got is not None and sorted(got) == sorted(here) and here
    _same_streams(here, got)


def test_a_long_recording_read_by_two_children_while_the_parent_works(recording, monkeypatch):
    """A long recording (here: any, BAG_PARALLEL_BYTES 0) is read by two forked children while
    ``meanwhile`` runs once in this process; the streams equal those read in one process."""
    from wind_node.analysis.children import can_fork

    if not can_fork():
        pytest.skip("no fork on this machine")
    _r, d, _cfg = recording
    path = str(d / "sim" / "recording")
    here, _ = cal_recording.read_calibration_streams(path, None, "/reference/static_pressure", 0.0)
    calls = []
    monkeypatch.setattr(cal_recording, "BAG_PARALLEL_BYTES", 0)
    got, _ = cal_recording.read_calibration_streams(
        path, None, "/reference/static_pressure", 0.0, meanwhile=lambda: calls.append(os.getpid())
    )
    assert calls == [os.getpid()]
    assert sorted(got) == sorted(here) and {"probe", "attitude", "velocity"} <= set(here)
    _same_streams(here, got)


def test_bad_input_one_line(recording, tmp_path):
    r, d, cfg = recording
    with pytest.raises(CalibrationError, match="go together"):
        cli.main(
            _args(
                bag=d / "sim" / "recording",
                config=cfg,
                out=tmp_path / "x.yaml",
                ground_pressure=95000,
                quiet=True,
            )
        )
    with pytest.raises(Exception) as e:
        cli.main(_args(bag=tmp_path / "nope", config=cfg, out=tmp_path / "x.yaml", quiet=True))
    assert "\n" not in str(e.value).strip()


def _bag(streams, path, extra=None):
    """The streams as a recording, with extra topics {topic: (msgtype, columns)}."""
    from msgs_adapters.convert import streams_to_columns
    from wind_node.io.bag import BagWriter

    with BagWriter(str(path)) as w:
        for topic, cols in streams_to_columns(streams).items():
            w.write_columns(topic, cols)
        for topic, (mt, cols) in (extra or {}).items():
            w.add_topic(topic, mt)
            w.write_columns(topic, cols)
    return path


def _cli(argv, capsys):
    from wind_node.cli import main

    rc = main(["calibrate"] + [str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    return rc, err


def test_reference_topic_trailing_cone(recording, tmp_path, capsys):
    """/reference/static_pressure (a cone 20 m below the probe) gives the level: the fitted file's
    dps over the flown range agrees with the truth; without it the file says the level is not
    determined and keeps the start's."""
    import numpy as np

    from wind_node.physics.static_error import polyval

    r, d, cfg = recording
    T = r.truth
    k = slice(None, None, 5)
    dz = -20.0
    p = T["p_s"][k] * np.exp(9.80665 * -dz / (287.05 * T["T_s"][k]))
    ns = np.round(T["t"][k] * 1e9).astype(np.int64)
    bag = _bag(
        r.streams,
        tmp_path / "cone",
        {
            "/reference/static_pressure": (
                "sensor_msgs/msg/FluidPressure",
                {"stamp_ns": ns, "fluid_pressure": p, "variance": np.zeros(ns.size)},
            )
        },
    )
    out = tmp_path / "fit.yaml"
    rc, err = _cli(
        [
            bag,
            "--config",
            cfg,
            "--out",
            out,
            "--methods",
            "dlr",
            "--no-report",
            "--quiet",
            "--reference-dz",
            dz,
        ],
        capsys,
    )
    assert rc == 0, err
    fit, t = load_config(str(out)), r.installation
    q = np.linspace(2000.0, 4000.0, 5)
    e = (
        polyval(fit.static_error_poly, q)
        + polyval(fit.static_error_beta_poly, 0.0)
        - polyval(t.static_error_poly, q)
    )
    assert np.all(np.abs(e) < 6.0), e
    head = out.read_text().split("wind_node")[0]
    assert "valid for q_c" in head and "NOT determined" not in head
    # the same recording without the topic: the level is the start file's (zero), and said so
    out2 = tmp_path / "fit2.yaml"
    rc, err = _cli(
        [
            bag,
            "--config",
            cfg,
            "--out",
            out2,
            "--methods",
            "dlr",
            "--no-report",
            "--quiet",
            "--ignore-reference-topic",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "NOT determined" in out2.read_text().split("wind_node")[0]
    # a ground pressure beside the topic is ambiguous: refused in one line
    rc, err = _cli(
        [
            bag,
            "--config",
            cfg,
            "--out",
            out2,
            "--ground-pressure",
            95000,
            "--ground-altitude",
            580,
            "--quiet",
        ],
        capsys,
    )
    assert rc == 2 and len(err) == 1 and "use one" in err[0] and "cone" in err[0]


def test_bad_intervals_and_nan_inputs_one_line(recording, tmp_path, capsys):
    """issue 18: `--intervals` with [] and NaN inputs: exit 2, one line naming the file, no
    traceback; a recording only partly NaN is calibrated, to the truth."""
    import numpy as np

    r, d, cfg = recording
    bag = d / "sim" / "recording"
    empty = tmp_path / "iv.json"
    empty.write_text("[]")
    for iv in (empty, "[]"):
        rc, err = _cli(
            [bag, "--config", cfg, "--out", tmp_path / "x.yaml", "--intervals", iv, "--quiet"], capsys
        )
        assert rc == 2 and len(err) == 1 and "no intervals" in err[0], err
        assert (str(empty) if iv == empty else "--intervals") in err[0]
    nan = tmp_path / "nan.json"
    nan.write_text('[{"label": "straight_level", "t_start": NaN, "t_end": 5}]')
    rc, err = _cli(
        [bag, "--config", cfg, "--out", tmp_path / "x.yaml", "--intervals", nan, "--quiet"], capsys
    )
    assert rc == 2 and len(err) == 1 and "finite" in err[0] and str(nan) in err[0], err
    # every static pressure NaN
    s = {k: dict(v) for k, v in r.streams.items()}
    s["probe"]["p_si"] = np.full_like(s["probe"]["p_si"], np.nan)
    b = _bag(s, tmp_path / "nan_ps")
    rc, err = _cli([b, "--config", cfg, "--out", tmp_path / "x.yaml", "--quiet"], capsys)
    assert rc == 2 and len(err) == 1 and "nan_ps" in err[0] and "/probe/static_pressure" in err[0], err
    # every third scan NaN on every channel and the attitude NaN for a minute: flagged, calibrated
    s = {k: dict(v) for k, v in r.streams.items()}
    for c in ("p_si", "q_ci", "dp_alpha", "dp_beta"):
        s["probe"][c] = s["probe"][c].copy()
        s["probe"][c][::3] = np.nan
    a = s["attitude"]
    a["roll"] = a["roll"].copy()
    a["roll"][1000:7000] = np.nan
    b = _bag(s, tmp_path / "nan_part")
    rc, err = _cli(
        [b, "--config", cfg, "--out", tmp_path / "y.yaml", "--methods", "dlr", "--no-report", "--quiet"],
        capsys,
    )
    assert rc == 0, err
    # the NaN samples left out, the rest fits the simulator's installation (tolerances as above)
    fit, t = load_config(str(tmp_path / "y.yaml")), r.installation
    assert abs(fit.alpha_offset_deg - t.alpha_offset_deg) < 0.1, fit.alpha_offset_deg
    assert abs(fit.beta_gain / t.beta_gain - 1) < 0.03, fit.beta_gain
