"""Display tests: make the helpers importable and keep ROS discovery on this machine."""

import os
import sys
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
sys.path.insert(0, str(Path(__file__).resolve().parent))
