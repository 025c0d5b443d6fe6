"""Stream behaviour common to all parsers: splits, garbage, corruption, random bytes."""

import functools
import math
import operator
import random

import pytest

from wind_node.io.parsers import aimms, framing, nmea, novatel, probe_scan, vectornav
from wind_node.io.parsers.framing import COUNTER_NAMES

R = math.radians


def _frames(kind):
    if kind == "aimms":
        return aimms.AimmsParser, [
            aimms.encode_met(100, 280.0, 0.5, 80000, 1.0, -2.0),
            aimms.encode_state(101, lat=50.0, lon=8.0, alt=1000, tas=80.0),
            aimms.encode_met(102, 281.0, 0.6, 80002, 1.5, -2.5),
        ]
    if kind == "nmea":
        return nmea.NmeaParser, [
            nmea.encode_gga(100.0, 50.1, 8.2, 300.0, 47.0),
            nmea.encode_hdt(R(12.5)),
            nmea.encode_pashr(100.1, R(90.0), R(1.0), R(-1.0)),
        ]
    if kind == "vectornav":
        return vectornav.VectorNavParser, [
            vectornav.encode_vnins(1.0, 2000, 0x0101, 0.1, 0.2, 0.3, 50.0, 8.0, 100.0, 1, 2, 3),
            vectornav.encode_vnymr(
                0.1, 0.2, 0.3, 1e-5, 2e-5, 3e-5, 0.0, 0.0, -9.81, 0.01, 0.02, 0.03, crc16=True
            ),
            vectornav.encode_vnins(1.1, 2000, 0x0101, 0.1, 0.2, 0.3, 50.0, 8.0, 100.0, 1, 2, 3, crc16=True),
        ]
    if kind == "novatel":
        return novatel.NovatelParser, [
            novatel.encode_inspvasa(2200, 100.0 + i, 50.0, 8.0, 300.0, 1.0, 2.0, -0.5, 0.01, 0.02, 1.5)
            for i in range(3)
        ]
    return probe_scan.ProbeScanParser, [
        probe_scan.encode_pscan(i, i * 0.01, 7e4, 4e3, 10, -5, 280, 0.4) for i in range(3)
    ]


KINDS = ["aimms", "nmea", "vectornav", "pscan", "novatel"]


def _no_errors(c):
    return all(c[k] == 0 for k in COUNTER_NAMES if k not in ("bytes_rx", "frames_ok"))


@pytest.mark.parametrize("kind", KINDS)
def test_clean_stream(kind):
    cls, frames = _frames(kind)
    p = cls()
    recs = p.feed(b"".join(frames), 1.0)
    assert len(recs) == 3 and p.counters["frames_ok"] == 3 and _no_errors(p.counters)
    assert p.counters["bytes_rx"] == sum(map(len, frames)) and p.pending == 0


@pytest.mark.parametrize("kind", KINDS)
def test_split_at_every_byte_position(kind):
    cls, frames = _frames(kind)
    data = b"".join(frames)
    ref = cls().feed(data, 0.0)
    for i in range(len(data) + 1):
        p = cls()
        recs = p.feed(data[:i], 0.0) + p.feed(data[i:], 0.0)
        assert recs == ref, i
        assert _no_errors(p.counters)
    p = cls()
    assert [r for b in data for r in p.feed(bytes([b]), 0.0)] == ref  # one byte per read


@pytest.mark.parametrize("kind", KINDS)
def test_garbage_between_frames(kind):
    cls, frames = _frames(kind)
    # Garbage without any sync character ('$' or SOH): counted byte for byte.
    g1, g2 = b"\x00\x02\xff garbage \x7f", b"\r\n\r\nxyz*12\n"
    p = cls()
    recs = p.feed(g1 + frames[0] + g2 + frames[1] + g1 + frames[2] + g2, 0.0)
    assert recs == cls().feed(b"".join(frames), 0.0)
    assert p.counters["resync_bytes"] == 2 * len(g1) + 2 * len(g2)


@pytest.mark.parametrize("kind", KINDS)
def test_corrupted_checksum_counted_never_emitted(kind):
    cls, frames = _frames(kind)
    f = bytearray(frames[1])
    if kind == "aimms":
        f[-1] ^= 0x01
    else:
        i = f.index(b"*") + 1
        f[i : i + 2] = b"00" if f[i : i + 2] != b"00" else b"11"
    p = cls()
    recs = p.feed(frames[0] + bytes(f) + frames[2], 0.0)
    assert recs == cls().feed(frames[0] + frames[2], 0.0)
    assert p.counters["checksum_errors"] == 1


@pytest.mark.parametrize("kind", KINDS)
def test_fake_header_and_truncated_frame(kind):
    cls, frames = _frames(kind)
    fake = {"aimms": b"\x01\x01\xfe\xc8", "novatel": b"%INSPVASA,12"}.get(kind, b"$GPGGA,12345")
    truncated = frames[0][: len(frames[0]) // 2]
    p = cls()
    recs = p.feed(b"xx" + fake + frames[0] + truncated + frames[1] + frames[2] + b"\x00" * 300, 0.0)
    assert recs == cls().feed(b"".join(frames), 0.0)


@pytest.mark.parametrize("kind", KINDS)
def test_random_bytes_never_raise(kind):
    cls, frames = _frames(kind)
    rng = random.Random(kind)
    p = cls()
    data = rng.randbytes(200_000)
    i = 0
    while i < len(data):
        k = rng.randint(1, 2000)
        p.feed(data[i : i + k], 0.0)
        i += k
    assert p.counters["internal_errors"] == 0 and p.counters["bytes_rx"] == len(data)
    # The parser still works: a valid frame after the noise is recovered.
    recs = p.feed(b"\n" + frames[0] + b"\x00" * 300, 0.0)
    assert recs[-1] == cls().feed(frames[0], 0.0)[0]
    assert p.pending <= 300


@pytest.mark.parametrize("kind", KINDS)
def test_pathological_sync_floods(kind):
    cls, frames = _frames(kind)
    p = cls()
    for flood in (b"$" * 100_000, b"%" * 100_000, b"\x01" * 100_000, b"\x01\x00\xff\xff" * 25_000):
        p.feed(flood, 0.0)
    recs = p.feed(b"\n" + frames[0] + b"\x00" * 300, 0.0)
    assert recs == cls().feed(frames[0], 0.0)
    assert p.counters["internal_errors"] == 0


def test_feed_never_raises_on_non_bytes():
    p = nmea.NmeaParser()
    assert p.feed("not bytes", 0.0) == [] and p.feed(None, 0.0) == []
    assert p.counters["internal_errors"] == 2
    assert p.feed(bytearray(nmea.encode_hdt(0.5)), 0.0)[0].heading == pytest.approx(0.5, abs=1e-4)
    assert p.feed(memoryview(nmea.encode_hdt(0.5)), 0.0)[0].heading == pytest.approx(0.5, abs=1e-4)


def test_safety_net_counts_a_decoder_bug():
    class Buggy(nmea.NmeaParser):
        def _hdt(self, f, t_rx):
            raise RuntimeError("bug")

    p = Buggy()
    recs = p.feed(nmea.encode_hdt(0.1) + nmea.encode_gga(1.0, 1.0, 1.0, 1.0), 0.0)
    assert len(recs) == 1 and p.counters["internal_errors"] == 1


def test_line_too_long_then_recovers():
    p = nmea.NmeaParser()
    recs = p.feed(b"$" + b"A" * 1000 + nmea.encode_hdt(0.2), 0.0)
    assert len(recs) == 1 and p.counters["too_long"] == 1


def test_xor8_matches_reference():
    rng = random.Random(0)
    for n in list(range(0, 70)) + [127, 128, 129, 255, 256, 1000]:
        b = rng.randbytes(n)
        assert framing.xor8(b) == functools.reduce(operator.xor, b, 0)


def test_safety_net_survives_a_framing_bug():
    class Broken(probe_scan.ProbeScanParser):
        def _scan(self, buf, out, t_rx):
            if buf[self._pos : self._pos + 1] == b"$":
                raise RuntimeError("bug before advancing")
            super()._scan(buf, out, t_rx)

    p = Broken()
    assert p.feed(b"$PSCAN$PSCAN", 0.0) == []  # terminates, counts
    assert p.counters["internal_errors"] >= 2


def test_cr_only_terminators():
    lines = [nmea.encode_hdt(0.1 * i) for i in range(1, 4)]
    p = nmea.NmeaParser()
    recs = p.feed(b"".join(x.replace(b"\r\n", b"\r") for x in lines) + b"$", 0.0)
    assert len(recs) == 3 and p.counters["resync_bytes"] == 0
