"""Bags written by BagWriter, read by rosbags (Reader, AnyReader), mcap/mcap_ros2 and us."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from bagtools import (
    FIXED_TOPICS,
    T0,
    anyreader_messages,
    assert_matches,
    mcap_file,
    mcap_messages,
    random_columns,
    rosbags_messages,
)
from rosbags.rosbag2 import Reader

from msgs_adapters import cdr
from msgs_adapters.topics import TOPICS
from wind_node.io.bag import BagWriter, bag_info, bag_topics, read_bag


@pytest.fixture(scope='module')
def written(tmp_path_factory):
    """Every contract topic for 2.5 s at 100 Hz (fix at 10 Hz with mixed frames), written in
    two windows, plus /diagnostics; returns (bag path, {topic: columns written})."""
    rng = np.random.default_rng(11)
    bag = tmp_path_factory.mktemp('rt') / 'flight'
    data = {}
    for i, topic in enumerate(FIXED_TOPICS):
        msgtype = TOPICS[topic].msgtype
        step = 100_000_000 if topic == '/ins/fix' else 10_000_000
        stamps = T0 + np.arange(0, 2_500_000_000, step) + i * 1000
        frames = None
        if topic == '/ins/fix':
            frames = np.array(['gps', 'gnss_antenna_2', 'abcd'] * 9, object)[: len(stamps)]
        data[topic] = random_columns(msgtype, stamps, rng, frames)
    with BagWriter(bag, chunk_seconds=0.5) as writer:
        for lo, hi in ((0, T0 + 1_200_000_000), (T0 + 1_200_000_000, T0 + 10**10)):
            for topic, columns in data.items():
                key = 'clock_ns' if topic == '/clock' else 'stamp_ns'
                sel = (columns[key] >= lo) & (columns[key] < hi)
                writer.write_columns(
                    topic, {k: v if isinstance(v, str) else v[sel] for k, v in columns.items()}
                )
        diag_type = cdr.TYPESTORE.types['diagnostic_msgs/msg/DiagnosticArray']
        status_type = cdr.TYPESTORE.types['diagnostic_msgs/msg/DiagnosticStatus']
        header_type = cdr.TYPESTORE.types['std_msgs/msg/Header']
        time_type = cdr.TYPESTORE.types['builtin_interfaces/msg/Time']
        diags = [
            diag_type(
                header=header_type(stamp=time_type(sec=T0 // 10**9 + k, nanosec=0), frame_id=''),
                status=[status_type(level=k % 3, name=f'stream{k}', message='ok', hardware_id='', values=[])],
            )
            for k in range(2)
        ]
        writer.write_columns('/diagnostics', {'message': diags})
    # Written keys and defaults as the reader is expected to return them.
    for topic, columns in data.items():
        if cdr.string_column(TOPICS[topic].msgtype) and 'frame_id' not in columns:
            columns['frame_id'] = TOPICS[topic].frame_id
    return bag, data


def test_our_reader_returns_every_column(written):
    bag, data = written
    back = read_bag(bag)
    assert set(back) == set(data) | {'/diagnostics'}
    for topic, columns in data.items():
        got = back[topic]
        assert set(got) == set(columns) | {'log_time_ns'}, topic
        key = 'clock_ns' if topic == '/clock' else 'stamp_ns'
        np.testing.assert_array_equal(got['log_time_ns'], columns[key])
        for name, value in columns.items():
            if isinstance(value, str):
                assert got[name] == value, (topic, name)
            else:
                np.testing.assert_array_equal(got[name], value, err_msg=f'{topic} {name}')
    assert [m.status[0].name for m in back['/diagnostics']['message']] == ['stream0', 'stream1']


@pytest.mark.parametrize('reader', [rosbags_messages, anyreader_messages, mcap_messages])
def test_independent_readers_see_every_message(written, reader):
    bag, data = written
    path = mcap_file(bag) if reader is mcap_messages else bag
    messages = reader(path)
    assert set(messages) == set(data) | {'/diagnostics'}
    for topic, columns in data.items():
        key = 'clock_ns' if topic == '/clock' else 'stamp_ns'
        times = np.array([t for t, _ in messages[topic]])
        # Log time = header stamp, messages in log-time order.
        np.testing.assert_array_equal(times, columns[key], err_msg=topic)
        assert_matches(columns, [m for _, m in messages[topic]], f'{reader.__name__} {topic}')
    assert len(messages['/diagnostics']) == 2


def test_metadata_is_rosbag2_version_9(written):
    bag, data = written
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == [mcap_file(bag).name]
    counts = {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']}
    assert counts == {
        **{t: len(c['clock_ns' if t == '/clock' else 'stamp_ns']) for t, c in data.items()},
        '/diagnostics': 2,
    }
    assert info['message_count'] == sum(counts.values())
    wind = next(
        t['topic_metadata']
        for t in info['topics_with_message_count']
        if t['topic_metadata']['name'] == '/wind'
    )
    assert wind['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert wind['type_description_hash'] == cdr.TYPESTORE.hash_rihs01(
        'geometry_msgs/msg/TwistWithCovarianceStamped'
    )
    with Reader(bag) as reader:  # rosbags matches metadata.yaml topics to MCAP channels
        assert reader.message_count == info['message_count']
        imu = next(c for c in reader.connections if c.topic == '/ins/imu')
        assert imu.ext.offered_qos_profiles[0].reliability.name == 'BEST_EFFORT'
        assert imu.msgdef.data == cdr.TYPESTORE.generate_msgdef('sensor_msgs/msg/Imu', ros_version=2)[0]


def test_info_and_topics(written):
    bag, data = written
    assert bag_topics(bag) == {t: TOPICS[t].msgtype for t in [*data, '/diagnostics']}
    info = bag_info(bag)
    assert info['complete'] and info['storage'] == 'mcap'
    assert info['start_ns'] == T0
    assert info['topics']['/ins/fix']['message_count'] == 25


def test_time_range_and_topic_selection(written):
    bag, data = written
    lo, hi = T0 + 500_000_000, T0 + 1_700_000_000
    back = read_bag(bag, topics=['/ins/imu', '/ins/fix'], start_ns=lo, stop_ns=hi)
    assert set(back) == {'/ins/imu', '/ins/fix'}
    for topic in back:
        sel = (data[topic]['stamp_ns'] >= lo) & (data[topic]['stamp_ns'] < hi)
        np.testing.assert_array_equal(back[topic]['stamp_ns'], data[topic]['stamp_ns'][sel])
        np.testing.assert_array_equal(
            back[topic]['latitude' if topic == '/ins/fix' else 'orientation.w'],
            data[topic]['latitude' if topic == '/ins/fix' else 'orientation.w'][sel],
        )
    assert list(back['/ins/fix']['frame_id']) == list(data['/ins/fix']['frame_id'][sel])


def test_bare_mcap_file_is_read(written):
    bag, data = written
    back = read_bag(mcap_file(bag), topics=['/probe/static_pressure'])
    np.testing.assert_array_equal(
        back['/probe/static_pressure']['fluid_pressure'], data['/probe/static_pressure']['fluid_pressure']
    )


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_compressions(tmp_path, compression):
    rng = np.random.default_rng(5)
    columns = random_columns('sensor_msgs/msg/Imu', T0 + np.arange(300) * 10_000_000, rng)
    with BagWriter(tmp_path / 'b', compression=compression) as writer:
        writer.write_columns('/ins/imu', columns)
    assert bag_info(tmp_path / 'b')['compression'] == [compression]
    messages = rosbags_messages(tmp_path / 'b')['/ins/imu']
    assert_matches({**columns, 'frame_id': 'base_link'}, [m for _, m in messages], compression)
    back = read_bag(tmp_path / 'b')['/ins/imu']
    np.testing.assert_array_equal(back['angular_velocity_covariance'], columns['angular_velocity_covariance'])


def test_rows_of_output_topics_are_read_by_every_reader(tmp_path):
    """``write_rows`` (the six output messages of a sample side by side, as `windcomp process`
    writes them) gives the messages rosbags, mcap_ros2 and our reader decode as written, in time
    order per topic, with per-topic sequence numbers; unsorted stamps take write_columns."""
    from msgs_adapters.convert import OUTPUT_TOPICS

    rng = np.random.default_rng(5)
    stamps = T0 + np.cumsum(rng.integers(0, 3, 300)) * 10_000_000  # repeated stamps included
    data = {t: random_columns(TOPICS[t].msgtype, stamps, rng) for t in OUTPUT_TOPICS}
    for cols in data.values():
        cols.pop('frame_id', None)
    bag = tmp_path / 'rows'
    with BagWriter(bag, chunk_seconds=0.5) as writer:
        assert writer.write_rows(
            {t: {k: v[:120] for k, v in c.items()} for t, c in data.items()}
        ) == 120 * len(OUTPUT_TOPICS)
        writer.write_rows({t: {k: v[120:] for k, v in c.items()} for t, c in data.items()})
        # unsorted stamps: the general path (sorted by log time on flush)
        back = {t: {k: v[::-1].copy() for k, v in c.items()} for t, c in data.items()}
        for c in back.values():
            c['stamp_ns'] = c['stamp_ns'] + 10**10
        writer.write_rows(back)
    assert bag_info(bag)['chunk_count'] > 2
    full = {t: {k: np.concatenate([v, v[::-1]]) for k, v in c.items()} for t, c in data.items()}
    for _t, c in full.items():
        c['stamp_ns'] = np.concatenate([stamps, stamps[::-1] + 10**10])
    ours = read_bag(bag)
    theirs = (('rosbags', rosbags_messages(bag)), ('mcap', mcap_messages(mcap_file(bag))))
    for topic, cols in full.items():
        order = np.argsort(cols['stamp_ns'], kind='stable')
        for who, msgs in ((who, by_topic[topic]) for who, by_topic in theirs):
            times = np.array([t for t, _ in msgs])
            assert (np.diff(times) >= 0).all(), who
            assert_matches(cols, [m for _, m in msgs], f'{who} {topic}', rows=order)
        for k, v in cols.items():
            np.testing.assert_array_equal(ours[topic][k], np.asarray(v)[order], err_msg=topic)
        assert ours[topic]['frame_id'] == TOPICS[topic].frame_id
    with open(mcap_file(bag), 'rb') as f:  # sequence numbers count each channel's messages
        from mcap.reader import make_reader

        seqs = {}
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            seqs.setdefault(channel.topic, []).append(message.sequence)
    assert all(sorted(s) == list(range(600)) for s in seqs.values())


def test_windows_read_in_threads_equal_iter_windows(tmp_path):
    """plan_windows + read_window from several threads on one BagReader (what `windcomp process`
    does with two) give iter_windows' windows; zstd contexts are per thread (a shared one
    corrupts chunks or crashes)."""
    from concurrent.futures import ThreadPoolExecutor

    from wind_node.io.bag.reader import BagReader, iter_windows, plan_windows, read_window

    rng = np.random.default_rng(3)
    bag = tmp_path / 'many_chunks'
    stamps = T0 + np.arange(6000) * 10_000_000
    with BagWriter(bag, chunk_seconds=0.1) as writer:
        for topic in ('/ins/imu', '/ins/velocity', '/probe/static_pressure'):
            writer.write_columns(topic, random_columns(TOPICS[topic].msgtype, stamps, rng))
    assert bag_info(bag)['chunk_count'] >= 600
    want = list(iter_windows(bag, window_s=1.0, margin_s=0.2))
    with BagReader(bag) as reader:
        plan = plan_windows(reader, 1.0, margin_s=0.2)
        assert plan.windows == [(w.start_ns, w.stop_ns) for w in want]
        for _ in range(3):
            with ThreadPoolExecutor(4) as pool:
                got = list(pool.map(lambda b: read_window(reader, plan, *b), plan.windows))
            for w, g in zip(want, got):
                assert w.columns.keys() == g.columns.keys()
                for topic, cols in w.columns.items():
                    for k, v in cols.items():
                        if not isinstance(v, str):
                            np.testing.assert_array_equal(g.columns[topic][k], v, err_msg=topic)


def test_reading_windows_keeps_memory_flat(tmp_path):
    """Window after window, memory stays at what one read needs: each read's batch buffers
    (up to BATCH_BYTES each) are freed when the read ends, not only when the cyclic garbage
    collector runs (it is switched off here, as between its rare full passes in a long
    `windcomp process`). Measured with tracemalloc (numpy reports its buffers to it)."""
    import gc
    import tracemalloc

    from wind_node.io.bag.reader import BATCH_BYTES, BagReader, plan_windows, read_window

    rng = np.random.default_rng(4)
    bag = tmp_path / 'windows'
    stamps = T0 + np.arange(4000) * 10_000_000
    with BagWriter(bag, chunk_seconds=0.5) as writer:
        writer.write_columns('/ins/imu', random_columns(TOPICS['/ins/imu'].msgtype, stamps, rng))
    with BagReader(bag) as reader:
        plan = plan_windows(reader, 1.0, margin_s=0.2)
        assert len(plan.windows) >= 30
        read_window(reader, plan, *plan.windows[0])
        gc.collect()
        gc.disable()
        try:
            tracemalloc.start()
            base = tracemalloc.get_traced_memory()[0]
            for b in plan.windows:
                read_window(reader, plan, *b)
            grown = tracemalloc.get_traced_memory()[0] - base
        finally:
            tracemalloc.stop()
            gc.enable()
    # a read needs two batch buffers of BATCH_BYTES; before, every read's stayed (~30 x 32 MiB)
    assert grown < BATCH_BYTES, grown


@pytest.mark.parametrize('sync_seconds, during', [(None, 0), (0.0, 3)])
def test_sync_seconds_spreads_the_fsyncs(tmp_path, monkeypatch, sync_seconds, during):
    """fsync at most once per ``sync_seconds`` (default ``chunk_seconds``) after written data,
    and always at ``close``: three windows written at once with a 10-s chunk give no fsync
    before ``close`` by default, at least one a window with ``sync_seconds=0``."""
    import os

    from wind_node.io.bag import writer as writer_module

    synced = []
    real = os.fsync
    monkeypatch.setattr(writer_module.os, 'fsync', lambda fd: (synced.append(fd), real(fd)))
    rng = np.random.default_rng(7)
    msgtype = TOPICS['/air_data/static_pressure'].msgtype
    with BagWriter(tmp_path / 's', chunk_seconds=10.0, sync_seconds=sync_seconds) as writer:
        writer.add_topic('/air_data/static_pressure')
        for k in range(3):
            stamps = T0 + (np.arange(100) + 100 * k) * 10_000_000
            writer.write_rows({'/air_data/static_pressure': random_columns(msgtype, stamps, rng)})
            writer.flush()
        writer._drain()  # the I/O thread's queue done: its fsyncs counted
        before_close = len(synced)
        assert before_close >= during and (during or before_close == 0), synced
    # at close: the file's and metadata.yaml's (with sync_seconds=0 the last flush's too)
    assert len(synced) - before_close == (2 if during == 0 else 3), synced
    assert len(read_bag(tmp_path / 's')['/air_data/static_pressure']['stamp_ns']) == 300
