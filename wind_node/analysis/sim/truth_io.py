"""Saving and loading a simulation's truth: ``truth.npz`` (columns) + ``truth.json`` (config,
installation, segments), so that a recording written from ``SimResult.streams`` can be compared
with what really happened."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from wind_node.analysis.sim.simulate import (
    TRUTH_COLUMNS,
    SimResult,
    TruthRecord,
    config_from_dict,
    config_to_dict,
)
from wind_node.physics.installation import Installation

FORMAT = "windcomp-sim-truth"
VERSION = 1


def _json_safe(x: object) -> object:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def save_truth(result: SimResult, path: str | os.PathLike) -> tuple[Path, Path]:
    """Write DIR/truth.npz and DIR/truth.json (DIR created if needed); returns both paths."""
    d = Path(path)
    d.mkdir(parents=True, exist_ok=True)
    npz = d / "truth.npz"
    js = d / "truth.json"
    np.savez_compressed(npz, **result.truth)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "epoch": result.epoch,
        "columns": {k: TRUTH_COLUMNS.get(k, "") for k in result.truth},
        "segments": [list(s) for s in result.segments],
        "segment_labels": list(result.segment_labels),
        "segment_info": result.segment_info,
        "installation": result.installation.to_dict(),
        "config": config_to_dict(result.config),
    }
    js.write_text(json.dumps(_json_safe(meta), indent=1))
    return npz, js


def load_truth(path: str | os.PathLike) -> TruthRecord:
    """Read a truth written by save_truth (DIR, or the path of truth.json/truth.npz inside it).
    Raises ValueError with a one-line reason when the files are missing or not a truth."""
    p = Path(path)
    d = p.parent if p.suffix in (".json", ".npz") else p
    js, npz = d / "truth.json", d / "truth.npz"
    if not js.is_file() or not npz.is_file():
        raise ValueError(f"no simulation truth in {d} (needs truth.json and truth.npz)")
    try:
        meta = json.loads(js.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{js}: not valid JSON ({e.msg})") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{js}: not a windcomp simulation truth")
    with np.load(npz) as z:
        truth = {k: z[k] for k in z.files}
    return TruthRecord(
        truth=truth,
        segments=[(s[0], float(s[1]), float(s[2])) for s in meta["segments"]],
        segment_labels=list(meta["segment_labels"]),
        segment_info=meta.get("segment_info", []),
        installation=Installation.from_dict(meta["installation"]),
        config=config_from_dict(meta["config"]),
        epoch=float(meta["epoch"]),
    )


def save_streams(streams: dict[str, dict[str, np.ndarray]], path: str | os.PathLike) -> Path:
    """Write the reading streams to one .npz (keys 'stream/column'); a plain-numpy companion to
    the rosbag2 recording, for tools and tests that do not need ROS types."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    flat = {f"{s}/{c}": v for s, cols in streams.items() for c, v in cols.items()}
    np.savez_compressed(p, **flat)
    return p


def load_streams(path: str | os.PathLike) -> dict[str, dict[str, np.ndarray]]:
    """Inverse of save_streams."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"no streams file {p}")
    out: dict = {}
    with np.load(p) as z:
        for k in z.files:
            s, _, c = k.partition("/")
            if not c:
                raise ValueError(f"{p}: key {k!r} is not 'stream/column'")
            out.setdefault(s, {})[c] = z[k]
    return out
