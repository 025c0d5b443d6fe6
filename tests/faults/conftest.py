"""Fault-injection tests (issue 18): full disk, damaged bags, bad values, bad files."""

import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
_IDS = itertools.cycle(range(60, 80))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # faulttools


@pytest.fixture
def domain_id():
    return next(_IDS)


@pytest.fixture
def small_disk(tmp_path):
    """A 512-KiB tmpfs (a disk that fills): needs root; skipped where mount is not allowed."""
    mnt = tmp_path / 'disk'
    mnt.mkdir()
    got = subprocess.run(
        ['mount', '-t', 'tmpfs', '-o', 'size=512k', 'tmpfs', str(mnt)], capture_output=True, text=True
    )
    if got.returncode:
        pytest.skip(f'cannot mount a tmpfs: {got.stderr.strip()}')
    yield mnt
    subprocess.run(['umount', '-l', str(mnt)], capture_output=True)


@pytest.fixture(scope='session')
def small_flight(tmp_path_factory):
    """A 15-s simulated level flight: (simulation result, recording path, installation file)."""
    from wind_node.analysis.sim import get_scenario, simulate
    from wind_node.analysis.sim.recording import write_simulation

    d = tmp_path_factory.mktemp('flight')
    res = simulate(get_scenario('level', seed=3, duration_scale=0.05))
    write_simulation(res, str(d / 'flight'))
    return res, d / 'flight' / 'recording', d / 'flight' / 'installation.yaml'
