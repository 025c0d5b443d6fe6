"""The diagnosis on the real NCAR GV recording (../shared/data, 301 s at 1 Hz), against what is
known about it (../shared/reference/peer-equations.md section 5):

- NCAR's stored wind matches the wind equations once the raw IRS heading THDG is raised by
  0.127 deg (true = THDG + 0.127, i.e. the contract's heading_offset_deg = -0.127);
- ATTACK lies 0.061 deg +- 0.004 below the radome formula evaluated with QCXC (nimbus divides by
  the raw QCF, which the file lacks): in the contract's terms our alpha is 0.06 deg too high;
- the vertical wind from these inputs has a mean of about +0.44 m/s against NCAR's WIC.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from wind_node.analysis.diagnosis import report as R
from wind_node.analysis.diagnosis.core import diagnose
from wind_node.io.config import load_config
from wind_node.io.importers.ncar import read_ncar_netcdf
from wind_node.physics import estimator

HERE = os.path.dirname(os.path.abspath(__file__))
# ../shared beside the repository (a git worktree sits one level deeper)
NC = next(
    (
        p
        for p in (os.path.join(HERE, *[".."] * k, "shared", "data", "ncar-gv-rafdata.nc") for k in (3, 4))
        if os.path.exists(p)
    ),
    os.path.join(HERE, "..", "..", "..", "shared", "data", "ncar-gv-rafdata.nc"),
)
CFG = os.path.join(HERE, "..", "..", "config", "ncar-gv.yaml")


@pytest.fixture(scope="module")
def ncar() -> tuple:
    streams, ref, _ = read_ncar_netcdf(NC)
    return streams, ref, load_config(CFG)


def _named(d):
    return {ex.effect: ex for ex in d.explanations}


def test_against_ncar_solution_finds_the_heading_offset(ncar: tuple) -> None:
    streams, ref, inst = ncar
    d = diagnose(streams, inst.replace(heading_offset_deg=0.0), solution=ref)
    named = _named(d)
    # both known differences are there (the heading and the 0.061 deg of attack, see below);
    # which is named first depends only on how the channels are weighted against each other
    assert "heading_offset" in named and set(named) <= {"heading_offset", "alpha_offset", "upwash"}
    assert d.inst_fit.heading_offset_deg == pytest.approx(-0.127, abs=0.01)
    assert not {"beta_offset", "sidewash"} & set(named)  # SSLIP agrees: the sideslip is not it
    rep = R.build(d)
    e = next(x for x in rep["explanations"] if x["effect"] == "heading_offset")
    assert e["residual_rms_after"] < 0.25 * e["residual_rms_before"]  # 0.5 m/s cross wind -> < 0.1


def test_with_ncars_file_the_heading_is_fine_and_the_known_attack_difference_shows(ncar: tuple) -> None:
    streams, ref, inst = ncar
    d = diagnose(streams, inst, solution=ref)
    named = _named(d)
    assert "heading_offset" not in named
    assert named and set(named) <= {"alpha_offset", "upwash"}  # the attack angle only
    # the fitted file lowers our alpha by the known 0.061 deg and then matches ATTACK
    a0 = estimator.estimate(streams, inst)["alpha"]
    a1 = estimator.estimate(streams, d.inst_fit)["alpha"]
    assert np.degrees(np.mean(a1 - a0)) == pytest.approx(-0.061, abs=0.01)
    rms_before = np.sqrt(np.mean((np.degrees(a0) - ref["ATTACK"]) ** 2))
    rms_after = np.sqrt(np.mean((np.degrees(a1) - ref["ATTACK"]) ** 2))
    assert rms_before > 0.05 and rms_after < 0.01


def test_against_the_self_simulation_an_attack_offset_cannot_be_told_from_a_mean_vertical_wind(
    ncar: tuple,
) -> None:
    """301 s of descent at one heading, with speed changes but no pitch oscillation and one
    turn: the mean vertical wind the self reference sees (the known ~0.44 m/s against WIC) is
    a mean_vertical_wind nuisance, not an alpha offset; the report says which manoeuvre would
    decide. The heading offset is not identifiable from this excerpt at all."""
    streams, ref, inst = ncar
    d = diagnose(streams, inst)
    assert d.mode == "self"
    named = _named(d)
    assert "alpha_offset" not in named and "heading_offset" not in named
    rep = R.build(d)
    assert set(rep) >= {"mismatches", "explanations", "unexplained"}
    ident = {a["effect"]: a["correlation"] for a in rep["identifiability"]["alpha_offset"]}
    assert ident["mean_vertical_wind"] > 0.9
    w = rep["nuisances"]["mean_vertical_wind"]
    assert 0.3 < w["mean"] < 0.6  # our vertical wind's mean, which the air (or alpha) must hold
    heading = next(c for c in rep["candidates"] if c["effect"] == "heading_offset")
    assert "not identifiable" in heading["reason"]
