"""The display's command-line options and its parameters file section, without rclpy (``windcomp
run`` builds its parser from them before it imports the display node, which it starts after its
graph is up)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from wind_node.live.display.params import DisplayParams


def params_from_config(path: str | Path, node_name: str = 'display') -> dict[str, Any]:
    """The `node_name:` → `ros__parameters:` section of a ROS 2 parameters file ({} if absent);
    ValueError with one line naming the file for one that is unreadable, not UTF-8 or not YAML."""
    from wind_node.io.config import ConfigError, load_yaml

    try:
        doc = load_yaml(path)  # the installation file's reader: one line naming the file
    except ConfigError as exc:
        raise ValueError(f'cannot read config {exc}') from None
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ValueError(f'config {path}: not a ROS 2 parameters file')
    for key in (node_name, '/' + node_name):
        sect = doc.get(key)
        if isinstance(sect, dict):
            params = sect.get('ros__parameters', {})
            if not isinstance(params, dict):
                raise ValueError(f'config {path}: {key}.ros__parameters is not a mapping')
            return dict(params)
    return {}


def add_display_options(ap: argparse.ArgumentParser, with_config: bool = True) -> None:
    """The display options.  `windcomp run` calls it with ``with_config=False``: its own
    ``--config`` (the same ROS 2 parameters file) then supplies the ``display:`` section."""
    g = ap.add_argument_group('display')
    if with_config:
        g.add_argument('--config', help='ROS 2 parameters file; reads its display: section')
    g.add_argument('--web-host', help='web display bind address (default 127.0.0.1)')
    g.add_argument('--web-port', type=int, help='web display port (default 8080; 0 = any)')
    g.add_argument('--iwg1-host', help='IWG1 UDP destination (default 127.0.0.1)')
    g.add_argument('--iwg1-port', type=int, help='IWG1 UDP port (default 31000)')
    g.add_argument('--iwg1-rate', type=float, help='IWG1 packets per second (default 1)')
    g.add_argument('--foxglove-host', help='Foxglove server bind address (default 127.0.0.1)')
    g.add_argument('--foxglove-port', type=int, help='Foxglove server port (default 8765)')
    g.add_argument('--no-web', action='store_true', help='do not serve the web display')
    g.add_argument('--no-iwg1', action='store_true', help='do not send IWG1')
    g.add_argument('--no-foxglove', action='store_true', help='do not run the Foxglove server')


def display_params_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Config file section overlaid with the command-line options."""
    params = params_from_config(args.config) if getattr(args, 'config', None) else {}
    for opt, key in (
        ('web_host', 'web_host'),
        ('web_port', 'web_port'),
        ('iwg1_host', 'iwg1_host'),
        ('iwg1_port', 'iwg1_port'),
        ('iwg1_rate', 'iwg1_rate_hz'),
        ('foxglove_host', 'foxglove_host'),
        ('foxglove_port', 'foxglove_port'),
    ):
        val = getattr(args, opt, None)
        if val is not None:
            params[key] = val
    for opt, key in (
        ('no_web', 'web_enable'),
        ('no_iwg1', 'iwg1_enable'),
        ('no_foxglove', 'foxglove_enable'),
    ):
        if getattr(args, opt, False):
            params[key] = False
    DisplayParams.from_mapping(params)  # fail early with a one-line reason
    return params
