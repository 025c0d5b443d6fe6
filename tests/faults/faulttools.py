"""Helpers of the fault tests (a module name of its own: test directories share one sys.path)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def windcomp(*args, timeout=180, **kw):
    """``python3 -m wind_node ARGS`` with this worktree first on the path."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.run(
        [sys.executable, '-m', 'wind_node', *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        **kw,
    )


def one_line(proc, *needles):
    """A refusal as the project makes it: exit 2, one stderr line holding ``needles``, no
    traceback or numpy warning; returns the line."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-1500:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert 'Traceback' not in proc.stderr and 'RuntimeWarning' not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]
