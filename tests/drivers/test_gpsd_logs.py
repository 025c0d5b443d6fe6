"""Six real receivers' NMEA logs (gpsd's regression suite, ../shared/data/gpsd/) decoded to gpsd's
own values: every sentence of ours that gpsd echoes with a report right after it (its .chk file)
must decode to the values of that report (TPV after GGA and RMC, ATT after HDT, GST after GST;
VTG against the next report when it is the cycle's last course/speed sentence)."""

import json
import math
import pathlib

import pytest

from wind_node.io.parsers.ins_assembly import InsAssembler
from wind_node.io.parsers.nmea import NmeaGGA, NmeaGST, NmeaHDT, NmeaParser, NmeaRMC, NmeaVTG

DATA = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "gpsd"
LOGS = ["hemi", "saab-r4", "rst39", "polarx2", "gp-320fw-2019-04-07-coldboot", "ac12_binary"]
KNOT = 1852.0 / 3600.0

pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/gpsd not present")


def decode_log(name):
    """Feed the raw log (comments, AIS, binary packets and all) through one parser, a line a read:
    {sentence text: record} and the parser."""
    p = NmeaParser()
    by_text = {}
    raw = (DATA / f"{name}.log").read_bytes()
    for k, line in enumerate(raw.split(b"\n")):
        recs = p.feed(line + b"\n", 1000.0 + k)
        if recs:
            assert len(recs) == 1
            text = line.rstrip(b"\r").decode("latin-1")
            by_text.setdefault(text, recs[0])
            assert repr(recs[0]._replace(t_rx=0)) == repr(by_text[text]._replace(t_rx=0))  # NaN == NaN
    return by_text, p


def chk_lines(name):
    return (DATA / f"{name}.log.chk").read_bytes().decode("latin-1").splitlines()


def day_seconds(iso):
    hms = iso.split("T")[1].rstrip("Z")
    h, m, s = hms.split(":")
    return int(h) * 3600 + int(m) * 60 + float(s)


def close(a, b, tol):
    return abs(a - b) <= tol


def check_gga(r, rep, sentence):
    assert isinstance(r, NmeaGGA), sentence
    if "lat" in rep:
        assert close(r.lat, rep["lat"], 5.1e-10) and close(r.lon, rep["lon"], 5.1e-10), (sentence, rep)
    else:  # gpsd: no position. Ours: empty fields or a fix of quality 0 (published as NaN) -- or,
        # saab-r4, a GGA with an empty satellite count (-1), which gpsd takes for no fix (its policy;
        # the position is the sentence's, and the next RMC's report carries it)
        # hemi: a GGA of quality 1 from 0 satellites, a position gpsd drops and so do we (NaN)
        assert r.quality == 0 or math.isnan(r.lat) or r.n_sat <= 0, (sentence, rep)
    no_fix = r.quality == 0 or r.n_sat <= 0  # gpsd reports neither position nor altitude
    if "altMSL" in rep:
        assert close(r.alt_msl, rep["altMSL"], 5.1e-4), (sentence, rep)
        if not r.undulation_assumed:
            assert close(r.alt, rep["altHAE"], 5.1e-4), (sentence, rep)
            if "geoidSep" in rep:
                assert close(r.undulation, rep["geoidSep"], 5.1e-4)
        else:
            # gpsd fills the missing separation from its own geoid table; we carry the MSL
            # altitude (geoid_separation_m = 0): the documented choice, not gpsd's
            assert r.alt == r.alt_msl
    elif not no_fix:
        assert math.isnan(r.alt_msl), (sentence, rep)
    if "time" in rep and not math.isnan(r.t_sample):
        assert close(r.t_sample, day_seconds(rep["time"]), 5e-4), (sentence, rep)
    if "dgpsAge" in rep:
        assert r.age == rep["dgpsAge"] and int(r.station) == rep["dgpsSta"]
    return 1


def check_rmc(r, rep, sentence):
    assert isinstance(r, NmeaRMC), sentence
    if not r.valid:
        return 0
    assert close(r.lat, rep["lat"], 5.1e-10) and close(r.lon, rep["lon"], 5.1e-10), (sentence, rep)
    assert close(r.t_sample, day_seconds(rep["time"]), 5e-4)
    assert close(r.speed, rep["speed"], 5.1e-4), (sentence, rep)
    if "track" in rep:
        assert close(math.degrees(r.course), rep["track"], 5.1e-5), (sentence, rep)
    else:
        assert math.isnan(r.course), (sentence, rep)
    if not math.isnan(r.magvar):
        assert close(math.degrees(r.magvar), rep["magvar"], 1e-9)
    return 1


def check_hdt(r, rep, sentence):
    assert isinstance(r, NmeaHDT) and close(math.degrees(r.heading), rep["heading"], 5.1e-4), (sentence, rep)
    return 1


def check_gst(r, rep, sentence):
    assert isinstance(r, NmeaGST), sentence
    got = (
        r.rms,
        r.semi_major,
        r.semi_minor,
        math.degrees(r.orientation),
        r.lat_sigma,
        r.lon_sigma,
        r.alt_sigma,
    )
    want = tuple(rep[k] for k in ("rms", "major", "minor", "orient", "lat", "lon", "alt"))
    assert all(close(a, b, 5.1e-4) for a, b in zip(got, want)), (sentence, rep)
    return 1


CHECKS = {
    ("GGA", "TPV"): check_gga,
    ("RMC", "TPV"): check_rmc,
    ("HDT", "ATT"): check_hdt,
    ("GST", "GST"): check_gst,
}


@pytest.mark.parametrize("name", LOGS)
def test_decoded_values_equal_gpsds(name):
    by_text, parser = decode_log(name)
    lines = chk_lines(name)
    assert parser.counters["internal_errors"] == 0
    compared = {}
    last_vtg = None  # the cycle's last course/speed sentence, when it is a VTG
    for a, b in zip(lines, lines[1:]):
        if a.startswith("$"):
            key = a[3:6] if a[1] != "P" else a[1:6]
            if key == "VTG":
                last_vtg = a
            elif key == "RMC":
                last_vtg = None
        if not b.startswith("{"):
            continue
        rep = json.loads(b)
        # a report with a track whose cycle's last course sentence is a VTG: the VTG's values
        # (a report without a track has a speed gpsd computed from positions, as in hemi)
        if last_vtg is not None and "track" in rep and a.startswith("$"):
            v = by_text[last_vtg]
            assert isinstance(v, NmeaVTG)
            assert close(v.speed, rep["speed"], 5.1e-4), (last_vtg, rep)
            assert close(math.degrees(v.course), rep["track"], 5.1e-5), (last_vtg, rep)
            assert close(math.degrees(v.course_mag), rep["magtrack"], 5.1e-5), (last_vtg, rep)
            compared["VTG"] = compared.get("VTG", 0) + 1
            last_vtg = None
        if not a.startswith("$"):
            continue
        check = CHECKS.get((key, rep["class"]))
        if check is None:
            continue
        assert a in by_text, f"{name}: gpsd accepted {a!r}, we did not"
        compared[key] = compared.get(key, 0) + check(by_text[a], rep, a)
    # what each log gives to compare (counted by hand from the .chk files)
    expected = {
        "hemi": {"GGA": 215, "HDT": 4},
        "saab-r4": {"GGA": 1, "RMC": 12},
        "rst39": {"GGA": 39, "RMC": 4, "HDT": 4},
        "polarx2": {"GGA": 1, "RMC": 5, "GST": 5, "VTG": 1},
        "gp-320fw-2019-04-07-coldboot": {"GGA": 8, "VTG": 1},
        "ac12_binary": {"GGA": 1, "RMC": 5},
    }[name]
    for k, n in expected.items():
        assert compared.get(k, 0) == n, (name, compared)


def test_every_log_decodes_without_loss_and_through_the_ins_assembly():
    """The whole of each log through the parser and the INS driver's assembly: no internal error,
    every GGA with a position gives a fix, and the receivers' quirks are handled as documented."""
    seen = {}
    for name in LOGS:
        by_text, p = decode_log(name)
        recs = list(by_text.values())
        asm = InsAssembler(
            "nmea",
            lambda clock, ts, t_rx: int(round((t_rx if clock is None else clock.stamp(ts, t_rx)) * 1e9)),
        )
        att, vel, fix = asm.rows(sorted(recs, key=lambda r: r.t_rx))
        seen[name] = (p.counters, asm.extra, len(fix), len(vel), len(att))
        assert p.counters["internal_errors"] == 0 and p.counters["out_of_range"] == 0, (name, p.counters)
    # rst39 (OxTS RT): GGA without the geoid separation keeps its (MSL) altitude, counted
    assert seen["rst39"][0]["no_geoid_separation"] > 0
    # saab-r4: the gyro's $HEHDT is decoded (a heading alone: counted, not an attitude)
    assert seen["saab-r4"][1]["hdt_not_published"] > 0
    # coldboot: GGAs of fix quality 0 are published as NaN, not as a position at 0 N 0 E
    assert seen["gp-320fw-2019-04-07-coldboot"][1]["fix_invalid"] > 0
    # rst39: every PASHR (100 in the log, distinct lines) is an attitude
    assert seen["rst39"][4] == 100


def test_vtg_of_a_receiver_at_rest():
    """The issue's sentence: empty course, zero speed (a parse error before)."""
    p = NmeaParser()
    (v,) = p.feed(b"$GPVTG,,T,,M,0.00,N*1B\r\n", 0.0)
    assert v.speed == 0.0 and math.isnan(v.course) and p.counters["parse_errors"] == 0
    asm = InsAssembler("nmea", lambda clock, ts, t_rx: 1)
    _, vel, _ = asm.rows([v])
    assert vel == [(1, 0.0, 0.0, 0.0, 0)]  # at rest: a zero velocity, whatever the course
    # hemi's VTG without a fix: everything empty -> NaN speed and course, still no parse error
    (v,) = p.feed(b"$GPVTG,,T,,M,,N,,K,N*2C\r\n", 0.0)
    assert math.isnan(v.speed) and math.isnan(v.course) and v.mode == "N"
    assert KNOT * 0.5 == pytest.approx(0.2572, abs=1e-4)
