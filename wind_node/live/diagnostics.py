"""/diagnostics publisher of one node."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from msgs_adapters.ros import diagnostic_array, msg_class, publisher_qos
from msgs_adapters.topics import DIAGNOSTICS_TOPIC
from wind_node.live.publishers import quiet_publisher_events

if TYPE_CHECKING:
    from rclpy.node import Node

# one status: (name, level 'ok'|'warn'|'error'|'stale', message, hardware_id, {key: value})
Status = tuple[str, str, str, str, Mapping[str, Any]]


class Diagnostics:
    """/diagnostics publisher of one node: ``publish(statuses)`` with the node's clock stamp."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.pub = node.create_publisher(
            msg_class('diagnostic_msgs/msg/DiagnosticArray'),
            DIAGNOSTICS_TOPIC,
            publisher_qos(10),
            event_callbacks=quiet_publisher_events(),
        )

    def publish(self, statuses: Iterable[Status]) -> None:
        stamp = self.node.get_clock().now().nanoseconds
        self.pub.publish(diagnostic_array(stamp, statuses))
