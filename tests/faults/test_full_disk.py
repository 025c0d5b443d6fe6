"""A full disk while recording (issue 18): the recorder says at once that it stopped, keeps what
it wrote recoverable, exits non-zero, honours SIGTERM within a second; the graph goes on.

Faults are injected twice: a writer whose disk refuses bytes past a budget (ENOSPC, as write(2)
does: the part that fits, then the error), and a real 512-KiB tmpfs under the commands.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from faulttools import ROOT, windcomp

from msgs_adapters import cdr
from wind_node.io.bag import BagWriteError, BagWriter, read_bag, recover
from wind_node.io.bag.writer import McapFile

T0 = 1_700_000_000_000_000_000


def _fp(i: int) -> bytes:
    p = cdr.encode(
        'sensor_msgs/msg/FluidPressure',
        {'stamp_ns': [T0 + i * 10_000_000], 'fluid_pressure': [float(i)]},
        'probe',
    )
    return cdr.as_u8(p.buffer).tobytes()


def test_writer_on_a_full_disk_keeps_its_whole_chunks(tmp_path, monkeypatch):
    budget = 40_000  # bytes the "disk" takes
    real = McapFile._write

    def limited(self, data):
        view = memoryview(data).cast('B')
        if self._pos + view.nbytes > budget:
            fit = max(0, budget - self._pos)
            if fit:
                real(self, view[:fit])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(self, view)

    monkeypatch.setattr(McapFile, '_write', limited)
    bag = tmp_path / 'full'
    writer = BagWriter(bag, compression='none', chunk_seconds=0.2)
    writer.add_topic('/probe/static_pressure')
    written = 0
    failed_at = None
    for i in range(5000):
        try:
            writer.write_raw('/probe/static_pressure', T0 + i * 10_000_000, _fp(i))
            written += 1
            if i % 20 == 19:
                writer.flush()  # as the recorder's 0.5-s timer does
        except BagWriteError as exc:
            failed_at = i
            assert 'recording stopped' in str(exc) and 'No space left' in str(exc)
            break
    assert failed_at is not None and writer.failed is not None
    # nothing more is taken or held: every later call fails at once, the buffers are empty
    t = time.perf_counter()
    for i in range(1000):
        with pytest.raises(BagWriteError):
            writer.write_raw('/probe/static_pressure', T0, _fp(i))
    assert time.perf_counter() - t < 1.0
    assert writer._pending_bytes == 0 and not writer._raw and not writer._pending
    with pytest.raises(BagWriteError, match='windcomp recover'):
        writer.close()
    kept = writer.kept_messages
    path = bag / f'{bag.name}_0.mcap'
    assert path.stat().st_size == writer._file.good_end <= budget  # cut at a whole chunk
    monkeypatch.undo()  # room again
    report = recover(bag)
    back = read_bag(bag)['/probe/static_pressure']
    # exactly the messages of the whole chunks, a prefix of what was written, nothing altered
    assert report.messages == kept == len(back['stamp_ns']) > 100
    np.testing.assert_array_equal(back['fluid_pressure'], np.arange(kept, dtype=float))
    assert kept <= written


def _replay_cmd(flight, out, rate, domain_id):
    res, rec, inst = flight
    return [
        'run',
        '--config',
        inst,
        '--replay',
        rec,
        '--rate',
        rate,
        '--record',
        out,
        '--domain-id',
        domain_id,
        '--no-display',
        '--quiet',
    ]


def test_run_replay_record_on_a_full_disk(small_flight, small_disk, tmp_path, domain_id):
    """`windcomp run --replay REC --rate 0 --record OUT` with OUT on a 512-KiB tmpfs: exit 1,
    one ERROR line at once on stderr, the wind node computes every scan all the same, and
    `recover` (once there is room) gives back a clean prefix of what was recorded."""
    res, rec, inst = small_flight
    out = small_disk / 'out'
    proc = windcomp(*_replay_cmd(small_flight, out, 0, domain_id))
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert 'Traceback' not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if 'recording stopped' in ln]
    assert errors and 'No space left on device' in errors[0] and str(out) in errors[0]
    assert 'recording FAILED' in proc.stderr
    n_probe = len(read_bag(rec, ['/probe/static_pressure'])['/probe/static_pressure']['stamp_ns'])
    # the graph went on: every scan computed (the summary line counts them)
    assert f'{n_probe} samples' in proc.stdout, proc.stdout
    moved = tmp_path / 'out'
    shutil.copytree(out, moved)
    report = recover(moved)
    assert not report.already_complete and report.messages > 0
    back = read_bag(moved)
    inputs = read_bag(rec)
    for topic, cols in back.items():
        if topic in inputs:  # a prefix of the recording's messages, values unaltered
            n = len(cols['stamp_ns'])
            np.testing.assert_array_equal(cols['stamp_ns'], inputs[topic]['stamp_ns'][:n])


def test_record_on_a_full_disk_stops_at_sigterm_within_a_second(small_flight, small_disk, domain_id):
    """`windcomp record OUT` (another process plays the flight) on a full tmpfs: the ERROR line
    comes at once, the recorder goes on running (no spinning, no growth), SIGTERM ends it
    within a second with status 1."""
    res, rec, inst = small_flight
    out = small_disk / 'rec'
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    recorder = subprocess.Popen(
        [sys.executable, '-m', 'wind_node', 'record', str(out), '--domain-id', str(domain_id)],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    player = None
    try:
        time.sleep(3.0)
        player = subprocess.Popen(
            [
                sys.executable,
                '-m',
                'wind_node',
                'play',
                str(rec),
                '--rate',
                '4',
                '--loop',
                '--domain-id',
                str(domain_id),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
        lines = []
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            line = recorder.stderr.readline()
            lines.append(line)
            if 'recording stopped' in line:
                break
        assert 'recording stopped' in lines[-1], lines
        assert 'No space left on device' in lines[-1]
        time.sleep(2.0)
        assert recorder.poll() is None  # still up: a recorder never dies of a full disk
        t = time.monotonic()
        recorder.send_signal(signal.SIGTERM)
        recorder.wait(timeout=10)
        took = time.monotonic() - t
    finally:
        for p in (player, recorder):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    rest = recorder.stderr.read()
    assert recorder.returncode == 1, rest
    assert 'FAILED' in rest and 'Traceback' not in rest
    assert took < 1.0, took


def test_process_on_a_full_disk_is_one_line_and_leaves_nothing(small_flight, small_disk):
    """`windcomp process` with its output on a 512-KiB tmpfs (the output is ~1 MB): exit 2, one
    line naming the output and the disk's error, and no half bag left (a rerun regenerates it,
    so the line says so instead of offering `recover`)."""
    res, rec, inst = small_flight
    out = small_disk / 'out'
    proc = windcomp('process', rec, '--config', inst, '--out', out, '--quiet')
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in proc.stderr
    assert str(out) in lines[0] and 'No space left on device' in lines[0] and 'removed' in lines[0]
    assert 'recover' not in lines[0]
    assert not out.exists()


def test_an_installation_file_or_report_on_a_full_disk_is_whole_or_absent(small_disk):
    """diagnose --write-config / --report and calibrate --out on a full disk: one line naming the
    file, and no cut file left (an 8192-byte invalid JSON was)."""
    from wind_node.analysis.diagnosis.report import write_json
    from wind_node.io.config import save_config
    from wind_node.physics.installation import Installation

    old = small_disk / 'fitted.yaml'
    save_config(Installation(), old)  # a file there before
    before = old.read_bytes()
    with open(small_disk / 'fill', 'wb', buffering=0) as fh:  # fill the disk
        try:
            while fh.write(b'\0' * 4096):
                pass
        except OSError:
            pass
    big = {'x': 'y' * 200_000}
    with pytest.raises(ValueError, match='report.json: cannot write'):
        write_json(big, str(small_disk / 'report.json'))
    assert not (small_disk / 'report.json').exists()
    with pytest.raises(ValueError, match='fitted.yaml: cannot write'):
        save_config(Installation(), old, comment='x' * 300_000)
    assert old.read_bytes() == before
    assert not [p.name for p in small_disk.iterdir() if '.tmp-' in p.name]
