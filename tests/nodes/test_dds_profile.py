"""windcomp's Fast DDS profile: a graph's participant announces itself every 0.5 s (Fast DDS's
default is 3 s), so that a graph restarted beside a running windcomp subscriber is matched at
once, not at that subscriber's next 3-s announcement; a profile of the user's is left alone.

Observed on the wire: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST a participant sends its
DATA(p) to the metatraffic unicast port of every participant id of its domain on 127.0.0.1
(RTPS port mapping: 7400 + 250 * domain + 10 + 2 * id), so a socket on the port of an id that
no participant uses receives each announcement.
"""

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

from wind_node.live.graph import USER_PROFILE_VARS

ROOT = Path(__file__).resolve().parents[2]
# a node: rmw makes the context's DDS participant with its first node
CHILD = (
    "import time\n"
    "from rclpy.node import Node\n"
    "from wind_node.live.graph import Graph\n"
    "with Graph(domain_id={domain}) as g:\n"
    "    g.add(Node('announcer', context=g.context))\n"
    "    time.sleep(3.6)\n"
)
UNUSED_ID = 7  # the test's one participant takes id 0


def announcement_times(domain_id: int, **env_changes: str) -> list:
    """Seconds after the first announcement of a Graph's participant in a child process at
    which each later one arrives (its RTPS packets on an unused participant id's port)."""
    port = 7400 + 250 * domain_id + 10 + 2 * UNUSED_ID
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', port))
    sock.settimeout(0.2)
    env = {k: v for k, v in os.environ.items() if k not in USER_PROFILE_VARS}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONPATH=str(ROOT), **env_changes)
    child = subprocess.Popen(
        [sys.executable, '-c', CHILD.format(domain=domain_id)],
        env=env,
        cwd=str(ROOT),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    got = []
    try:
        end = time.monotonic() + 20.0
        while time.monotonic() < end and (child.poll() is None or not got):
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            if data[:4] == b'RTPS':
                got.append(time.monotonic())
    finally:
        sock.close()
        _, err = child.communicate(timeout=20)
    assert child.returncode == 0, err.decode()[-500:]
    assert b'ERROR' not in err, err.decode()[-500:]  # Fast DDS says so when a profile does not parse
    return [t - got[0] for t in got]


def later(times: list) -> list:
    """The announcements 1.2-3.2 s after the first: past Fast DDS's initial burst (5 more at
    0.1-s intervals) and before the child ends."""
    return [t for t in times if 1.2 <= t <= 3.2]


def test_graph_announces_every_half_second(domain_id):
    times = announcement_times(domain_id)
    # every 0.5 s: ~1.5, 2.0, 2.5, 3.0 s; with Fast DDS's 3 s, none (the next at ~3.5 s)
    assert len(later(times)) >= 3, times


def test_a_users_profile_is_left_alone(tmp_path, domain_id):
    # the user's own profile (here an empty one: Fast DDS's defaults) is what the graph uses
    own = tmp_path / 'mine.xml'
    own.write_text(
        '<?xml version="1.0" encoding="UTF-8" ?>\n'
        '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>'
        '<participant profile_name="mine" is_default_profile="true"><rtps/></participant>'
        '</profiles></dds>\n'
    )
    times = announcement_times(domain_id, FASTRTPS_DEFAULT_PROFILES_FILE=str(own))
    assert later(times) == [], times
