"""`windcomp display` options, the parameters file, ROS parameter overrides, and the
standalone command run for real (SIGINT ends it with exit code 0)."""

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import urllib.request

import pytest
from display_helpers import REPO, Graph, wait_until

from wind_node.commands.display import add_arguments
from wind_node.commands.display import main as main_display
from wind_node.live.display import display_params_from_args, params_from_config, start_display


def _parser():
    ap = argparse.ArgumentParser(prog='windcomp')
    p = ap.add_subparsers(dest='cmd').add_parser('display')
    add_arguments(p)
    p.set_defaults(func=main_display)
    return ap


def _free_tcp_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_options_overlay_the_config(tmp_path):
    cfg = tmp_path / 'params.yaml'
    cfg.write_text(
        'wind_node:\n  ros__parameters:\n    pressure_delay_s: 0.05\n'
        'display:\n  ros__parameters:\n    web_port: 8181\n    iwg1_port: 31001\n'
        '    trace_window_s: 600.0\n'
    )
    args = _parser().parse_args(
        ['display', '--config', str(cfg), '--web-port', '0', '--iwg1-host', '127.0.0.2', '--no-foxglove']
    )
    assert args.func is main_display
    p = display_params_from_args(args)
    assert p == {
        'web_port': 0,
        'iwg1_port': 31001,
        'trace_window_s': 600.0,
        'iwg1_host': '127.0.0.2',
        'foxglove_enable': False,
    }
    assert params_from_config(cfg, 'other_node') == {}


def test_bad_input_is_one_line_and_nonzero(tmp_path, capsys):
    cfg = tmp_path / 'params.yaml'
    cfg.write_text('display:\n  ros__parameters:\n    web_prot: 1\n')
    args = _parser().parse_args(['display', '--config', str(cfg)])
    assert main_display(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and 'unknown display parameter' in err
    args = _parser().parse_args(['display', '--config', str(tmp_path / 'missing.yaml')])
    assert main_display(args) == 2
    assert 'cannot read config' in capsys.readouterr().err
    args = _parser().parse_args(['display', '--web-port', '99999'])
    assert main_display(args) == 2
    assert 'web_port' in capsys.readouterr().err


def test_port_in_use_is_a_clear_error():
    graph = Graph(domain_id=56)
    busy = socket.socket()
    try:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(ValueError, match='cannot open a server socket'):
            start_display(graph.ctx, {'web_port': port, 'iwg1_enable': False, 'foxglove_enable': False})
        with pytest.raises(ValueError, match='foxglove: cannot start the server'):
            start_display(graph.ctx, {'web_enable': False, 'iwg1_enable': False, 'foxglove_port': port})
        # Nothing is left behind: the same node name starts fine afterwards.
        h = start_display(graph.ctx, {'web_port': 0, 'iwg1_enable': False, 'foxglove_enable': False})
        assert graph.ctx.ok() and h.web_port
        h.stop()
    finally:
        busy.close()
        graph.close()


def test_ros_params_file_overrides(tmp_path):
    import rclpy

    port = _free_tcp_port()
    cfg = tmp_path / 'params.yaml'
    cfg.write_text(
        f'display:\n  ros__parameters:\n    web_port: {port}\n'
        '    iwg1_enable: false\n    foxglove_enable: false\n'
        '    push_rate_hz: 4\n'
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=57, args=['--ros-args', '--params-file', str(cfg)])
    handle = None
    try:
        handle = start_display(ctx, {'web_port': 0, 'iwg1_enable': True})
        assert handle.web_port == port
        assert handle.iwg1_sender is None and handle.foxglove_port is None
        assert handle.node.params.push_rate_hz == 4.0  # int in YAML is fine
        assert handle.node.get_parameter('web_port').value == port
    finally:
        if handle is not None:
            handle.stop()
        rclpy.shutdown(context=ctx)


def test_standalone_command_serves_and_stops_on_sigint():
    port = _free_tcp_port()
    env = dict(
        os.environ,
        ROS_DOMAIN_ID='58',
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''),
    )
    code = (
        'import argparse, sys\n'
        'from wind_node.commands.display import add_arguments, main\n'
        'ap = argparse.ArgumentParser(prog="windcomp")\n'
        'p = ap.add_subparsers().add_parser("display")\n'
        'add_arguments(p)\n'
        'p.set_defaults(func=main)\n'
        'a = ap.parse_args(sys.argv[1:])\n'
        'sys.exit(a.func(a))\n'
    )
    proc = subprocess.Popen(
        [sys.executable, '-c', code, 'display', '--web-port', str(port), '--no-iwg1', '--no-foxglove'],
        env=env,
        cwd=str(REPO),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:

        def latest():
            try:
                with urllib.request.urlopen(f'http://127.0.0.1:{port}/api/latest', timeout=1) as r:
                    return json.loads(r.read())
            except OSError:
                return None

        snap = wait_until(latest, 30, step=0.2, what='standalone display')
        assert snap['groups'] == {}  # nothing published yet
        assert {r['name'] for r in snap['streams']} >= {'/wind', '/air_data/flow'}
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert f'web http://127.0.0.1:{port}/' in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_help():
    with pytest.raises(SystemExit) as e:
        _parser().parse_args(['display', '--help'])
    assert e.value.code == 0
