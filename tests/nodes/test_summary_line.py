"""`windcomp run`'s periodic summary line never prints an old wind as the current one (an audit:
the last valid wind printed for 25 s after the INS died, every sample NaN meanwhile)."""

from __future__ import annotations

from types import SimpleNamespace

from wind_node.live.graph_assembly import SUMMARY_STALE_S, summary_line


def _wind(age_s: float) -> SimpleNamespace:
    last = {'u': 3.0, 'v': 4.0, 'w': 0.1, 'tas': 70.0, 'age_s': age_s}
    return SimpleNamespace(stats={'computed': 1000, 'nan': 10}, last=last, _summary_rate=100.0)


def test_a_recent_wind_is_printed_and_an_old_one_is_not():
    line = summary_line(10.0, _wind(0.2), {'ins': SimpleNamespace(mode='live')})
    assert '+3.00' in line and '5.0 m/s from 217 deg' in line  # from (u, v) = (3, 4): 216.9 deg
    line = summary_line(40.0, _wind(SUMMARY_STALE_S + 23.0), {'ins': SimpleNamespace(mode='live')})
    assert 'wind -- (no valid sample for 25 s)' in line and '+3.00' not in line
