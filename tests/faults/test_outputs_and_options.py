"""Outputs that would overwrite an input or cannot be written, and options that cannot make
sense, are refused before any work (exit 2, one line naming the file or the option): never a
result lost or silently changed (audit of 2026-12-21)."""

from __future__ import annotations

import hashlib
import shutil
import sys
from pathlib import Path

import pytest
from faulttools import one_line, windcomp


def _md5(path):
    return hashlib.md5(path.read_bytes()).hexdigest()


def test_calibrate_never_writes_over_its_installation_file(small_flight, tmp_path):
    _, rec, inst = small_flight
    cfg = tmp_path / 'inst.yaml'
    shutil.copy(inst, cfg)
    before = _md5(cfg)
    one_line(
        windcomp('calibrate', rec, '--config', cfg, '--out', cfg, '--no-report', '--quiet'),
        str(cfg),
        'is also',
    )
    assert _md5(cfg) == before
    one_line(
        windcomp('calibrate', rec, '--config', cfg, '--out', tmp_path, '--no-report', '--quiet'), 'directory'
    )


def test_diagnose_checks_its_outputs_first(small_flight, tmp_path):
    _, rec, inst = small_flight
    cfg = tmp_path / 'inst.yaml'
    shutil.copy(inst, cfg)
    before = _md5(cfg)
    rep = tmp_path / 'r.json'
    args = ('diagnose', rec, '--config', cfg, '--report', rep, '--no-plots', '--quiet')
    one_line(windcomp(*args, '--write-config', cfg), str(cfg), 'is also')
    assert _md5(cfg) == before and not rep.exists()
    one_line(windcomp(*args, '--write-config', tmp_path), 'directory')
    assert not rep.exists()  # refused before the report, not after it


@pytest.mark.parametrize(
    ('option', 'value', 'needle'),
    [
        ('--block-s', 'nan', '--block-s'),
        ('--wind-window-s', 'inf', '--wind-window-s'),
        ('--block-s', '1e9', 'blocks'),
    ],
)
def test_diagnose_refuses_blocks_that_cannot_work(small_flight, tmp_path, option, value, needle):
    _, rec, inst = small_flight
    proc = windcomp(
        'diagnose', rec, '--config', inst, '--report', tmp_path / 'r.json', '--quiet', option, value
    )
    line = one_line(proc, needle)
    assert value != '1e9' or str(rec) in line  # a recording too short for them is named
    assert not (tmp_path / 'r.json').exists()


def test_calibrate_names_the_recording_it_cannot_use(small_flight, tmp_path):
    from wind_node.io.bag import BagWriter

    _, _, inst = small_flight
    empty = tmp_path / 'empty'
    with BagWriter(str(empty)):
        pass
    one_line(
        windcomp('calibrate', empty, '--config', inst, '--out', tmp_path / 'f.yaml', '--quiet'),
        str(empty),
        'lacks',
    )


def test_simulate_keeps_an_existing_flight_whole(small_flight, tmp_path):
    _, rec, _ = small_flight
    out = tmp_path / 'flight'
    shutil.copytree(rec.parent, out)
    before = {p.name: _md5(p) for p in out.iterdir() if p.is_file()}
    one_line(windcomp('simulate', '--scenario', 'turbulence', '--seed', '7', '--out', out), 'exists already')
    assert {p.name: _md5(p) for p in out.iterdir() if p.is_file()} == before  # truth unchanged


def test_simulate_refuses_in_one_line_before_it_flies(tmp_path):
    one_line(
        windcomp('simulate', '--scenario', 'level', '--out', tmp_path / 'a', '--set', 'rates.ins=abc'),
        'rate ins',
    )
    blocker = tmp_path / 'file'
    blocker.write_text('')
    one_line(windcomp('simulate', '--scenario', 'level', '--out', blocker / 'x'), str(blocker))


def test_a_static_error_no_flight_can_have_is_refused(small_flight, tmp_path):
    _, rec, inst = small_flight
    cfg = tmp_path / 'huge.yaml'
    text = inst.read_text()
    assert 'static_error_poly:' in text
    lines = [
        (ln[: ln.index('static_error_poly:')] + 'static_error_poly: [1.0e30, 0.0, 0.0, 0.0]')
        if ln.strip().startswith('static_error_poly:')
        else ln
        for ln in text.splitlines()
    ]
    cfg.write_text('\n'.join(lines) + '\n')
    one_line(
        windcomp('process', rec, '--config', cfg, '--out', tmp_path / 'o'), str(cfg), 'static_error_poly'
    )
    assert not (tmp_path / 'o').exists()


def test_process_refuses_a_window_of_no_length(small_flight, tmp_path):
    _, rec, inst = small_flight
    proc = windcomp('process', rec, '--config', inst, '--out', tmp_path / 'o', '--window', '1e-9', timeout=30)
    one_line(proc, '--window', 'at least 1 s')  # it ran for ever: 10^10 windows


@pytest.mark.parametrize(
    ('section', 'line', 'needle'),
    [
        ('graph', 'seed: abc', 'seed'),
        ('graph', 'summary_period_s: -1.0', 'summary_period_s'),
        ('graph', 'replay_batch_interval_s: .nan', 'replay_batch_interval_s'),
        ('graph', 'duration_scale: -3.0', 'duration_scale'),
        ('probe_driver', 'baud: -5', 'baud'),
    ],
)
def test_run_names_the_graph_file_of_a_bad_parameter(
    small_flight, tmp_path, domain_id, section, line, needle
):
    """A node's parameter from --graph: the file named, not only the node (printed 122 summary
    lines in 12 s for summary_period_s -1)."""
    _, _, inst = small_flight
    graph = tmp_path / 'graph.yaml'
    graph.write_text(f'{section}:\n  ros__parameters:\n    {line}\n')
    proc = windcomp(
        'run', '--simulate', '--scenario', 'level', '--graph', graph, '--config', inst,
        '--no-display', '--quiet', '--duration', '3', '--domain-id', domain_id, timeout=60,
    )  # fmt: skip
    one_line(proc, str(graph), needle)


def test_import_refuses_options_it_would_ignore_and_impossible_epochs(tmp_path):
    capture = tmp_path / 'c.nmea'
    capture.write_bytes(b'$GPGGA,120000.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n')
    out = tmp_path / 'o'
    # said to be wrong, not "no valid nmea frame in the capture"
    one_line(
        windcomp('import', 'serial-capture', '--format', 'nmea', capture, '--out', out, '--epoch', 'nan'),
        '--epoch',
    )
    one_line(
        windcomp('import', 'serial-capture', '--format', 'nmea', tmp_path, '--out', out), 'is a directory'
    )
    one_line(
        windcomp('import', 'aimms-capture', capture, '--out', out, '--epoch', '5'),
        '--epoch',
        'serial-capture',
    )
    # within serial-capture, an option of another capture format (audit of 2026-12-22: exit 0,
    # ignored; an --epoch before 1970 gave "no valid nmea frame in the capture")
    for fmt, option in (
        ('vectornav', ('--epoch', '1e6')),
        ('vectornav', ('--geoid-separation', '-33.8')),
        ('nmea', ('--aimms-checksum', 'twos_complement')),
    ):
        args = ('import', 'serial-capture', '--format', fmt, capture, '--out', out, *option)
        one_line(windcomp(*args), option[0], 'not ' + fmt)
    one_line(
        windcomp('import', 'serial-capture', '--format', 'nmea', capture, '--out', out, '--epoch=-1e9'),
        '--epoch',
    )
    assert not out.exists()


def test_an_import_that_fails_leaves_nothing_and_names_its_file(tmp_path):
    """Stamps beyond ROS time (an NCAR file whose Time counts from 1900): one line naming the
    file, and no empty bag left behind (a re-run was refused: "exists already")."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'importers'))
    import ncar_layouts as L

    var, g = L.derive(records=30)
    dims, t, attrs = var['Time']
    var['Time'] = (dims, t, {**attrs, 'units': 'seconds since 1900-01-01 00:00:00 +0000'})
    nc = L.write(tmp_path / 'old.nc', var, g)
    out = tmp_path / 'o'
    one_line(windcomp('import', 'ncar-netcdf', nc, '--out', out), str(nc), 'stamp')
    assert not out.exists()


def test_two_outputs_of_one_run_are_never_one_file(small_flight, tmp_path):
    _, rec, inst = small_flight
    x = tmp_path / 'x.json'
    proc = windcomp(
        'diagnose', rec, '--config', inst, '--no-plots', '--quiet', '--report', x, '--write-config', x
    )
    one_line(proc, '--write-config', 'is also')  # the report was replaced by the YAML
    assert not x.exists()
    out = tmp_path / 'o.yaml'
    one_line(
        windcomp('calibrate', rec, '--config', inst, '--quiet', '--out', out, '--report', out), '--report'
    )
    one_line(
        windcomp('calibrate', rec, '--config', inst, '--quiet', '--out', out, '--report', inst), 'is a file'
    )
    assert not out.exists()  # refused before the calibration, not after it


def test_diagnose_names_a_recording_without_ins(small_flight, tmp_path):
    from wind_node.analysis.sim.recording import write_recording

    res, _, inst = small_flight
    probe = tmp_path / 'probe_only'
    write_recording({'probe': res.streams['probe']}, probe)
    line = one_line(windcomp('diagnose', probe, '--config', inst, '--report', tmp_path / 'r.json', '--quiet'))
    assert str(probe) in line and 'no attitude, velocity, temperature stream' in line


def test_run_names_the_file_of_a_bad_display_parameter(small_flight, tmp_path, domain_id):
    _, _, inst = small_flight
    graph = tmp_path / 'graph.yaml'
    graph.write_text('display:\n  ros__parameters:\n    web_port: 70000\n')
    proc = windcomp(
        'run', '--simulate', '--scenario', 'level', '--graph', graph, '--config', inst, '--no-iwg1',
        '--foxglove-port', '0', '--quiet', '--duration', '3', '--domain-id', domain_id, timeout=60,
    )  # fmt: skip
    one_line(proc, str(graph), 'web_port')
