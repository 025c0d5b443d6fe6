"""ROS message columns <-> physics streams: the one place where frames are converted.

Message columns are what ``msgs_adapters.cdr.decode`` returns (and ``encode`` takes): a dict of
numpy arrays keyed by the flattened message field path (``stamp_ns``, ``fluid_pressure``,
``orientation.x``, ``twist.twist.linear.x``, ...), in the message's own frame (ENU, FLU, deg C).
Streams are the physics-frame dicts of the README ("Internal data model"): NED, FRD, Euler angles,
kelvin. Batched: one call converts a whole recording or one live sample alike.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike

from msgs_adapters import topics
from wind_node.physics import frames
from wind_node.physics.constants import T0_C
from wind_node.physics.limits import LIMITS

PROBE_TOPICS = {
    "/probe/static_pressure": "p_si",
    "/probe/dynamic_pressure": "q_ci",
    "/probe/alpha_pressure": "dp_alpha",
    "/probe/beta_pressure": "dp_beta",
}
INPUT_TOPICS = topics.INPUT_TOPICS
# the estimator's outputs: the contract's output topics except the diagnostics
OUTPUT_TOPICS = tuple(t for t in topics.OUTPUT_TOPICS if t != topics.DIAGNOSTICS_TOPIC)


def _t(cols):
    return np.asarray(cols["stamp_ns"], dtype=np.int64)


def _seconds(ns):
    return np.asarray(ns, dtype=np.int64) / 1e9


def _occurrence(stamps):
    """For each stamp, how many equal stamps come before it (0 for the first of its value)."""
    order = np.argsort(stamps, kind="stable")
    ss = stamps[order]
    run_start = np.r_[0, np.flatnonzero(ss[1:] != ss[:-1]) + 1] if len(ss) else np.zeros(0, np.int64)
    lengths = np.diff(np.r_[run_start, len(ss)])
    rank = np.empty(len(ss), np.int64)
    rank[order] = np.arange(len(ss)) - np.repeat(run_start, lengths)
    return rank


def probe_stream(
    topic_columns: Mapping[str, Mapping[str, np.ndarray | str]],
) -> tuple[dict[str, np.ndarray], int]:
    """:func:`probe_scans` with the number of scans missing a port."""
    out, missing = probe_scans(topic_columns)
    return out, int(np.count_nonzero(missing))


def probe_scans(
    topic_columns: Mapping[str, Mapping[str, np.ndarray | str]],
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The ``probe`` stream from the four /probe/* topics (one scan = one identical stamp).

    When the four topics' stamps are identical (the contract), values pair up in order and
    duplicates are kept. Otherwise scans are matched by header stamp (the k-th message of a stamp
    on one topic with the k-th of that stamp on the others), whatever the order or the log times:
    a port missing from a scan is NaN there (the estimator flags it ``nan_input``), never a
    value of another scan. Returns (stream, bool mask of the scans missing a port).
    """
    present = {
        k: topic_columns[k] for k in PROBE_TOPICS if k in topic_columns and len(topic_columns[k]["stamp_ns"])
    }
    if not present:
        return {}, np.zeros(0, bool)
    stamps = [_t(c) for c in present.values()]
    same = len(present) == 4 and all(
        s.shape == stamps[0].shape and np.array_equal(s, stamps[0]) for s in stamps
    )
    if same:
        t_ns = stamps[0]
        out = {"t_ns": t_ns, "t": _seconds(t_ns)}
        for topic, name in PROBE_TOPICS.items():
            out[name] = np.asarray(present[topic]["fluid_pressure"], dtype=float)
        return out, np.zeros(len(t_ns), bool)
    key = np.dtype([("t", "<i8"), ("k", "<i8")])
    keys = []
    for s in stamps:
        k = np.empty(len(s), key)
        k["t"], k["k"] = s, _occurrence(s)
        keys.append(k)
    scans, where = np.unique(np.concatenate(keys), return_inverse=True)
    where = where.reshape(-1)
    t_ns = scans["t"].copy()
    out = {"t_ns": t_ns, "t": _seconds(t_ns)}
    missing = np.zeros(len(t_ns), bool)
    bounds = np.cumsum([0] + [len(s) for s in stamps])
    slot = dict(zip(present, zip(bounds[:-1].tolist(), bounds[1:].tolist())))
    for topic, name in PROBE_TOPICS.items():
        col = np.full(t_ns.shape, np.nan)
        have = np.zeros(len(t_ns), bool)
        if topic in present:
            lo, hi = slot[topic]
            col[where[lo:hi]] = np.asarray(present[topic]["fluid_pressure"], dtype=float)
            have[where[lo:hi]] = True
        out[name] = col
        missing |= ~have
    return out, missing


# stream column -> its name in wind_node.physics.limits.LIMITS (the same name unless listed)
_LIMIT_OF = {"a_x": "accel", "a_y": "accel", "a_z": "accel"}


def reject_unphysical(
    streams: dict[str, dict[str, np.ndarray]], counts: dict[str, int] | None = None, own: object | None = None
) -> dict[str, dict[str, np.ndarray]]:
    """Set every value outside its physical range (``wind_node.physics.limits``; NaN and inf
    included) to NaN, in place, keeping its stamp: the estimator then flags the samples that
    would have used it (``nan_input``) instead of interpolating a wrong value into them.

    ``counts``: a dict that gets ``{"rejected <column>": n}`` added, counting only samples
    stamped in ``own`` = (start_ns, stop_ns) when given (windows with margins count once).
    """
    for stream in streams.values():
        mine = None
        if own is not None and counts is not None:
            t_ns = _ns(stream)
            mine = (t_ns >= own[0]) & (t_ns < own[1])
        for name, values in list(stream.items()):
            lim = LIMITS.get(_LIMIT_OF.get(name, name))
            if lim is None or name in ("t", "t_ns"):
                continue
            v = np.asarray(values, dtype=float)
            bad = ~((v >= lim.lo) & (v <= lim.hi))  # NaN compares False: no warning, rejected
            if not bad.any():
                continue
            values = np.array(values, dtype=float)
            values[bad] = np.nan
            stream[name] = values
            if counts is not None:
                n = int(np.count_nonzero(bad if mine is None else bad & mine))
                if n:
                    counts[f"rejected {name}"] = counts.get(f"rejected {name}", 0) + n
    return streams


# |q|^2 of an orientation beyond 1 +- this is no rotation anyone meant (normalising a float32
# quaternion leaves ~1e-7)
QUATERNION_NORM2_TOL = 0.1


def _unknown(c: Mapping, key: str, element: int) -> np.ndarray | None:
    """Where a covariance column marks its element ``element`` unknown (REP-145: -1), the
    samples whose value the source did not give (the drivers publish 0 there); None when the
    columns carry no covariance or mark nothing."""
    cov = c.get(key)
    if cov is None:
        return None
    cov = np.asarray(cov, dtype=float)
    if cov.ndim != 2 or cov.shape[1] <= element:
        return None
    unknown = cov[:, element] == -1.0
    return unknown if unknown.any() else None


def columns_to_streams(
    topic_columns: Mapping[str, Mapping[str, np.ndarray | str]],
    counts: dict[str, int] | None = None,
    own: object | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Physics streams from decoded message columns of the contract's input topics.

    Values that cannot be physical become NaN (``reject_unphysical``). ``counts``: a dict that
    gets the rejections and ``probe scans missing a port`` added; ``own``: (start_ns, stop_ns)
    of the samples to count (a window's own range).
    """
    streams = {}
    probe, gap = probe_scans(topic_columns)
    if probe:
        streams["probe"] = probe
        if counts is not None and gap.any():
            if own is not None:
                gap &= (probe["t_ns"] >= own[0]) & (probe["t_ns"] < own[1])
            if gap.any():
                counts["probe scans missing a port"] = counts.get("probe scans missing a port", 0) + int(
                    np.count_nonzero(gap)
                )
    c = topic_columns.get("/air/total_temperature")
    if c is not None:
        streams["temperature"] = {"t": _seconds(_t(c)), "T_total": np.asarray(c["temperature"], float) + T0_C}
    c = topic_columns.get("/air/relative_humidity")
    if c is not None:
        streams["humidity"] = {"t": _seconds(_t(c)), "rh": np.asarray(c["relative_humidity"], float)}
    c = topic_columns.get("/ins/imu")
    if c is not None:
        qx, qy, qz, qw = (np.asarray(c[f"orientation.{k}"], float) for k in "xyzw")
        with np.errstate(over="ignore", invalid="ignore"):  # garbage enters here: rejected below
            roll, pitch, heading = frames.euler_from_quat_enu_flu(qx, qy, qz, qw)
            norm2 = qx * qx + qy * qy + qz * qz + qw * qw
        bad = ~(np.abs(norm2 - 1.0) <= QUATERNION_NORM2_TOL)  # NaN and inf too
        if bad.any():  # not a rotation (w = 1e200 read as level, heading 90 deg): no attitude
            # (NaN: reject_unphysical counts them as rejected roll, pitch, heading)
            roll, pitch, heading = (np.where(bad, np.nan, x) for x in (roll, pitch, heading))
        p, q, r = frames.frd_to_flu(
            np.asarray(c["angular_velocity.x"], float), c["angular_velocity.y"], c["angular_velocity.z"]
        )
        unknown = _unknown(c, "angular_velocity_covariance", 0)
        if unknown is not None:  # a source without body rates: unknown, not zero
            p, q, r = (np.where(unknown, np.nan, x) for x in (p, q, r))
        ax, ay, az = frames.frd_to_flu(
            np.asarray(c["linear_acceleration.x"], float),
            c["linear_acceleration.y"],
            c["linear_acceleration.z"],
        )
        streams["attitude"] = {
            "t": _seconds(_t(c)),
            "roll": roll,
            "pitch": pitch,
            "heading": heading,
            "p": p,
            "q": np.asarray(q, float),
            "r": np.asarray(r, float),
            "a_x": ax,
            "a_y": np.asarray(ay, float),
            "a_z": np.asarray(az, float),
        }
    c = topic_columns.get("/ins/velocity")
    if c is not None:
        n, e, d = frames.enu_to_ned(
            np.asarray(c["twist.twist.linear.x"], float),
            np.asarray(c["twist.twist.linear.y"], float),
            np.asarray(c["twist.twist.linear.z"], float),
        )
        d = np.asarray(d, float)
        unknown = _unknown(c, "twist.covariance", 14)
        if unknown is not None:  # a source without vertical velocity (NMEA VTG): unknown, not zero
            d = np.where(unknown, np.nan, d)
        streams["velocity"] = {"t": _seconds(_t(c)), "v_n": n, "v_e": e, "v_d": d}
    c = topic_columns.get("/ins/fix")
    if c is not None:
        streams["fix"] = {
            "t": _seconds(_t(c)),
            "lat": np.asarray(c["latitude"], float),
            "lon": np.asarray(c["longitude"], float),
            "alt": np.asarray(c["altitude"], float),
        }
    return reject_unphysical(streams, counts, own)


def _ns(stream):
    if "t_ns" in stream:
        return np.asarray(stream["t_ns"], dtype=np.int64)
    return np.round(np.asarray(stream["t"], dtype=float) * 1e9).astype(np.int64)


def streams_to_columns(
    streams: Mapping[str, Mapping[str, ArrayLike]], variances: Mapping[str, float] | None = None
) -> dict[str, dict[str, np.ndarray]]:
    """Message columns of the input topics from physics streams (simulator, importers, replay).

    variances: optional {topic: variance} to fill the messages' variance fields (0 = unknown).
    """
    variances = variances or {}
    out = {}
    pr = streams.get("probe")
    if pr:
        ns = _ns(pr)
        for topic, name in PROBE_TOPICS.items():
            out[topic] = {
                "stamp_ns": ns,
                "fluid_pressure": np.asarray(pr[name], float),
                "variance": np.full(ns.shape, float(variances.get(topic, 0.0))),
            }
    s = streams.get("temperature")
    if s:
        ns = _ns(s)
        out["/air/total_temperature"] = {
            "stamp_ns": ns,
            "temperature": np.asarray(s["T_total"], float) - T0_C,
            "variance": np.full(ns.shape, float(variances.get("/air/total_temperature", 0.0))),
        }
    s = streams.get("humidity")
    if s:
        ns = _ns(s)
        out["/air/relative_humidity"] = {
            "stamp_ns": ns,
            "relative_humidity": np.asarray(s["rh"], float),
            "variance": np.full(ns.shape, float(variances.get("/air/relative_humidity", 0.0))),
        }
    s = streams.get("attitude")
    if s:
        ns = _ns(s)
        n = ns.shape[0]
        qx, qy, qz, qw = frames.quat_enu_flu_from_euler(s["roll"], s["pitch"], s["heading"])
        wx, wy, wz = frames.frd_to_flu(np.asarray(s["p"], float), s["q"], s["r"])
        zeros = np.zeros(n)
        ax, ay, az = frames.frd_to_flu(
            np.asarray(s.get("a_x", zeros), float), s.get("a_y", zeros), s.get("a_z", zeros)
        )
        cov = np.zeros((n, 9))
        out["/ins/imu"] = {
            "stamp_ns": ns,
            "orientation.x": qx,
            "orientation.y": qy,
            "orientation.z": qz,
            "orientation.w": qw,
            "orientation_covariance": cov,
            "angular_velocity.x": wx,
            "angular_velocity.y": np.asarray(wy, float),
            "angular_velocity.z": np.asarray(wz, float),
            "angular_velocity_covariance": cov,
            "linear_acceleration.x": np.asarray(ax, float),
            "linear_acceleration.y": np.asarray(ay, float),
            "linear_acceleration.z": np.asarray(az, float),
            "linear_acceleration_covariance": cov,
        }
    s = streams.get("velocity")
    if s:
        ns = _ns(s)
        e, nn, u = frames.ned_to_enu(
            np.asarray(s["v_n"], float), np.asarray(s["v_e"], float), np.asarray(s["v_d"], float)
        )
        z = np.zeros(ns.shape)
        cov = np.zeros((ns.shape[0], 36))
        cov[:, 21] = cov[:, 28] = cov[:, 35] = -1.0  # angular part unused
        out["/ins/velocity"] = {
            "stamp_ns": ns,
            "twist.twist.linear.x": np.asarray(e, float),
            "twist.twist.linear.y": np.asarray(nn, float),
            "twist.twist.linear.z": np.asarray(u, float),
            "twist.twist.angular.x": z,
            "twist.twist.angular.y": z,
            "twist.twist.angular.z": z,
            "twist.covariance": cov,
        }
    s = streams.get("fix")
    if s:
        ns = _ns(s)
        n = ns.shape[0]
        out["/ins/fix"] = {
            "stamp_ns": ns,
            "status.status": np.zeros(n, dtype=np.int8),
            "status.service": np.ones(n, dtype=np.uint16),
            "latitude": np.asarray(s["lat"], float),
            "longitude": np.asarray(s["lon"], float),
            "altitude": np.asarray(s["alt"], float),
            "position_covariance": np.zeros((n, 9)),
            "position_covariance_type": np.zeros(n, dtype=np.uint8),
        }
    return out


# The covariance elements of the twist topics: ((row, col) of the 6x6, air key, sign). Body FRD ->
# FLU flips y and z: the variances stay, the covariances with one flipped axis change sign.
WIND_COV = (
    ((0, 0), "var_u", 1),
    ((1, 1), "var_v", 1),
    ((2, 2), "var_w", 1),
    ((0, 1), "cov_uv", 1),
    ((0, 2), "cov_uw", 1),
    ((1, 2), "cov_vw", 1),
)
UA_COV = (
    ((0, 0), "var_ua_x", 1),
    ((1, 1), "var_ua_y", 1),
    ((2, 2), "var_ua_z", 1),
    ((0, 1), "cov_ua_xy", -1),
    ((0, 2), "cov_ua_xz", -1),
    ((1, 2), "cov_ua_yz", 1),
)


def air_to_columns(
    air: Mapping[str, ArrayLike], topics: Iterable[str] | None = None
) -> dict[str, dict[str, np.ndarray]]:
    """Message columns of the output topics (all, or those in ``topics``) from the estimator's
    ``air`` columns.

    Stamps are the physical sample times (``t_ns`` when present). The wind covariance fills rows and
    columns 0-2 of /wind (var_u, var_v, var_w and, when present, cov_uv, cov_uw, cov_vw); without an
    estimate they are 0 (unknown). The angular part is unused: its diagonal is -1.
    """
    ns = _ns(air)
    n = ns.shape[0]
    z = np.zeros(n)
    return _air_columns(air, ns, n, z, None if topics is None else set(topics))


def _air_columns(air, ns, n, z, want):
    out = {}

    def wanted(topic):
        return want is None or topic in want

    def cov6(elements):
        """The 6x6 twist covariance from ((row, col), key, sign) elements; angular diagonal -1."""
        if n == 1:  # one live sample: a list, not a dozen one-element array stores
            row = [0.0] * 36
            for (i, j), key, sign in elements:
                if key in air:
                    v = float(air[key][0])
                    row[6 * i + j] = row[6 * j + i] = v if sign > 0 else sign * v
            row[21] = row[28] = row[35] = -1.0
            return np.array([row])
        cov = np.zeros((n, 36))
        for (i, j), key, sign in elements:
            if key in air:
                cov[:, 6 * i + j] = cov[:, 6 * j + i] = air[key] if sign > 0 else sign * np.asarray(air[key])
        cov[:, 21] = cov[:, 28] = cov[:, 35] = -1.0
        return cov

    def twist(x, y, z_, cov):
        """TwistWithCovarianceStamped columns: linear (x, y, z_), no angular part."""
        return {
            "stamp_ns": ns,
            "twist.twist.linear.x": x,
            "twist.twist.linear.y": y,
            "twist.twist.linear.z": z_,
            "twist.twist.angular.x": z,
            "twist.twist.angular.y": z,
            "twist.twist.angular.z": z,
            "twist.covariance": cov,
        }

    if wanted("/wind"):
        wind_cov = cov6(WIND_COV)
        out["/wind"] = twist(
            np.asarray(air["u"], float), np.asarray(air["v"], float), np.asarray(air["w"], float), wind_cov
        )
    if wanted("/air_data/flow"):
        out["/air_data/flow"] = {
            "stamp_ns": ns,
            "vector.x": np.asarray(air["tas"], float),
            "vector.y": np.asarray(air["alpha"], float),
            "vector.z": np.asarray(air["beta"], float),
        }
    if wanted("/air_data/velocity"):
        ua_cov = cov6(UA_COV)
        fx, fy, fz = frames.frd_to_flu(np.asarray(air["ua_x"], float), air["ua_y"], air["ua_z"])
        out["/air_data/velocity"] = twist(fx, np.asarray(fy, float), np.asarray(fz, float), ua_cov)
    if wanted("/air_data/static_pressure"):
        out["/air_data/static_pressure"] = {
            "stamp_ns": ns,
            "fluid_pressure": np.asarray(air["p_s"], float),
            "variance": np.asarray(air.get("var_p_s", z), float),
        }
    if wanted("/air_data/dynamic_pressure"):
        out["/air_data/dynamic_pressure"] = {
            "stamp_ns": ns,
            "fluid_pressure": np.asarray(air["q_c"], float),
            "variance": np.asarray(air.get("var_q_c", z), float),
        }
    if wanted("/air_data/static_temperature"):
        out["/air_data/static_temperature"] = {
            "stamp_ns": ns,
            "temperature": np.asarray(air["T_s"], float) - T0_C,
            "variance": np.asarray(air.get("var_T_s", z), float),
        }
    return out


def columns_to_air(topic_columns: Mapping[str, Mapping[str, np.ndarray | str]]) -> dict[str, np.ndarray]:
    """The estimator's ``air`` columns back from output-topic message columns (tests, display)."""
    w = topic_columns["/wind"]
    f = topic_columns["/air_data/flow"]
    air = {
        "t_ns": _t(w),
        "t": _seconds(_t(w)),
        "u": np.asarray(w["twist.twist.linear.x"], float),
        "v": np.asarray(w["twist.twist.linear.y"], float),
        "w": np.asarray(w["twist.twist.linear.z"], float),
        "tas": np.asarray(f["vector.x"], float),
        "alpha": np.asarray(f["vector.y"], float),
        "beta": np.asarray(f["vector.z"], float),
    }
    cov = np.asarray(w["twist.covariance"], float)
    air["var_u"], air["var_v"], air["var_w"] = cov[:, 0], cov[:, 7], cov[:, 14]
    if "/air_data/velocity" in topic_columns:
        c = topic_columns["/air_data/velocity"]
        x, y, z = frames.frd_to_flu(
            np.asarray(c["twist.twist.linear.x"], float), c["twist.twist.linear.y"], c["twist.twist.linear.z"]
        )
        air["ua_x"], air["ua_y"], air["ua_z"] = x, np.asarray(y, float), np.asarray(z, float)
    for topic, key, off in (
        ("/air_data/static_pressure", "p_s", 0.0),
        ("/air_data/dynamic_pressure", "q_c", 0.0),
    ):
        if topic in topic_columns:
            air[key] = np.asarray(topic_columns[topic]["fluid_pressure"], float) + off
    if "/air_data/static_temperature" in topic_columns:
        air["T_s"] = np.asarray(topic_columns["/air_data/static_temperature"]["temperature"], float) + T0_C
    return air
