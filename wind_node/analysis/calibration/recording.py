"""The recording a calibration reads: its input topics as streams, and the reference static
pressure topic (a trailing cone) when it has one."""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np

from wind_node.analysis.calibration.common import CalibrationError
from wind_node.analysis.calibration.flight import PressureReference, StaticPressureSeries
from wind_node.analysis.children import can_fork, start_in_child


def read_calibration_streams(
    bag: str,
    ref: PressureReference | None,
    ref_topic: str,
    reference_dz: float,
    use_topic: bool = True,
    topic_given: bool = False,
    meanwhile: Callable[[], None] | None = None,
) -> tuple[dict[str, dict[str, np.ndarray]], PressureReference | StaticPressureSeries | None]:
    """(streams, pressure reference) of the recording ``bag``: the input topics' streams (checked:
    the ones a calibration needs, each with a finite value) and ``ref``, or the ``ref_topic``
    series (``reference_dz`` m above the static ports) when ``use_topic`` and the recording has
    it (``topic_given``: the topic was named, its absence is an error). ``meanwhile()`` is called
    in this process while forked children read a long recording (else before the reading).
    CalibrationError (one line) for what cannot be calibrated with."""
    from msgs_adapters.convert import INPUT_TOPICS, PROBE_TOPICS, columns_to_streams
    from wind_node.io.bag import BagError
    from wind_node.io.bag.reader import BagReader

    streams = {}
    try:
        with BagReader(bag) as reader:
            # only the input topics (the bag may hold outputs), a few at a time: the message
            # columns the streams do not use (covariances, quaternions) go before the next
            # group is read (a 2-h flight: 450 MB peak instead of 680 MB, and faster)
            have = [t for t in INPUT_TOPICS if t in reader.topics]
            big = ("/ins/imu", "/ins/velocity")
            groups = (
                [[t for t in have if t in PROBE_TOPICS]]
                + [[t] for t in big if t in have]
                + [[t for t in have if t not in PROBE_TOPICS and t not in big]]
            )
            groups = [g for g in groups if g]
            # a long recording: the INS attitude (the largest group after the probe) read by a
            # forked child with a reader of its own, beside this process (same columns); with
            # work to do meanwhile, the other groups by a second child
            parts = []
            if len(groups) > 2 and is_long(bag) and can_fork():
                parts.append([groups.pop(1)])
                if meanwhile is not None:
                    parts.append(groups)
                    groups = []
            children = [
                (
                    part,
                    start_in_child(lambda part=part: _read_groups(BagReader, bag, part, columns_to_streams)),
                )
                for part in parts
            ]
            if meanwhile is not None:
                meanwhile()
            for g in groups:
                streams.update(columns_to_streams(reader.read(g)))
            for part, child in children:
                got = child() if child is not None else None
                if got is None:  # the child failed (it says nothing): read here, where errors show
                    got = {}
                    for g in part:
                        got.update(columns_to_streams(reader.read(g)))
                streams.update(got)
            if use_topic and ref_topic in reader.topics:
                ref = _reference_series(reader, ref_topic, bag, reference_dz, ref)
            elif topic_given and use_topic:
                raise CalibrationError(f"{bag}: no topic {ref_topic} (--reference-topic)")
    except BagError as exc:
        raise CalibrationError(str(exc)) from None
    missing = [k for k in ("probe", "attitude", "velocity", "temperature") if k not in streams]
    if missing:
        raise CalibrationError(
            f"{bag}: recording lacks the {', '.join(missing)} stream(s) needed for a calibration"
        )
    if "fix" not in streams:
        raise CalibrationError(
            f"{bag}: recording has no /ins/fix altitude: the pressure references need the DGPS height"
        )
    _check_finite(streams, bag)
    return streams, ref


# the columns every calibration needs, with the topic they come from
_NEEDED = {
    ("probe", "p_si"): "/probe/static_pressure",
    ("probe", "q_ci"): "/probe/dynamic_pressure",
    ("probe", "dp_alpha"): "/probe/alpha_pressure",
    ("probe", "dp_beta"): "/probe/beta_pressure",
    ("temperature", "T_total"): "/air/total_temperature",
    ("attitude", "roll"): "/ins/imu",
    ("attitude", "pitch"): "/ins/imu",
    ("attitude", "heading"): "/ins/imu",
    ("velocity", "v_n"): "/ins/velocity",
    ("fix", "alt"): "/ins/fix",
}


BAG_PARALLEL_BYTES = 50_000_000  # a recording this large is read by two processes


def is_long(bag: str) -> bool:
    """Whether the recording's files are large enough to be read by forked processes (False
    when its size cannot be told: the reading then reports what is wrong)."""
    try:
        return os.path.getsize(_bag_file(bag)) > BAG_PARALLEL_BYTES
    except OSError:
        return False


def _bag_file(path):
    """The recording's size is that of its files (a rosbag2 directory or one .mcap file)."""
    if os.path.isdir(path):
        return max((os.path.join(path, f) for f in os.listdir(path)), key=os.path.getsize, default=path)
    return path


def _read_groups(reader_cls, bag, groups, to_streams):
    """Streams of the topic groups, read with a reader of this process's own."""
    out = {}
    with reader_cls(bag) as r:
        for g in groups:
            out.update(to_streams(r.read(g)))
    return out


def _check_finite(streams, bag):
    """A needed input with no finite value at all is refused here, naming it (partly non-finite
    inputs are the estimator's: those samples are flagged and left out)."""
    for (st, col), topic in _NEEDED.items():
        v = streams.get(st, {}).get(col)
        if v is not None and not np.isfinite(np.asarray(v, dtype=float)).any():
            raise CalibrationError(
                f"{bag}: {topic} holds no finite value ({len(v)} messages): " "nothing to calibrate with"
            )


def _reference_series(reader, topic: str, bag: str, reference_dz: float, ground) -> StaticPressureSeries:
    """The reference static pressure topic as a :class:`StaticPressureSeries`."""
    mt = reader.topics[topic]
    mt = getattr(mt, "msgtype", mt)
    if not mt.endswith("FluidPressure"):
        raise CalibrationError(f"{bag}: {topic} is {mt}, not sensor_msgs/msg/FluidPressure")
    if ground is not None:
        raise CalibrationError(
            f"{bag} has the reference static pressure {topic} and "
            "--ground-pressure was given: use one (--ignore-reference-topic)"
        )
    cols = reader.read([topic])[topic]
    t = np.asarray(cols["stamp_ns"], dtype=np.int64) / 1e9
    try:
        return StaticPressureSeries(t, cols["fluid_pressure"], reference_dz, name=topic)
    except CalibrationError as exc:
        raise CalibrationError(f"{bag}: {exc}") from None
