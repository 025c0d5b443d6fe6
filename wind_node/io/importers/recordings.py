"""Other recordings -> a contract recording: NCAR RAF netCDF files and AIMMS-20 captures
(``windcomp import FORMAT FILE --out BAG``: wind_node.commands.importer)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from msgs_adapters.convert import air_to_columns, streams_to_columns
from wind_node.physics.constants import T0_C

if TYPE_CHECKING:
    from wind_node.io.importers.ncar import NcarImport
    from wind_node.io.parsers.capture import CaptureReader

NCAR_REFERENCE_TOPICS = {
    "/ncar/wind": "geometry_msgs/msg/TwistWithCovarianceStamped",
    "/ncar/air_data/flow": "geometry_msgs/msg/Vector3Stamped",
}


def ncar_reference_columns(ref: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """NCAR's own solution as output-style columns for the /ncar/* comparison topics: /ncar/wind
    when the file has NCAR's horizontal wind, /ncar/air_data/flow when it has TASX, ATTACK or SSLIP
    (what is missing is NaN)."""
    n = len(ref["t"])
    nan = np.full(n, np.nan)
    get = lambda k, f=1.0, o=0.0: ref[k] * f + o if k in ref else nan  # noqa: E731
    air = {
        "t": ref["t"],
        "t_ns": ref.get("t_ns"),
        "u": get("u"),
        "v": get("v"),
        "w": get("w"),
        "tas": get("TASX"),
        "alpha": np.radians(get("ATTACK")),
        "beta": np.radians(get("SSLIP")),
        "ua_x": nan,
        "ua_y": nan,
        "ua_z": nan,
        "p_s": get("PSXC", 100.0),
        "q_c": get("QCXC", 100.0),
        "T_s": get("ATX", 1.0, T0_C),
    }
    if air["t_ns"] is None:
        del air["t_ns"]
    cols = air_to_columns(air)
    out = {}
    if "u" in ref and "v" in ref:
        out["/ncar/wind"] = cols["/wind"]
    if any(k in ref for k in ("TASX", "ATTACK", "SSLIP")):
        out["/ncar/air_data/flow"] = cols["/air_data/flow"]
    return out


def import_ncar(path: str, out: str, compression: str = "zstd") -> tuple[int, NcarImport]:
    """Write the NCAR file's inputs on the contract topics and NCAR's solution on /ncar/*."""
    from wind_node.io.bag import BagWriter
    from wind_node.io.importers.ncar import read_ncar

    r = read_ncar(path)
    cols = streams_to_columns(r.streams)
    n = 0
    with BagWriter(out, compression=compression) as w:
        for topic, c in cols.items():
            n += w.write_columns(topic, c)
        for topic, c in ncar_reference_columns(r.ref).items():
            w.add_topic(
                topic, NCAR_REFERENCE_TOPICS[topic], frame_id="enu" if "wind" in topic else "base_link"
            )
            n += w.write_columns(topic, c)
    return n, r


def ncar_summary(r: NcarImport) -> str:
    """What an NCAR import read, for the terminal: records, rates, the variable names used."""
    a = r.attrs
    rates = sorted(set(r.rates.values()))
    rate = f"{rates[0]} Hz" if len(rates) == 1 else ", ".join(f"{s} {hz} Hz" for s, hz in r.rates.items())
    names = ", ".join(f"{k}={'/'.join(v)}" for k, v in r.names.items())
    rej = ", ".join(f"{k} {v}" for k, v in r.rejected.items()) or "none"
    notes = "".join(f"; {x}" for x in r.notes)
    return (
        f"{a.get('Platform', '?')} {a.get('ProjectName', '')} {a.get('FlightNumber', '')} "
        f"({r.file_format}): {r.records} records, {rate}; variables {names}; "
        f"outside the physical range (NaN): {rej}{notes}"
    )


def import_aimms_capture(
    path: str, out: str, compression: str = "zstd", checksum: str = "sum"
) -> tuple[int, int, int, dict[str, int], CaptureReader]:
    """A raw AIMMS-20 capture -> the topics its packets carry (wind_node.io.parsers.aimms_topics),
    stamped by the packets' sample clock exactly as the live driver stamps them."""
    from wind_node.io.bag import BagWriter
    from wind_node.io.parsers.aimms import AimmsMet, AimmsParser, AimmsState
    from wind_node.io.parsers.aimms_topics import AIMMS_TOPICS, met_columns, state_columns, vertical_wind_for
    from wind_node.io.parsers.capture import parse_capture

    parser = AimmsParser(checksum=checksum)
    records, reader = parse_capture(path, parser)
    met_clock, state_clock = AimmsParser.make_sample_clock(), AimmsParser.make_sample_clock()
    mets = [r for r in records if isinstance(r, AimmsMet)]
    states = [r for r in records if isinstance(r, AimmsState)]
    if not mets and not states:
        raise ValueError(
            f"{path}: no valid AIMMS-20 packet in the capture "
            f"({parser.counters.get('checksum_errors', 0)} checksum errors; try --aimms-checksum)"
        )

    def ns(clock: object, rs: list) -> np.ndarray:
        return np.array([int(round(clock.stamp(r.t_sample, r.t_rx) * 1e9)) for r in rs], dtype=np.int64)

    t_met, t_state = ns(met_clock, mets), ns(state_clock, states)
    cols = {}
    if states:
        cols.update(state_columns(t_state, states))
    if mets:
        w = vertical_wind_for(t_met, t_state, [s.w_wind for s in states])
        cols.update(met_columns(t_met, mets, w))
    n = 0
    with BagWriter(out, compression=compression) as writer:
        for topic, c in cols.items():
            if topic in AIMMS_TOPICS:
                msgtype, frame = AIMMS_TOPICS[topic]
                writer.add_topic(topic, msgtype, frame_id=frame)
            n += writer.write_columns(topic, c)
    return n, len(mets), len(states), dict(parser.counters), reader
