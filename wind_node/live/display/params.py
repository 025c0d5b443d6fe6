"""Parameters of the display node (ROS 2 parameters under `display:` → `ros__parameters:`).

Every network default is loopback: a deployment sets its own cabin addresses.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from msgs_adapters.topics import TOPICS
from wind_node.io.parsers.aimms_topics import AIMMS_TOPICS

# The contract's topics and their ROS 2 types: msgs_adapters.topics is the one table (the
# replay-only /clock left out; outputs first, the order of the page's health rows).
CONTRACT_TOPICS: dict[str, str] = {
    t: s.msgtype for d in ('output', 'input') for t, s in TOPICS.items() if s.direction == d
}
# Every topic of the graph: the contract's and the AIMMS-20's own solution (/aimms/*, README
# "Deliberate extensions"); Foxglove carries all of them as raw CDR.
GRAPH_TOPICS: dict[str, str] = {
    **CONTRACT_TOPICS,
    **{t: msgtype for t, (msgtype, _frame) in AIMMS_TOPICS.items()},
}

# Topics whose content the web page and IWG1 show (decoded in the node).
DISPLAY_TOPICS: tuple[str, ...] = (
    '/wind',
    '/air_data/flow',
    '/air_data/static_pressure',
    '/air_data/dynamic_pressure',
    '/air_data/static_temperature',
    '/air/total_temperature',
    '/ins/fix',
    '/diagnostics',
)

# What a running graph must deliver: its outputs and the wind node's required inputs.
EXPECTED_TOPICS: tuple[str, ...] = (
    '/wind',
    '/air_data/flow',
    '/probe/static_pressure',
    '/probe/dynamic_pressure',
    '/probe/alpha_pressure',
    '/probe/beta_pressure',
    '/air/total_temperature',
    '/ins/imu',
    '/ins/velocity',
)


@dataclass
class DisplayParams:
    """All display settings; names are the ROS parameter names.

    Ports 0 mean "any free port" (tests); the bound port is on the handle.
    """

    web_enable: bool = True
    web_host: str = '127.0.0.1'
    web_port: int = 8080
    push_rate_hz: float = 10.0  # SSE updates per second to each browser
    history_rate_hz: float = 5.0  # trace points per second of sample time
    history_s: float = 600.0  # length of the trace ring buffer (s of sample time)
    trace_window_s: float = 300.0  # default window of the page's traces
    client_queue: int = 64  # per-browser queue length (oldest dropped)
    web_max_clients: int = 32  # connections at once (one thread each); beyond: 503
    web_request_timeout_s: float = 10.0  # a request head (or an idle keep-alive) must end in this
    iwg1_enable: bool = True
    iwg1_host: str = '127.0.0.1'
    iwg1_port: int = 31000
    iwg1_rate_hz: float = 1.0
    foxglove_enable: bool = True
    foxglove_host: str = '127.0.0.1'
    foxglove_port: int = 8765
    foxglove_topics: list[str] = field(default_factory=lambda: list(GRAPH_TOPICS))
    # Topics shown red when nothing arrived (others get a row once seen).
    expected_topics: list[str] = field(default_factory=lambda: list(EXPECTED_TOPICS))
    age_warn_s: float = 1.0  # a stream older than this is amber
    age_error_s: float = 3.0  # ... and older than this red
    stale_s: float = 5.0  # IWG1/page fields older than this are left empty
    qos_depth: int = 50

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> DisplayParams:
        """Build from a dict (unknown keys are an error, types are coerced)."""
        p = cls()
        if not values:
            return p
        known = {f.name: f for f in fields(cls)}
        for key, val in values.items():
            if key not in known:
                raise ValueError(f'unknown display parameter {key!r} ' f'(known: {", ".join(sorted(known))})')
            setattr(p, key, _coerce(key, getattr(p, key), val))
        p.validate()
        return p

    def validate(self) -> None:
        for name in ('web_port', 'iwg1_port', 'foxglove_port'):
            port = getattr(self, name)
            if not 0 <= port <= 65535:
                raise ValueError(f'{name} must be 0..65535, got {port}')
        for name in (
            'push_rate_hz',
            'history_rate_hz',
            'iwg1_rate_hz',
            'history_s',
            'trace_window_s',
            'age_warn_s',
            'age_error_s',
            'stale_s',
            'web_request_timeout_s',
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)}')
        if not self.web_request_timeout_s <= 3600.0:  # a socket timeout must be finite
            raise ValueError(f'web_request_timeout_s must be <= 3600, got ' f'{self.web_request_timeout_s}')
        if self.client_queue < 1 or self.qos_depth < 1 or self.web_max_clients < 1:
            raise ValueError('client_queue, qos_depth and web_max_clients must be >= 1')
        for t in self.foxglove_topics:
            topic, _, msgtype = t.partition(':')
            if not msgtype and topic not in GRAPH_TOPICS:
                raise ValueError(
                    f'foxglove topic {topic!r} is not a topic of the graph; '
                    f'give it as "topic:pkg/msg/Type"'
                )

    def foxglove_topic_types(self) -> dict[str, str]:
        """topic → ROS 2 type name for the Foxglove channels."""
        out = {}
        for t in self.foxglove_topics:
            topic, _, msgtype = t.partition(':')
            out[topic] = msgtype or GRAPH_TOPICS[topic]
        return out

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# Not nodes.params.coerce_parameter: display parameters are dynamically typed (a YAML value may
# be 'on' or a comma list), so this one parses text, which the node parameters' rule refuses.
def _coerce(key: str, default: Any, val: Any) -> Any:
    try:
        if isinstance(default, bool):
            if isinstance(val, str):
                if val.lower() in ('1', 'true', 'yes', 'on'):
                    return True
                if val.lower() in ('0', 'false', 'no', 'off'):
                    return False
                raise ValueError(val)
            return bool(val)
        if isinstance(default, int):
            if isinstance(val, float) and not val.is_integer():
                raise ValueError(val)
            return int(val)
        if isinstance(default, float):
            return float(val)
        if isinstance(default, list):
            if isinstance(val, str):
                return [s.strip() for s in val.split(',') if s.strip()]
            return [str(v) for v in val]
        return str(val)
    except (TypeError, ValueError):
        raise ValueError(f'display parameter {key}: cannot use {val!r}') from None
