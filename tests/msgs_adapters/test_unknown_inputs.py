"""A value the INS does not give is unknown, never zero (INTERFACE.md: a sample that cannot be
computed is NaN, "never silently dropped or invented"). The body rates of a source without them
(VectorNav in ``vnins`` mode, NMEA PASHR, NovAtel INSPVA, the AIMMS-20 as the INS) and the
vertical velocity of NMEA VTG are published as 0 with covariance -1 (REP-145); the wind node reads
them as NaN: with a lever arm no wind can be computed from them (Omega x L), without one the rates
do not enter at all, and without vertical velocity there is no w."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from msgs_adapters.convert import columns_to_streams
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.io.parsers.ins_assembly import ins_message_columns
from wind_node.live.drivers.ins_node import IMU, VEL, unknown_as_nan
from wind_node.physics import estimator, pipeline

RATES = ("p", "q", "r")


def _ins_streams(n: int = 3) -> dict:
    t = np.arange(n, dtype=np.int64) * 10_000_000 + 1_700_000_000_000_000_000
    att = {
        "t_ns": t,
        "roll": np.full(n, 0.1),
        "pitch": np.full(n, 0.05),
        "heading": np.full(n, 1.0),
        "p": np.full(n, 0.02),
        "q": np.full(n, -0.01),
        "r": np.full(n, 0.03),
        "a_x": np.zeros(n),
        "a_y": np.zeros(n),
        "a_z": np.full(n, -9.81),
    }
    vel = {"t_ns": t, "v_n": np.full(n, 50.0), "v_e": np.full(n, 20.0), "v_d": np.full(n, -2.0)}
    return {"attitude": att, "velocity": vel}


def test_messages_marked_unknown_are_read_as_nan() -> None:
    """Messages made as the drivers make them (0 and covariance -1 where unknown) read back as
    NaN exactly there; the known samples keep their values."""
    st = _ins_streams()
    known_rates, known_vd = np.array([1, 0, 1]), np.array([0, 1, 1])
    cols = ins_message_columns({k: dict(v) for k, v in st.items()}, known_rates, known_vd)
    assert cols["/ins/imu"]["angular_velocity_covariance"][1, 0] == -1.0
    back = columns_to_streams(cols)
    for k in RATES:
        got = back["attitude"][k]
        assert math.isnan(got[1]) and np.allclose(got[[0, 2]], st["attitude"][k][[0, 2]], atol=1e-15)
    vd = back["velocity"]["v_d"]
    assert math.isnan(vd[0]) and np.allclose(vd[1:], -2.0, atol=1e-15)
    # all known: nothing becomes NaN
    all_known = columns_to_streams(ins_message_columns({k: dict(v) for k, v in st.items()}, None, None))
    assert all(np.isfinite(all_known["attitude"][k]).all() for k in RATES)
    assert np.isfinite(all_known["velocity"]["v_d"]).all()


def test_in_process_records_carry_nan_where_unknown() -> None:
    """The INS driver's records for the in-process wind node: the same rule as the messages."""
    rec = {
        IMU: {"t_ns": [1, 2], "p": [0.0, 0.1], "q": [0.0, 0.2], "r": [0.0, 0.3]},
        VEL: {"t_ns": [1, 2], "v_d": [0.0, -1.0]},
    }
    got = unknown_as_nan(rec, [0, 1], [0, 1])
    for k in RATES:
        assert math.isnan(got[IMU][k][0]) and got[IMU][k][1] == rec[IMU][k][1]
    assert math.isnan(got[VEL]["v_d"][0]) and got[VEL]["v_d"][1] == -1.0
    assert rec[IMU]["p"][0] == 0.0  # the messages' records are left as they are
    assert unknown_as_nan(rec, [1, 1], [1, 1]) is rec


@pytest.fixture(scope="module")
def flight():
    res = simulate(get_scenario("demo", seed=3, duration_scale=0.3))
    return res


def _without(streams: dict, stream: str, keys: tuple) -> dict:
    out = {k: dict(v) for k, v in streams.items()}
    for k in keys:
        out[stream][k] = np.full(len(out[stream]["t"]), np.nan)
    return out


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_no_lever_arm_needs_no_rates(flight, backend: str) -> None:
    """Omega x 0 = 0: without a lever arm, unknown rates give the wind and its covariance of the
    true rates, exactly."""
    inst = dataclasses.replace(flight.installation, lever_arm=(0.0, 0.0, 0.0))
    ref = pipeline.estimate_streams(flight.streams, inst, backend=backend)
    got = pipeline.estimate_streams(_without(flight.streams, "attitude", RATES), inst, backend=backend)
    ok = (ref["flags"] & estimator.NAN_BITS) == 0
    assert ok.mean() > 0.99
    for k in ("u", "v", "w", "tas", "var_u", "var_v", "var_w", "cov_uv"):
        assert np.array_equal(got[k][ok], ref[k][ok]), k
    assert np.array_equal(got["flags"], ref["flags"])


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_lever_arm_without_rates_or_no_vertical_velocity_is_no_wind(flight, backend: str) -> None:
    """With a lever arm and no rates, or with no vertical velocity, no sample's wind can be
    computed: NaN and flagged, never the wind of invented zeros."""
    inst = flight.installation
    assert any(inst.lever_arm)
    for stream, keys in (("attitude", RATES), ("velocity", ("v_d",))):
        got = pipeline.estimate_streams(_without(flight.streams, stream, keys), inst, backend=backend)
        assert not np.isfinite(got["u"] + got["v"] + got["w"]).any(), stream
        assert ((got["flags"] & estimator.NAN_BITS) != 0).all(), stream


def test_an_orientation_that_is_no_rotation_is_rejected() -> None:
    """|q| far from 1 (w = 1e200, inf, zeros) is no attitude: NaN there, not level with heading
    90 deg (which moved that sample's wind by 70 m/s); a normalised float32 quaternion passes."""
    st = _ins_streams(4)
    cols = ins_message_columns({k: dict(v) for k, v in st.items()}, None, None)
    imu = cols["/ins/imu"]
    q = {k: np.array(imu[f"orientation.{k}"], dtype=float) for k in "xyzw"}
    q["w"][1] = 1e200
    q["x"][2] = np.inf
    for k in "xyzw":
        q[k][3] = 0.0
    q32 = np.array([q[k][0] for k in "xyzw"], dtype=np.float32)
    q["x"][0], q["y"][0], q["z"][0], q["w"][0] = (float(v) for v in q32 / np.linalg.norm(q32))
    for k in "xyzw":
        imu[f"orientation.{k}"] = q[k]
    att = columns_to_streams(cols)["attitude"]
    assert np.isfinite([att[k][0] for k in ("roll", "pitch", "heading")]).all()
    assert att["roll"][0] == pytest.approx(0.1, abs=1e-6)
    for i in (1, 2, 3):
        assert all(math.isnan(att[k][i]) for k in ("roll", "pitch", "heading")), i
