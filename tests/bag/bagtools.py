"""Helpers of the bag tests: random contract data and the independent readers' view of a bag."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from msgs_adapters import cdr
from msgs_adapters.topics import TOPICS

T0 = 1_700_000_000_000_000_000  # ns
# Contract topics of fixed layout (all but /diagnostics).
FIXED_TOPICS = [t for t, s in TOPICS.items() if cdr.is_fixed_layout(s.msgtype)]


def random_columns(msgtype: str, stamps: np.ndarray, rng: np.random.Generator, frames: object = None) -> dict:
    """Random values for every column of ``msgtype`` (NaN and infinities included)."""
    n = len(stamps)
    columns: dict = {}
    for name, dtype, shape in cdr.column_specs(msgtype):
        if name in ('stamp_ns', 'clock_ns'):
            columns[name] = np.asarray(stamps, np.int64)
        elif dtype.kind == 'f':
            values = rng.normal(0, 100, size=(n, *shape))
            values.reshape(n, -1)[::7, 0] = np.nan
            values.reshape(n, -1)[3::11, -1] = -np.inf
            columns[name] = values
        else:
            columns[name] = rng.integers(0, 100, size=(n, *shape)).astype(dtype)
    if frames is not None:
        columns['frame_id'] = frames
    return columns


def reference(msg: object, column: str) -> object:
    """``column`` read from a message object (rosbags / mcap_ros2) by its ROS field names."""
    if column in ('stamp_ns', 'clock_ns'):
        stamp = msg.header.stamp if column == 'stamp_ns' else msg.clock
        return stamp.sec * 10**9 + stamp.nanosec
    if column == 'frame_id':
        return msg.header.frame_id
    for part in column.split('.'):
        msg = getattr(msg, part)
    return msg


def assert_matches(columns: dict, messages: list, what: str, rows: np.ndarray | None = None) -> None:
    """Every column value equals the message field (NaN equal to NaN); ``rows`` selects and
    orders the column rows that ``messages`` correspond to."""
    rows = np.arange(len(messages)) if rows is None else rows
    assert len(rows) == len(messages), what
    for name, value in columns.items():
        if name == 'log_time_ns':
            continue
        got = [reference(m, name) for m in messages]
        if name == 'frame_id':
            want = [value] * len(rows) if isinstance(value, str) else list(np.asarray(value)[rows])
            assert got == want, f'{what}: {name}'
            continue
        np.testing.assert_array_equal(
            np.asarray(got, dtype=np.asarray(value).dtype), np.asarray(value)[rows], err_msg=f'{what}: {name}'
        )


def rosbags_messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    """{topic: [(log time, message)]} read by rosbags' Reader + deserialize_cdr."""
    out: dict[str, list] = {}
    with Reader(path) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, cdr.TYPESTORE.deserialize_cdr(raw, conn.msgtype)))
    return out


def anyreader_messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    """{topic: [(log time, message)]} read by rosbags' AnyReader (types from the bag)."""
    out: dict[str, list] = {}
    with AnyReader([Path(path)]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def mcap_messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    """{topic: [(log time, message)]} read by the mcap reader with the mcap_ros2 decoder."""
    out: dict[str, list] = {}
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            assert message.log_time == message.publish_time
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def mcap_file(bag: Path) -> Path:
    (file,) = sorted(Path(bag).glob('*.mcap'))
    return file
