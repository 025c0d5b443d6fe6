"""NovAtel ASCII logs of serial-formats.md §6 (CRC-32 init 0, no final XOR)."""

import math
import zlib

import pytest

from wind_node.io.parsers import novatel
from wind_node.io.parsers.novatel import NovatelParser

R = math.radians
INSPVAA = (
    b"#INSPVAA,USB1,0,67.5,FINESTEERING,2209,490558.000,02000020,18bc,16809;2209,490558.000000000,"
    b"51.15043714042,-114.03067871718,1080.3548,0.0051,-0.0014,-0.0012,-0.296402993,0.311887972,"
    b"157.992156267,INS_SOLUTION_GOOD*cc698020\r\n"
)
INSPVASA = (
    b"%INSPVASA,2209,490712.000;2209,490712.000000000,51.15043713712,-114.03067872932,1080.3580,"
    b"0.0014,-0.0007,0.0015,-0.293782412,0.302470613,157.989827209,INS_SOLUTION_GOOD*a87ab88b\r\n"
)
RAWIMUSA = (
    b"%RAWIMUSA,2209,491612.254;2209,491612.253588,ea5afe00,329303960,-2512321,4410363,309705,"
    b"607017,-1009773*1fb76c28\r\n"
)


def test_crc_is_not_zlib():
    body = INSPVAA[1 : INSPVAA.index(b"*")]
    assert novatel.novatel_crc32(body) == 0xCC698020
    assert zlib.crc32(body) == 0x3A9A62E3  # the reference's warning: zlib differs


def test_inspvaa_long_header():
    (r,) = NovatelParser().feed(INSPVAA, 1.0)
    assert (r.week, r.t_sample) == (2209, 490558.0)
    assert (r.lat, r.lon, r.height) == (51.15043714042, -114.03067871718, 1080.3548)
    assert (r.v_n, r.v_e, r.v_u) == (0.0051, -0.0014, -0.0012)
    assert (r.roll, r.pitch, r.azimuth) == (R(-0.296402993), R(0.311887972), R(157.992156267))
    assert r.status == "INS_SOLUTION_GOOD"


def test_inspvasa_short_header_and_encoder():
    (r,) = NovatelParser().feed(INSPVASA, 1.0)
    assert (r.week, r.t_sample, r.lat, r.lon, r.height) == (
        2209,
        490712.0,
        51.15043713712,
        -114.03067872932,
        1080.358,
    )
    assert (r.v_n, r.v_e, r.v_u, r.azimuth) == (0.0014, -0.0007, 0.0015, R(157.989827209))
    assert (
        novatel.encode_inspvasa(
            2209,
            490712.0,
            51.15043713712,
            -114.03067872932,
            1080.358,
            0.0014,
            -0.0007,
            0.0015,
            R(-0.293782412),
            R(0.302470613),
            R(157.989827209),
        )
        == INSPVASA
    )


def test_rawimusa():
    (r,) = NovatelParser().feed(RAWIMUSA, 1.0)
    assert (r.week, r.t_sample, r.imu_status) == (2209, 491612.253588, 0xEA5AFE00)
    assert r.accel_counts == (329303960, -2512321, 4410363) and r.gyro_counts == (309705, 607017, -1009773)


def test_stream_garbage_split_and_bad_crc():
    stream = (
        b"junk%%#"
        + INSPVAA
        + b"\x00\xff"
        + RAWIMUSA[:30]
        + INSPVASA
        + RAWIMUSA.replace(b"*1fb76c28", b"*1fb76c29")
    )
    ref = NovatelParser().feed(INSPVAA + INSPVASA, 0.0)
    for i in range(0, len(stream), 7):
        p = NovatelParser()
        assert p.feed(stream[:i], 0.0) + p.feed(stream[i:], 0.0) == ref
    assert p.counters["checksum_errors"] == 1 and p.counters["frames_ok"] == 2


def test_no_header_separator_is_parse_error():
    body = b"INSPVASA,2209,1.0,2209"
    p = NovatelParser()
    assert p.feed(b"%" + body + b"*%08x\r\n" % novatel.novatel_crc32(body), 0.0) == []
    assert p.counters["parse_errors"] == 1


@pytest.mark.parametrize("v", [(-33.5, 151.25, -12.3456, 100.1234, -200.5, 5.25, 0.1, -0.2, 6.0)])
def test_round_trip(v):
    lat, lon, h, vn, ve, vu, roll, pitch, az = v
    (r,) = NovatelParser().feed(novatel.encode_inspvasa(2300, 345678.123456789, *v), 0.0)
    assert r.t_sample == pytest.approx(345678.123456789, abs=1e-9)
    assert (r.lat, r.lon) == pytest.approx((lat, lon), abs=1e-11)
    assert (r.height, r.v_n, r.v_e, r.v_u) == pytest.approx((h, vn, ve, vu), abs=5e-5)
    assert (r.roll, r.pitch, r.azimuth) == pytest.approx((roll, pitch, az), abs=R(1e-9))
