"""Cabin operator displays: web page (SSE), IWG1 UDP feed, Foxglove WebSocket server.

`start_display(context, params) -> DisplayHandle` and `DisplayNode` need rclpy; they are
imported lazily so `format_iwg1`/`parse_iwg1` work without ROS.
"""

from __future__ import annotations

from wind_node.live.display.iwg1 import format_iwg1, parse_iwg1
from wind_node.live.display.params import CONTRACT_TOPICS, DisplayParams

_LAZY = (
    'DisplayNode',
    'DisplayHandle',
    'start_display',
    'add_display_options',
    'display_params_from_args',
    'params_from_config',
)
__all__ = ['CONTRACT_TOPICS', 'DisplayParams', 'format_iwg1', 'parse_iwg1', *_LAZY]


def __getattr__(name: str) -> object:
    if name in _LAZY:
        from wind_node.live.display import node

        return getattr(node, name)
    raise AttributeError(name)
