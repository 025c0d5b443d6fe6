"""The real NCAR GV recording: our estimator against NCAR nimbus's own solution in the file."""

import os

import numpy as np
import pytest

from wind_node.io.config import load_config
from wind_node.io.importers.ncar import ImportError_, read_ncar_netcdf
from wind_node.physics.estimator import estimate

HERE = os.path.dirname(__file__)
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
NC = os.path.join(ROOT, "..", "shared", "data", "ncar-gv-rafdata.nc")


@pytest.fixture(scope="module")
def solved():
    streams, ref, attrs = read_ncar_netcdf(NC)
    inst = load_config(os.path.join(ROOT, "config", "ncar-gv.yaml"))
    return estimate(streams, inst), ref, attrs


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_file_identity(solved):
    _, ref, attrs = solved
    assert attrs["FlightNumber"] == "rf04" and "IDEAS" in attrs["ProjectName"]
    assert len(ref["t"]) == 301


def test_every_sample_valid(solved):
    air, _, _ = solved
    assert np.all(air["flags"] == 0)


def test_tas_matches_tasx(solved):
    # the reference document: TASX reproducible to 0.02 m/s from PSXC, QCXC, ATX, EWX
    air, ref, _ = solved
    d = air["tas"] - ref["TASX"]
    assert abs(d.mean()) < 0.02 and d.std() < 0.02


def test_sideslip_matches_sslip(solved):
    air, ref, _ = solved
    d = np.degrees(air["beta"]) - ref["SSLIP"]
    assert abs(d.mean()) < 0.005 and d.std() < 0.005


def test_attack_matches_attack_within_qcf_offset(solved):
    # nimbus divides ADIFR by the raw QCF (not in the file): 0.06 deg +- 0.004 deg expected
    air, ref, _ = solved
    d = np.degrees(air["alpha"]) - ref["ATTACK"]
    assert 0.04 < d.mean() < 0.08 and d.std() < 0.01


def test_horizontal_wind_matches_wdc_wsc(solved):
    # after the documented +0.127 deg heading correction: horizontal rms below 0.1 m/s
    air, ref, _ = solved
    du, dv = air["u"] - ref["u"], air["v"] - ref["v"]
    assert rms(du) < 0.1 and rms(dv) < 0.1
    assert rms(np.hypot(air["u"], air["v"]) - ref["WSC"]) < 0.1


def test_heading_offset_sign_matters(solved):
    # the same processing without the heading correction is worse by the +0.5 m/s the reference shows
    streams, ref, _ = read_ncar_netcdf(NC)
    inst = load_config(os.path.join(ROOT, "config", "ncar-gv.yaml")).replace(heading_offset_deg=0.0)
    air = estimate(streams, inst)
    assert 0.3 < np.mean(air["u"] - ref["u"]) < 0.7
    flipped = estimate(streams, inst.replace(heading_offset_deg=+0.127))
    assert rms(flipped["u"] - ref["u"]) > 0.8


def test_not_a_netcdf_file(tmp_path):
    bad = tmp_path / "x.nc"
    bad.write_bytes(b"garbage")
    with pytest.raises(ImportError_, match="not a netCDF"):
        read_ncar_netcdf(str(bad))
    with pytest.raises(ImportError_, match="no such file"):
        read_ncar_netcdf(str(tmp_path / "none.nc"))
