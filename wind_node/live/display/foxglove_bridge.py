"""Foxglove WebSocket server carrying the graph's topics as raw CDR with ROS 2 schemas.

Foxglove and Lichtblick decode `cdr` channels whose schema is a `ros2msg` definition (the
same pair foxglove_bridge uses).  The schema text is rosbags' generated ROS 2 msgdef of the
contract type; the payload is the DDS message bytes as received (never re-encoded).  Viewers
connect to a `FoxgloveFront` on the public address, which relays to the SDK's server on a loopback
port and adds what foxglove_bridge sends and the SDK cannot (``ROS_DISTRO`` in ``serverInfo``, an
answer to a client's close frame).
"""

from __future__ import annotations

import logging

import foxglove

from wind_node.live.display.foxglove_front import FoxgloveFront
from wind_node.live.display.state import typestore

_log = logging.getLogger(__name__)

# The schemas come from rosbags' Jazzy typestore: the metadata says so, as foxglove_bridge does.
ROS_DISTRO = 'jazzy'


def ros2_schema(msgtype: str) -> foxglove.Schema:
    """foxglove.Schema of a ROS 2 type, e.g. 'geometry_msgs/msg/TwistWithCovarianceStamped'."""
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return foxglove.Schema(name=msgtype, encoding='ros2msg', data=text.encode('utf-8'))


class FoxgloveBridge:
    """One Foxglove server on its own foxglove.Context (several may run in one process)."""

    def __init__(
        self,
        topics: dict[str, str],
        host: str = '127.0.0.1',
        port: int = 8765,
        name: str = 'windcomp',
        max_clients: int = 16,
    ) -> None:
        self.context = foxglove.Context()
        self.channels: dict[str, foxglove.Channel] = {}
        for topic, msgtype in topics.items():
            try:
                schema = ros2_schema(msgtype)
            except Exception as exc:  # noqa: BLE001
                raise ValueError(f'foxglove: unknown ROS 2 type {msgtype!r} for {topic}: ' f'{exc}') from None
            self.channels[topic] = foxglove.Channel(
                topic, message_encoding='cdr', schema=schema, context=self.context
            )
        try:
            self.server = foxglove.start_server(name=name, host='127.0.0.1', port=0, context=self.context)
        except Exception as exc:  # noqa: BLE001 — the SDK raises RuntimeError on bind errors
            raise ValueError(f'foxglove: cannot start the server: {exc}') from None
        try:
            self.front = FoxgloveFront(
                host, port, self.server.port, {'ROS_DISTRO': ROS_DISTRO}, max_clients=max_clients
            ).start()
        except OSError as exc:
            self.server.stop()
            raise ValueError(f'foxglove: cannot start the server on {host}:{port}: {exc}') from None
        self.logged = 0
        self.errors = 0

    @property
    def port(self) -> int:
        """The viewers' port (the front's)."""
        return self.front.port

    def wants(self, topic: str) -> bool:
        """True when a viewer is subscribed to ``topic`` (its messages are worth making)."""
        ch = self.channels.get(topic)
        return ch is not None and ch.has_sinks()

    def log(self, topic: str, raw: bytes, log_time_ns: int | None = None) -> None:
        """Forward one message's CDR bytes; cheap when no client is subscribed."""
        ch = self.channels.get(topic)
        if ch is None:
            return
        try:
            ch.log(bytes(raw), log_time=log_time_ns)
            self.logged += 1
        except Exception:  # noqa: BLE001 — a viewer problem never reaches the graph
            self.errors += 1
            if self.errors == 1:
                _log.exception('foxglove: log failed on %s', topic)

    def stop(self) -> None:
        try:
            self.front.stop()
            self.server.stop()
        finally:
            for ch in self.channels.values():
                try:
                    ch.close()
                except Exception:  # noqa: BLE001
                    pass
