"""`calibrate --intervals FILE`: what cannot be a manoeuvre is refused in one line naming the
file (audit of 2026-12-21: the same interval twice doubled every fit's points, a 1-ms one
failed inside the fit, `t_start: true` was taken for 1 s)."""

from __future__ import annotations

import json

import pytest

from wind_node.analysis.calibration.common import CalibrationError
from wind_node.analysis.calibration.manoeuvres import load_intervals

T0 = 1780308516.0


def _file(tmp_path, intervals):
    p = tmp_path / 'iv.json'
    p.write_text(json.dumps(intervals))
    return str(p)


def _iv(label='pitch_oscillation', a=T0, b=T0 + 19.0):
    return {'label': label, 't_start': a, 't_end': b}


@pytest.mark.parametrize(
    ('intervals', 'needle'),
    [
        ([_iv(), _iv()], 'overlap'),
        ([_iv(), _iv(a=T0 + 10.0, b=T0 + 30.0)], 'overlap'),
        ([_iv(b=T0 + 0.001)], 's long'),
        ([_iv(b=1e300)], 's long'),
        ([_iv(a=True, b=T0)], 'numbers'),
    ],
)
def test_impossible_intervals_are_refused_naming_the_file(tmp_path, intervals, needle):
    path = _file(tmp_path, intervals)
    with pytest.raises(CalibrationError, match=needle) as err:
        load_intervals(path)
    assert path in str(err.value) and '\n' not in str(err.value)


def test_manoeuvres_of_different_kinds_may_share_time_and_order_is_kept_by_time(tmp_path):
    # a sideslip step flown inside a straight leg: both are real
    got = load_intervals(
        _file(
            tmp_path, [_iv(a=T0 + 40.0, b=T0 + 60.0), _iv('straight_level', T0, T0 + 100.0), _iv(b=T0 + 20.0)]
        )
    )
    assert [(iv.label, iv.t_start) for iv in got] == [
        ('straight_level', T0),
        ('pitch_oscillation', T0),
        ('pitch_oscillation', T0 + 40.0),
    ]
