"""NMEA 0183 sentences: the vendor samples of serial-formats.md §6 decoded exactly."""

import functools
import math
import operator

import pytest

from wind_node.io.parsers import nmea
from wind_node.io.parsers.nmea import NmeaParser

R = math.radians
HDT = b"$GPHDT,74.20,T*34\r\n"
VTG = b"$GPVTG,147.44,T,164.31,M,0.26,N,0.49,K,D*2C\r\n"
GGA = b"$GPGGA,195959.00,1541.31258893,N,05130.51204125,W,2,06,1.5,9.2,M,-37.6,M,4.0,0138*7E\r\n"
GST = b"$GPGST,195959.00,0.30,0.36,0.26,283.74,0.26,0.36,0.68*68\r\n"
PASHR = b"$PASHR,163029.000,158.09,T,-0.30,+0.31,+0.01,0.029,0.029,0.059,1,1*3B\r\n"
# Ashtech ATT: Spectra ProFlex 800 reference manual p.515 example, UHDAS diagnostics page.
ATT1 = b"$PASHR,ATT,310080.0,248.57,+04.22,,0.0027,0.0000,0*2B\r\n"
ATT2 = b"$PASHR,ATT,88536.0000,345.9640,0.0390,-0.9052,0.0024,0.0144,0*0E\r\n"


def one(line):
    p = NmeaParser()
    recs = p.feed(line, 7.0)
    assert len(recs) == 1, p.counters
    assert p.counters["frames_ok"] == 1
    return recs[0]


def xor_ref(body: bytes) -> int:
    return functools.reduce(operator.xor, body, 0)


def wrap_ref(body: str) -> bytes:
    return b"$%s*%02X\r\n" % (body.encode(), xor_ref(body.encode()))


def test_hdt():
    r = one(HDT)
    assert isinstance(r, nmea.NmeaHDT) and r.talker == "GP" and r.t_rx == 7.0
    assert r.heading == R(74.20) and math.isnan(r.t_sample)


def test_vtg():
    r = one(VTG)
    assert r.course == R(147.44) and r.course_mag == R(164.31)
    assert r.speed == pytest.approx(0.26 * 1852 / 3600, rel=1e-15) and r.mode == "D"


def test_gga():
    r = one(GGA)
    assert r.t_sample == 19 * 3600 + 59 * 60 + 59.0
    assert r.lat == pytest.approx(15 + 41.31258893 / 60, abs=1e-13)
    assert r.lon == pytest.approx(-(51 + 30.51204125 / 60), abs=1e-13)
    assert (r.quality, r.n_sat, r.hdop) == (2, 6, 1.5)
    assert (r.alt_msl, r.undulation) == (9.2, -37.6)
    assert r.alt == pytest.approx(9.2 - 37.6, abs=1e-12)  # ellipsoidal = MSL + undulation
    assert (r.age, r.station, r.talker) == (4.0, "0138", "GP")


def test_gst():
    r = one(GST)
    assert r.t_sample == 71999.0
    assert (r.rms, r.semi_major, r.semi_minor) == (0.30, 0.36, 0.26)
    assert r.orientation == R(283.74)
    assert (r.lat_sigma, r.lon_sigma, r.alt_sigma) == (0.26, 0.36, 0.68)


def test_pashr_novatel():
    r = one(PASHR)
    assert isinstance(r, nmea.NmeaPASHR)
    assert r.t_sample == 16 * 3600 + 30 * 60 + 29.0
    assert r.heading == R(158.09) and r.heading_true
    assert r.roll == R(-0.30) and r.pitch == R(0.31) and r.heave == 0.01
    assert (r.roll_sigma, r.pitch_sigma, r.heading_sigma) == (R(0.029), R(0.029), R(0.059))
    assert (r.gnss_quality, r.ins_status) == (1, 1)


def test_pashr_ashtech_att():
    r = one(ATT1)
    assert isinstance(r, nmea.NmeaPashrAtt)
    assert r.t_sample == 310080.0 and r.heading == R(248.57) and r.pitch == R(4.22)
    assert math.isnan(r.roll) and (r.mrms, r.brms, r.reset) == (0.0027, 0.0, 0)
    r = one(ATT2)
    assert (r.t_sample, r.heading, r.pitch, r.roll) == (88536.0, R(345.9640), R(0.0390), R(-0.9052))
    assert (r.mrms, r.brms) == (0.0024, 0.0144)


def test_other_pashr_replies_unknown():
    p = NmeaParser()
    assert p.feed(wrap_ref("PASHR,POS,0,09,123456.00,4807.038,N,01131.000,E"), 0.0) == []
    assert p.counters["unknown_ids"] == 1


@pytest.mark.parametrize("talker", ["GN", "IN", "GL", "GA"])
def test_talker_independent(talker):
    body = GGA[3 : GGA.index(b"*")].decode()
    r = one(wrap_ref(talker + body))
    assert r.talker == talker and r == one(GGA)._replace(talker=talker)


def test_all_in_one_stream_lf_only_and_unknown():
    stream = HDT + VTG.replace(b"\r\n", b"\n") + wrap_ref("GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1") + GGA
    p = NmeaParser()
    recs = p.feed(stream, 0.0)
    assert [type(r).__name__ for r in recs] == ["NmeaHDT", "NmeaVTG", "NmeaGGA"]
    assert p.counters["unknown_ids"] == 1


def test_missing_and_wrong_checksum():
    p = NmeaParser()
    assert p.feed(b"$GPHDT,74.20,T\r\n$GPHDT,74.20,T*35\r\n$GPHDT,74.20,T*3\r\n", 0.0) == []
    assert p.counters["checksum_errors"] == 3 and p.counters["frames_ok"] == 0


def test_empty_fields_nan():
    r = one(wrap_ref("GPGGA,,,,,,0,00,,,M,,M,,"))
    assert r.quality == 0 and r.n_sat == 0
    assert all(math.isnan(x) for x in (r.t_sample, r.lat, r.lon, r.alt, r.hdop, r.age))


def test_bad_fields_parse_error():
    p = NmeaParser()
    assert p.feed(wrap_ref("GPGGA,195959.00,1541.3,X,05130.5,W,2,06,1.5,9.2,M,-37.6,M,,"), 0.0) == []
    assert p.feed(wrap_ref("GPGGA,256060.00,1541.3,N,05130.5,W,2,06,1.5,9.2,M,-37.6,M,,"), 0.0) == []
    assert p.feed(wrap_ref("GPHDT,abc,T"), 0.0) == []
    assert p.counters["parse_errors"] == 3


def test_too_long():
    p = NmeaParser(max_len=82)
    assert p.feed(GGA, 0.0) == []  # the NOAA GGA is 86 characters: over the nominal 82
    assert p.counters["too_long"] == 1
    assert len(NmeaParser().feed(GGA, 0.0)) == 1  # default max_len 128


def test_encoders_reproduce_vendor_sentences():
    assert nmea.encode_hdt(R(74.20)) == HDT
    assert (
        nmea.encode_pashr(59429.0, R(158.09), R(-0.30), R(0.31), 0.01, R(0.029), R(0.029), R(0.059), 1, 1)
        == PASHR
    )


def test_encoder_round_trips():
    p = NmeaParser()
    lat, lon = -33.123456789, 151.987654321
    (g,) = p.feed(
        nmea.encode_gga(
            86399.99, lat, lon, 1234.5678, undulation=22.25, quality=4, n_sat=17, hdop=0.7, talker="GN"
        ),
        0.0,
    )
    assert g.t_sample == pytest.approx(86399.99, abs=1e-9) and g.talker == "GN"
    assert abs(g.lat - lat) <= 0.5e-8 / 60 + 1e-12 and abs(g.lon - lon) <= 0.5e-8 / 60 + 1e-12
    assert abs(g.alt - 1234.5678) <= 1e-3 and g.undulation == 22.25 and (g.quality, g.n_sat) == (4, 17)
    (v,) = p.feed(nmea.encode_vtg(R(359.996), 123.456), 0.0)  # rounds to 360.00 -> wraps to 0
    assert v.course == pytest.approx(0.0, abs=1e-12) and abs(v.speed - 123.456) <= 0.0005 * 1852 / 3600 + 1e-9
    (h,) = p.feed(nmea.encode_hdt(R(-10.0)), 0.0)
    assert h.heading == pytest.approx(R(350.0))
    (s,) = p.feed(nmea.encode_gst(12.5, 1.1, 2.2, 3.3, R(45.0), 0.4, 0.5, 0.6), 0.0)
    assert (s.t_sample, s.rms, s.semi_major, s.orientation, s.alt_sigma) == (12.5, 1.1, 2.2, R(45.0), 0.6)
    (a,) = p.feed(nmea.encode_pashr(1.0, R(10), R(-5.5), R(2.25), heave=-0.3, ins_status=None), 0.0)
    assert (a.roll, a.pitch, a.heave, a.ins_status) == (R(-5.5), R(2.25), -0.3, -1)
    assert math.isnan(a.roll_sigma)
    assert p.counters["frames_ok"] == 5


def test_latlon_minute_rounding_carry():
    # 59.9999999999 minutes must carry into the degrees, not print "60.00000000".
    line = nmea.encode_gga(0.0, 10.99999999999, -1e-11, 0.0)
    assert b",1100.00000000,N," in line and b",00000.00000000,W," in line
    (g,) = NmeaParser().feed(line, 0.0)
    assert g.lat == 11.0


def test_an_impossible_geoid_separation_or_msl_altitude_gives_no_height():
    """The height is MSL + separation: a separation of 500 m (Earth's: -106..+85 m) or an MSL
    altitude of 30 050 m is NaN and counted, and so is the sum, which alone passed its range
    (8500 m beside neighbours at 7980 m; 29 950 m)."""
    p = nmea.NmeaParser()
    (good,) = p.feed(nmea.encode_gga(3600.0, 48.0, 11.0, 8027.0, undulation=47.0), 0.0)
    assert good.alt == pytest.approx(8027.0, abs=1e-3)
    for alt, und in ((8500.0, 500.0), (29950.0, -100.0)):
        before = p.counters["out_of_range"]
        (r,) = p.feed(nmea.encode_gga(3600.0, 48.0, 11.0, alt, undulation=und), 0.0)
        assert math.isnan(r.alt), (alt, und, r)
        assert p.counters["out_of_range"] == before + 1
