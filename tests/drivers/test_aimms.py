"""AIMMS-20 framer and decoders against serial-formats.md §1.2-1.4."""

import math
import struct

import pytest

from wind_node.io.parsers import aimms
from wind_node.io.parsers.aimms import AimmsMet, AimmsParser, AimmsState, AimmsUnknown

# Synthetic test vector of serial-formats.md §1.3 (12:34:56, -5.25 degC, RH 0.456,
# 85000 Pa, N 3.10, E -4.20, 5.22 m/s, 323.60 deg, status 0b101; checksum 0x0763).
VECTOR = bytes.fromhex("01 00 FF 12 0C 22 38 F3 FD C8 01 04 A6 36 01 5C FE 0A 02 68 7E 05 63 07")


def test_vector_checksum_rule():
    assert aimms.aimms_checksum(VECTOR[:22]) == 0x0763 == VECTOR[22] | VECTOR[23] << 8


def test_vector_decodes_exactly():
    p = AimmsParser()
    (r,) = p.feed(VECTOR, 5.0)
    assert isinstance(r, AimmsMet)
    assert r.t_rx == 5.0
    assert r.t_sample == 12 * 3600 + 34 * 60 + 56
    assert r.temperature == pytest.approx(-5.25 + 273.15, abs=1e-12)
    assert r.rh == pytest.approx(0.456, abs=1e-15)
    assert r.p_static == 85000.0
    assert r.wind_n == pytest.approx(3.10, abs=1e-15)
    assert r.wind_e == pytest.approx(-4.20, abs=1e-15)
    assert r.wind_speed == pytest.approx(5.22, abs=1e-15)
    assert r.wind_dir == pytest.approx(math.radians(323.60), abs=1e-15)
    assert r.status == 0b101
    assert r.wind_valid and r.gps_good and not r.purge_on
    assert p.counters["frames_ok"] == 1
    assert sum(v for k, v in p.counters.items() if k not in ("frames_ok", "bytes_rx")) == 0


def test_encoder_reproduces_vector():
    f = aimms.encode_met(45296, 273.15 - 5.25, 0.456, 85000, 3.10, -4.20, 5.22, math.radians(323.60), 0b101)
    assert f == VECTOR


def test_met_round_trip_resolution():
    f = aimms.encode_met(86399, 300.123, 0.9876, 101325.0, -45.678, 12.345)
    (r,) = AimmsParser().feed(f, 0.0)
    assert r.t_sample == 86399
    assert abs(r.temperature - 300.123) <= 0.005 + 1e-9
    assert abs(r.rh - 0.9876) <= 0.0005 + 1e-12
    assert abs(r.p_static - 101325.0) <= 1.0
    half = 0.005 + 1e-9  # half the 0.01 m/s resolution
    assert abs(r.wind_n + 45.678) <= half and abs(r.wind_e - 12.345) <= half
    assert abs(r.wind_speed - math.hypot(45.678, 12.345)) <= half
    # The direction is where the wind comes FROM: opposite to the N/E vector.
    to_dir = math.atan2(r.wind_e, r.wind_n)
    assert math.isclose((r.wind_dir - to_dir) % (2 * math.pi), math.pi, abs_tol=1e-3)


def test_state_layout_by_hand():
    # AIMMS-30 _PositionData offsets of §1.4, packed by hand (not via the table).
    raw = struct.pack(
        "<BBBffhhhhhhhhhhhh",
        23,
        59,
        58,
        51.25,
        -1.5,
        1234,
        5012,
        -321,
        150,
        -1234,
        456,
        17950,
        8888,
        -123,
        210,
        5000,
        -2500,
    )
    assert len(raw) == 35
    head = bytes((1, 1, 0xFE, 35)) + raw
    frame = head + struct.pack("<H", sum(head) & 0xFFFF)
    (r,) = AimmsParser().feed(frame, 1.0)
    assert isinstance(r, AimmsState)
    assert r.t_sample == 23 * 3600 + 59 * 60 + 58
    assert (r.lat, r.lon, r.alt) == (51.25, -1.5, 1234.0)
    assert r.v_n == pytest.approx(50.12) and r.v_e == pytest.approx(-3.21) and r.v_d == pytest.approx(1.50)
    assert r.roll == pytest.approx(math.radians(-12.34))
    assert r.pitch == pytest.approx(math.radians(4.56))
    assert r.heading == pytest.approx(math.radians(17950 / 50))  # yaw is /50
    assert r.tas == pytest.approx(88.88) and r.w_wind == pytest.approx(-1.23)
    assert r.sideslip == pytest.approx(math.radians(2.10))
    assert r.aoa_ratio == pytest.approx(0.5) and r.sideslip_ratio == pytest.approx(-0.25)


def test_state_round_trip():
    vals = dict(
        lat=-33.8675,
        lon=151.2070,
        alt=3048,
        v_n=-80.5,
        v_e=33.3,
        v_d=-2.2,
        roll=0.3,
        pitch=-0.05,
        heading=math.radians(271.3),
        tas=95.5,
        w_wind=1.25,
        sideslip=-0.02,
        aoa_ratio=0.1234,
        sideslip_ratio=-0.0321,
    )
    f = aimms.encode_state(40000.7, **vals)
    assert len(f) == 41
    (r,) = AimmsParser().feed(f, 0.0)
    assert r.t_sample == 40000
    for k, v in vals.items():
        tol = {"lat": 1e-5, "lon": 1e-5, "alt": 0.5, "heading": math.radians(0.01)}.get(k, 0.0051)
        if k in ("roll", "pitch", "sideslip"):
            tol = math.radians(0.005) + 1e-12
        if k.endswith("ratio"):
            tol = 5e-5 + 1e-12
        assert abs(getattr(r, k) - v) <= tol, k


def test_custom_state_table_and_length_mismatch():
    table = [
        ("utc_hour", "B", 1),
        ("utc_minute", "B", 1),
        ("utc_second", "B", 1),
        ("", "2x", 1),
        ("heading", "H", math.radians(0.01)),
        ("alt", "i", 0.1),
    ]
    p = AimmsParser(state_table=table)
    f = aimms.encode_state(3661, table=table, heading=math.radians(359.99), alt=12345.6)
    assert len(f) == 6 + 3 + 2 + 2 + 4
    (r,) = p.feed(f, 0.0)
    assert r.t_sample == 3661 and r.heading == pytest.approx(math.radians(359.99))
    assert r.alt == pytest.approx(12345.6) and math.isnan(r.lat)
    # A default (35-byte) state frame does not fit this table: length error, not a record.
    assert p.feed(aimms.encode_state(10, alt=5), 0.0) == []
    assert p.counters["length_errors"] == 1
    # Met packet with wrong N (valid checksum) is a length error too.
    assert p.feed(aimms.encode_frame(0, VECTOR[4:21]), 0.0) == []
    assert p.counters["length_errors"] == 2


def test_bad_table_rejected():
    with pytest.raises(ValueError, match="unknown state field"):
        AimmsParser(state_table=[("bogus", "h", 1)])
    with pytest.raises(ValueError, match="struct code"):
        AimmsParser(state_table=[("alt", "4s", 1)])
    with pytest.raises(ValueError, match="checksum variant"):
        AimmsParser(checksum="crc")


def test_unknown_ids_counted_not_fatal():
    p = AimmsParser()
    stream = (
        aimms.encode_frame(4, b"\x10\x00")
        + VECTOR
        + aimms.encode_frame(5, b"\x01\x02\x03\x04\x05\x06")
        + VECTOR
    )
    recs = p.feed(stream, 0.0)
    assert len(recs) == 2 and all(isinstance(r, AimmsMet) for r in recs)
    assert p.counters["unknown_ids"] == 2
    q = AimmsParser(emit_unknown=True)
    recs = q.feed(stream, 0.0)
    assert [type(r) for r in recs] == [AimmsUnknown, AimmsMet, AimmsUnknown, AimmsMet]
    assert recs[0].packet_id == 4 and recs[0].payload == b"\x10\x00"


def test_every_single_bit_flip_rejected_and_next_frame_kept():
    for i in range(len(VECTOR)):
        for bit in range(8):
            bad = bytearray(VECTOR)
            bad[i] ^= 1 << bit
            p = AimmsParser()
            # A flipped length byte makes the framer wait for more bytes: pad.
            recs = p.feed(bytes(bad) + VECTOR + bytes(300), 0.0)
            assert len(recs) == 1 and recs[0] == AimmsParser().feed(VECTOR, 0.0)[0], (i, bit)


def test_corrupted_checksum_counted_never_emitted():
    bad = VECTOR[:-1] + bytes([VECTOR[-1] ^ 0x40])
    p = AimmsParser()
    assert p.feed(bad * 3, 0.0) == []
    assert p.counters["checksum_errors"] == 3 and p.counters["frames_ok"] == 0


def test_fake_header_in_garbage():
    # A fake header announcing 255 data bytes, then real frames inside its span.
    fake = b"\x55\xaa\x01\x00\xff\xff\x13\x37"
    p = AimmsParser()
    recs = p.feed(fake + VECTOR + b"\x00\x01\x02" + VECTOR * 5, 0.0)
    recs += p.feed(bytes(300), 0.0)  # the fake frame's span completes, fails, rescans
    assert len(recs) == 6
    assert p.counters["checksum_errors"] == 1


@pytest.mark.parametrize("variant", ["twos_complement", "sum_without_soh"])
def test_checksum_variants(variant):
    f = aimms.encode_met(1, 280.0, 0.5, 80000, 1.0, 2.0, variant=variant)
    assert AimmsParser().feed(f, 0.0) == []  # default plain sum rejects it
    (r,) = AimmsParser(checksum=variant).feed(f, 0.0)
    assert r.p_static == 80000
    counts = aimms.count_checksum_variants(f * 10 + VECTOR)
    assert counts[variant] == 10 and counts["sum"] == 1


def test_twos_complement_definition():
    f = aimms.encode_met(1, 280.0, 0.5, 80000, 1.0, 2.0, variant="twos_complement")
    assert (sum(f[:-2]) + (f[-2] | f[-1] << 8)) & 0xFFFF == 0


def test_encoder_range_errors():
    with pytest.raises(ValueError, match="p_static"):
        aimms.encode_met(0, 280.0, 0.5, 200000.0, 0, 0)
    with pytest.raises(ValueError, match="UTC"):
        aimms.encode_met(86400, 280.0, 0.5, 80000, 0, 0)
    with pytest.raises(ValueError, match="not in the state table"):
        aimms.encode_state(0, bogus=1.0)


def test_over_pyserial_loop():
    serial = pytest.importorskip("serial")
    port = serial.serial_for_url("loop://", timeout=0.1)
    port.write(b"\xff\x01junk" + VECTOR + VECTOR[:10])
    port.write(VECTOR[10:])
    p = AimmsParser()
    recs = []
    while True:
        d = port.read(7)
        if not d:
            break
        recs += p.feed(d, 0.0)
    assert len(recs) == 2
    port.close()
