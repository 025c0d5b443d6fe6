"""What a viewer sees of the Foxglove server beyond the channels: serverInfo metadata as
foxglove_bridge sends it, a close answered with a close frame, the subprotocol the SDK accepts,
and a bounded number of viewers. Loopback only; the client is websocket-client (RFC 6455)."""

import json
import socket
import struct
import time

import pytest

from wind_node.live.display.foxglove_bridge import FoxgloveBridge
from wind_node.live.display.params import GRAPH_TOPICS

websocket = pytest.importorskip('websocket')
SUBPROTOCOL = 'foxglove.sdk.v1'


@pytest.fixture
def bridge():
    b = FoxgloveBridge(GRAPH_TOPICS, '127.0.0.1', 0, max_clients=3)
    try:
        yield b
    finally:
        b.stop()


def connect(port, protocols=(SUBPROTOCOL,)):
    return websocket.create_connection(
        f'ws://127.0.0.1:{port}/', subprotocols=list(protocols), timeout=5, suppress_origin=True
    )


def test_server_info_carries_ros_distro(bridge):
    ws = connect(bridge.port)
    try:
        assert ws.getsubprotocol() == SUBPROTOCOL
        info = json.loads(ws.recv())
        assert info['op'] == 'serverInfo' and info['name'] == 'windcomp'
        # foxglove_bridge's key and value on ROS 2 Jazzy; the SDK's own entry is kept.
        assert info['metadata']['ROS_DISTRO'] == 'jazzy'
        assert info['metadata']['fg-library'].startswith('foxglove-sdk')
        adv = json.loads(ws.recv())
        assert adv['op'] == 'advertise'
        assert {c['topic'] for c in adv['channels']} == set(GRAPH_TOPICS)
    finally:
        ws.close()


def test_a_client_close_is_answered_with_a_close_frame(bridge):
    ws = connect(bridge.port)
    ws.recv()
    ws.send_close(4001, b'done')
    t0 = time.monotonic()
    op, frame = None, None
    while op != websocket.ABNF.OPCODE_CLOSE:  # advertise may come first
        op, frame = ws.recv_data_frame(True)
    assert time.monotonic() - t0 < 2.0
    assert struct.unpack('!H', frame.data[:2])[0] == 4001  # RFC 6455 5.5.1: the code echoed
    ws.shutdown()
    assert bridge.front.closes_answered == 1


def test_stop_sends_going_away(bridge):
    ws = connect(bridge.port)
    ws.recv()
    bridge.stop()
    op = None
    deadline = time.monotonic() + 5
    while op != websocket.ABNF.OPCODE_CLOSE and time.monotonic() < deadline:
        op, frame = ws.recv_data_frame(True)
    assert op == websocket.ABNF.OPCODE_CLOSE
    assert struct.unpack('!H', frame.data[:2])[0] == 1001
    ws.shutdown()


def test_only_the_sdk_subprotocol_is_accepted(bridge):
    # ws-protocol 0.8 / Lichtblick <= 1.21 offer only foxglove.websocket.v1: HTTP 400.
    with pytest.raises(websocket.WebSocketBadStatusException) as err:
        connect(bridge.port, ('foxglove.websocket.v1',))
    assert err.value.status_code == 400
    ws = connect(bridge.port, ('foxglove.websocket.v1', SUBPROTOCOL))
    assert ws.getsubprotocol() == SUBPROTOCOL
    ws.close()


def test_viewers_beyond_the_limit_get_503(bridge):
    held = [connect(bridge.port) for _ in range(3)]
    try:
        with pytest.raises(websocket.WebSocketBadStatusException) as err:
            connect(bridge.port)
        assert err.value.status_code == 503
        assert bridge.front.refused == 1
        held.pop().close()
        deadline = time.monotonic() + 5
        while True:  # the freed slot is usable again
            try:
                connect(bridge.port).close()
                break
            except websocket.WebSocketBadStatusException:
                assert time.monotonic() < deadline
                time.sleep(0.05)
    finally:
        for ws in held:
            ws.close()


def test_a_silent_connection_is_dropped(bridge):
    bridge.front.handshake_timeout_s = 0.5
    s = socket.create_connection(('127.0.0.1', bridge.port), timeout=5)
    try:
        s.sendall(b'GET / HTTP/1.1\r\nHost: x\r\n')  # never finished
        t0 = time.monotonic()
        assert s.recv(100) == b''  # closed by the server
        assert time.monotonic() - t0 < 3.0
        assert bridge.front.dropped == 1
    finally:
        s.close()
