"""Ordering and completeness: out-of-order and duplicate stamps, interleaving, live flushing,
windows."""

from __future__ import annotations

import time

import numpy as np
from bagtools import T0, mcap_file, mcap_messages, rosbags_messages
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from sensor_msgs.msg import FluidPressure

from wind_node.io.bag import BagWriter, iter_windows, read_bag, recover


def test_out_of_order_and_duplicate_stamps_are_kept(tmp_path):
    # A clock step back and repeated stamps, as a misbehaving sensor might send them.
    stamps = T0 + np.array([0, 10, 20, 20, 20, 5, 30, 15, 40, 40], np.int64) * 10**6
    values = np.arange(len(stamps), dtype=float)
    with BagWriter(tmp_path / 'b', chunk_seconds=0.015) as writer:
        writer.write_columns('/probe/static_pressure', {'stamp_ns': stamps, 'fluid_pressure': values})
    back = read_bag(tmp_path / 'b')['/probe/static_pressure']
    order = np.argsort(stamps, kind='stable')  # log-time order, ties in recorded order
    np.testing.assert_array_equal(back['stamp_ns'], stamps[order])
    np.testing.assert_array_equal(back['fluid_pressure'], values[order])
    for messages in (rosbags_messages(tmp_path / 'b'), mcap_messages(mcap_file(tmp_path / 'b'))):
        got = sorted(m.fluid_pressure for _, m in messages['/probe/static_pressure'])
        assert got == sorted(values.tolist())


def test_topics_interleave_in_time_inside_chunks(tmp_path):
    stamps = T0 + np.arange(200) * 10_000_000
    with BagWriter(tmp_path / 'b', chunk_seconds=0.5) as writer:
        # Whole topics one after the other, as an offline process writes them.
        writer.write_columns('/wind', {'stamp_ns': stamps + 3})
        writer.write_columns('/air_data/flow', {'stamp_ns': stamps, 'vector.x': stamps * 1.0})
    with open(mcap_file(tmp_path / 'b'), 'rb') as f:
        reader = make_reader(f)
        chunk_indexes = reader.get_summary().chunk_indexes
        assert len(chunk_indexes) == 4
        for ci in chunk_indexes:
            assert ci.message_end_time - ci.message_start_time < 500_000_000
            assert len(ci.message_index_offsets) == 2  # both topics in every chunk
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=False)]
    assert times == sorted(times)  # file order is log-time order


def test_live_raw_writes_reach_the_file_every_chunk_period(tmp_path):
    bag = tmp_path / 'live'
    writer = BagWriter(bag, chunk_seconds=0.05)
    msg = FluidPressure()
    msg.header.frame_id = 'probe'
    for i in range(30):
        msg.header.stamp.sec, msg.fluid_pressure = 1000 + i, 9e4 + i
        writer.write_raw('/probe/static_pressure', (1000 + i) * 10**9, serialize_message(msg))
    size = mcap_file(bag).stat().st_size
    time.sleep(0.06)
    writer.poll()  # a recorder's timer: flushes although no message arrived
    deadline = time.monotonic() + 5
    while mcap_file(bag).stat().st_size == size and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)  # let the I/O thread finish the write it started
    # Readable now, while the writer is still open (as after a crash), via recover().
    snapshot = tmp_path / 'snapshot'
    snapshot.mkdir()
    (snapshot / 'x.mcap').write_bytes(mcap_file(bag).read_bytes())
    recover(snapshot)
    early = read_bag(snapshot)['/probe/static_pressure']
    np.testing.assert_array_equal(early['fluid_pressure'], 9e4 + np.arange(30))
    writer.close()
    back = read_bag(bag)['/probe/static_pressure']
    assert back['frame_id'] == 'probe'
    np.testing.assert_array_equal(back['stamp_ns'], (1000 + np.arange(30)) * 10**9)


def test_windows_cover_every_message_once(tmp_path):
    stamps = T0 + np.arange(1000) * 10_000_000  # 10 s
    with BagWriter(tmp_path / 'b', chunk_seconds=0.3) as writer:
        writer.write_columns('/ins/imu', {'stamp_ns': stamps, 'orientation.w': np.arange(1000.0)})
        writer.write_columns(
            '/air/relative_humidity', {'stamp_ns': stamps[::10], 'relative_humidity': np.full(100, 0.5)}
        )
    windows = list(iter_windows(tmp_path / 'b', window_s=3.0, margin_s=0.25))
    assert len(windows) == 4
    core = []
    for w in windows:
        imu = w.columns['/ins/imu']
        t = imu['log_time_ns']
        assert t.min() >= w.start_ns - 250_000_000 and t.max() < w.stop_ns + 250_000_000
        if w.start_ns > T0:  # the margin reaches back into the previous window
            assert t.min() == w.start_ns - 250_000_000
        inside = (t >= w.start_ns) & (t < w.stop_ns)
        core.append(imu['orientation.w'][inside])
        assert set(w.columns) == {'/ins/imu', '/air/relative_humidity'}
    np.testing.assert_array_equal(np.concatenate(core), np.arange(1000.0))
    only = list(iter_windows(tmp_path / 'b', window_s=3.0, topics=['/air/relative_humidity']))
    assert sum(len(w.columns['/air/relative_humidity']['stamp_ns']) for w in only) == 100


def test_raw_writes_of_several_messages_at_once_are_the_single_writes(tmp_path):
    import pytest

    from wind_node.io.bag import BagError

    msg = FluidPressure()
    msg.header.frame_id = 'probe'
    stamps, payloads = [], []
    for i in (0, 2, 1, 1, 3):  # out of order and duplicated: kept as given, sorted stably
        msg.header.stamp.sec, msg.fluid_pressure = 1000 + i, 9e4 + len(payloads)
        stamps.append((1000 + i) * 10**9)
        payloads.append(serialize_message(msg))
    with BagWriter(tmp_path / 'one', chunk_seconds=0.5) as w:
        for t, p in zip(stamps, payloads):
            w.write_raw('/probe/static_pressure', t, p)
    with BagWriter(tmp_path / 'many', chunk_seconds=0.5) as w:
        w.write_raw_many('/probe/static_pressure', stamps[:2], payloads[:2])
        w.write_raw_many('/probe/static_pressure', stamps[2:], payloads[2:])
        with pytest.raises(BagError):  # all or none
            w.write_raw_many('/probe/static_pressure', [stamps[0], -1], payloads[:2])
    one = read_bag(tmp_path / 'one')['/probe/static_pressure']
    many = read_bag(tmp_path / 'many')['/probe/static_pressure']
    for k in ('stamp_ns', 'fluid_pressure'):
        np.testing.assert_array_equal(many[k], one[k])
    np.testing.assert_array_equal(one['fluid_pressure'], 9e4 + np.array([0, 2, 3, 1, 4]))
