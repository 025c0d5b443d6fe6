"""NCAR RAF layouts beyond the shipped 1-Hz GV file: high-rate (Time, spsN) files, mixed rates,
other years' and projects' variable names and units, netCDF-4, files without NCAR's solution,
the whole 493-variable layout nimbus writes (parked on the ground) and malformed files.

Where no public file exists the layouts are derived from the shipped GV file (``ncar_layouts``:
mean-preserving upsampling, so each record's mean is the 1-Hz value, as in nimbus's averaging).
The 1-Hz result they are held to is the estimator on the 1-Hz file, itself held to NCAR's own
solution by ``test_import_ncar.py``.
"""

import calendar
import os
import subprocess
import sys

import ncar_layouts as L
import numpy as np
import pytest

from msgs_adapters.convert import columns_to_air
from wind_node.io.bag import read_bag
from wind_node.io.config import load_config
from wind_node.io.importers.ncar import QUANTITIES, ImportError_, read_ncar
from wind_node.physics import estimator
from wind_node.physics.estimator import estimate

CFG = os.path.join(L.ROOT, "config", "ncar-gv.yaml")
WIND_KEYS = ("u", "v", "w", "tas", "alpha", "beta", "T_s")
# probe, attitude at their sensors' rates or near them, GPS at 5 Hz, slow ones at 1 Hz
MIXED = (
    {n: 25 for n in ("PSXC", "QCXC", "ADIFR", "BDIFR", "RTH1", "THDG")}
    | {"ROLL": 50, "PITCH": 50}
    | {n: 5 for n in ("GGVEW", "GGVNS", "GGVSPD", "GGALT")}
    | {"LATC": -1, "LONC": -1}
)


def windcomp(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "wind_node", *args],
        capture_output=True,
        text=True,
        cwd=L.ROOT,
        env=env,
        timeout=300,
    )


@pytest.fixture(scope="module")
def inst():
    return load_config(CFG)


@pytest.fixture(scope="module")
def one_hz(inst):
    r = read_ncar(L.GV)
    return r, estimate(r.streams, inst)


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def averaged(air, t_rec_ns):
    return {k: L.record_means(air["t_ns"], air[k], t_rec_ns) for k in WIND_KEYS}


def assert_agrees(avg, ref, sl=slice(None)):
    """A high-rate result averaged to 1 s against the 1-Hz result (measured: u, v, w rms 0.4-1.5
    mm/s, max 1 cm/s; TAS 5e-5 m/s rms; alpha, beta 3e-6 deg rms)."""
    for k in ("u", "v", "w"):
        d = (avg[k] - ref[k])[sl]
        assert rms(d) < 0.005 and np.max(np.abs(d)) < 0.03, (k, rms(d), np.max(np.abs(d)))
    d = (avg["tas"] - ref["tas"])[sl]
    assert rms(d) < 0.001 and np.max(np.abs(d)) < 0.003
    for k in ("alpha", "beta"):
        assert np.max(np.abs(np.degrees(avg[k] - ref[k])[sl])) < 2e-4
    assert np.max(np.abs((avg["T_s"] - ref["T_s"])[sl])) < 1e-3


# ---------------------------------------------------------------- high rate
def test_25hz_file_imported_processed_and_averaged_agrees_with_the_1hz_file(tmp_path, one_hz):
    """`windcomp import` + `windcomp process` of a (Time, sps25) layout: 25 stamps a record at
    Time + j/25, and its 1-s means equal the 1-Hz processing of the 1-Hz file."""
    r1, a1 = one_hz
    var, g = L.derive(default_rate=25)
    nc = L.write(tmp_path / "gv25.nc", var, g)
    rec, out = tmp_path / "rec", tmp_path / "out"
    p = windcomp("import", "ncar-netcdf", nc, "--out", str(rec))
    assert p.returncode == 0, p.stderr
    assert "301 records, 25 Hz" in p.stdout
    cols = read_bag(str(rec))
    # the sps dimension expanded to stamps: Time (seconds since the file's epoch) + j/25
    epoch = calendar.timegm((2013, 10, 1, 0, 0, 0))  # the Time units of the file
    t_rec_ns = (var["Time"][1].astype(np.int64) + epoch) * 1_000_000_000
    want = (t_rec_ns[:, None] + np.arange(25)[None, :] * 40_000_000).ravel()
    for topic in (
        "/probe/static_pressure",
        "/ins/imu",
        "/ins/velocity",
        "/air/total_temperature",
        "/ncar/wind",
    ):
        np.testing.assert_array_equal(cols[topic]["stamp_ns"], want, err_msg=topic)
    np.testing.assert_allclose(
        cols["/probe/alpha_pressure"]["fluid_pressure"], var["ADIFR"][1].astype(float).ravel() * 100.0
    )
    p = windcomp("process", str(rec), "--config", CFG, "--out", str(out))
    assert p.returncode == 0, p.stderr
    air = columns_to_air(read_bag(str(out)))
    assert air["u"].size == 301 * 25 and np.all(np.isfinite(air["u"]))
    avg = {k: L.record_means(air["t_ns"], air[k], t_rec_ns) for k in ("u", "v", "w", "tas", "alpha", "beta")}
    a1 = dict(a1)
    avg["T_s"] = a1["T_s"]  # not on /wind or /air_data/flow
    assert_agrees(avg, a1)
    # and NCAR's own 1-Hz wind is met as well as from the 1-Hz file (README table: u 0.060, v 0.033)
    for k in ("u", "v"):
        assert rms(avg[k] - r1.ref[k]) < 0.1
        assert abs(rms(avg[k] - r1.ref[k]) - rms(a1[k] - r1.ref[k])) < 0.003


def test_mixed_rates_each_variable_at_its_own_rate(tmp_path, inst, one_hz):
    r1, a1 = one_hz
    var, g = L.derive(rates=MIXED)
    r = read_ncar(L.write(tmp_path / "mixed.nc", var, g))
    # a stream takes its fastest member's rate; streams keep their own
    assert r.rates == {"probe": 25, "temperature": 25, "humidity": 1, "attitude": 50, "velocity": 5, "fix": 5}
    # a sample stands for its interval [Time + j/N, Time + (j+1)/N): stamped at its middle less half a
    # sample of the fastest (50 Hz) variable, so the 50-Hz attitude sits on Time + j/50
    t0 = r1.streams["probe"]["t_ns"][0]
    for s, n in (("attitude", 50), ("probe", 25), ("velocity", 5), ("humidity", 1)):
        off = r.streams[s]["t_ns"][:n] - t0
        np.testing.assert_array_equal(off, np.round(((np.arange(n) + 0.5) / n - 0.01) * 1e9).astype(np.int64))
    air = estimate(r.streams, inst)
    # only where the slower streams have not begun or have ended (the first and last record) is
    # anything flagged: no INS or no humidity, never interpolated beyond the data
    rec = np.searchsorted(r1.streams["probe"]["t_ns"], air["t_ns"], side="right") - 1
    flagged = air["flags"] != 0
    assert set(np.unique(rec[flagged])) == {0, 300}
    assert set(np.unique(air["flags"][flagged])) <= {
        estimator.NO_INS | estimator.HUMIDITY_ASSUMED,
        estimator.HUMIDITY_ASSUMED,
        estimator.NO_INS,
    }
    assert_agrees(averaged(air, r1.streams["probe"]["t_ns"]), a1, slice(1, -1))


def test_netcdf4_file_reads_as_its_netcdf3_twin(tmp_path, inst):
    var, g = L.derive(rates=MIXED)
    r3 = read_ncar(L.write(tmp_path / "m3.nc", var, g))
    r4 = read_ncar(L.write(tmp_path / "m4.nc", var, g, fmt="NETCDF4"))
    assert r3.file_format == "netCDF-3" and r4.file_format == "NETCDF4"
    for s in r3.streams:
        for k in r3.streams[s]:
            np.testing.assert_array_equal(r3.streams[s][k], r4.streams[s][k], err_msg=f"{s}.{k}")
    for k in r3.ref:
        np.testing.assert_array_equal(r3.ref[k], r4.ref[k])


# ---------------------------------------------------------------- other names and units
RENAMED = {
    "PSXC": "PSFDC",
    "QCXC": "QCFC",
    "RTH1": "RTHL1",
    "ATX": "ATRL",
    "EWX": "EW_DPL",
    "ROLL": "ROLL_IRS2",
    "PITCH": "PITCH_IRS2",
    "THDG": "THDG_IRS2",
    "GGVEW": "VEWC",
    "GGVNS": "VNSC",
    "GGVSPD": "VSPD",
    "LATC": "GGLAT",
    "LONC": "GGLON",
    "GGALT": "GGALT_NVTL",
    "TASX": "TASF",
    "ATTACK": "AKRD",
    "SSLIP": "SSRD",
}
UNITS = {
    "PSXC": ("Pa", 100.0, 0.0),
    "RTH1": ("K", 1.0, 273.15),
    "GGALT": ("ft", 1 / 0.3048, 0.0),
    "GGVSPD": ("knots", 3600 / 1852.0, 0.0),
}


def test_renamed_layout_with_other_units_gives_the_same_result(tmp_path, inst, one_hz):
    """Another project's names (VSPD for GGVSPD, RTHL1, ATRL, EW_DPL, second IRS, ...) and units (Pa,
    K, ft, knots) give the 1-Hz file's result; NCAR's wind from UIC/VIC instead of WDC/WSC."""
    r1, a1 = one_hz
    var, g = L.derive(rename=RENAMED, units=UNITS, drop={"RTH2", "DPXC", "WDC", "WSC"})
    var["UIC"] = (("Time",), r1.ref["u"].astype(np.float32), {"units": "m/s"})
    var["VIC"] = (("Time",), r1.ref["v"].astype(np.float32), {"units": "m/s"})
    r = read_ncar(L.write(tmp_path / "renamed.nc", var, g))
    assert r.names["v_up"] == ("VSPD",) and r.names["T_total"] == ("RTHL1",)
    assert r.names["attitude"] == ("ROLL_IRS2", "PITCH_IRS2", "THDG_IRS2")
    assert r.names["wind_uv"] == ("UIC", "VIC") and r.names["TASX"] == ("TASF",)
    air = estimate(r.streams, inst)
    assert np.all(air["flags"] == 0)
    tol = {"u": 2e-4, "v": 2e-4, "w": 2e-4, "tas": 2e-4, "alpha": 2e-6, "beta": 2e-6, "T_s": 1e-4}
    for k in WIND_KEYS:  # float32 storage of the converted values: ~1e-7 relative
        np.testing.assert_allclose(air[k], a1[k], rtol=0, atol=tol[k], err_msg=k)
    np.testing.assert_allclose(r.streams["fix"]["alt"], r1.streams["fix"]["alt"], atol=1e-3)
    np.testing.assert_allclose(r.ref["u"], r1.ref["u"], atol=1e-5)
    np.testing.assert_allclose(r.ref["TASX"], r1.ref["TASX"])


def test_dew_point_instead_of_vapour_pressure(tmp_path, inst, one_hz):
    r1, a1 = one_hz
    var, g = L.derive(drop={"EWX"})
    r = read_ncar(L.write(tmp_path / "dp.nc", var, g))
    assert r.names["dew_point"] == ("DPXC",) and "e_vapour" not in r.names
    # nimbus's EWX came from DPXC over water: the two humidities agree within 1.5 % (measured 0.6-1.1 %
    # at DP -50 to -60 C: Bolton against nimbus's formula); over ice they would differ by ~40 %
    np.testing.assert_allclose(r.streams["humidity"]["rh"], r1.streams["humidity"]["rh"], rtol=0.015)
    air = estimate(r.streams, inst)
    assert np.max(np.abs(air["tas"] - a1["tas"])) < 1e-3


def test_humidity_from_the_first_source_with_data(tmp_path, one_hz):
    """EWX all fill values but DPXC valid: the dew point is used; only RHUM: RHUM (percent)."""
    r1, _ = one_hz
    var, g = L.derive()
    d, x, a = var["EWX"]
    var["EWX"] = (d, np.full_like(x, a["_FillValue"]), a)
    r = read_ncar(L.write(tmp_path / "ewfill.nc", var, g))
    assert r.names["dew_point"] == ("DPXC",) and "e_vapour" not in r.names
    np.testing.assert_allclose(r.streams["humidity"]["rh"], r1.streams["humidity"]["rh"], rtol=0.015)
    var, g = L.derive(drop={"EWX", "DPXC"})
    var["RHUM"] = (("Time",), (100.0 * r1.streams["humidity"]["rh"]).astype(np.float32), {"units": "%"})
    r = read_ncar(L.write(tmp_path / "rhum.nc", var, g))
    assert r.names["rh_percent"] == ("RHUM",)
    np.testing.assert_allclose(r.streams["humidity"]["rh"], r1.streams["humidity"]["rh"], rtol=1e-6)


def test_no_humidity_at_all_is_flagged_not_refused(tmp_path, inst):
    var, g = L.derive(drop={"EWX", "DPXC"})
    r = read_ncar(L.write(tmp_path / "dry.nc", var, g))
    assert "humidity" not in r.streams and any("no humidity" in n for n in r.notes)
    air = estimate(r.streams, inst)
    assert np.all(air["flags"] == estimator.HUMIDITY_ASSUMED) and np.all(np.isfinite(air["u"]))


def test_file_without_ncars_solution(tmp_path):
    """No WDC/WSC/TASX/ATTACK/SSLIP: imported without /ncar/* topics (was KeyError: 'WDC')."""
    var, g = L.derive(drop={"WDC", "WSC", "TASX", "ATTACK", "SSLIP"})
    nc = L.write(tmp_path / "nosol.nc", var, g)
    out = tmp_path / "rec"
    p = windcomp("import", "ncar-netcdf", nc, "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "no NCAR solution" in p.stdout
    topics = set(read_bag(str(out)))
    assert "/probe/static_pressure" in topics and not {t for t in topics if t.startswith("/ncar/")}


def test_only_the_wind_of_ncars_solution(tmp_path):
    var, g = L.derive(drop={"TASX", "ATTACK", "SSLIP"})
    out = tmp_path / "rec"
    p = windcomp("import", "ncar-netcdf", L.write(tmp_path / "w.nc", var, g), "--out", str(out))
    assert p.returncode == 0, p.stderr
    cols = read_bag(str(out))
    assert "/ncar/wind" in cols and "/ncar/air_data/flow" not in cols


def test_values_outside_the_physical_range_are_rejected_where_they_enter(tmp_path, inst):
    var, g = L.derive()
    for name, k, bad in (("PSXC", 10, 5000.0), ("THDG", 20, 999.0), ("GGVEW", 30, 3000.0)):
        x = var[name][1].copy()
        x[k] = bad
        var[name] = (var[name][0], x, var[name][2])
    r = read_ncar(L.write(tmp_path / "bad.nc", var, g))
    # PSXC is also NCAR's own copy of the static pressure (/ncar/...): rejected there too
    assert r.rejected == {"p_si": 1, "heading": 1, "v_e": 1, "PSXC": 1}
    assert np.isnan(r.streams["probe"]["p_si"][10]) and np.isnan(r.streams["attitude"]["heading"][20])
    air = estimate(r.streams, inst)
    assert np.isnan(air["u"][10]) and air["flags"][10] != 0
    assert np.isnan(air["u"][30])
    assert np.isfinite(air["u"][40])  # nothing beyond what the fault touched
    flagged = set(np.flatnonzero(air["flags"]))
    assert {10, 20, 30} <= flagged and len(flagged) <= 9  # the angle's rate differences touch neighbours


def test_alias_table_names_are_unique():
    seen = {}
    for q in QUANTITIES:
        for alt in q.alternatives:
            for n in alt:
                assert n not in seen, (n, q.key, seen.get(n))
                seen[n] = q.key


# ---------------------------------------------------------------- the real nimbus layout
def test_nimbus_full_layout_parked_on_the_ground(tmp_path, inst):
    """The 493 variables nimbus writes, parked (TAS 1.4 m/s, EWX all fill): imports; every sample
    flagged low TAS; no wind; NCAR's own wind there is 0 (nimbus zeroes winds below 30 m/s)."""
    var, _ = L.read_file(L.NIMBUS)
    assert len(var) == 493
    rec, out = tmp_path / "rec", tmp_path / "out"
    p = windcomp("import", "ncar-netcdf", L.NIMBUS, "--out", str(rec))
    assert p.returncode == 0, p.stderr
    assert "45 records, 1 Hz" in p.stdout and "no valid value in EWX" in p.stdout
    cols = read_bag(str(rec))
    np.testing.assert_array_equal(cols["/ncar/wind"]["twist.twist.linear.x"], 0.0)
    p = windcomp("process", str(rec), "--config", CFG, "--out", str(out))
    assert p.returncode == 0, p.stderr
    air = columns_to_air(read_bag(str(out)))
    assert air["u"].size == 45
    for k in ("u", "v", "w", "tas", "alpha", "beta"):
        assert np.all(np.isnan(air[k])), k
    r = read_ncar(L.NIMBUS)
    a = estimate(r.streams, inst)
    assert np.all(a["flags"] & estimator.LOW_TAS) and np.all(a["flags"] & estimator.HUMIDITY_ASSUMED)
    # the file's reference variables, read independently: what the importer took
    np.testing.assert_allclose(r.streams["probe"]["p_si"], var["PSXC"][1] * 100.0)
    np.testing.assert_allclose(r.streams["temperature"]["T_total"], var["RTX"][1] + 273.15)
    # ellipsoidal altitude: GGALT (MSL) plus the geoid height above WGS-84 the file carries
    np.testing.assert_allclose(
        r.streams["fix"]["alt"], var["GGALT"][1].astype(float) + var["GGEOIDHT"][1], rtol=1e-6
    )
    assert np.all(r.ref["TASX"] < 2.0)


def test_nimbus_layout_at_25hz(tmp_path, inst):
    """The same layout with its scalars at 25 Hz (vectors stay (Time, sps1, VectorN), unused)."""
    var, g = L.derive(default_rate=25, src=L.NIMBUS)
    r = read_ncar(L.write(tmp_path / "nimbus25.nc", var, g))
    assert r.rates["probe"] == 25 and r.streams["probe"]["t"].size == 45 * 25
    a = estimate(r.streams, inst)
    assert np.all(a["flags"] & estimator.LOW_TAS) and np.all(np.isnan(a["u"]))


# ---------------------------------------------------------------- malformed files
def _gv(**kw):
    return L.derive(**kw)


def _case(tmp_path, name):
    """(path, expected words of the message) of a malformed file."""
    p = tmp_path / f"{name}.nc"
    src = open(L.GV, "rb").read()
    if name == "random_bytes":
        p.write_bytes(np.random.default_rng(1).bytes(4000))
        return p, "not a netCDF file"
    if name == "empty":
        p.write_bytes(b"")
        return p, "empty"
    if name == "truncated":
        p.write_bytes(src[: len(src) // 2])
        return p, "truncated"
    if name == "truncated_header":
        p.write_bytes(src[:200])
        return p, "truncated"
    if name == "random_after_signature":
        p.write_bytes(b"CDF\x01" + np.random.default_rng(2).bytes(3000))
        return p, "corrupt"
    if name == "truncated_netcdf4":
        var, g = _gv(default_rate=5)
        full = L.write(tmp_path / "full4.nc", var, g, fmt="NETCDF4")
        data = open(full, "rb").read()
        p.write_bytes(data[: len(data) // 2])
        return p, "truncated"
    if name == "no_records":
        var, g = _gv(records=0)
        return L.write(p, var, g), "0 valid record(s)"
    if name == "one_record":
        var, g = _gv(records=1)
        return L.write(p, var, g), "1 valid record(s)"
    if name == "missing_adifr":
        var, g = _gv(drop={"ADIFR", "GGVSPD"})
        return L.write(p, var, g), "missing radome vertical differential pressure (ADIFR); vertical speed"
    if name == "wrong_shape":
        var, g = _gv()
        d, x, a = var["ADIFR"]
        var["ADIFR"] = (("Time", "Vector4"), np.repeat(x[:, None], 4, axis=1), a)
        return L.write(p, var, g), "variable ADIFR has dimensions (Time, Vector4)"
    if name == "sps_length":
        var, g = _gv(rates={"ADIFR": 25})
        return _sps_mismatch(p, var, g), "sps25 has length 24"
    if name == "time_backwards":
        var, g = _gv()
        d, x, a = var["Time"]
        x = x.copy()
        x[100] = x[99]
        var["Time"] = (d, x, a)
        return L.write(p, var, g), "Time does not increase (record 100"
    if name == "bad_units":
        var, g = _gv(units={"PSXC": ("inHg", 1.0, 0.0)})
        return L.write(p, var, g), "variable PSXC has units 'inHg'"
    if name == "no_time":
        var, g = _gv(rename={"Time": "time"})
        return L.write(p, var, g), "no Time variable"
    if name == "time_units":
        var, g = _gv()
        var["Time"][2]["units"] = "hours since 2013-10-01 00:00:00 +0000"
        return L.write(p, var, g), "are not 'seconds since"
    if name == "directory":
        p.mkdir()
        return p, "is a directory"
    raise AssertionError(name)


def _sps_mismatch(p, var, g):
    d, x, a = var["ADIFR"]
    var["ADIFR"] = (d, x[:, :24], a)  # a dimension named sps25 of length 24
    return L.write(p, var, g)


MALFORMED = (
    "random_bytes",
    "empty",
    "truncated",
    "truncated_header",
    "random_after_signature",
    "truncated_netcdf4",
    "no_records",
    "one_record",
    "missing_adifr",
    "wrong_shape",
    "sps_length",
    "time_backwards",
    "bad_units",
    "no_time",
    "time_units",
    "directory",
)


@pytest.mark.parametrize("name", MALFORMED)
def test_malformed_file_in_process(tmp_path, name):
    path, words = _case(tmp_path, name)
    with pytest.raises(ImportError_) as e:
        read_ncar(str(path))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(path)) and words in msg, msg


def test_malformed_files_one_line_exit_2(tmp_path, capsys):
    """The command: one line on stderr naming the file and the problem, exit 2, no traceback.
    The first case runs as a process of its own, the others through the same entry point in this
    process (an interpreter start each cost ~1 s)."""
    from wind_node.cli import main

    for i, name in enumerate(MALFORMED):
        path, words = _case(tmp_path, name)
        argv = ["import", "ncar-netcdf", str(path), "--out", str(tmp_path / f"out_{name}")]
        if i == 0:
            p = windcomp(*argv)
        else:
            capsys.readouterr()
            rc = main(argv)
            p = subprocess.CompletedProcess(argv, rc, *capsys.readouterr())
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1, (name, p.returncode, p.stderr)
        assert str(path) in lines[0] and words in lines[0] and "Traceback" not in p.stderr, (name, lines)
        assert not os.path.exists(tmp_path / f"out_{name}"), name  # no half-written recording


def test_netcdf4_file_without_the_reader(tmp_path):
    """netCDF-4 needs the netCDF4 package: without it, one line that says so (netCDF-3 still reads)."""
    var, g = _gv()
    nc4 = L.write(tmp_path / "gv4.nc", var, g, fmt="NETCDF4")
    fake = tmp_path / "fake"
    (fake / "netCDF4").mkdir(parents=True)
    (fake / "netCDF4" / "__init__.py").write_text("raise ImportError('No module named netCDF4')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(fake), L.ROOT, os.environ.get("PYTHONPATH", "")]))
    p = windcomp("import", "ncar-netcdf", nc4, "--out", str(tmp_path / "o4"), env=env)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert nc4 in p.stderr and "needs the netCDF4 package" in p.stderr
    p = windcomp("import", "ncar-netcdf", L.GV, "--out", str(tmp_path / "o3"), env=env)
    assert p.returncode == 0, p.stderr


def test_a_slow_variables_impossible_value_is_not_interpolated_into_its_neighbours(tmp_path):
    """A 1-Hz PSXC record of 5000 hPa in a file whose probe stream is 25 Hz (ADIFR): rejected at
    its own rate, before the interpolation, not after it (the 0.5 s either side carried 515-1076
    hPa, physical-looking, while the truth was ~330 hPa); what it touches is NaN, nothing kept."""
    var, g = L.derive(rates={"ADIFR": 25})
    good = read_ncar(L.write(tmp_path / "good.nc", var, g)).streams["probe"]["p_si"]
    x = var["PSXC"][1].copy()
    x[150] = 5000.0
    var["PSXC"] = (var["PSXC"][0], x, var["PSXC"][2])
    r = read_ncar(L.write(tmp_path / "bad.nc", var, g))
    got = r.streams["probe"]["p_si"]
    assert r.rejected["p_si"] == 1
    changed = ~(np.isclose(got, good, rtol=0, atol=1e-6) | np.isnan(got))
    assert not changed.any(), got[changed]  # every value kept is the good file's
    lost = np.flatnonzero(np.isnan(got) & np.isfinite(good))
    assert 0 < lost.size <= 2 * 25 and abs(lost.mean() / 25 - 150) < 1.5  # the record's +-1 s


def test_infinities_and_ncars_own_values_are_range_checked(tmp_path):
    """inf in an input, and NCAR's own solution beyond any aircraft (TASX 5e4 m/s, WSC 9e3 m/s,
    ATTACK 170 deg): NaN and counted, not written into the recording as they were."""
    var, g = L.derive()
    n = len(var["Time"][1])
    var["GGEOIDHT"] = (("Time",), np.full(n, 18.5, np.float32), {"units": "m"})
    for name, k, bad in (
        ("QCXC", 10, np.inf),
        ("GGALT", 11, -np.inf),
        ("TASX", 12, 5e4),
        ("WSC", 13, 9e3),
        ("ATTACK", 14, 170.0),
        ("GGEOIDHT", 15, 500.0),
    ):
        x = var[name][1].astype(float).copy()
        x[k] = bad
        var[name] = (var[name][0], x.astype(var[name][1].dtype), var[name][2])
    r = read_ncar(L.write(tmp_path / "inf.nc", var, g))
    assert {
        "q_ci": 1,
        "alt": 1,
        "TASX": 1,
        "WSC": 1,
        "ATTACK": 1,
        "geoid": 1,
    }.items() <= r.rejected.items(), r.rejected
    assert np.isnan(r.streams["fix"]["alt"][15])  # GGALT + an impossible geoid height: no height
    assert np.isnan(r.streams["probe"]["q_ci"][10]) and np.isnan(r.streams["fix"]["alt"][11])
    assert np.isnan(r.ref["TASX"][12]) and np.isnan(r.ref["u"][13]) and np.isnan(r.ref["ATTACK"][14])
    for col in (r.streams["probe"]["q_ci"], r.streams["fix"]["alt"], r.ref["TASX"], r.ref["u"]):
        assert not np.isinf(col).any()


def test_a_slower_variable_is_never_extrapolated(tmp_path):
    """docs/ncar-import.md: values are interpolated between a slower variable's samples, never
    held beyond them. A 1-Hz PSXC beside a 25-Hz ADIFR: before its first sample (0.48 s into the
    first record) and after its last, the 25-Hz probe stream is NaN, not the first value held."""
    var, g = L.derive(rates={"ADIFR": 25})
    r = read_ncar(L.write(tmp_path / "edge.nc", var, g))
    p = r.streams["probe"]["p_si"]
    assert np.isnan(p[:12]).all() and np.isfinite(p[12:-12]).all() and np.isnan(p[-12:]).all()


def test_high_rate_records_closer_than_a_second_are_refused(tmp_path):
    """(Time, sps25) records 0.5 s apart: each record's 25 samples span a second, so they would
    interleave with the next record's (imported as "25 Hz" before, ADIFR alternating); refused
    with one line."""
    var, g = L.derive(rates={"ADIFR": 25}, records=40)
    dims, t, attrs = var["Time"]
    var["Time"] = (dims, t[0] + 0.5 * np.arange(len(t)), attrs)
    nc = L.write(tmp_path / "half.nc", var, g)
    with pytest.raises(ValueError, match="0.5 s apart .* a high-rate record holds one second"):
        read_ncar(nc)
