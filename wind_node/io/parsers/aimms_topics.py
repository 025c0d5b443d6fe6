"""AIMMS-20 records -> message columns of the topics they feed (no ROS; one record or a batch).

Used by the AIMMS driver node (live) and by ``windcomp import aimms-capture`` (offline), so a
capture replayed either way gives the same messages. What the packets carry:

- met packet (ID 0): ``/aimms/wind`` (TwistWithCovarianceStamped, ``enu``: x east, y north (the
  packet's wind vector, toward), z the vertical wind of the latest state packet within 1 s, else
  NaN; all NaN when the wind-valid bit is clear), ``/aimms/air_temperature`` (degC),
  ``/aimms/static_pressure`` (Pa), ``/aimms/relative_humidity`` (0..1);
- aircraft-state packet (ID 1): ``/aimms/flow`` (Vector3Stamped: x TAS, y angle of attack (not in
  the packet: NaN), z sideslip), and the contract's ``/ins/imu`` (attitude only: the packet has no
  rates, so rates are 0 with covariance[0] = -1), ``/ins/velocity``, ``/ins/fix``.
The raw probe pressures never leave the AIMMS's internal CAN bus, so the contract's /probe/* topics
cannot be fed from this port.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from msgs_adapters.convert import T0_C, streams_to_columns

if TYPE_CHECKING:
    from wind_node.io.parsers.aimms import AimmsMet, AimmsState

TWIST = "geometry_msgs/msg/TwistWithCovarianceStamped"
AIMMS_TOPICS = {
    "/aimms/wind": (TWIST, "enu"),
    "/aimms/air_temperature": ("sensor_msgs/msg/Temperature", "probe"),
    "/aimms/static_pressure": ("sensor_msgs/msg/FluidPressure", "probe"),
    "/aimms/relative_humidity": ("sensor_msgs/msg/RelativeHumidity", "probe"),
    "/aimms/flow": ("geometry_msgs/msg/Vector3Stamped", "base_link"),
}
VERTICAL_WIND_MAX_AGE_NS = 1_000_000_000


def met_columns(
    t_ns: np.ndarray | Sequence[int], mets: Sequence[AimmsMet], w_up: np.ndarray | Sequence[float]
) -> dict[str, dict[str, np.ndarray]]:
    """Columns of the met-packet topics. t_ns: stamps (ns); mets: AimmsMet records; w_up: the
    vertical wind to attach to each (NaN when no state packet within 1 s)."""
    t = np.asarray(t_ns, dtype=np.int64)
    n = t.size
    valid = np.array([m.wind_valid for m in mets], dtype=bool)
    nan = np.full(n, np.nan)
    east = np.where(valid, [m.wind_e for m in mets], np.nan) if n else nan
    north = np.where(valid, [m.wind_n for m in mets], np.nan) if n else nan
    up = np.where(valid, np.asarray(w_up, dtype=float), np.nan) if n else nan
    cov = np.zeros((n, 36))
    cov[:, 21] = cov[:, 28] = cov[:, 35] = -1.0
    z = np.zeros(n)
    return {
        "/aimms/wind": {
            "stamp_ns": t,
            "twist.twist.linear.x": east,
            "twist.twist.linear.y": north,
            "twist.twist.linear.z": up,
            "twist.twist.angular.x": z,
            "twist.twist.angular.y": z,
            "twist.twist.angular.z": z,
            "twist.covariance": cov,
        },
        "/aimms/air_temperature": {
            "stamp_ns": t,
            "temperature": np.array([m.temperature for m in mets], float) - T0_C,
            "variance": z,
        },
        "/aimms/static_pressure": {
            "stamp_ns": t,
            "fluid_pressure": np.array([m.p_static for m in mets], float),
            "variance": z,
        },
        "/aimms/relative_humidity": {
            "stamp_ns": t,
            "relative_humidity": np.array([m.rh for m in mets], float),
            "variance": z,
        },
    }


def state_columns(
    t_ns: np.ndarray | Sequence[int], states: Sequence[AimmsState]
) -> dict[str, dict[str, np.ndarray]]:
    """Columns of /aimms/flow and of the contract's /ins/imu, /ins/velocity, /ins/fix."""
    t = np.asarray(t_ns, dtype=np.int64)
    col = lambda name: np.array([getattr(s, name) for s in states], dtype=float)  # noqa: E731
    zero = np.zeros(t.size)
    streams = {
        "attitude": {
            "t_ns": t,
            "roll": col("roll"),
            "pitch": col("pitch"),
            "heading": np.mod(col("heading"), 2 * np.pi),
            "p": zero,
            "q": zero,
            "r": zero,
        },
        "velocity": {"t_ns": t, "v_n": col("v_n"), "v_e": col("v_e"), "v_d": col("v_d")},
        "fix": {"t_ns": t, "lat": col("lat"), "lon": col("lon"), "alt": col("alt")},
    }
    cols = streams_to_columns(streams)
    for key in ("angular_velocity_covariance", "linear_acceleration_covariance"):
        c = np.array(cols["/ins/imu"][key], dtype=float)
        c[:, 0] = -1.0  # the packet has no rates or accelerations
        cols["/ins/imu"][key] = c
    out = {k: cols[k] for k in ("/ins/imu", "/ins/velocity", "/ins/fix")}
    out["/aimms/flow"] = {
        "stamp_ns": t,
        "vector.x": col("tas"),
        "vector.y": np.full(t.size, np.nan),
        "vector.z": col("sideslip"),
    }
    return out


def vertical_wind_for(
    met_t_ns: np.ndarray | Sequence[int],
    state_t_ns: np.ndarray | Sequence[int],
    state_w: np.ndarray | Sequence[float],
) -> np.ndarray:
    """For each met stamp, the vertical wind of the latest state packet at most 1 s before it."""
    met_t = np.asarray(met_t_ns, dtype=np.int64)
    st = np.asarray(state_t_ns, dtype=np.int64)
    w = np.asarray(state_w, dtype=float)
    if st.size == 0:
        return np.full(met_t.size, np.nan)
    order = np.argsort(st, kind="stable")
    st, w = st[order], w[order]
    i = np.searchsorted(st, met_t, side="right") - 1
    ok = (i >= 0) & (met_t - st[np.clip(i, 0, None)] <= VERTICAL_WIND_MAX_AGE_NS)
    return np.where(ok, w[np.clip(i, 0, None)], np.nan)
