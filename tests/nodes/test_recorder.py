"""``windcomp record``: a bag that rosbags and the mcap reader read back with every message, and
a recorder killed with SIGKILL whose bag ``windcomp recover`` restores to its last second."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
from node_helpers import wait_until
from rclpy.node import Node

from msgs_adapters import cdr
from msgs_adapters.ros import msg_class, publisher_qos
from wind_node.io.bag import read_bag, recover
from wind_node.live.graph import Graph
from wind_node.live.recorder import RecorderNode

FP = 'sensor_msgs/msg/FluidPressure'
STR = 'std_msgs/msg/String'
T0 = 1_780_000_000_000_000_000


def fp_payload(i):
    p = cdr.encode(
        FP, {'stamp_ns': [T0 + i * 10_000_000], 'fluid_pressure': [80000.0 + i], 'variance': [0.0]}, 'probe'
    )
    return cdr.as_u8(p.buffer).tobytes()


def test_recorded_bag_reads_back_with_every_message(tmp_path, domain_id):
    out = tmp_path / 'bag'
    n = 500
    with Graph(domain_id) as g:
        src = g.add(Node('source', context=g.context))
        pub_fp = src.create_publisher(msg_class(FP), '/probe/static_pressure', publisher_qos(1000))
        pub_str = src.create_publisher(msg_class(STR), '/operator/note', publisher_qos(1000))
        rec = g.add(RecorderNode('recorder', {'out': str(out)}, context=g.context))
        g.start()
        assert wait_until(lambda: pub_fp.get_subscription_count() and pub_str.get_subscription_count(), 5)
        from std_msgs.msg import String

        for i in range(n):
            pub_fp.publish(fp_payload(i))
            if i % 50 == 0:
                pub_str.publish(String(data=f'note {i}'))
        assert wait_until(
            lambda: rec.counts.get('/probe/static_pressure') == n
            and rec.counts.get('/operator/note') == n // 50,
            10,
        ), rec.counts
    # rosbags (the rosbag2 reader of another project) reads the directory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([out], default_typestore=ts) as reader:
        got = {}
        for conn, t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            got.setdefault(conn.topic, []).append((t, msg))
    fp = got['/probe/static_pressure']
    assert len(fp) == n and len(got['/operator/note']) == n // 50
    assert [m.fluid_pressure for _, m in fp] == [80000.0 + i for i in range(n)]
    assert all(m.header.frame_id == 'probe' for _, m in fp)
    # the log time is the header stamp
    assert [t for t, _ in fp] == [T0 + i * 10_000_000 for i in range(n)]
    assert [m.data for _, m in got['/operator/note']] == [f'note {i}' for i in range(0, n, 50)]
    # the mcap reader with the ROS 2 decoder (what Foxglove uses) reads the file
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = sorted(out.glob('*.mcap'))
    assert len(files) == 1
    with open(files[0], 'rb') as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        vals = [
            m.fluid_pressure for _, ch, _, m in r.iter_decoded_messages(topics=['/probe/static_pressure'])
        ]
        summary = r.get_summary()
    assert vals == [80000.0 + i for i in range(n)]
    assert summary.statistics.message_count == n + n // 50
    assert (out / 'metadata.yaml').exists()


RECORD = (
    'import sys, argparse; from wind_node.commands.record import add_arguments, main; '
    'p = argparse.ArgumentParser(); add_arguments(p); sys.exit(main(p.parse_args()))'
)


def test_sigkilled_recorder_bag_recovers_to_the_last_second(tmp_path, domain_id):
    out = tmp_path / 'killed'
    proc = subprocess.Popen(
        [
            sys.executable,
            '-c',
            RECORD,
            str(out),
            '--topics',
            '/probe/static_pressure',
            '--domain-id',
            str(domain_id),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'),
    )
    sent = []
    try:
        with Graph(domain_id) as g:
            src = g.add(Node('source', context=g.context))
            pub = src.create_publisher(msg_class(FP), '/probe/static_pressure', publisher_qos(1000))
            g.start()
            assert wait_until(lambda: pub.get_subscription_count() >= 1, 20), 'no recorder'
            t0 = time.monotonic()
            i = 0
            while time.monotonic() - t0 < 3.0:  # 100 Hz for 3 s
                pub.publish(fp_payload(i))
                sent.append((time.monotonic(), i))
                i += 1
                time.sleep(max(0.0, t0 + i * 0.01 - time.monotonic()))
            t_kill = time.monotonic()
            proc.send_signal(signal.SIGKILL)
            proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == -signal.SIGKILL
    report = recover(out)
    assert not report.already_complete
    cols = read_bag(out)['/probe/static_pressure']
    got = np.round(cols['fluid_pressure'] - 80000.0).astype(int)
    # a contiguous run of what was sent (nothing lost in the middle, nothing invented) ...
    assert len(got) > 0 and np.array_equal(got, np.arange(got[0], got[0] + len(got)))
    np.testing.assert_array_equal(cols['stamp_ns'], T0 + got * 10_000_000)
    # ... reaching to within one second of the kill
    sent_before = [k for t, k in sent if t <= t_kill - 1.0]
    assert got[-1] >= sent_before[-1], (got[-1], sent_before[-1])
