"""Bad bag directories: metadata.yaml of wrong types, non-UTF-8 or a directory, a storage file
that is a directory, a damaged MCAP header length, a second recovery over an earlier backup.

Every command given such a bag prints one line on stderr naming the file and the problem and
exits 2 (or repairs what it can: ``recover``), never a traceback, never a success that changed
the result.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from bagtools import mcap_file
from mcap.reader import make_reader

from wind_node import cli
from wind_node.io.bag import BagReader, read_bag, recover

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    """A 15-s simulated level flight: (recording bag, installation file)."""
    from wind_node.analysis.sim import get_scenario, simulate
    from wind_node.analysis.sim.recording import write_simulation

    d = tmp_path_factory.mktemp('flight')
    write_simulation(simulate(get_scenario('level', seed=3, duration_scale=0.05)), str(d / 'flight'))
    return d / 'flight' / 'recording', d / 'flight' / 'installation.yaml'


def _copy(flight, tmp_path: Path, name: str = 'bag') -> Path:
    bag = tmp_path / name
    shutil.copytree(flight[0], bag)
    return bag


def _edit_metadata(bag: Path, key: str, value: object) -> None:
    path = bag / 'metadata.yaml'
    doc = yaml.safe_load(path.read_text())
    doc['rosbag2_bagfile_information'][key] = value
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def _windcomp(*args: object) -> subprocess.CompletedProcess:
    """``python3 -m wind_node ARGS`` of this worktree (the process's own stderr, logging too)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.run(
        [sys.executable, '-m', 'wind_node', *map(str, args)],
        capture_output=True,
        text=True,
        timeout=180,
        env=env,
    )


def _args(command: str, bag: Path, flight, tmp_path: Path) -> list[str]:
    if command == 'process':
        return ['process', str(bag), '--config', str(flight[1]), '--out', str(tmp_path / 'out'), '--quiet']
    if command == 'run --replay':
        return ['run', '--replay', str(bag), '--config', str(flight[1]), '--no-display', '--quiet']
    return [command, str(bag)]


def _cli(capsys, args: list[str]) -> tuple[int, str]:
    """(exit status, stderr) of the command run in this process (a traceback: the test fails)."""
    rc = cli.main(args)
    return rc, capsys.readouterr().err


def _one_line(rc: int, err: str, *needles: str) -> str:
    assert rc == 2, (rc, err[-1500:])
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert 'Traceback' not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


WRONG_TYPES = [
    ('relative_file_paths', 5, 'relative_file_paths must be a list'),
    ('relative_file_paths', [5], 'relative_file_paths[0] must be a file name'),
    ('relative_file_paths', [], 'relative_file_paths lists no file'),
    ('relative_file_paths', ['recording_0.mcap', 'recording_0.mcap'], 'lists recording_0.mcap twice'),
    ('custom_data', 5, 'custom_data must be a mapping'),
    ('custom_data', [1, 2], 'custom_data must be a mapping, not list [1, 2]'),
    ('custom_data', {'log_time_clock': [1]}, 'custom_data.log_time_clock must be a string'),
    ('files', 5, 'files must be a list'),
    ('files', [5], 'files[0] must be a mapping'),
    ('topics_with_message_count', 5, 'topics_with_message_count must be a list'),
    ('message_count', 'many', 'message_count must be an integer >= 0'),
    ('duration', 5, 'duration must be a mapping'),
    (
        'starting_time',
        {'nanoseconds_since_epoch': 1.5},
        'starting_time.nanoseconds_since_epoch must be an integer',
    ),
]


@pytest.mark.parametrize('command', ['info', 'process'])
@pytest.mark.parametrize('key, value, problem', WRONG_TYPES, ids=[f'{k}={v!r}' for k, v, _ in WRONG_TYPES])
def test_metadata_of_wrong_types_is_one_line(flight, tmp_path, capsys, command, key, value, problem):
    bag = _copy(flight, tmp_path)
    _edit_metadata(bag, key, value)
    rc, err = _cli(capsys, _args(command, bag, flight, tmp_path))
    _one_line(rc, err, f'{bag / "metadata.yaml"}: not a rosbag2 metadata file', problem)
    assert not (tmp_path / 'out').exists()


def test_metadata_types_rosbag2_writes_are_read(flight, tmp_path):
    """What rosbag2 versions write stays readable: no custom_data (null), a version-8 topic
    with its QoS as YAML text, no files list; custom_data scalars as their text."""
    bag = _copy(flight, tmp_path)
    path = bag / 'metadata.yaml'
    doc = yaml.safe_load(path.read_text())
    info = doc['rosbag2_bagfile_information']
    info['version'] = 8
    del info['files']
    info['custom_data'] = None
    info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'] = '- history: 3\n'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    ref = read_bag(flight[0])
    back = read_bag(bag)
    assert {t: len(c['log_time_ns']) for t, c in back.items()} == {
        t: len(c['log_time_ns']) for t, c in ref.items()
    }
    _edit_metadata(bag, 'custom_data', {'log_time_is_stamp': True, 'count': 3})
    with BagReader(bag) as reader:
        assert reader.custom_data == {'log_time_is_stamp': 'true', 'count': '3'}


UNREADABLE = {
    'non-UTF-8': (
        b'rosbag2_bagfile_information:\n  version: \xc8\xff\n',
        'not UTF-8 text: byte 0xc8 at offset',
    ),
    # libyaml's loader recursed to a segmentation fault (exit -11) on this
    'nested 10^5 deep': (b'[' * 100_000 + b']' * 100_000, 'nested deeper than 32 levels at line 1'),
    'impossible date': (b'rosbag2_bagfile_information:\n  version: 2001-13-45\n', 'ValueError: month'),
    'empty': (b'', 'no rosbag2_bagfile_information mapping'),
}


@pytest.mark.parametrize('command', ['info', 'process'])
@pytest.mark.parametrize('kind', list(UNREADABLE))
def test_unreadable_metadata_is_one_line(flight, tmp_path, capsys, command, kind):
    bag = _copy(flight, tmp_path)
    text, problem = UNREADABLE[kind]
    (bag / 'metadata.yaml').write_bytes(text)
    if kind.startswith('nested'):  # a crash would end this process: in its own
        proc = _windcomp(*_args(command, bag, flight, tmp_path))
        rc, err = proc.returncode, proc.stderr
    else:
        rc, err = _cli(capsys, _args(command, bag, flight, tmp_path))
    _one_line(rc, err, f'{bag / "metadata.yaml"}: not a rosbag2 metadata file', problem)


def test_non_utf8_metadata_replay_and_recover(flight, tmp_path, capsys):
    """``run --replay`` names the file; ``recover`` rewrites the metadata from the MCAP file
    (keeping the unreadable one) instead of failing or calling the bag checked."""
    bag = _copy(flight, tmp_path)
    text = UNREADABLE['non-UTF-8'][0]
    (bag / 'metadata.yaml').write_bytes(text)
    proc = _windcomp(*_args('run --replay', bag, flight, tmp_path))
    _one_line(proc.returncode, proc.stderr, str(bag / 'metadata.yaml'), 'not UTF-8 text')
    rc = cli.main(['recover', str(bag)])
    out = capsys.readouterr()
    assert rc == 0 and not out.err, out
    assert 'metadata.yaml rewritten (not a rosbag2 metadata file (not UTF-8 text' in out.out
    assert f'original kept as {bag / "metadata.yaml.orig"}' in out.out
    assert (bag / 'metadata.yaml.orig').read_bytes() == text
    assert cli.main(['info', str(bag)]) == 0
    assert '/ins/imu' in capsys.readouterr().out
    assert 'metadata checked' in recover(bag).line()  # and now it is


def test_recover_rewrites_metadata_the_reader_refuses(flight, tmp_path, capsys):
    bag = _copy(flight, tmp_path)
    _edit_metadata(bag, 'custom_data', {'log_time_is_stamp': 'true', 'mine': [1]})
    before = (bag / 'metadata.yaml').read_bytes()
    assert cli.main(['recover', str(bag)]) == 0
    assert 'custom_data.mine must be a string' in capsys.readouterr().out
    assert (bag / 'metadata.yaml.orig').read_bytes() == before
    with BagReader(bag) as reader:
        assert reader.custom_data == {'log_time_is_stamp': 'true'}  # from the MCAP file
    bag2 = _copy(flight, tmp_path, 'bag2')
    _edit_metadata(bag2, 'relative_file_paths', ['other_0.mcap'])
    assert cli.main(['recover', str(bag2), '--no-backup']) == 0
    assert 'it listed other_0.mcap, not in the bag' in capsys.readouterr().out
    assert not list(bag2.glob('*.orig'))
    with BagReader(bag2) as reader:
        assert reader.custom_data == {'log_time_is_stamp': 'true'}  # the old file's, kept
    assert len(read_bag(bag2)['/ins/imu']['log_time_ns']) == len(
        read_bag(flight[0])['/ins/imu']['log_time_ns']
    )


@pytest.mark.parametrize('command', ['info', 'process', 'run --replay'])
def test_storage_file_that_is_a_directory(flight, tmp_path, capsys, command):
    bag = _copy(flight, tmp_path)
    storage = mcap_file(bag)
    storage.unlink()
    storage.mkdir()
    if command.startswith('run'):
        proc = _windcomp(*_args(command, bag, flight, tmp_path))
        rc, err = proc.returncode, proc.stderr
    else:
        rc, err = _cli(capsys, _args(command, bag, flight, tmp_path))
    _one_line(rc, err, f'{storage}: a directory, not an MCAP file')


def _metadata_dir_bag(flight, tmp_path: Path) -> Path:
    bag = _copy(flight, tmp_path)
    (bag / 'metadata.yaml').unlink()
    (bag / 'metadata.yaml').mkdir()
    return bag


def test_metadata_that_is_a_directory_info_and_recover(flight, tmp_path, capsys):
    bag = _metadata_dir_bag(flight, tmp_path)
    before = mcap_file(bag).read_bytes()
    rc, err = _cli(capsys, ['info', str(bag)])
    _one_line(rc, err, f'{bag / "metadata.yaml"}: cannot read the metadata file (Is a directory)')
    rc, err = _cli(capsys, ['recover', str(bag)])  # was: "already complete (metadata checked)"
    _one_line(rc, err, f'{bag / "metadata.yaml"}: a directory, not a metadata file')
    assert mcap_file(bag).read_bytes() == before and (bag / 'metadata.yaml').is_dir()


def test_metadata_that_is_a_directory_process(flight, tmp_path, capsys):
    bag = _metadata_dir_bag(flight, tmp_path)
    rc, err = _cli(capsys, _args('process', bag, flight, tmp_path))
    _one_line(rc, err, f'{bag / "metadata.yaml"}: cannot read the metadata file (Is a directory)')
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('where, flip', [('huge', (16, 0x40)), ('short', (9, 0x10)), ('zero', (9, 0x14))])
def test_damaged_header_length(flight, tmp_path, caplog, where, flip):
    """The Header's length field damaged, the rest whole: read around it (its two strings give
    the length) with one warning; ``process`` gives the undamaged recording's output and
    ``recover`` rewrites the file (it said "nothing to recover" after process said "truncated
    ... run windcomp recover")."""
    bag = _copy(flight, tmp_path)
    path = mcap_file(bag)
    data = bytearray(path.read_bytes())
    data[flip[0]] ^= flip[1]
    path.write_bytes(bytes(data))
    ref = read_bag(flight[0])
    with caplog.at_level(logging.WARNING, logger='wind_node.io.bag'):
        back = read_bag(bag)
    assert [r.getMessage() for r in caplog.records] == [
        f"{path}: damaged MCAP header (its length field): read from the header's strings; "
        f'windcomp recover rewrites the file'
    ]
    for topic, columns in ref.items():
        for name, column in columns.items():
            np.testing.assert_array_equal(back[topic][name], column, err_msg=f'{topic} {name}')

    proc = _windcomp('process', path, '--config', flight[1], '--out', tmp_path / 'out', '--quiet')
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines() == [caplog.records[0].getMessage()]
    good = _windcomp('process', flight[0], '--config', flight[1], '--out', tmp_path / 'ref_out', '--quiet')
    assert good.returncode == 0, good.stderr
    ref_out, out = read_bag(tmp_path / 'ref_out'), read_bag(tmp_path / 'out')
    for topic, columns in ref_out.items():
        for name, column in columns.items():
            np.testing.assert_array_equal(out[topic][name], column, err_msg=f'{topic} {name}')

    report = recover(bag)
    assert not report.already_complete and report.corrupt_chunks == 0
    assert 'damaged header length repaired' in report.line()
    assert (bag / (path.name + '.orig')).read_bytes() == data
    assert path.read_bytes()[9:17] == (20).to_bytes(8, 'little')  # profile 'ros2', library 'windcomp'
    with open(path, 'rb') as f:  # whole for the independent reader too
        assert sum(1 for _ in make_reader(f).iter_messages()) == sum(
            len(c['log_time_ns']) for c in ref.values()
        )
    assert recover(bag).already_complete


def test_recover_keeps_the_first_backup(flight, tmp_path, capsys):
    """A second recovery of the same bag keeps the first one's backup (``.orig``) and puts the
    new one beside it (``.orig.1``): nothing is lost."""
    bag = _copy(flight, tmp_path)
    path = mcap_file(bag)
    whole = path.read_bytes()
    first, second = whole[: len(whole) // 2], whole[:-100]
    path.write_bytes(first)
    assert cli.main(['recover', str(bag)]) == 0
    assert f'original kept as {path}.orig' in capsys.readouterr().out
    path.write_bytes(second)  # damaged again, e.g. a new recording copied over it
    assert cli.main(['recover', str(bag)]) == 0
    assert capsys.readouterr().out.strip().endswith(f'original kept as {path}.orig.1')
    assert Path(f'{path}.orig').read_bytes() == first
    assert Path(f'{path}.orig.1').read_bytes() == second


def test_an_mcap_file_that_metadata_does_not_list_is_named(flight, tmp_path, caplog):
    """A storage file beside metadata.yaml that it does not list (a second recording copied in,
    a split whose metadata was not rewritten) is not read, as rosbag2 reads only the listed
    files, but not in silence: one warning names the bag and the file."""
    bag = _copy(flight, tmp_path)
    (only,) = sorted(bag.glob('*.mcap'))
    whole = read_bag(bag)
    shutil.copy(only, bag / 'extra_flight.mcap')
    caplog.set_level(logging.WARNING, logger='wind_node.io.bag')
    got = read_bag(bag)
    lines = [r.getMessage() for r in caplog.records if 'metadata.yaml' in r.getMessage()]
    assert lines == [
        f'{bag}: extra_flight.mcap not listed in metadata.yaml: not read (rosbag2 reads only the listed files)'
    ]
    # what is read is the listed file, as before
    assert got.keys() == whole.keys()
    for topic in whole:
        np.testing.assert_array_equal(got[topic]['stamp_ns'], whole[topic]['stamp_ns'])
    # the command line says it on stderr too, and goes on
    r = _windcomp('info', bag)
    assert r.returncode == 0 and 'extra_flight.mcap not listed in metadata.yaml' in r.stderr, r.stderr
