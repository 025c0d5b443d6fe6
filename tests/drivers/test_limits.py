"""Values that cannot be physical, in frames whose checksum holds, are rejected and counted at
every parser (the issue's values: latitude 999, yaw 1e30 deg, roll 1e6 deg, velocities +-inf,
p -1e30, T -999 C, week -7); in-range values next to them are kept."""

import math

import pytest

from wind_node.io.parsers import aimms, nmea, novatel, probe_scan, vectornav
from wind_node.io.parsers.framing import nmea_wrap
from wind_node.physics.limits import LIMITS, in_range, value_in_range

R = math.radians


def feed_one(parser, frame):
    recs = parser.feed(frame, 1.0)
    return recs, parser.counters


def vnins(**over):
    f = dict(
        tow="1000.000000",
        week="2300",
        status="0002",
        yaw="+010.000",
        pitch="+002.000",
        roll="-003.000",
        lat="+45.00000000",
        lon="+007.00000000",
        alt="+01000.000",
        vn="+050.000",
        ve="-002.000",
        vd="+000.500",
        au="00.1",
        pu="01.0",
        vu="0.10",
    )
    f.update(over)
    return nmea_wrap("VNINS," + ",".join(f.values()), crc16=True)


@pytest.mark.parametrize(
    "field,value,name",
    [
        ("lat", "+999.00000000", "lat"),
        ("yaw", "1e30", "yaw"),
        ("roll", "1e6", "roll"),
        ("vn", "inf", "v_n"),
        ("ve", "-inf", "v_e"),
        ("alt", "-1e30", "alt"),
    ],
)
def test_vectornav_out_of_range_value_rejected(field, value, name):
    p = vectornav.VectorNavParser()
    (r,), c = feed_one(p, vnins(**{field: value}))
    assert math.isnan(getattr(r, name)) and c["out_of_range"] == 1 and p.rejected_fields == {name: 1}
    assert r.pitch == R(2.0) and r.t_sample == 1000.0  # the frame's other values are kept


def test_vectornav_week_out_of_range_rejects_the_frame():
    p = vectornav.VectorNavParser()
    recs, c = feed_one(p, vnins(week="-7"))
    assert recs == [] and c["out_of_range"] == 1 and c["frames_ok"] == 0 and p.rejected_fields == {"week": 1}
    recs, c = feed_one(p, vnins())
    assert len(recs) == 1 and c["frames_ok"] == 1  # the next good frame decodes


def test_vectornav_ymr_rates_and_accelerations():
    p = vectornav.VectorNavParser()
    f = vectornav.encode_vnymr(
        0.1, 0.2, 0.3, 1e-5, 2e-5, 3e-5, 0.0, 0.0, -9.8, 0.01, 100.0, 0.03
    )  # q 100 rad/s
    (r,), c = feed_one(p, f)
    assert math.isnan(r.q) and r.p == 0.01 and c["out_of_range"] == 1


def test_nmea_out_of_range():
    p = nmea.NmeaParser()
    # lat 999 deg with a valid checksum: rejected (NaN), the longitude and altitude kept
    body = "GPGGA,120000.00,99900.000,N,00800.000,E,1,08,1.0,300.0,M,47.0,M,,"
    (g,), c = feed_one(p, nmea_wrap(body))
    assert math.isnan(g.lat) and g.lon == 8.0 and g.alt == 347.0 and p.rejected_fields["lat"] == 1
    (h,), _ = feed_one(p, nmea_wrap("GPHDT,1e30,T"))
    assert math.isnan(h.heading)
    (v,), _ = feed_one(p, nmea_wrap("GPVTG,1e30,T,,M,1e9,N,,K,A"))
    assert math.isnan(v.course) and math.isnan(v.speed)  # course checked before the modulo
    (a,), _ = feed_one(p, nmea.encode_pashr(1.0, R(10), R(1e6), R(2)))
    assert math.isnan(a.roll) and a.pitch == R(2)
    assert p.counters["out_of_range"] == 4  # frames; the VTG had two


def test_pscan_out_of_range_channels():
    p = probe_scan.ProbeScanParser()
    (s,), c = feed_one(p, nmea_wrap("PSCAN,1,0.010000,-1e30,4500.000,12.500,-3.250,-999.000,0.4500"))
    assert math.isnan(s.p_si) and math.isnan(s.T_total) and s.q_ci == 4500.0 and s.dp_alpha == 12.5
    assert c["out_of_range"] == 1 and p.rejected_fields == {"p_si": 1, "T_total": 1}
    (s,), _ = feed_one(p, nmea_wrap("PSCAN,2,0.020000,70000.00,inf,12.500,-3.250,15.000,7.0"))
    assert math.isnan(s.q_ci) and math.isnan(s.rh) and s.T_total == pytest.approx(288.15)


def test_novatel_out_of_range():
    p = novatel.NovatelParser()
    f = novatel.encode_inspvasa(2300, 1000.0, 999.0, 7.0, 1000.0, float("inf"), 0.0, 0.0, 0.0, 0.0, R(1e30))
    (r,), c = feed_one(p, f)
    assert math.isnan(r.lat) and math.isnan(r.v_n) and math.isnan(r.azimuth) and r.lon == 7.0
    recs, c = feed_one(p, novatel.encode_inspvasa(-7, 1000.0, 45.0, 7.0, 1000.0, 0, 0, 0, 0, 0, 0))
    assert recs == [] and p.rejected_fields["week"] == 1


def test_aimms_out_of_range():
    p = aimms.AimmsParser()
    # lat a float32 on the wire: 999 fits the field; heading 600 deg fits int16 /50
    f = aimms.encode_state(100, lat=999.0, lon=7.0, alt=1000, heading=R(600.0), tas=80.0)
    (r,), c = feed_one(p, f)
    assert math.isnan(r.lat) and math.isnan(r.heading) and r.lon == 7.0 and r.tas == 80.0
    f = aimms.encode_met(100, 273.15 - 99.0, 0.5, 80000.0, 1.0, 2.0)  # -99 C: still physical
    (m,), c = feed_one(p, f)
    assert m.temperature == pytest.approx(174.15) and c["out_of_range"] == 1


def test_limits_table_is_consistent():
    for name, lim in LIMITS.items():
        assert lim.lo < lim.hi and lim.unit and lim.why, name
        assert value_in_range(name, lim.lo) and value_in_range(name, lim.hi)
        assert not value_in_range(name, float("nan")) and not value_in_range(name, float("inf"))
    assert list(in_range("lat", [0.0, 90.0, 90.0001, float("nan"), -float("inf")])) == [
        True,
        True,
        False,
        False,
        False,
    ]


def test_hdg_true_heading_from_deviation_and_variation():
    p = nmea.NmeaParser()
    # sensor 98.3, deviation 1.5 E, variation 12.6 W: true = 98.3 + 1.5 - 12.6 = 87.2 deg
    (h,), _ = feed_one(p, nmea_wrap("HCHDG,98.3,1.5,E,12.6,W"))
    assert isinstance(h, nmea.NmeaHDG) and h.talker == "HC"
    assert h.heading == pytest.approx(R(87.2), abs=1e-12)
    assert h.deviation == R(1.5) and h.variation == R(-12.6)
    (h,), _ = feed_one(p, nmea_wrap("HCHDG,359.0,,,2.0,E"))  # deviation empty: compensated compass
    assert h.heading == pytest.approx(R(1.0), abs=1e-12)
    (h,), _ = feed_one(p, nmea_wrap("HCHDG,45.0,0.0,E,,"))  # no variation: no true heading
    assert math.isnan(h.heading) and h.heading_sensor == R(45.0)
    assert nmea.encode_hdg(R(98.3), R(1.5), R(-12.6)) == nmea_wrap("HCHDG,98.3,1.5,E,12.6,W")


def test_gga_without_geoid_separation_keeps_its_altitude():
    line = b"$GPGGA,204132.10,4205.733715,N,08802.040978,W,2,08,1.0,221.921,M,,,3,0138*15\r\n"  # OxTS, rst39
    p = nmea.NmeaParser()
    (g,), c = feed_one(p, line)
    assert (
        g.alt == 221.921 and g.alt_msl == 221.921 and g.undulation_assumed and c["no_geoid_separation"] == 1
    )
    (g,), _ = feed_one(nmea.NmeaParser(geoid_separation_m=-33.83), line)  # the local value, if known
    assert g.alt == pytest.approx(221.921 - 33.83, abs=1e-9) and g.undulation == -33.83
    with pytest.raises(ValueError):
        nmea.NmeaParser(geoid_separation_m=1e6)


def _inspva_with_percent_in_header():
    # a long-header INSPVAA whose port field carries a '%' (a NovAtel-format receiver's port name)
    body = (
        b"INSPVAA,COM%1,0,67.5,FINESTEERING,2209,490558.000,02000020,18bc,16809;2209,490558.000000000,"
        b"51.15043714042,-114.03067871718,1080.3548,0.0051,-0.0014,-0.0012,-0.296402993,0.311887972,"
        b"157.992156267,INS_SOLUTION_GOOD"
    )
    return b"#" + body + b"*%08x\r\n" % novatel.novatel_crc32(body)


def test_novatel_percent_inside_a_header_field_is_no_frame_start():
    line = _inspva_with_percent_in_header()
    for chunks in ([line], [line[:20], line[20:]], [bytes([b]) for b in line]):
        p = novatel.NovatelParser()
        recs = [r for ch in chunks for r in p.feed(ch, 0.0)]
        assert len(recs) == 1 and recs[0].lat == 51.15043714042, p.counters
        assert p.counters["resync_bytes"] == 0 and p.counters["checksum_errors"] == 0
    # after garbage without a line end, and with a broken line before it
    p = novatel.NovatelParser()
    recs = p.feed(b"\x00garbage%junk" + line[:30] + b"\r\n" + line, 0.0)
    assert len(recs) == 1 and p.counters["frames_ok"] == 1
    # a broken line that holds an inner '%': the '%' is taken as a new start, and fails too
    bad = line.replace(b"51.15", b"51.16")
    p = novatel.NovatelParser()
    assert p.feed(bad + line, 0.0)[0].lat == 51.15043714042 and p.counters["frames_ok"] == 1
    assert p.counters["checksum_errors"] == 1
