"""Bags written by others (rosbags' Writer, mcap_ros2's writer), read by read_bag."""

from __future__ import annotations

import numpy as np
import pytest
from bagtools import T0, assert_matches, random_columns
from mcap_ros2.writer import Writer as McapRos2Writer
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import get_types_from_msg

from msgs_adapters import cdr
from wind_node.io.bag import bag_info, read_bag

QOS = Qos(
    QosHistory.KEEP_LAST,
    10,
    QosReliability.RELIABLE,
    QosDurability.VOLATILE,
    QosTime(0, 0),
    QosTime(0, 0),
    QosLiveliness.AUTOMATIC,
    QosTime(0, 0),
    False,
)
TYPES = {
    '/probe/static_pressure': 'sensor_msgs/msg/FluidPressure',
    '/ins/imu': 'sensor_msgs/msg/Imu',
    '/ins/fix': 'sensor_msgs/msg/NavSatFix',
    '/wind': 'geometry_msgs/msg/TwistWithCovarianceStamped',
    '/clock': 'rosgraph_msgs/msg/Clock',
}


def rosbags_objects(msgtype: str, columns: dict, frames: list[str]) -> list:
    """rosbags message objects with the values of ``columns``, built from the typestore."""
    out = []
    for i in range(len(next(iter(columns.values())))):
        payload = cdr.encode(
            msgtype,
            {k: v[i : i + 1] for k, v in columns.items()},
            frame_id=frames[i] if cdr.string_column(msgtype) else None,
        )
        out.append(cdr.TYPESTORE.deserialize_cdr(cdr.as_u8(payload.buffer).tobytes(), msgtype))
    return out


@pytest.mark.parametrize('compressed', [False, True])
def test_rosbags_writer_bag_is_read(tmp_path, compressed):
    rng = np.random.default_rng(2)
    bag = tmp_path / 'foreign'
    written = {}
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        conns = {
            t: writer.add_connection(t, mt, typestore=cdr.TYPESTORE, offered_qos_profiles=[QOS])
            for t, mt in TYPES.items()
        }
        for topic, msgtype in TYPES.items():
            stamps = T0 + np.arange(150) * 10_000_000 + len(written)
            columns = random_columns(msgtype, stamps, rng)
            frames = [('gps', 'antenna')[i % 2] for i in range(len(stamps))]
            written[topic] = (columns, frames, rosbags_objects(msgtype, columns, frames))
        # Interleaved in time, as a recorder writes them.
        order = sorted(
            (int(t), topic, i)
            for topic, (c, _, _) in written.items()
            for i, t in enumerate(c['clock_ns' if topic == '/clock' else 'stamp_ns'])
        )
        for t, topic, i in order:
            msg = written[topic][2][i]
            writer.write(conns[topic], t, cdr.TYPESTORE.serialize_cdr(msg, TYPES[topic]))
    back = read_bag(bag)
    assert set(back) == set(TYPES)
    for topic, (columns, frames, objects) in written.items():
        got = back[topic]
        key = 'clock_ns' if topic == '/clock' else 'stamp_ns'
        np.testing.assert_array_equal(got['log_time_ns'], columns[key])
        assert_matches({k: v for k, v in got.items() if k != 'log_time_ns'}, objects, topic)
    assert bag_info(bag)['topics']['/wind']['message_count'] == 150


def test_mcap_ros2_writer_file_with_a_custom_type(tmp_path):
    """A bare .mcap (mcap_ros2 writer) with a type our typestore lacks: learnt from the schema."""
    msgdef = (
        'std_msgs/Header header\nfloat64 airspeed\nint16[3] counts\n'
        + '=' * 80
        + '\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n'
        + '=' * 80
        + '\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n'
    )
    path = tmp_path / 'custom.mcap'
    with open(path, 'wb') as f:
        writer = McapRos2Writer(f)
        schema = writer.register_msgdef('test_msgs/msg/Airspeed', msgdef)
        for i in range(20):
            msg = {
                'header': {'stamp': {'sec': 1000 + i, 'nanosec': 5}, 'frame_id': 'pitot'},
                'airspeed': 50.0 + i,
                'counts': [i, -i, 7],
            }
            writer.write_message(
                '/pitot', schema, msg, log_time=(1000 + i) * 10**9 + 5, publish_time=(1000 + i) * 10**9 + 5
            )
        writer.finish()
    assert not cdr.known_msgtype('test_msgs/msg/Airspeed')
    back = read_bag(path)['/pitot']
    np.testing.assert_array_equal(back['airspeed'], 50.0 + np.arange(20))
    np.testing.assert_array_equal(back['counts'][:, 1], -np.arange(20))
    np.testing.assert_array_equal(back['stamp_ns'], (1000 + np.arange(20)) * 10**9 + 5)
    assert back['frame_id'] == 'pitot'
    # What rosbags would parse from the same text agrees with what was learnt.
    assert set(get_types_from_msg(msgdef, 'test_msgs/msg/Airspeed')) >= {'test_msgs/msg/Airspeed'}
