"""One clock a bag (issue 18): `windcomp run --replay BAG --record OUT` logs every message on
the replay's clock (the recording's time), and the bag's metadata says which clock."""

from __future__ import annotations

import numpy as np
import yaml
from faulttools import windcomp

from wind_node.io.bag import BagReader, read_bag


def test_replay_record_is_on_the_replay_clock(small_flight, tmp_path, domain_id):
    res, rec, inst = small_flight
    out = tmp_path / 'out'
    proc = windcomp(
        'run',
        '--config',
        inst,
        '--replay',
        rec,
        '--rate',
        0,
        '--record',
        out,
        '--domain-id',
        domain_id,
        '--no-display',
        '--quiet',
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    with BagReader(rec) as r:
        first, last = r.time_range()
    back = read_bag(out)
    assert '/diagnostics' in back and len(back['/diagnostics']['log_time_ns']) > 0
    for topic, cols in back.items():  # every message inside the recording's own time span
        t = cols['log_time_ns']
        assert t.min() >= first - 10**9 and t.max() <= last + 10**9, topic
    with BagReader(out) as r:
        info = r.info()
    assert info['duration_s'] < (last - first) / 1e9 + 2.0  # not 13 years
    # the wall-clock stamps of /diagnostics are kept in the message itself
    wall = back['/diagnostics']['stamp_ns']
    assert np.all(np.abs(wall - back['/diagnostics']['log_time_ns']) > 10**9 * 3600)
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['custom_data']['log_time_clock'].startswith('replay')
    assert str(rec) in meta['custom_data']['log_time_clock']
    info_out = windcomp('info', out)
    assert 'replay' in info_out.stdout


def test_live_record_says_its_clock(tmp_path):
    """A bag written without a replay says its log times are the header stamps."""
    from wind_node.io.bag import BagWriter

    with BagWriter(tmp_path / 'b', custom_data={'log_time_clock': 'header stamps'}) as w:
        w.write_columns('/probe/static_pressure', {'stamp_ns': [1], 'fluid_pressure': [1.0]})
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    # and, written from columns at their stamps, that the log times are the stamps
    assert meta['rosbag2_bagfile_information']['custom_data'] == {
        'log_time_clock': 'header stamps',
        'log_time_is_stamp': 'true',
    }
    with BagWriter(tmp_path / 'c') as w:  # other log times: not said
        w.write_columns(
            '/probe/static_pressure', {'stamp_ns': [1], 'log_time_ns': [5], 'fluid_pressure': [1.0]}
        )
    meta = yaml.safe_load((tmp_path / 'c' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['custom_data'] is None
