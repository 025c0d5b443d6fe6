"""SIGINT/SIGTERM during ``process``, ``calibrate`` and ``diagnose``: the command ends within a
few seconds, leaves no forked helper behind, and ``process`` never leaves an output bag that
looks complete but holds only part of the flight (it is removed, or at worst truncated)."""

import os
import signal
import subprocess
import sys
import time

import pytest

from wind_node.analysis.sim import get_scenario, simulate
from wind_node.analysis.sim.recording import write_simulation

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    # 12 min at full rates: process takes ~1-3 s, calibrate and diagnose several
    d = tmp_path_factory.mktemp("signals")
    write_simulation(simulate(get_scenario("calibration", seed=1, duration_scale=0.3)), str(d / "f"))
    return str(d / "f" / "recording"), str(d / "f" / "installation.yaml")


def _windcomp(args):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(
        [sys.executable, "-m", "wind_node", *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _with_path(tag):
    """Live processes whose command line names ``tag`` (forked helpers keep the parent's);
    a zombie's cmdline is empty."""
    pids = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if tag.encode() in f.read():
                    pids.append(int(pid))
        except OSError:
            pass
    return pids


def _children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def _signal_and_check(proc, sig, tag):
    """Send ``sig``; the command must end within 5 s and nothing naming ``tag`` outlive it by
    more than ~2 s. Returns the exit status."""
    proc.send_signal(sig)
    try:
        rc = proc.wait(5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"{sig.name}: still running 5 s after the signal")
    deadline = time.monotonic() + 2.5
    while (left := _with_path(tag)) and time.monotonic() < deadline:
        time.sleep(0.1)
    for pid in left:  # not to leave them to the rest of the suite
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    assert not left, f"{sig.name}: helper process(es) {left} survived the command"
    assert rc in (0, 2, 130, 143, -sig), rc
    return rc


def _info(path):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run(
        [sys.executable, "-m", "wind_node", "info", path], env=env, capture_output=True, text=True
    ).stdout


@pytest.mark.parametrize(
    "sig,delays",
    [(signal.SIGINT, (0.1, 0.3, 0.5, 0.8)), (signal.SIGTERM, (0.1, 0.3, 0.5, 0.8))],
    ids=["SIGINT", "SIGTERM"],
)
def test_process_signal_leaves_no_partial_bag_that_looks_complete(flight, tmp_path, sig, delays):
    rec, cfg = flight
    for i, delay in enumerate(delays):  # several delays: the race is in the last windows too
        out = str(tmp_path / f"out{i}")
        proc = _windcomp(["process", rec, "--config", cfg, "--out", out, "--quiet"])
        t0 = time.monotonic()
        while not _children(proc.pid) and proc.poll() is None and time.monotonic() - t0 < 20:
            time.sleep(0.02)  # the writer child forked: the bag is being written
        time.sleep(delay)
        done_before = proc.poll() is not None
        rc = _signal_and_check(proc, sig, out)
        if done_before or rc == 0:
            continue  # it finished first: a whole output is right
        if os.path.exists(out):
            assert "TRUNCATED" in _info(out), f"delay {delay}: a partial output that looks complete"
        assert rc in (130, 143, 2), f"delay {delay}: exit status {rc}"


@pytest.mark.parametrize(
    "command,sig",
    [("calibrate", signal.SIGINT), ("diagnose", signal.SIGTERM)],
)
def test_signal_leaves_no_helper_behind(flight, tmp_path, command, sig):
    rec, cfg = flight
    if command == "calibrate":
        args = ["--out", str(tmp_path / "c.yaml"), "--no-report"]
    else:
        args = ["--report", str(tmp_path / "d.json"), "--no-plots"]
    proc = _windcomp([command, rec, "--config", cfg, *args, "--quiet"])
    t0 = time.monotonic()
    while not _children(proc.pid) and proc.poll() is None and time.monotonic() - t0 < 30:
        time.sleep(0.05)
    assert proc.poll() is None, f"{command} ended before it forked a helper"
    time.sleep(0.5)  # the helper at work (reading the recording)
    _signal_and_check(proc, sig, str(tmp_path))
