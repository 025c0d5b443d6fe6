"""A bad node parameter of `windcomp run` (graph file or installation file) is refused before
the graph starts: exit 2, one stderr line naming the file, the node and the parameter, no
traceback, no bag left behind; `windcomp record --exclude` is checked and resolved as --topics."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import wind_node
from wind_node.live.graph_assembly import DEFAULT_CONFIG

# the tree under test (PYTHONPATH's), for the child processes
ROOT = Path(wind_node.__file__).resolve().parents[1]


def _env() -> dict:
    return dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''),
    )


def _windcomp(*args, timeout: float = 90.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'wind_node', *map(str, args)],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _installation(tmp_path: Path, **wind) -> Path:
    """The default installation's wind_node section alone (its driver sections would override
    the graph file's), with ``wind`` set in it."""
    doc = yaml.safe_load(DEFAULT_CONFIG.read_text())
    rp = dict(doc['wind_node']['ros__parameters'])
    rp.update(wind)
    path = tmp_path / 'installation.yaml'
    # YAML 1.1 writes NaN and infinities as .nan / .inf, as a user would
    path.write_text(yaml.safe_dump({'wind_node': {'ros__parameters': rp}}))
    return path


def _graph(tmp_path: Path, doc: dict) -> Path:
    path = tmp_path / 'bad-graph.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def _refused(res: subprocess.CompletedProcess, file: Path, node: str, param: str) -> None:
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr[-2000:]
    assert len(lines) == 1, res.stderr[-2000:]
    assert 'Traceback' not in res.stderr
    assert str(file) in lines[0] and f'{node}:' in lines[0] and param in lines[0], lines[0]


def _run_sim(graph: Path, config: Path, domain_id: int, *extra) -> subprocess.CompletedProcess:
    return _windcomp(
        'run', '--simulate', '--scenario', 'level', '--graph', graph, '--config', config,
        '--duration', 3, '--no-display', '--quiet', '--domain-id', domain_id, *extra,
    )  # fmt: skip


def _section(node: str, **params) -> dict:
    return {node: {'ros__parameters': params}}


DRIVER_CASES = [  # F, H: the drivers' parameters
    ('probe_driver', 'read_timeout_s', -1.0),
    ('probe_driver', 'device_epoch_s', float('nan')),
    ('probe_driver', 'qos_depth', -5),
    ('ins_driver', 'qos_depth', 0),
    ('ins_driver', 'pair_window_s', float('nan')),
    ('ins_driver', 'diagnostics_period_s', 0.0),
    ('aimms_driver', 'checksum', 'bogus'),
    ('probe_driver', 'max_line', 0),
    ('probe_driver', 'capture_dir', '/etc/hostname'),
]


@pytest.mark.parametrize(
    ('node', 'param', 'value'), DRIVER_CASES, ids=[f'{n}.{p}' for n, p, _ in DRIVER_CASES]
)
def test_a_bad_driver_parameter_is_refused_naming_file_node_and_parameter(
    tmp_path, domain_id, node, param, value
):
    graph = _graph(tmp_path, _section(node, **{param: value}))
    _refused(_run_sim(graph, _installation(tmp_path), domain_id), graph, node, param)


WIND_CASES = [  # H, I: the wind node's run-time parameters (installation file)
    ('stream_timeout_s', 0.0),
    ('stream_timeout_s', float('inf')),
    ('max_wait_s', float('nan')),
    ('history_samples', 0),
    ('covariance_period_s', 0.0),
    ('min_batch_interval_s', -1.0),
    ('coalesce_s', float('nan')),
    ('check_period_s', -0.05),
    ('qos_depth', 0),
    ('jump_threshold_s', float('nan')),
    ('diagnostics_period_s', 0.0),
]


@pytest.mark.parametrize(('param', 'value'), WIND_CASES, ids=[f'{p}={v}' for p, v in WIND_CASES])
def test_a_bad_wind_node_parameter_is_refused_naming_file_and_parameter(tmp_path, domain_id, param, value):
    cfg = _installation(tmp_path, **{param: value})
    graph = _graph(tmp_path, {})
    _refused(_run_sim(graph, cfg, domain_id), cfg, 'wind_node', param)


@pytest.mark.parametrize(
    ('doc', 'node', 'what'),
    [
        ({'probe_driver': {'ros__parameters': [1, 2]}}, 'probe_driver', 'ros__parameters'),
        ({'probe_driver': 5}, 'probe_driver', 'section'),
        (_section('graph', drivers=[]), 'graph', 'drivers'),
    ],
    ids=['ros__parameters-list', 'section-number', 'drivers-empty'],
)
def test_a_malformed_section_is_refused_naming_file_and_node(tmp_path, domain_id, doc, node, what):
    graph = _graph(tmp_path, doc)
    _refused(_run_sim(graph, _installation(tmp_path), domain_id), graph, node, what)


@pytest.mark.parametrize(
    ('param', 'value'),
    [('topics', ['not a topic!!']), ('chunk_seconds', float('nan')), ('discovery_period_s', 0.0)],
)
def test_a_bad_recorder_parameter_is_refused_before_the_bag_is_made(tmp_path, domain_id, param, value):
    graph = _graph(tmp_path, _section('recorder', **{param: value}))
    out = tmp_path / 'out'
    res = _run_sim(graph, _installation(tmp_path), domain_id, '--record', out)
    _refused(res, graph, 'recorder', param)
    assert not out.exists()  # the rerun is not blocked


def test_record_exclude_is_checked_and_resolved_as_topics(tmp_path, domain_id):
    res = _windcomp('record', tmp_path / 'bad', '--exclude', 'bad name!', '--duration', 1, timeout=30)
    assert res.returncode == 2 and 'bad name!' in res.stderr and 'Traceback' not in res.stderr
    assert not (tmp_path / 'bad').exists()
    # a graph publishing /wind and /diagnostics; `diagnostics` excluded by its relative name
    graph = subprocess.Popen(
        [sys.executable, '-m', 'wind_node', 'run', '--simulate', '--scenario', 'level',
         '--duration', '25', '--no-display', '--quiet', '--domain-id', str(domain_id)],
        env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        time.sleep(5.0)
        out = tmp_path / 'rec'
        res = _windcomp(
            'record', out, '--topics', '/wind', 'diagnostics', '--exclude', 'diagnostics',
            '--duration', 4, '--domain-id', domain_id, timeout=60,
        )  # fmt: skip
    finally:
        graph.terminate()
        graph.wait(30)
    assert res.returncode == 0, res.stderr[-2000:]
    from wind_node.io.bag import BagReader

    with BagReader(str(out)) as reader:
        topics = set(reader.topics)
    assert '/wind' in topics and '/diagnostics' not in topics, topics
    assert '/diagnostics' not in res.stdout, res.stdout  # the per-topic counts
