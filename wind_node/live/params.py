"""Node parameters: declared with their defaults, one coercion rule for every node's values.

The rule (``coerce_parameter``) is strict: a value must already be of its default's kind (an int
is taken for a float, nothing is parsed from text): the values come from code and YAML
configurations, already typed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from wind_node.io.config import WIND_DEFAULTS

if TYPE_CHECKING:
    from rclpy.node import Node


def node_kwargs() -> dict[str, bool]:
    """Keyword arguments of every graph node: no parameter services (each adds six services to
    the executor's wait set, and there is no ``ros2 param`` here)."""
    return {'start_parameter_services': False}


def declare_parameters(
    node: Node, defaults: Mapping[str, Any], overrides: Mapping[str, Any] | None
) -> dict[str, Any]:
    """Declare ``defaults`` on ``node`` with values from ``overrides``; return the final dict.

    ValueError (one line) for an unknown parameter or a value of the wrong kind.
    """
    overrides = dict(overrides or {})
    name = node.get_name()
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise ValueError(
            f'{name}: unknown parameter(s) {", ".join(unknown)} ' f'(known: {", ".join(sorted(defaults))})'
        )
    out = {}
    for key, default in defaults.items():
        value = overrides.get(key, default)
        value = coerce_parameter(name, key, value, default)
        node.declare_parameter(key, value)
        out[key] = node.get_parameter(key).value
    return out


def coerce_parameter(node: str, key: str, value: Any, default: Any) -> Any:
    """``value`` for parameter ``key`` of node ``node``, of the kind of ``default`` (see the module
    docstring); ValueError (one line) otherwise."""
    bad = ValueError(f'{node}: parameter {key} must be like {default!r}, got {value!r}')
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise bad
        return value
    if isinstance(default, (list, tuple)):
        if not isinstance(value, (list, tuple)):
            raise bad
        if (
            default
            and all(isinstance(x, str) for x in default)
            or (not default and all(isinstance(x, str) for x in value))
        ):
            if not all(isinstance(x, str) for x in value):
                raise bad
            return list(value)
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            raise bad
        return [float(x) for x in value]
    return value


# (lowest, highest, lowest allowed itself) of WIND_DEFAULTS' numbers: NaN and infinities fail
WIND_RANGES = {
    'max_wait_s': (0.0, 60.0, True),
    'stream_timeout_s': (0.0, 3600.0, False),  # 0: no stream waited for, every scan NaN
    'check_period_s': (0.0, 10.0, False),
    'min_batch_interval_s': (0.0, 10.0, True),
    'coalesce_s': (0.0, 1.0, True),
    'covariance_period_s': (0.0, 3600.0, False),
    'history_samples': (1, 10_000_000, True),
    'jump_threshold_s': (0.0, 1e6, False),
    'diagnostics_period_s': (0.0, 1e7, False),
    'qos_depth': (1, 1_000_000, True),
}


def check_wind_parameters(p: dict, node: str = 'wind_node') -> dict:
    """The wind node's run-time parameters ``p`` (keys of WIND_DEFAULTS; missing ones take
    their defaults) coerced and range-checked; ValueError (one line starting with ``node``,
    naming the parameter) otherwise."""
    out = {}
    for key, default in WIND_DEFAULTS.items():
        v = coerce_parameter(node, key, p.get(key, default), default)
        if key in WIND_RANGES:
            check_range(node, key, v, *WIND_RANGES[key])
        out[key] = v
    return out


def check_range(node: str, key: str, value: float, lo: float, hi: float, lo_ok: bool) -> None:
    """ValueError (one line starting with ``node``, naming the parameter) unless ``lo < value
    <= hi`` (``lo <= value`` when ``lo_ok``); NaN and infinities beyond the bounds fail."""
    if not ((lo <= value if lo_ok else lo < value) and value <= hi):
        cmp = '<=' if lo_ok else '<'
        raise ValueError(f'{node}: parameter {key} = {value!r} is out of range ({lo} {cmp} {key} <= {hi})')
