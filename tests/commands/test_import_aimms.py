"""`windcomp import aimms-capture`: a raw AIMMS-20 capture becomes the topics its packets carry."""

import math
import os
import subprocess
import sys

import numpy as np

from wind_node.io.bag import read_bag
from wind_node.io.parsers.aimms import encode_met, encode_state
from wind_node.io.parsers.capture import CaptureWriter

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def test_capture_to_recording(tmp_path):
    cap = tmp_path / "aimms.cap"
    t0 = 1.7e9 + 12 * 3600  # host time of 12:00:00 UTC of some day
    with CaptureWriter(str(cap)) as w:
        for k in range(20):  # 20 s at 1 Hz: a met and a state packet a second, garbage between
            utc = 12 * 3600 + k
            w.write(
                encode_state(
                    utc,
                    lat=45.0 + 1e-4 * k,
                    lon=7.5,
                    alt=3000.0,
                    v_n=80.0,
                    v_e=-5.0,
                    v_d=0.5,
                    roll=math.radians(10.0),
                    pitch=math.radians(2.0),
                    heading=math.radians(350.0),
                    tas=81.25,
                    w_wind=0.4,
                    sideslip=math.radians(-1.5),
                ),
                t0 + k + 0.02,
            )
            w.write(b"\x00garbage\x01\xff", t0 + k + 0.03)
            frame = encode_met(utc, 268.15, 0.45, 70000.0, wind_n=3.1, wind_e=-4.2)
            if k == 7:  # a corrupted frame: counted, not imported
                frame = frame[:-1] + bytes([frame[-1] ^ 0x5A])
            w.write(frame, t0 + k + 0.05)
    out = tmp_path / "bag"
    r = subprocess.run(
        [sys.executable, "-m", "wind_node", "import", "aimms-capture", str(cap), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    assert "19 met and 20 state packets" in r.stdout and "checksum_errors 1" in r.stdout
    cols = read_bag(str(out))
    wind = cols["/aimms/wind"]
    assert len(wind["stamp_ns"]) == 19
    np.testing.assert_allclose(wind["twist.twist.linear.x"], -4.2)  # east, toward
    np.testing.assert_allclose(wind["twist.twist.linear.y"], 3.1)
    np.testing.assert_allclose(wind["twist.twist.linear.z"], 0.4)  # from the state packet of that second
    np.testing.assert_allclose(cols["/aimms/air_temperature"]["temperature"], -5.0, atol=1e-9)
    np.testing.assert_allclose(cols["/aimms/static_pressure"]["fluid_pressure"], 70000.0)
    flow = cols["/aimms/flow"]
    np.testing.assert_allclose(flow["vector.x"], 81.25)
    np.testing.assert_allclose(np.degrees(flow["vector.z"]), -1.5, atol=0.01)
    # the attitude reaches the contract's /ins/imu; decode it back through the adapters
    from msgs_adapters.convert import columns_to_streams

    s = columns_to_streams(cols)
    np.testing.assert_allclose(np.degrees(s["attitude"]["heading"]), 350.0, atol=0.02)
    np.testing.assert_allclose(np.degrees(s["attitude"]["roll"]), 10.0, atol=0.01)
    np.testing.assert_allclose(s["velocity"]["v_n"], 80.0)
    # stamps follow the packets' whole-second UTC clock, one second apart
    d = np.diff(cols["/ins/velocity"]["stamp_ns"]) / 1e9
    np.testing.assert_allclose(d, 1.0, atol=0.05)


def test_capture_without_packets(tmp_path):
    cap = tmp_path / "noise.cap"
    with CaptureWriter(str(cap)) as w:
        w.write(bytes(range(256)) * 4, 1.7e9)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "wind_node",
            "import",
            "aimms-capture",
            str(cap),
            "--out",
            str(tmp_path / "b"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "no valid AIMMS-20 packet" in r.stderr and r.stderr.count("\n") == 1
