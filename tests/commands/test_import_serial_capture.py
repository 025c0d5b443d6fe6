"""`windcomp import serial-capture`: a simulated flight's serial byte streams (written by the
simulator's devices, as they reach the drivers' ports) round-trip to the flight's values; a bad
sample time with a valid checksum drops only its own scan; gpsd's real receiver logs import with
gpsd's values; bad input is one line and exit 2."""

import json
import math
import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from msgs_adapters.convert import columns_to_streams
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.analysis.sim.recording import write_simulation
from wind_node.io.bag import read_bag
from wind_node.io.importers.serial_capture import import_serial_capture
from wind_node.io.parsers.capture import CaptureWriter
from wind_node.io.parsers.framing import nmea_wrap
from wind_node.live.devices import FlightEncoder

ROOT = Path(__file__).resolve().parents[2]
GPSD = ROOT.parent / "shared" / "data" / "gpsd"
LATENCY = 0.002  # the port's minimum delay: part of the sample clock's offset


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flight")
    res = simulate(get_scenario("level", seed=5, duration_scale=0.02))  # 10 s at 100 Hz
    write_simulation(res, str(tmp / "flight"))
    streams = columns_to_streams(read_bag(tmp / "flight" / "recording"))
    return streams, FlightEncoder(streams, devices=("probe", "ins"))


def _capture(path, enc, device, rng, bad=None):
    """The device's bytes as the driver's capture_dir would store them: one chunk a sample, each
    received 2-5 ms after it was taken (every 10th sample after 2 ms); ``bad`` (index -> frame) puts a frame into the chunk of
    the 54 samples from that index on (one read holding 55 frames)."""
    with CaptureWriter(str(path), meta={"source": device}) as w:
        n = enc.count(device)
        i = 0
        t = enc.t[device]
        while i < n:
            if bad and i in bad:
                data = (
                    b"".join(enc.frames(device, k) for k in range(i, i + 27))
                    + bad[i]
                    + b"".join(enc.frames(device, k) for k in range(i + 27, i + 54))
                )
                w.write(data, float(t[i + 53]) + LATENCY + 0.001)
                i += 54
                continue
            jitter = 0.0 if i % 10 == 0 else rng.uniform(0.0, 0.003)  # every 10th on the minimum
            w.write(enc.frames(device, i), float(t[i]) + LATENCY + jitter)
            i += 1


def test_simulated_probe_stream_round_trips_and_bad_stamps_drop_only_their_scan(tmp_path, flight):
    streams, enc = flight
    pr = streams["probe"]
    n = len(pr["t"])
    # the three sample times, each with a valid checksum, inside a read of 54 good scans
    bad = {
        200 + 100 * j: nmea_wrap(f"PSCAN,{9000 + j},{t},70000.00,4500.000,1.000,1.000,15.000,0.4500")
        for j, t in enumerate(("1e25", "1e300", "1e20"))
    }
    cap = tmp_path / "probe.wcap"
    _capture(cap, enc, "probe", random.Random(1), bad)
    out = tmp_path / "probe-bag"
    msg = import_serial_capture(str(cap), str(out), "pscan")
    assert "bad_sample_time 3" in msg, msg
    cols = read_bag(str(out))
    got = columns_to_streams(cols)["probe"]
    assert len(got["t_ns"]) == n  # every good scan, none of the bad
    # stamps: the sample clock maps the device clock onto host time (the minimum latency is part
    # of the offset) with no jump: the flight's own sample times, 1 us resolution of the line
    t_true = np.asarray(pr["t"], float)
    lag = got["t_ns"] / 1e9 - t_true
    assert np.all((lag[:10] >= LATENCY - 2e-6) & (lag[:10] <= LATENCY + 0.003))  # before a quick arrival
    np.testing.assert_allclose(lag[10:], LATENCY, atol=2e-6)
    for k, res in (("p_si", 0.005), ("q_ci", 5e-4), ("dp_alpha", 5e-4), ("dp_beta", 5e-4)):
        np.testing.assert_allclose(got[k], pr[k], atol=res + 1e-9)
    T = columns_to_streams(cols)["temperature"]
    assert len(T["t"]) == n
    np.testing.assert_allclose(T["T_total"], enc.T, atol=5e-4 + 1e-9)


def test_simulated_ins_stream_round_trips(tmp_path, flight):
    streams, enc = flight
    cap = tmp_path / "ins.wcap"
    _capture(cap, enc, "ins", random.Random(2))
    out = tmp_path / "ins-bag"
    msg = import_serial_capture(str(cap), str(out), "vectornav")
    assert "imu_unpaired" not in msg, msg
    got = columns_to_streams(read_bag(str(out)))
    a, v = streams["attitude"], streams["velocity"]
    n = len(a["t"])
    assert len(got["attitude"]["t"]) == n and len(got["velocity"]["t"]) == n
    t_true = np.asarray(a["t"], float)
    lag = got["attitude"]["t"] - t_true
    np.testing.assert_allclose(lag[10:], LATENCY, atol=2e-6)
    np.testing.assert_array_equal(got["velocity"]["t"], got["attitude"]["t"])  # one sample
    d = math.radians(0.0005) + 1e-9  # 0.001 deg on the wire
    np.testing.assert_allclose(got["attitude"]["roll"], a["roll"], atol=d)
    np.testing.assert_allclose(got["attitude"]["pitch"], a["pitch"], atol=d)
    dh = (got["attitude"]["heading"] - a["heading"] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(dh)) <= d
    for k in ("p", "q", "r"):
        np.testing.assert_allclose(got["attitude"][k], a[k], atol=5e-7 + 1e-9)
    for k in ("v_n", "v_e", "v_d"):
        np.testing.assert_allclose(got["velocity"][k], v[k], atol=5e-4 + 1e-9)
    np.testing.assert_allclose(got["fix"]["lat"], enc.lat, atol=5e-9 + 1e-12)
    np.testing.assert_allclose(got["fix"]["alt"], enc.alt, atol=5e-4 + 1e-9)


def _gpsd_fix_reports(name):
    """gpsd's TPV after each GGA: {UTC time of day: (lat, lon, altMSL)}."""
    lines = (GPSD / f"{name}.log.chk").read_text("latin-1").splitlines()
    out = {}
    for a, b in zip(lines, lines[1:]):
        if a[3:6] == "GGA" and b.startswith("{"):
            r = json.loads(b)
            if "lat" in r and "time" in r:
                h, m, s = r["time"].split("T")[1].rstrip("Z").split(":")
                out[round(int(h) * 3600 + int(m) * 60 + float(s), 3)] = (r["lat"], r["lon"], r.get("altMSL"))
    return out


@pytest.mark.skipif(not GPSD.is_dir(), reason="../shared/data/gpsd not present")
@pytest.mark.parametrize("name", ["rst39", "hemi"])
def test_gpsd_logs_import_with_gpsds_values(tmp_path, name):
    out = tmp_path / "bag"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "wind_node",
            "import",
            "serial-capture",
            "--format",
            "nmea",
            str(GPSD / f"{name}.log"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    fix = read_bag(str(out))["/ins/fix"]
    want = _gpsd_fix_reports(name)
    tod = np.round((fix["stamp_ns"] / 1e9) % 86400.0, 3)
    matched = 0
    for t, lat, lon, alt in zip(tod, fix["latitude"], fix["longitude"], fix["altitude"]):
        if t in want:
            glat, glon, galt = want[t]
            assert abs(lat - glat) <= 5.1e-10 and abs(lon - glon) <= 5.1e-10
            if name == "rst39":  # no geoid separation in its GGA: the MSL altitude (README)
                assert abs(alt - galt) <= 5.1e-4
            matched += 1
    assert matched == len(want) and matched >= 5, (matched, len(want))
    if name == "rst39":
        assert "no_geoid_separation 40" in r.stdout


def test_bad_input_one_line_exit_2(tmp_path):
    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "wind_node", "import", "serial-capture", *args],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )

    noise = tmp_path / "noise.bin"
    noise.write_bytes(bytes(random.Random(3).randbytes(5000)).replace(b"$", b"x"))
    for args, text in (
        (["--format", "nmea", str(tmp_path / "missing"), "--out", str(tmp_path / "a")], "no such file"),
        (["--format", "nmea", str(noise), "--out", str(tmp_path / "b")], "no valid nmea frame"),
        ([str(noise), "--out", str(tmp_path / "c")], "needs --format"),
        (["--format", "pscan", str(noise), "--out", str(tmp_path / "d")], "no valid pscan frame"),
    ):
        r = run(*args)
        assert r.returncode == 2 and text in r.stderr and r.stderr.count("\n") == 1, (args, r.stderr)
        assert not os.path.exists(args[-1])  # nothing half-written
