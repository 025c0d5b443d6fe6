"""``windcomp diagnose``'s helper processes (reading the recording, drawing the plots): the
report, the fitted file and the PNG files are those the command writes without them, whether the
helpers do the work or die before they can (the command then does it itself)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import pytest
import test_diagnose_cli

from wind_node.commands import diagnose as cli

# the command tests' recording on disk (their fixture "recorded", here by this name)
cli_recording = test_diagnose_cli.recorded


def _run(d: Path, bag: Path, cfg: Path, tag: str) -> tuple[dict, str, dict[str, bytes]]:
    out = d / tag
    out.mkdir()
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    args = p.parse_args(
        [
            str(bag),
            "--config",
            str(cfg),
            "--report",
            str(out / "r.json"),
            "--write-config",
            str(out / "f.yaml"),
        ]
    )
    assert cli.main(args) == 0
    rep = json.loads((out / "r.json").read_text())
    rep.pop("elapsed_s")
    for e in rep["explanations"]:
        e["plot"] = os.path.basename(e["plot"])
    pngs = {f.name: f.read_bytes() for f in sorted(out.glob("*.png"))}
    return rep, (out / "f.yaml").read_text(), pngs


def _logged(func, log: Path, what: str):
    """func, writing 'what pid' to log on each call (the helpers are forked: the log shows
    which process did the work)."""

    def wrapped(*a, **k):
        with open(log, "a") as fh:
            fh.write(f"{what} {os.getpid()}\n")
        return func(*a, **k)

    return wrapped


def test_helpers_and_their_fallback_write_the_same_files(
    cli_recording: tuple, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import numpy as np

    _, bag, cfg, _ = cli_recording
    log = tmp_path / "who.log"
    monkeypatch.setattr(cli, "read_recording", _logged(cli.read_recording, log, "read"))
    monkeypatch.setattr(cli.R, "render_plots", _logged(cli.R.render_plots, log, "plot"))
    seen = []  # (streams, Diagnosis) of each run
    real = cli.diagnose

    def diagnosed(streams, inst, **kw):
        seen.append((streams, real(streams, inst, **kw) if not seen else None))
        if seen[-1][1] is None:  # the second run: the first one's diagnosis, the same steps
            d = seen[0][1]
            for step in ("prepared", "fitted"):
                kw["on_step"](step, d)
            seen[-1] = (streams, d)
        return seen[-1][1]

    monkeypatch.setattr(cli, "diagnose", diagnosed)
    # the helpers (other threads of the test process would keep them from being forked)
    monkeypatch.setattr(cli, "can_fork", lambda: True)
    with_helpers = _run(tmp_path, bag, cfg, "helpers")
    who = log.read_text().split()
    me = str(os.getpid())
    assert who[0::2] == ["read", "plot"] and me not in who[1::2], who
    # helpers that die at once: the command reads and draws in this process
    log.unlink()
    monkeypatch.setattr(cli, "_read_all", lambda paths: os._exit(3))
    monkeypatch.setattr(cli, "_plot_work", lambda conn: os._exit(3))
    fallback = _run(tmp_path, bag, cfg, "fallback")
    assert log.read_text().split() == ["read", me, "plot", me]
    # what the helper read is what this process reads
    (a, _), (b, _) = seen
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].keys() == b[k].keys()
        for c in a[k]:
            assert np.array_equal(a[k][c], b[k][c], equal_nan=True), (k, c)
    rep, fitted, pngs = with_helpers
    assert rep["explanations"] and rep["explanations"][0]["plot"].endswith("_1_static_pressure_sideslip.png")
    assert set(pngs) == {e["plot"] for e in rep["explanations"]}
    assert all(len(b) > 5000 for b in pngs.values())
    assert fallback == with_helpers


def test_a_bad_recording_read_by_the_helper_is_one_error(
    cli_recording: tuple, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    _, bag, cfg, _ = cli_recording
    monkeypatch.setattr(cli, "can_fork", lambda: True)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a recording at all")
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    args = p.parse_args([str(bad), "--config", str(cfg), "--report", str(tmp_path / "r.json")])
    with pytest.raises(ValueError, match="bad.mcap"):
        cli.main(args)
    assert not (tmp_path / "r.json").exists()
