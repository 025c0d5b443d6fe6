"""``windcomp diagnose`` end to end: a recording on disk, the report, the fitted file, plots,
the summary, a given simulation as the reference, bad input."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from wind_node.analysis.diagnosis.concealed import CASES, file_installation, sim_config
from wind_node.analysis.diagnosis.core import diagnose
from wind_node.analysis.sim.simulate import simulate
from wind_node.commands import diagnose as cli
from wind_node.io.config import load_config, save_config

CONTRACT_KEYS = {"mismatches", "explanations", "unexplained"}
MISMATCH_KEYS = {"channel", "t_start", "t_end", "segment", "rms"}
EXPLANATION_KEYS = {"effect", "parameters", "evidence", "residual_rms_before", "residual_rms_after"}
CONFIDENCE = {"high", "good", "moderate", "ambiguous"}
CONTRACT_EFFECTS = set(
    "static_source_error static_pressure_sideslip static_pressure_attack upwash sidewash alpha_offset "
    "beta_offset lever_arm pressure_delay heading_offset stagnation_loss temperature_recovery "
    "humidity".split()
)
CONTRACT_NUISANCES = set(
    "mean_vertical_wind wind_drift wind_shear turbulence gps_altitude_noise ins_velocity_noise".split()
)


def _parser():
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    return p


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    from wind_node.analysis.sim.recording import write_recording

    d = tmp_path_factory.mktemp("diag")
    case = CASES["static_pressure_sideslip"]
    res = simulate(sim_config(case, 7, 0.4))
    bag = d / "recording"
    write_recording(res.streams, str(bag))
    cfg = d / "installation.yaml"
    save_config(file_installation(case), str(cfg))
    return d, bag, cfg, res


def test_cli_writes_report_fitted_file_and_plots(recorded: tuple, capsys: pytest.CaptureFixture) -> None:
    d, bag, cfg, res = recorded
    rep_path = d / "report.json"
    fitted = d / "fitted.yaml"
    args = _parser().parse_args(
        [str(bag), "--config", str(cfg), "--report", str(rep_path), "--write-config", str(fitted)]
    )
    assert cli.main(args) == 0
    rep = json.loads(rep_path.read_text())
    assert CONTRACT_KEYS <= set(rep)
    assert rep["unexplained"] is False
    assert rep["mismatches"] and all(MISMATCH_KEYS <= set(m) for m in rep["mismatches"])
    assert any(m["channel"] in ("p_s", "p_si") and "sideslip_step" in m["segment"] for m in rep["mismatches"])
    ex = rep["explanations"]
    assert ex and all(EXPLANATION_KEYS <= set(e) for e in ex)
    first = ex[0]
    assert first["effect"] == "static_pressure_sideslip"
    assert first["residual_rms_after"] < 0.5 * first["residual_rms_before"]
    # the evidence carries the numbers of this recording, e.g. its largest sideslip
    assert "beta_i" in first["evidence"] and "deg" in first["evidence"] and "Pa" in first["evidence"]
    b2 = load_config(str(fitted)).static_error_beta_poly[2]
    assert b2 == pytest.approx(res.installation.static_error_beta_poly[2], abs=0.15)
    assert first["parameters"]["static_error_beta_poly"][2] == pytest.approx(b2)
    # the extension: each change's 95 % interval (selection-adjusted, README) holds the fitted
    # value and the simulator's true one; this effect is named far past its threshold, so the
    # selection leaves its +-2 sigma as it is
    ch = first["changes"]["static_error_beta_poly[2]"]
    lo, hi = ch["interval_95"]
    assert lo <= ch["to"] <= hi and lo <= res.installation.static_error_beta_poly[2] <= hi
    assert first["selection_adjusted"] is False and first["chi2_gain"] > 4 * 40
    assert hi - lo == pytest.approx(4.0 * ch["sigma"], rel=1e-6)
    # the extension (README): what this flight resolves. Its sideslip steps resolve the sideslip
    # static error (the simulator hid 0.43 Pa/deg^2 in c2, above the stated detectable change);
    # with no pitch oscillations, an angle-of-attack gain error cannot be seen
    rs = rep["resolution"]["static_pressure_sideslip"]
    assert rs["resolved"] is True
    det = rs["parameters"]["static_error_beta_poly[2]"]["detectable_change"]
    hidden = abs(
        res.installation.static_error_beta_poly[2]
        - file_installation(CASES["static_pressure_sideslip"]).static_error_beta_poly[2]
    )
    assert 0 < det < hidden
    blind = {c["effect"]: c for c in rep["cannot_tell"]}
    assert "upwash" in blind and "static_pressure_sideslip" not in blind
    assert rep["resolution"]["upwash"]["resolved"] is False
    # README's meaning of the keys: resolved when the detectable change is at most the plausible
    # size; for an effect it cannot tell, sigma would have to be sigma_too_large times smaller
    assert det <= rs["parameters"]["static_error_beta_poly[2]"]["plausible_size"]
    for prm in rep["resolution"]["upwash"]["parameters"].values():
        assert prm["plausible_size"] > 0
        assert prm["detectable_change"] is None or prm["detectable_change"] > prm["plausible_size"]
    assert blind["upwash"]["sigma_too_large"] > 1.0
    # the contract's confidence and alternatives (INTERFACE.md: its names, written out here)
    assert first["confidence"] in {"high", "good", "moderate"}  # named far past its threshold
    assert all(e["confidence"] in CONFIDENCE for e in ex)
    for e in ex:
        assert isinstance(e["alternatives"], list)
        for a in e["alternatives"]:
            assert a["effect"] in CONTRACT_EFFECTS | CONTRACT_NUISANCES and isinstance(a["score"], float)
    assert "pitch oscillations" in blind["upwash"]["shows_in"]
    png = d / "report_1_static_pressure_sideslip.png"
    assert png.exists() and png.stat().st_size > 5000
    assert first["plot"].endswith(".png")
    out = capsys.readouterr().out
    assert "static_pressure_sideslip" in out and "unexplained: no" in out
    assert "fitted installation" in out
    assert "cannot see an error of plausible size in: " in out and "upwash" in out


def test_an_ambiguous_explanation_is_not_written(
    recorded: tuple, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    """INTERFACE.md: an ambiguous explanation is a question for the next flight, not a finding:
    ``--write-config`` leaves its parameters at the given installation's values. The diagnosis
    is made ambiguous by giving its explanation an alternative that explains the data as well
    (what a tie is); the file written must then carry the installation file's value, not the
    fitted one (the test above: the same flight's fit written when it is not ambiguous)."""
    d, bag, cfg, res = recorded
    real = cli.diagnose

    def tied(*a, **k):
        dg = real(*a, **k)
        ex = dg.explanations[0]
        ex.alternatives = [("alpha_offset", ex.score), *ex.alternatives]
        return dg

    monkeypatch.setattr(cli, "diagnose", tied)
    fitted = tmp_path / "fitted.yaml"
    rep_path = tmp_path / "report.json"
    args = _parser().parse_args(
        [str(bag), "--config", str(cfg), "--report", str(rep_path), "--write-config", str(fitted)]
    )
    assert cli.main(args) == 0
    first = json.loads(rep_path.read_text())["explanations"][0]
    assert first["effect"] == "static_pressure_sideslip" and first["confidence"] == "ambiguous"
    given = file_installation(CASES["static_pressure_sideslip"]).static_error_beta_poly
    assert first["changes"]["static_error_beta_poly[2]"]["to"] != pytest.approx(given[2], abs=0.1)
    assert load_config(str(fitted)).static_error_beta_poly == pytest.approx(given)
    text = fitted.read_text()
    assert "static_pressure_sideslip: not written (ambiguous" in text and "alpha_offset" in text
    assert "ambiguous, not written: static_pressure_sideslip" in capsys.readouterr().out


def test_a_given_simulation_as_the_reference(recorded: tuple) -> None:
    """The simulation is flown with the installation file (which lacks the effect), the
    recording with the truth; the diagnosis must find what the file left out."""
    d, bag, cfg, res = recorded
    case = CASES["static_pressure_sideslip"]
    sim_cfg = sim_config(case, 8, 0.4).replace(installation=file_installation(case))
    sim = simulate(sim_cfg)
    dg = diagnose(res.streams, file_installation(case), simulation=sim.streams)
    assert dg.mode == "simulation"
    assert [e.effect for e in dg.explanations][:1] == ["static_pressure_sideslip"]
    b2 = dg.inst_fit.static_error_beta_poly[2]
    assert b2 == pytest.approx(-1.63, abs=0.2)


def test_bad_input_gives_one_line_errors(recorded: tuple, tmp_path: Path) -> None:
    d, bag, cfg, res = recorded
    p = _parser()
    with pytest.raises(ValueError, match="no such recording"):
        cli.main(
            p.parse_args([str(tmp_path / "nope"), "--config", str(cfg), "--report", str(tmp_path / "r.json")])
        )
    with pytest.raises(ValueError, match="no such installation file"):
        cli.main(
            p.parse_args(
                [str(bag), "--config", str(tmp_path / "none.yaml"), "--report", str(tmp_path / "r.json")]
            )
        )
    with pytest.raises(ValueError, match="stores a solution"):
        cli.main(
            p.parse_args(
                [str(bag), "--config", str(cfg), "--report", str(tmp_path / "r.json"), "--against-solution"]
            )
        )
    with pytest.raises(ValueError, match="directory"):
        cli.main(
            p.parse_args(
                [
                    str(bag),
                    "--config",
                    str(cfg),
                    "--quiet",
                    "--report",
                    str(tmp_path / "no" / "dir" / "r.json"),
                ]
            )
        )


def test_report_is_plain_json_with_per_manoeuvre_tables(recorded: tuple) -> None:
    from wind_node.analysis.diagnosis import report as R

    d, bag, cfg, res = recorded
    dg = diagnose(res.streams, file_installation(CASES["static_pressure_sideslip"]))
    rep = R.build(dg)
    json.dumps(rep)  # plain types only
    before = rep["residuals"]["before"]["p_s"]
    after = rep["residuals"]["after"]["p_s"]
    assert after["sideslip_step"] < 0.5 * before["sideslip_step"]
    assert set(rep["channels"]) >= {"wind_along", "wind_cross", "wind_up", "p_s", "T_s"}
    assert all(np.isfinite(c["noise_sigma"]) for c in rep["channels"].values())
    text = R.summary(dg, rep)
    assert "explanations (best first)" in text
