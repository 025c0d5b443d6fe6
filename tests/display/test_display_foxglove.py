"""A Foxglove WebSocket client on loopback subscribes to /wind and decodes it with the
schema the server advertises (parsed by rosbags as a ROS 2 .msg definition).

Client: websocket-client speaking the Foxglove WebSocket protocol (`foxglove.sdk.v1`, the
subprotocol of foxglove-sdk 0.30; same messages as `foxglove.websocket.v1`).
"""

import json
import re
import struct
import time

import pytest
from display_helpers import Graph, msg_class, wait_until

from wind_node.live.display import start_display

SUBPROTOCOL = 'foxglove.sdk.v1'


def typestore_from_advertised(schema_name: str, schema_text: str):
    """A fresh rosbags typestore holding only what the server's schema text defines."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.EMPTY)
    sections = re.split(r'^=+\s*$', schema_text, flags=re.M)
    types = {}
    types.update(get_types_from_msg(sections[0], schema_name))
    for sec in sections[1:]:
        head, _, body = sec.strip().partition('\n')
        assert head.startswith('MSG: '), head
        pkg, name = head[5:].strip().split('/')
        types.update(get_types_from_msg(body, f'{pkg}/msg/{name}'))
    ts.register(types)
    return ts


def test_foxglove_client_decodes_wind():
    import websocket

    graph = Graph(domain_id=52)
    handle = ws = None
    try:
        handle = start_display(graph.ctx, {'web_enable': False, 'iwg1_enable': False, 'foxglove_port': 0})
        pub_node = graph.node('test_wind_pub')
        Wind = msg_class('geometry_msgs/msg/TwistWithCovarianceStamped')
        pub = pub_node.create_publisher(Wind, '/wind', 10)
        graph.spin(pub_node)

        ws = websocket.create_connection(
            f'ws://127.0.0.1:{handle.foxglove_port}/',
            subprotocols=[SUBPROTOCOL],
            timeout=10,
            suppress_origin=True,
        )
        channels = {}
        deadline = time.monotonic() + 10
        while '/wind' not in channels and time.monotonic() < deadline:
            op = json.loads(ws.recv())
            if op.get('op') == 'advertise':
                channels.update({c['topic']: c for c in op['channels']})
        ch = channels['/wind']
        assert ch['encoding'] == 'cdr'
        assert ch['schemaName'] == 'geometry_msgs/msg/TwistWithCovarianceStamped'
        assert ch['schemaEncoding'] == 'ros2msg'
        # Every contract topic is offered, each with its ROS 2 type.
        assert channels['/air_data/flow']['schemaName'] == 'geometry_msgs/msg/Vector3Stamped'
        assert channels['/ins/imu']['schemaName'] == 'sensor_msgs/msg/Imu'
        assert channels['/diagnostics']['schemaName'] == 'diagnostic_msgs/msg/DiagnosticArray'
        # ... and the AIMMS-20's own solution, recorded by the graph, too (types typed out here).
        assert {t: channels[t]['schemaName'] for t in channels if t.startswith('/aimms/')} == {
            '/aimms/wind': 'geometry_msgs/msg/TwistWithCovarianceStamped',
            '/aimms/air_temperature': 'sensor_msgs/msg/Temperature',
            '/aimms/static_pressure': 'sensor_msgs/msg/FluidPressure',
            '/aimms/relative_humidity': 'sensor_msgs/msg/RelativeHumidity',
            '/aimms/flow': 'geometry_msgs/msg/Vector3Stamped',
        }

        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 7, 'channelId': ch['id']}]}))
        wait_until(lambda: pub.get_subscription_count() > 0, 10, what='display subscribed')

        msg = Wind()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1380658201, 250_000_000
        msg.header.frame_id = 'enu'
        msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = -42.6, -5.3, 0.42
        cov = [0.0] * 36
        cov[0], cov[7], cov[14] = 0.09, 0.16, 0.0225
        cov[21] = cov[28] = cov[35] = -1.0
        msg.twist.covariance = cov

        got = None
        deadline = time.monotonic() + 15
        while got is None and time.monotonic() < deadline:
            pub.publish(msg)  # until the subscription is live on the server
            ws.settimeout(0.5)
            try:
                frame = ws.recv()
            except websocket.WebSocketTimeoutException:
                continue
            if isinstance(frame, bytes) and frame[0] == 0x01:
                got = frame
        assert got is not None, 'no /wind message from the Foxglove server'
        sub_id, log_time = struct.unpack_from('<IQ', got, 1)
        assert sub_id == 7
        assert log_time == 1380658201_250_000_000  # log time = header stamp
        ts = typestore_from_advertised(ch['schemaName'], ch['schema'])
        dec = ts.deserialize_cdr(got[13:], ch['schemaName'])
        assert dec.header.frame_id == 'enu'
        assert (dec.header.stamp.sec, dec.header.stamp.nanosec) == (1380658201, 250_000_000)
        lin = dec.twist.twist.linear
        assert (lin.x, lin.y, lin.z) == (-42.6, -5.3, 0.42)
        assert dec.twist.covariance[7] == pytest.approx(0.16)
        assert dec.twist.covariance[35] == -1.0
    finally:
        if ws is not None:
            ws.close()
        if handle is not None:
            handle.stop()
        graph.close()


def _advertised(port):
    import websocket

    ws = websocket.create_connection(
        f'ws://127.0.0.1:{port}/', subprotocols=[SUBPROTOCOL], timeout=10, suppress_origin=True
    )
    try:
        topics = []
        ws.settimeout(1.0)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            try:
                op = json.loads(ws.recv())
            except websocket.WebSocketTimeoutException:
                break
            if op.get('op') == 'advertise':
                topics += [c['topic'] for c in op['channels']]
        return topics
    finally:
        ws.close()


def test_two_displays_in_one_process_do_not_share_channels():
    # Each display has its own foxglove.Context: on a shared one the second server would
    # advertise every topic twice.
    graph = Graph(domain_id=53)
    handles = []
    try:
        for k in range(2):
            handles.append(
                start_display(
                    graph.ctx,
                    {'web_enable': False, 'iwg1_enable': False, 'foxglove_port': 0},
                    node_name=f'display_{k}',
                )
            )
        assert handles[0].foxglove_port != handles[1].foxglove_port
        for h in handles:
            topics = _advertised(h.foxglove_port)
            assert topics.count('/wind') == 1 and len(topics) == len(set(topics)) == 21
    finally:
        for h in handles:
            h.stop()
        graph.close()
