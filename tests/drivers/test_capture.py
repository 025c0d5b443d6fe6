"""Raw capture files: write, read back, truncation, replay through a parser."""

import os
import struct

import pytest

from wind_node.io.parsers import aimms, capture
from wind_node.io.parsers.capture import CaptureError, CaptureReader, CaptureWriter


def _write(path, chunks, meta=None):
    with CaptureWriter(path, meta=meta) as w:
        for t, d in chunks:
            w.write(d, t)
    return path


def test_write_read_round_trip(tmp_path):
    chunks = [(1000.0 + 0.01 * i, bytes([i]) * (i + 1)) for i in range(50)] + [(2000.5, bytes(range(256)))]
    p = _write(tmp_path / "a.wcap", chunks, meta={"source": "aimms", "baud": 19200})
    got, r = capture.read_capture(p)
    assert got == chunks and r.meta == {"source": "aimms", "baud": 19200}
    assert not r.truncated and r.records == len(chunks)
    # Layout as documented: magic, uint32 header length, JSON, (float64, uint32, bytes)...
    raw = p.read_bytes()
    assert raw[:8] == capture.MAGIC
    (hlen,) = struct.unpack_from("<I", raw, 8)
    assert struct.unpack_from("<dI", raw, 12 + hlen) == (1000.0, 1)


def test_bytes_reach_the_os_before_close(tmp_path):
    p = tmp_path / "live.wcap"
    w = CaptureWriter(p)
    w.write(b"abc", 5.0)
    got, r = capture.read_capture(p)  # separate open while the writer is still open
    assert got == [(5.0, b"abc")]
    w.close()
    with pytest.raises(ValueError, match="closed"):
        w.write(b"x")


@pytest.mark.parametrize("cut", [1, 5, 12, 13, 20])
def test_truncated_capture_keeps_complete_records(tmp_path, cut):
    chunks = [(float(i), b"x" * 10) for i in range(5)]
    p = _write(tmp_path / "t.wcap", chunks)
    size = os.path.getsize(p)
    with open(p, "r+b") as f:
        f.truncate(size - 22 + cut)  # the last record is 12 + 10 bytes: keep `cut` of them
    got, r = capture.read_capture(p)
    assert got == chunks[:4] and r.truncated and r.trailing_bytes == cut


def test_not_a_capture(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(b"hello world, not a capture")
    with pytest.raises(CaptureError, match="bad magic"):
        CaptureReader(p)
    p.write_bytes(capture.MAGIC + struct.pack("<I", 100) + b"{}")
    with pytest.raises(CaptureError, match="header truncated"):
        CaptureReader(p)


def test_replay_fast_and_realtime(tmp_path):
    chunks = [(10.0, b"a"), (10.5, b"b"), (10.5, b"c"), (12.0, b"d")]
    p = _write(tmp_path / "r.wcap", chunks)
    seen = []
    r = capture.replay(p, lambda t, d: seen.append((t, d)))
    assert seen == chunks and r.records == 4
    # Real time at rate 2 with a fake clock: waits are the recorded gaps / 2.
    now = [100.0]
    sleeps = []

    def sleep(dt):
        sleeps.append(dt)
        now[0] += dt

    seen.clear()
    capture.replay(p, lambda t, d: seen.append(d), realtime=True, rate=2.0, sleep=sleep, clock=lambda: now[0])
    assert seen == [b"a", b"b", b"c", b"d"]
    assert sleeps == pytest.approx([0.25, 0.75])
    with pytest.raises(ValueError, match="rate"):
        capture.replay(p, print, realtime=True, rate=0)


def test_capture_replays_through_the_same_parser(tmp_path):
    frames = [aimms.encode_met(i, 280 + i, 0.5, 80000 + 2 * i, 1.0, 2.0) for i in range(20)]
    stream = b"\x00junk".join(frames)
    cuts = [0, 3, 30, 31, 100, 101, 250, len(stream)]
    chunks = [(50.0 + 0.05 * k, stream[a:b]) for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:]))]
    live = aimms.AimmsParser()
    live_recs = [r for t, d in chunks for r in live.feed(d, t)]
    p = _write(tmp_path / "c.wcap", chunks)
    replay_parser = aimms.AimmsParser()
    recs, reader = capture.parse_capture(p, replay_parser)
    assert recs == live_recs and len(recs) == 20  # same records, same receive times
    assert replay_parser.counters == live.counters
