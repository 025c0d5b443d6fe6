"""Installation files: ROS 2 parameter files (``config/*.yaml``) <-> :class:`Installation`.

The wind node's parameters sit under ``wind_node: ros__parameters:``; other nodes' sections in the
same file are kept untouched when a fitted file is written.
"""
from __future__ import annotations

import copy
import os

import yaml

from wind_node.physics.installation import Installation


class ConfigError(ValueError):
    """A missing, unreadable or nonsensical installation file (the message is one line)."""


def read_parameter_file(path):
    """The whole parameter file as a dict; ConfigError with a one-line reason on failure."""
    if not os.path.exists(path):
        raise ConfigError(f"{path}: no such installation file")
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        line = f" at line {where.line + 1}" if where is not None else ""
        raise ConfigError(f"{path}: not valid YAML{line}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: not a ROS 2 parameters file (expected a mapping of node names)")
    return doc


def wind_node_parameters(doc, path="config"):
    """The ``wind_node`` -> ``ros__parameters`` mapping of a parameter file."""
    section = doc.get("wind_node")
    if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
        raise ConfigError(f"{path}: no 'wind_node: ros__parameters:' section")
    return section["ros__parameters"]


REQUIRED = ("lever_arm", "flow_angle_model")


def load_config(path) -> Installation:
    """Read an installation file; ConfigError (one line) for a missing or nonsensical parameter."""
    params = wind_node_parameters(read_parameter_file(path), path)
    for key in REQUIRED:
        if key not in params:
            raise ConfigError(f"{path}: missing parameter wind_node.{key}")
    model = params.get("flow_angle_model")
    needs = {"k_factor": "k_factor", "aventech": "aventech_coefficients", "radome": "radome_alpha"}
    if model in needs and needs[model] not in params:
        raise ConfigError(f"{path}: flow_angle_model {model} needs parameter wind_node.{needs[model]}")
    try:
        return Installation.from_dict(params)
    except ValueError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def load_sigmas(path):
    """The input uncertainties of the installation file (``wind_node.uncertainty``; Table 3 defaults)."""
    from wind_node.pipeline import sigmas_from_params
    params = wind_node_parameters(read_parameter_file(path), path)
    try:
        return sigmas_from_params(params)
    except ValueError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def node_parameters(path, node):
    """``ros__parameters`` of another node in the same file ({} when the file has no such section)."""
    doc = read_parameter_file(path)
    section = doc.get(node) or {}
    return dict(section.get("ros__parameters") or {})


def save_config(inst: Installation, path, template=None, comment=None):
    """Write ``inst`` as a parameter file; other sections and keys of ``template`` are kept."""
    doc = copy.deepcopy(read_parameter_file(template)) if template else {}
    section = doc.setdefault("wind_node", {}).setdefault("ros__parameters", {})
    section.update(inst.to_dict())
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    with open(path, "w", encoding="utf-8") as fh:
        if comment:
            for line in comment.splitlines():
                fh.write(f"# {line}\n")
        fh.write(text)
