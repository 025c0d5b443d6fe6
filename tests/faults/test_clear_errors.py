"""Bad input gives exit status 2 and one line on stderr naming the file and the problem, never a
traceback (issue 18): broken bags for play/run --replay/info/recover, impossible numbers on the
command line, a failed process, numpy's warnings."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from faulttools import one_line as _one_line
from faulttools import windcomp

from wind_node.io.bag import BagWriter


@pytest.fixture(scope='module')
def broken(tmp_path_factory, small_flight):
    res, rec, inst = small_flight
    d = tmp_path_factory.mktemp('broken')
    (d / 'emptydir').mkdir()
    (d / 'empty.mcap').write_bytes(b'')
    (d / 'random.mcap').write_bytes(np.random.default_rng(1).bytes(5000))
    data = next(rec.glob('*.mcap')).read_bytes()
    (d / 'cut.mcap').write_bytes(data[: len(data) // 3])
    (d / 'cutbag').mkdir()
    (d / 'cutbag' / 'cutbag_0.mcap').write_bytes(data[: len(data) // 3])
    return d


@pytest.mark.parametrize(
    'name, problem',
    [
        ('emptydir', 'not a rosbag2 bag'),
        ('empty.mcap', 'not an MCAP file'),
        ('random.mcap', 'not an MCAP file'),
        ('cut.mcap', 'truncated'),
        ('cutbag', 'truncated'),
    ],
)
@pytest.mark.parametrize('command', ['play', 'run --replay', 'info'])
def test_broken_bags(broken, small_flight, command, name, problem):
    path = broken / name
    args = command.split() + [path]
    if command.startswith('run'):
        args += ['--config', small_flight[2], '--no-display', '--quiet']
    if command == 'info' and problem == 'truncated':  # info describes it, and says so
        proc = windcomp(*args)
        assert proc.returncode == 0 and 'TRUNCATED: run windcomp recover' in proc.stdout
        return
    line = _one_line(windcomp(*args), str(path), problem)
    if problem == 'truncated':  # and what to do about it
        assert 'windcomp recover' in line


def test_recover_errors(broken, tmp_path):
    _one_line(windcomp('recover', tmp_path / 'missing'), 'missing', 'no such file')
    _one_line(windcomp('recover', broken / 'random.mcap'), 'random.mcap', 'nothing to recover')
    folder = tmp_path / 'folder'
    folder.mkdir()
    for name in ('a', 'b'):
        with BagWriter(tmp_path / name) as w:
            w.write_columns('/probe/static_pressure', {'stamp_ns': [1, 2], 'fluid_pressure': [1.0, 2.0]})
        shutil.copy(tmp_path / name / f'{name}_0.mcap', folder / f'{name}.mcap')
    _one_line(windcomp('recover', folder), str(folder), 'not one bag')


@pytest.mark.parametrize(
    'args, needle',
    [
        (['process', 'REC', '--config', 'CFG', '--out', 'OUT', '--window', 'inf'], '--window'),
        (['process', 'REC', '--config', 'CFG', '--out', 'OUT', '--window', '0'], '--window'),
        (['process', 'REC', '--config', 'CFG', '--out', 'OUT', '--window', 'nan'], '--window'),
        (['run', '--config', 'CFG', '--duration', '-1', '--no-display'], '--duration'),
        (['run', '--config', 'CFG', '--duration', 'nan', '--no-display'], '--duration'),
        (['run', '--config', 'CFG', '--rate', 'nan', '--no-display'], '--rate'),
        (['run', '--config', 'CFG', '--replay', 'REC', '--rate', '-2', '--no-display'], '--rate'),
        (['play', 'REC', '--rate', 'nan'], '--rate'),
        (['record', 'OUT', '--duration', 'nan'], '--duration'),
    ],
)
def test_impossible_numbers(small_flight, tmp_path, args, needle):
    res, rec, inst = small_flight
    subst = {'REC': rec, 'CFG': inst, 'OUT': tmp_path / 'out'}
    _one_line(windcomp(*[subst.get(a, a) for a in args]), needle)
    assert not (tmp_path / 'out').exists()


def test_failed_process_leaves_no_bag(small_flight, tmp_path):
    """A recording whose probe topics hold no message: the error, and no output left behind
    to block the rerun (which gives the same error, not 'exists already')."""
    res, rec, inst = small_flight
    empty = tmp_path / 'empty_probe'
    from wind_node.io.bag import read_bag

    data = read_bag(rec)
    with BagWriter(empty) as w:
        for topic, cols in data.items():
            if topic.startswith('/probe/'):
                w.add_topic(topic)
            else:
                w.write_columns(topic, cols)
    out = tmp_path / 'out'
    for _ in range(2):
        _one_line(windcomp('process', empty, '--config', inst, '--out', out, '--quiet'), 'no probe samples')
        assert not out.exists()


def test_garbage_values_give_no_numpy_warnings(small_flight, tmp_path):
    """NaN, inf and impossible values in every input: flagged and counted, exit 0, and not one
    RuntimeWarning on stderr."""
    res, rec, inst = small_flight
    from wind_node.io.bag import read_bag

    data = read_bag(rec)
    rng = np.random.default_rng(2)
    bad = tmp_path / 'bad'
    with BagWriter(bad) as w:
        for topic, cols in data.items():
            cols = dict(cols)
            for k, v in cols.items():
                if k not in ('stamp_ns', 'log_time_ns') and isinstance(v, np.ndarray) and v.dtype.kind == 'f':
                    v = v.copy()
                    hit = rng.random(v.shape) < 0.05
                    v[hit] = rng.choice([np.nan, np.inf, -np.inf, 1e30, -999.0], hit.sum())
                    cols[k] = v
            w.write_columns(topic, cols)
    proc = windcomp('process', bad, '--config', inst, '--out', tmp_path / 'out', '--quiet')
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'Warning' not in proc.stderr, proc.stderr[-2000:]
    # the NaN probe values are rejected values, not scans missing a port
    assert 'rejected p_si' in proc.stdout and 'probe scans missing' not in proc.stdout
