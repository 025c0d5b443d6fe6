"""The simulated flight of `windcomp run` is kept between runs (wind_node.live.flight_cache): the
kept flight is the simulator's own, value for value; a second start reads it without importing
the simulator; a damaged file is flown again. (One test: the child process that flies a miss
imports the simulator, ~1 s on a busy host.)"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from wind_node.live import flight_cache
from wind_node.physics.installation import Installation

ROOT = Path(__file__).resolve().parents[2]
ARGS = ('level', 3, 0.02, Installation().to_dict())  # a 10-s level leg


def _same(a, b):
    assert set(a.streams) == set(b.streams)
    for s in a.streams:
        assert set(a.streams[s]) == set(b.streams[s])
        for k in a.streams[s]:
            np.testing.assert_array_equal(a.streams[s][k], b.streams[s][k])
    assert set(a.truth) == set(b.truth)
    for k in a.truth:
        np.testing.assert_array_equal(a.truth[k], b.truth[k])


def test_cached_flight_is_the_simulators_and_needs_no_scipy(tmp_path, monkeypatch):
    monkeypatch.setenv('WINDCOMP_CACHE_DIR', str(tmp_path))
    from wind_node.analysis.sim import get_scenario, simulate

    res = simulate(get_scenario('level', seed=3, duration_scale=0.02, installation=Installation().to_dict()))
    truth = flight_cache.Flight(res.streams, res.truth)
    src = flight_cache.FlightSource(*ARGS).start()
    assert not src.cached and src.child is not None  # a miss: flown by a child process
    _same(src.flight(), truth)
    assert len(list(tmp_path.glob('flight-*.npz'))) == 1
    # the next start reads the file, and imports neither the simulator nor scipy for it
    code = (
        'import sys; from wind_node.live.flight_cache import FlightSource; '
        f'import wind_node.physics.installation as I; s = FlightSource({ARGS[0]!r}, '
        f'{ARGS[1]}, {ARGS[2]}, I.Installation().to_dict()).start(); '
        'f = s.flight(); print(s.cached, len(f.streams["probe"]["t"]), '
        '"wind_node.analysis.sim" in sys.modules, "scipy.signal" in sys.modules)'
    )
    out = subprocess.run(
        [sys.executable, '-c', code],
        capture_output=True,
        text=True,
        check=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert out.stdout.split() == ['True', str(len(res.streams['probe']['t'])), 'False', 'False']
    # another installation is another flight
    other = dict(ARGS[3], pressure_delay_s=0.05)
    assert flight_cache.flight_key(*ARGS[:3], other) != flight_cache.flight_key(*ARGS)
    # a damaged file: "cached", but unreadable: flown here and written anew
    src.path.write_bytes(b'not an npz')
    again = flight_cache.FlightSource(*ARGS).start()
    assert again.cached
    _same(again.flight(), truth)
    assert flight_cache.load(src.path) is not None
