"""VectorNav ASCII: vendor samples of serial-formats.md §6, both checksum forms."""

import binascii
import math

import pytest

from wind_node.io.parsers import vectornav as vn
from wind_node.io.parsers.framing import crc16_xmodem
from wind_node.io.parsers.vectornav import VectorNavParser

R = math.radians
YMR = (
    b"$VNYMR,+100.949,-007.330,+000.715,-00.0049,-00.2449,+00.5397,-01.258,-00.100,-09.701,"
    b"-00.000018,+00.001122,-00.000551*69\r\n"
)
INS1 = (
    b"$VNINS,224159.474991,2048,8085,-149.042,+013.639,+010.915,+40.09623362,-088.20139124,"
    b"+00204.179,+000.023,+000.007,-000.248,20.5,02.5,0.20*6F\r\n"
)
INS2 = (
    b"$VNINS,125176.941097,2332,8206,+082.014,+000.014,+001.063,+51.51992529,-000.11006359,"
    b"+00089.216,-000.001,-000.008,-000.125,03.9,01.2,0.10*65\r\n"
)
REPLIES = b"$VNRRG,01,VN-200T-CR*31\r\n$VNWRG,07,2*6F\r\n$VNRRG,35,1,1,1,1*75\r\n"


def test_crc16_xmodem_check_value():
    assert crc16_xmodem(b"123456789") == 0x31C3


def test_ymr_sample():
    (r,) = VectorNavParser().feed(YMR, 3.0)
    assert (r.yaw, r.pitch, r.roll) == (R(100.949), R(-7.330), R(0.715))
    assert (r.mag_x, r.mag_y, r.mag_z) == (-0.0049 * 1e-4, -0.2449 * 1e-4, 0.5397 * 1e-4)  # gauss -> tesla
    assert (r.a_x, r.a_y, r.a_z) == (-1.258, -0.100, -9.701)
    assert (r.p, r.q, r.r) == (-0.000018, 0.001122, -0.000551)
    assert r.t_rx == 3.0 and math.isnan(r.t_sample)


def test_ins_samples():
    p = VectorNavParser()
    r1, r2 = p.feed(INS1 + INS2, 0.0)
    assert (r1.t_sample, r1.week, r1.status_raw, r1.status) == (224159.474991, 2048, "8085", 0x8085)
    assert (r1.yaw, r1.pitch, r1.roll) == (R(-149.042), R(13.639), R(10.915))
    assert (r1.lat, r1.lon, r1.alt) == (40.09623362, -88.20139124, 204.179)
    assert (r1.v_n, r1.v_e, r1.v_d) == (0.023, 0.007, -0.248)
    assert (r1.att_unc, r1.pos_unc, r1.vel_unc) == (R(20.5), 2.5, 0.20)
    assert (r2.t_sample, r2.week, r2.status_raw, r2.status) == (125176.941097, 2332, "8206", 0x8206)
    assert (r2.lat, r2.lon, r2.alt, r2.v_d) == (51.51992529, -0.11006359, 89.216, -0.125)
    assert p.counters["frames_ok"] == 2


def test_status_not_hex_kept_raw():
    line = vn.nmea_wrap("VNINS,1.0,2000,ZZ12,0,0,0,0,0,0,0,0,0,0,0,0")
    (r,) = VectorNavParser().feed(line, 0.0)
    assert r.status_raw == "ZZ12" and r.status == -1


def test_replies_are_non_data():
    p = VectorNavParser()
    assert p.feed(REPLIES, 0.0) == []
    assert p.counters["non_data"] == 3 and p.counters["frames_ok"] == 0 and p.counters["checksum_errors"] == 0
    q = VectorNavParser(emit_replies=True)
    recs = q.feed(REPLIES + YMR, 0.0)
    assert [r.command for r in recs[:3]] == ["RRG", "WRG", "RRG"]
    assert recs[0].fields == ("01", "VN-200T-CR") and q.counters["frames_ok"] == 1


def test_crc16_form_and_bad_checksums():
    body = INS1[1 : INS1.index(b"*")]
    crc_line = b"$" + body + b"*%04X\r\n" % binascii.crc_hqx(body, 0)
    p = VectorNavParser()
    (r,) = p.feed(crc_line, 0.0)
    assert r == VectorNavParser().feed(INS1, 0.0)[0]
    bad_crc = b"$" + body + b"*%04X\r\n" % (binascii.crc_hqx(body, 0) ^ 1)
    assert p.feed(bad_crc + INS1.replace(b"*6F", b"*6E") + INS1.replace(b"*6F", b""), 0.0) == []
    assert p.counters["checksum_errors"] == 3


def test_unchecked_xx():
    line = b"$VNWRG,07,40*XX\r\n"
    p = VectorNavParser()
    assert p.feed(line, 0.0) == [] and p.counters["checksum_errors"] == 1
    q = VectorNavParser(accept_unchecked=True)
    assert q.feed(line, 0.0) == [] and q.counters["non_data"] == 1


def test_field_count_and_unknown():
    p = VectorNavParser()
    assert p.feed(vn.nmea_wrap("VNYMR,1,2,3"), 0.0) == []
    assert p.feed(vn.nmea_wrap("VNQTN,0,0,0,1"), 0.0) == []
    assert p.counters["length_errors"] == 1 and p.counters["unknown_ids"] == 1


def test_encoders_reproduce_samples():
    assert (
        vn.encode_vnymr(
            R(100.949),
            R(-7.330),
            R(0.715),
            -0.0049e-4,
            -0.2449e-4,
            0.5397e-4,
            -1.258,
            -0.100,
            -9.701,
            -0.000018,
            0.001122,
            -0.000551,
        )
        == YMR
    )
    assert (
        vn.encode_vnins(
            224159.474991,
            2048,
            0x8085,
            R(-149.042),
            R(13.639),
            R(10.915),
            40.09623362,
            -88.20139124,
            204.179,
            0.023,
            0.007,
            -0.248,
            R(20.5),
            2.5,
            0.20,
        )
        == INS1
    )
    assert (
        vn.encode_vnins(
            125176.941097,
            2332,
            0x8206,
            R(82.014),
            R(0.014),
            R(1.063),
            51.51992529,
            -0.11006359,
            89.216,
            -0.001,
            -0.008,
            -0.125,
            R(3.9),
            1.2,
            0.10,
        )
        == INS2
    )


@pytest.mark.parametrize("crc16", [False, True])
def test_round_trip(crc16):
    vals = dict(
        t_sample=604799.123456,
        week=2400,
        status=0x0ABC,
        yaw=R(-179.9994),
        pitch=R(45.1234),
        roll=R(-89.9),
        lat=-45.123456789,
        lon=179.987654321,
        alt=-12.3456,
        v_n=-123.4567,
        v_e=0.0004,
        v_d=9.9999,
        att_unc=R(0.5),
        pos_unc=1.2,
        vel_unc=0.05,
    )
    (r,) = VectorNavParser().feed(vn.encode_vnins(**vals, crc16=crc16), 0.0)
    assert r.week == 2400 and r.status == 0x0ABC and r.status_raw == "0ABC"
    assert abs(r.t_sample - vals["t_sample"]) < 1e-9
    for k in ("yaw", "pitch", "roll"):
        assert abs(getattr(r, k) - vals[k]) <= R(0.0005) + 1e-12
    assert abs(r.lat - vals["lat"]) <= 5e-9 + 1e-12 and abs(r.lon - vals["lon"]) <= 5e-9 + 1e-12
    for k in ("alt", "v_n", "v_e", "v_d"):
        assert abs(getattr(r, k) - vals[k]) <= 5e-4 + 1e-12
    y = dict(
        yaw=R(12.3456),
        pitch=R(-1.0),
        roll=R(2.0),
        mag_x=0.3e-4,
        mag_y=-0.12345e-4,
        mag_z=0.5e-4,
        a_x=0.1234,
        a_y=-9.8066,
        a_z=3.0,
        p=0.0000123,
        q=-1.2345678,
        r=0.5,
    )
    (m,) = VectorNavParser().feed(vn.encode_vnymr(**y, crc16=crc16), 0.0)
    assert abs(m.yaw - y["yaw"]) <= R(0.0005) + 1e-12 and abs(m.mag_y - y["mag_y"]) <= 0.5e-8 + 1e-15
    assert abs(m.a_y - y["a_y"]) <= 5e-4 + 1e-12 and abs(m.q - y["q"]) <= 5e-7 + 1e-12
