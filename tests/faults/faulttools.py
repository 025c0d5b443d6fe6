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
