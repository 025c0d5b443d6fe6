"""The simulated flight that ``windcomp simulate``'s options name: a scenario with ``--set``
overrides (wind_node.commands.simulate)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

import yaml

from wind_node.analysis.sim.scenarios import get_scenario

if TYPE_CHECKING:
    from wind_node.analysis.sim.simulate import SimConfig


def parse_overrides(items: list[str]) -> dict:
    """['a.b=1', 'a.c.d=[1,2]'] -> {'a': {'b': 1, 'c': {'d': [1, 2]}}}; ValueError on bad items."""
    out: dict = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: expected SECTION.FIELD=VALUE")
        try:
            value = yaml.safe_load(val)
        except yaml.YAMLError:
            raise ValueError(f"--set {item!r}: value is not valid YAML") from None
        parts = key.strip().split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
            if not isinstance(d, dict):
                raise ValueError(f"--set {item!r}: {p} already set to a value")
        d[parts[-1]] = value
    return out


def build_config(args: argparse.Namespace) -> SimConfig:
    """SimConfig from the parsed options of ``windcomp simulate`` (scenario, seed, scale, --set,
    --no-noise); ValueError (one line) for a bad override."""
    ov = parse_overrides(args.set)
    if args.no_noise:
        ov["noise"] = False
    if "seed" in ov:
        raise ValueError("--set seed=...: use --seed")
    try:
        return get_scenario(args.scenario, seed=args.seed, duration_scale=args.duration_scale, **ov)
    except TypeError as e:  # a field of the wrong kind
        raise ValueError(str(e)) from None
