"""The live graph's heap is frozen while it runs (``wind_node.live.graph.freeze_heap``).

Why: after start-up a full collection of Python's cyclic garbage collector looked at every tracked
object (numpy, rclpy, numba's registries, the display's servers) and held the GIL for 40-70 ms,
every ~20 s at 100 Hz: the scans under way were that late (the live bench's maximum latency
47-72 ms in 5 of 9 rounds without, 2.4-4.9 ms in 9 of 9 with). What is checked here is the cause,
not a timing: what a full collection has to look at (``gc.get_objects()``: the tracked objects
outside the frozen generation), against the objects alive, before and after; that garbage and
reference counting still work; that a graph is frozen from its start to its close (``windcomp
run``, ``record``, ``play``), a display started after it too, and ``windcomp display`` while it
serves.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import weakref

import pytest

from wind_node.analysis.sim import get_scenario, simulate
from wind_node.analysis.sim.recording import write_simulation
from wind_node.live.graph import freeze_heap, thaw_heap

# the end of each command's script: the command run, then what the collector holds after it
TAIL = r"""
p = argparse.ArgumentParser()
add_arguments(p)
code = main(p.parse_args())
seen['frozen_after'] = gc.get_freeze_count()
print('SEEN ' + json.dumps(seen))
sys.exit(code)
"""


def run_seen(script: str, args: list, **env: str) -> dict:
    """A command's ``script`` + ``TAIL`` in a child process with ``args``: what it saw."""
    proc = subprocess.run(
        [sys.executable, '-c', script + TAIL, *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', **env),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(next(line for line in proc.stdout.splitlines() if line.startswith('SEEN '))[5:])


class Thing:
    """A tracked object a weak reference can follow."""

    def __init__(self) -> None:
        self.other: Thing | None = None


def old_garbage_cycle() -> weakref.ref:
    """A weak reference to a reference cycle that became garbage in the oldest generation (only
    a full collection finds it). With the collector disabled."""
    holder = [Thing()]
    holder[0].other = Thing()
    holder[0].other.other = holder[0]  # a cycle: only the collector frees it
    dead = weakref.ref(holder[0])
    gc.collect(1)  # alive: moved on to generation 1, then 2
    gc.collect(1)
    holder.clear()  # now garbage
    return dead


def test_freeze_collects_first_then_keeps_the_living_out_of_full_collections():
    gc.disable()  # no automatic collection in between
    try:
        dead = old_garbage_cycle()
        before = len(gc.get_objects())
        alive = Thing()
        plain = Thing()  # no cycle: freed by its reference count, frozen or not
        freed = weakref.ref(plain)
        freeze_heap(full=True)
        assert dead() is None, 'the old cycle made before the freeze was not collected'
        looked_at = len(gc.get_objects())
        assert gc.get_freeze_count() > 0.9 * before
        assert looked_at < 0.05 * before, (looked_at, before)  # a full collection's work now
        assert not any(o is alive for o in gc.get_objects())
        del plain
        assert freed() is None
    finally:
        thaw_heap()
        gc.enable()
    assert gc.get_freeze_count() == 0
    assert any(o is alive for o in gc.get_objects())


def test_young_freeze_leaves_old_garbage_frozen_until_thawed():
    """``full=False`` (beside a running graph): only the young generations are collected
    first, so a cycle that became garbage in the oldest generation stays frozen, and thawing
    hands it back to the collector (the documented cost of not pausing the graph)."""
    gc.disable()  # no automatic collection in between
    try:
        dead = old_garbage_cycle()
        freeze_heap(full=False)
        gc.collect()
        assert dead() is not None, 'a frozen cycle was collected'
        thaw_heap()
        gc.collect()
        assert dead() is None, 'the thawed cycle was not collected'
    finally:
        thaw_heap()
        gc.enable()


RUN = r"""
import argparse, gc, json, sys
from wind_node.commands.run import add_arguments, main
from wind_node.live import graph

seen = {}
start = graph.Graph.start


def start_and_look(self):
    # what a full collection would look at once the graph has started
    out = start(self)
    seen.setdefault('frozen_at_start', gc.get_freeze_count())
    seen.setdefault('tracked_at_start', len(gc.get_objects()))
    return out


close = graph.Graph.close


def look_and_close(self):
    # and when it closes, the display (started after the graph in run and simulate) included
    seen.setdefault('frozen_at_close', gc.get_freeze_count())
    seen.setdefault('tracked_at_close', len(gc.get_objects()))
    return close(self)


graph.Graph.start = start_and_look
graph.Graph.close = look_and_close
"""


@pytest.mark.parametrize('mode', ['replay', 'simulate', 'simulate with display'])
def test_windcomp_run_freezes_before_the_first_scan_and_thaws_at_the_end(tmp_path, domain_id, mode):
    """A replay (the player's graph) and the built-in flight through the serial drivers (the
    live graph's path; ``run_live`` makes the same call before its drivers read)."""
    res = simulate(get_scenario('level', seed=4, duration_scale=0.02))
    write_simulation(res, str(tmp_path / 'flight'))
    how = (
        ['--replay', str(tmp_path / 'flight' / 'recording'), '--rate', '0']
        if mode == 'replay'
        else ['--simulate', '--duration', '3']
    )
    how += (
        ['--web-port', '0', '--foxglove-port', '0', '--no-iwg1']
        if mode.endswith('display')
        else ['--no-display']
    )
    seen = run_seen(
        RUN,
        [
            '--config',
            str(tmp_path / 'flight' / 'installation.yaml'),
            *how,
            '--domain-id',
            str(domain_id),
            '--quiet',
        ],
    )
    # nearly everything alive at the start is out of the collector's reach while the graph runs
    assert seen['frozen_at_start'] > 100_000, seen
    assert seen['tracked_at_start'] < 0.02 * seen['frozen_at_start'], seen
    # and still at the end: a display started after the graph was frozen too
    assert seen['tracked_at_close'] < 0.05 * seen['frozen_at_close'], seen
    assert seen['frozen_after'] == 0, seen


def test_a_graph_is_frozen_from_its_start_to_its_close(domain_id):
    """``Graph.start`` / ``close``: what ``windcomp record`` and ``play`` run on."""
    from wind_node.live.graph import Graph

    with Graph(domain_id) as g:
        assert gc.get_freeze_count() == 0
        g.start()
        assert gc.get_freeze_count() > 10 * len(gc.get_objects())
    assert gc.get_freeze_count() == 0


DISPLAY = r"""
import argparse, gc, json, os, signal, sys, threading, time
from wind_node.commands.display import add_arguments, main

seen = {}


def stop_when_frozen():
    end = time.monotonic() + 30
    while time.monotonic() < end and not gc.get_freeze_count():
        time.sleep(0.05)
    seen['frozen_while_up'] = gc.get_freeze_count()
    seen['tracked_while_up'] = len(gc.get_objects())
    os.kill(os.getpid(), signal.SIGINT)


threading.Thread(target=stop_when_frozen, daemon=True).start()
"""


def test_windcomp_display_is_frozen_while_it_serves(domain_id):
    seen = run_seen(DISPLAY, ['--web-port', '0', '--no-foxglove', '--no-iwg1'], ROS_DOMAIN_ID=str(domain_id))
    assert seen['frozen_while_up'] > 10_000, seen
    assert seen['tracked_while_up'] < 0.02 * seen['frozen_while_up'], seen
    assert seen['frozen_after'] == 0, seen
