"""Bad input to ``windcomp play``, ``record`` and ``display``: one line on stderr naming the file or
the option, exit status 2, within seconds: never two lines, a hang, a crawl, a busy loop or a
silent success (audit v6, v9, v12, v13, v14, v22, v26)."""

from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wind_node.cli import build_parser
from wind_node.io.bag import BagWriter
from wind_node.live.replay import Replay

ROOT = Path(__file__).resolve().parents[2]
N = 1500  # > the 1000 messages the player plays before it paces: a crawl shows
HANG_S = 20.0  # every refusal takes ~1 s; the defects hung or crawled for minutes
_IDS = itertools.cycle(range(90, 97))  # this file's domain ids (the other tests': 10-79)


@pytest.fixture
def domain_id() -> int:
    return next(_IDS)


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> Path:
    """1500 static pressures 1 ms apart (distinct stamps)."""
    path = tmp_path_factory.mktemp('bags') / 'small'
    t = 1_780_308_000 * 10**9 + np.arange(N, dtype=np.int64) * 1_000_000
    with BagWriter(path) as w:
        w.write_columns('/probe/static_pressure', {'stamp_ns': t, 'fluid_pressure': np.full(N, 80000.0)})
    return path


@pytest.fixture(scope='module')
def empty_bag(tmp_path_factory) -> Path:
    """A valid bag with one topic and no message."""
    path = tmp_path_factory.mktemp('bags') / 'empty'
    with BagWriter(path) as w:
        w.add_topic('/probe/static_pressure')
    return path


def windcomp(*args: object, domain_id: int) -> subprocess.CompletedProcess:
    """``python3 -m wind_node ARGS`` in its own process group; fails the test (and kills the group)
    when it runs longer than HANG_S."""
    env = dict(
        os.environ,
        PYTHONPATH=str(ROOT),
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        ROS_DOMAIN_ID=str(domain_id),
    )
    proc = subprocess.Popen(
        [sys.executable, '-m', 'wind_node', *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=HANG_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f'windcomp {" ".join(map(str, args))}: still running after {HANG_S} s')
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def one_line(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """The single stderr line of a refusal (exit status 2), holding every needle."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-1500:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def usage_error(capsys, argv: list[str], *needles: str) -> str:
    """The parser's one-line refusal of ``argv`` (exit status 2), holding every needle."""
    with pytest.raises(SystemExit) as exc:
        build_parser(argv[0]).parse_args(argv)
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------------------------- play


@pytest.mark.parametrize('window', ['nan', '0', '-1', 'inf'])
def test_play_pace_window_must_be_finite_and_positive(bag, capsys, window):
    """v9 (nan: two lines, a ValueError from int()), v12 (0, -1: one message a 0.5 s)."""
    usage_error(
        capsys,
        ['play', str(bag), '--rate', '0', '--pace-topic', '/wind', '--pace-window', window],
        '--pace-window',
    )


def test_play_negative_pace_window_ends_at_once(bag, domain_id):
    """v12: --pace-window -1 played on for minutes."""
    args = ['play', bag, '--rate', '0', '--pace-topic', '/probe/static_pressure', '--pace-window=-1']
    one_line(
        windcomp(*args, '--wait-subscribers', '0', '--domain-id', domain_id, domain_id=domain_id),
        '--pace-window',
    )


def test_play_nan_pace_window_is_one_line(bag, domain_id):
    """v9: '[ERROR] ... playback failed' and 'error: ValueError: ...'."""
    args = ['play', bag, '--rate', '0', '--pace-topic', '/probe/static_pressure', '--pace-window', 'nan']
    one_line(
        windcomp(*args, '--wait-subscribers', '0', '--domain-id', domain_id, domain_id=domain_id),
        '--pace-window',
    )


def test_play_pace_topic_nobody_publishes_is_refused(bag, domain_id):
    """v12: a pace topic neither in the bag nor of the wind node: crawled, no warning."""
    args = ['play', bag, '--rate', '0', '--pace-topic', '/no/such', '--wait-subscribers', '0']
    line = one_line(windcomp(*args, '--domain-id', domain_id, domain_id=domain_id), str(bag), '/no/such')
    assert '/probe/static_pressure' in line and '/wind' in line  # what it could pace on


def test_play_paced_on_a_silent_wind_topic_plays_on(bag, domain_id):
    """v12, _pace: /wind with no wind node running: one stamp a 0.5 s timeout (a crawl); now a
    whole window a timeout, and a warning."""
    args = ['play', bag, '--rate', '0', '--pace-topic', '/wind', '--wait-subscribers', '0']
    proc = windcomp(*args, '--domain-id', domain_id, domain_id=domain_id)
    assert proc.returncode == 0, proc.stderr[-1500:]
    assert f'played {N} messages' in proc.stdout
    assert 'pace topic /wind: nothing received' in proc.stderr


def test_play_empty_bag_loop_is_refused_and_plain_ends_at_once(empty_bag, domain_id):
    """v13: a bag of no message with --loop looped forever at 100 % CPU."""
    one_line(
        windcomp(
            'play',
            empty_bag,
            '--loop',
            '--wait-subscribers',
            '0',
            '--domain-id',
            domain_id,
            domain_id=domain_id,
        ),
        str(empty_bag),
        'no message to play',
    )
    proc = windcomp('play', empty_bag, '--domain-id', domain_id, domain_id=domain_id)
    assert proc.returncode == 0 and 'played 0 messages' in proc.stdout, proc.stderr


def test_replay_loop_of_nothing_stops_after_one_pass():
    """v13 below the command: Replay looped a pass of no item again and again (the guard only
    bounds the defect's spin)."""
    rp = Replay(lambda: [], lambda it: it, 0.0, loop=True, stopped=lambda: rp.passes_started > 100)
    assert list(rp) == [] and rp.passes_started == 1
    items = []
    rp = Replay(lambda: [1, 2], lambda it: it, 0.0, loop=True, stopped=lambda: len(items) >= 5)
    items.extend(rp)
    assert items == [1, 2, 1, 2, 1] and rp.passes_started == 3  # looping goes on


@pytest.mark.parametrize('wait', ['-5', 'nan'])
def test_play_wait_subscribers_must_be_finite_and_non_negative(bag, domain_id, wait):
    """v22: --wait-subscribers=-5 played and exited 0."""
    args = ['play', bag, '--rate', '0', f'--wait-subscribers={wait}', '--domain-id', domain_id]
    one_line(windcomp(*args, domain_id=domain_id), '--wait-subscribers')


# ----------------------------------------------------------------------------------- record


def test_record_invalid_topic_name_is_refused(tmp_path, capsys, domain_id):
    """v22: an invalid topic name recorded nothing and exited 0 (an empty bag)."""
    out = tmp_path / 'out'
    usage_error(capsys, ['record', str(out), '--topics', '/ok', 'not a topic!!'], '--topics', 'not a topic!!')
    args = ['record', out, '--duration', '2', '--topics', 'not a topic!!', '--domain-id', domain_id]
    one_line(windcomp(*args, domain_id=domain_id), '--topics', 'not a topic!!')
    assert not out.exists()
    # a relative name is what ROS resolves it to (discovery reports /wind, never wind)
    assert build_parser('record').parse_args(['record', str(out), '--topics', 'wind']).topics == ['/wind']


def test_record_duration_zero_is_refused_as_help_says(tmp_path, capsys, domain_id):
    """v14: --duration 0 was accepted and recorded forever; --help says S seconds, default until
    Ctrl-C (as run --duration: > 0)."""
    out = tmp_path / 'out'
    usage_error(capsys, ['record', str(out), '--duration', '0'], '--duration')
    one_line(
        windcomp('record', out, '--duration', '0', '--domain-id', domain_id, domain_id=domain_id),
        '--duration',
    )
    assert not out.exists()
    assert build_parser('record').parse_args(['record', str(out)]).duration is None


# ---------------------------------------------------------------------------------- display


def test_display_with_nothing_to_serve_is_refused(domain_id):
    """v14: --no-web --no-iwg1 --no-foxglove served nothing until killed."""
    proc = windcomp('display', '--no-web', '--no-iwg1', '--no-foxglove', domain_id=domain_id)
    one_line(proc, 'nothing to serve', '--no-web')


def test_display_server_that_cannot_start_names_host_port(domain_id):
    """v26: exit status 1 and the OS error alone ('Name or service not known')."""
    busy = socket.socket()
    try:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        one_line(
            windcomp('display', '--web-port', port, '--no-iwg1', '--no-foxglove', domain_id=domain_id),
            f'web display 127.0.0.1:{port}',
            'Address already in use',
        )
    finally:
        busy.close()
    one_line(
        windcomp(
            'display',
            '--web-host',
            '999.1.1.1',
            '--web-port',
            '0',
            '--no-iwg1',
            '--no-foxglove',
            domain_id=domain_id,
        ),
        'web display 999.1.1.1:0',
        '[Errno',
    )
    # both web and IWG1 on: the one that failed
    one_line(
        windcomp(
            'display', '--web-port', '0', '--iwg1-host', '999.1.1.1', '--no-foxglove', domain_id=domain_id
        ),
        'IWG1 destination 999.1.1.1:',
        '[Errno',
    )


@pytest.mark.parametrize(
    'content, problem',
    [
        (b'\xfe\xff\x00garbage\x80', 'not UTF-8'),  # a codec message without the file
        (b'wind_node: [unclosed\n', 'not valid YAML at line'),  # PyYAML's 8 lines
    ],
)
def test_display_bad_config_is_one_line_naming_the_file(tmp_path, capsys, content, problem):
    """v6 (no ROS: the config is read before rclpy)."""
    from wind_node.commands.display import main

    cfg = tmp_path / 'cfg.yaml'
    cfg.write_bytes(content)
    args = build_parser('display').parse_args(['display', '--config', str(cfg), '--no-iwg1', '--no-foxglove'])
    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(cfg) in lines[0] and problem in lines[0], lines
