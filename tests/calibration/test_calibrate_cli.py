"""windcomp calibrate end to end: bag in, fitted installation file and HTML report out."""
import argparse
import os

import pytest

from wind_node.config import load_config, save_config
from wind_node.sim.scenarios import get_scenario
from wind_node.sim.simulate import simulate

from wind_node.calibration import cli
from wind_node.calibration.common import CalibrationError

from conftest import wrong_installation


def _args(**kw):
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    argv = [str(kw.pop("bag"))]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    return p.parse_args(argv)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from wind_node.commands.simulate import write_simulation
    d = tmp_path_factory.mktemp("calrec")
    r = simulate(get_scenario("calibration", seed=9, duration_scale=0.3))
    write_simulation(r, str(d / "sim"))
    cfg = d / "wrong.yaml"
    save_config(wrong_installation(r.installation), str(cfg))
    return r, d, cfg


def test_calibrate_writes_config_and_report(recording):
    r, d, cfg = recording
    atm = r.config.atmosphere
    out = d / "fitted.yaml"
    rc = cli.main_calibrate(_args(bag=d / "sim" / "recording", config=cfg, out=out, quiet=True,
                                  ground_pressure=atm.p0, ground_altitude=atm.ground_alt,
                                  ground_temperature=atm.T0))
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


def test_bad_input_one_line(recording, tmp_path):
    r, d, cfg = recording
    with pytest.raises(CalibrationError, match="go together"):
        cli.main_calibrate(_args(bag=d / "sim" / "recording", config=cfg, out=tmp_path / "x.yaml",
                                 ground_pressure=95000, quiet=True))
    with pytest.raises(Exception) as e:
        cli.main_calibrate(_args(bag=tmp_path / "nope", config=cfg, out=tmp_path / "x.yaml", quiet=True))
    assert "\n" not in str(e.value).strip()
