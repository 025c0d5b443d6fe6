"""Installation files: ROS 2 parameter files (``config/*.yaml``) <-> :class:`Installation`.

The wind node's parameters sit under ``wind_node: ros__parameters:``; other nodes' sections in the
same file are kept untouched when a fitted file is written.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import os
import re
from typing import TYPE_CHECKING

import yaml

from wind_node.io.files import write_text_atomically
from wind_node.physics.installation import Installation

if TYPE_CHECKING:
    from wind_node.physics.covariance import InputSigmas

INSTALLATION_KEYS = tuple(f.name for f in dataclasses.fields(Installation))
# The wind node's own run-time parameters (wind_node.live.wind) beside the installation's in
# ``wind_node: ros__parameters:``: defaults, and the keys a file may set.
WIND_DEFAULTS = {
    'max_wait_s': 0.5,
    'stream_timeout_s': 1.0,
    'check_period_s': 0.05,
    'min_batch_interval_s': 0.002,
    'coalesce_s': 0.002,  # wait this long in a callback for the rest of a scan (0: off)
    'covariance': True,
    'covariance_period_s': 0.1,
    'lossless': True,
    'best_effort_inputs': False,
    'history_samples': 2000,
    'jump_threshold_s': 2.0,  # a stamp this far ahead of its stream's last needs confirming
    'diagnostics_period_s': 1.0,
    'qos_depth': 5000,  # publisher history: a whole batch of a fast replay stays queued
}


class ConfigError(ValueError):
    """A missing, unreadable or nonsensical installation file (the message is one line)."""


MAX_FILE_BYTES = 1 << 20  # an installation file is a few kB
MAX_DEPTH = 20  # nesting of mappings and lists
# YAML 1.1 reads 1e-4 (no dot) as a string; YAML 1.2 and every ROS user mean a number
_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?(?:[eE][-+]?[0-9]+)$")


class _LimitedLoader(yaml.SafeLoader):
    """yaml's safe loader with limits: nesting depth, no alias of a mapping or list (an alias
    bomb expands to billions of nodes from a few lines), duplicated keys refused, and
    ``1e-4``-style exponents read as floats."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            anchored = self.anchors.get(event.anchor)
            if isinstance(anchored, (yaml.MappingNode, yaml.SequenceNode)):
                raise yaml.YAMLError(
                    f"alias *{event.anchor} of a mapping or list at line "
                    f"{event.start_mark.line + 1} (not allowed here)"
                )
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise yaml.YAMLError(f"nested deeper than {MAX_DEPTH} levels at line " f"{mark.line + 1}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:
                raise yaml.YAMLError(f"unhashable key at line {key_node.start_mark.line + 1}") from None
            if first is not None:
                raise yaml.YAMLError(
                    f"duplicated key {key!r} at line "
                    f"{key_node.start_mark.line + 1} (first at line {first})"
                )
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


_LimitedLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def load_yaml(path: str | os.PathLike) -> object:
    """The YAML document of ``path`` with the limits of :class:`_LimitedLoader`; ConfigError
    (one line naming the file) for anything else."""
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: {size} bytes: too large for an installation file")
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        return yaml.load(text, Loader=_LimitedLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        line = f" at line {where.line + 1}" if where is not None else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{line}: {what}") from None
    except (RecursionError, MemoryError):
        raise ConfigError(f"{path}: YAML too deeply nested or too large") from None


def read_parameter_file(path: str | os.PathLike) -> dict:
    """The whole parameter file as a dict; ConfigError with a one-line reason on failure."""
    if not os.path.exists(path):
        raise ConfigError(f"{path}: no such installation file")
    doc = load_yaml(path)
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: not a ROS 2 parameters file (expected a mapping of node names)")
    return doc


def wind_node_parameters(doc: dict, path: str | os.PathLike = "config") -> dict:
    """The ``wind_node`` -> ``ros__parameters`` mapping of a parameter file."""
    section = doc.get("wind_node")
    if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
        raise ConfigError(f"{path}: no 'wind_node: ros__parameters:' section")
    return section["ros__parameters"]


def check_known_keys(params: dict, path: str | os.PathLike) -> None:
    """ConfigError for a key of ``wind_node.ros__parameters`` that nothing reads, with a
    did-you-mean (a misspelt key would otherwise silently leave its default in place)."""
    known = set(INSTALLATION_KEYS) | {"uncertainty"}
    unknown = [k for k in params if k not in known and not str(k).startswith("uncertainty.")]
    if not unknown:
        return
    known |= set(WIND_DEFAULTS)
    for key in unknown:
        if key not in known:
            close = difflib.get_close_matches(str(key), sorted(known), n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ConfigError(f"{path}: unknown parameter wind_node.{key}{hint}")


def sigmas_from_params(params: dict) -> InputSigmas:
    """InputSigmas from the wind node's ``uncertainty`` parameters (Table 3 defaults for the rest)."""
    from wind_node.physics.covariance import InputSigmas

    block = params.get("uncertainty") or {}
    flat = {k.split(".", 1)[1]: v for k, v in params.items() if k.startswith("uncertainty.")}
    block = {**block, **flat}
    fields = InputSigmas.__dataclass_fields__
    kw = {}
    for k, v in block.items():
        if k not in fields:
            raise ValueError(f"unknown uncertainty parameter {k!r} (one of {', '.join(fields)})")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"uncertainty.{k} must be a number >= 0, got {v!r}")
        kw[k] = float(v)
    return InputSigmas(**kw)


REQUIRED = ("lever_arm", "flow_angle_model")


def load_config(path: str | os.PathLike) -> Installation:
    """Read an installation file; ConfigError (one line) for a missing or nonsensical parameter."""
    params = wind_node_parameters(read_parameter_file(path), path)
    check_known_keys(params, path)
    for key in REQUIRED:
        if key not in params:
            raise ConfigError(f"{path}: missing parameter wind_node.{key}")
    model = params.get("flow_angle_model")
    needs = {"k_factor": "k_factor", "aventech": "aventech_coefficients", "radome": "radome_alpha"}
    if model in needs and needs[model] not in params:
        raise ConfigError(f"{path}: flow_angle_model {model} needs parameter wind_node.{needs[model]}")
    try:
        return Installation.from_dict(params)
    except (ValueError, TypeError, OverflowError) as exc:
        raise ConfigError(f"{path}: {exc}"[:300]) from None


def load_sigmas(path: str | os.PathLike) -> InputSigmas:
    """The input uncertainties of the installation file (``wind_node.uncertainty``; Table 3 defaults)."""
    params = wind_node_parameters(read_parameter_file(path), path)
    block = params.get("uncertainty")
    if block is not None and not isinstance(block, dict):
        raise ConfigError(
            f"{path}: wind_node.uncertainty must be a mapping of input sigmas "
            f"(e.g. uncertainty: {{q_c: 1.0}}), got {block!r}"[:200]
        )
    try:
        return sigmas_from_params(params)
    except (ValueError, TypeError, OverflowError) as exc:
        raise ConfigError(f"{path}: {exc}"[:300]) from None


def node_parameters(path: str | os.PathLike, node: str) -> dict:
    """``ros__parameters`` of another node in the same file ({} when the file has no such section)."""
    doc = read_parameter_file(path)
    section = doc.get(node) or {}
    return dict(section.get("ros__parameters") or {})


def save_config(
    inst: Installation,
    path: str | os.PathLike,
    template: str | os.PathLike | None = None,
    comment: str | None = None,
) -> None:
    """Write ``inst`` as a parameter file; other sections and keys of ``template`` are kept."""
    doc = copy.deepcopy(read_parameter_file(template)) if template else {}
    section = doc.setdefault("wind_node", {}).setdefault("ros__parameters", {})
    section.update(inst.to_dict())
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    head = "".join(f"# {line}\n" for line in comment.splitlines()) if comment else ""
    write_text_atomically(path, head + text)  # a full disk leaves no cut installation file
