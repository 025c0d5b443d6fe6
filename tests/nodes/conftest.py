"""Node-graph tests: helpers importable, ROS discovery on this machine, one domain id per test."""

import itertools
import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
sys.path.insert(0, str(Path(__file__).resolve().parent))

# This task's range is 10-49; tests run one after another, each with its own context.
_IDS = itertools.cycle(range(10, 50))


@pytest.fixture
def domain_id():
    return next(_IDS)
