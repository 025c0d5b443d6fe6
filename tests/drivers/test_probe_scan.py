"""$PSCAN (windcomp's ASSUMED probe-scan format): decode, sequence, round trip."""

import functools
import math
import operator

import pytest

from wind_node.io.parsers import probe_scan as ps
from wind_node.io.parsers.probe_scan import ProbeScanParser


def line(body: str) -> bytes:
    return b"$%s*%02X\r\n" % (body.encode(), functools.reduce(operator.xor, body.encode(), 0))


def test_marked_assumed():
    assert "ASSUMED" in ps.__doc__ and "ASSUMED" in ps.PSCAN_FORMAT_DOC
    assert "NOT from a vendor document" in ps.PSCAN_FORMAT_DOC


def test_decode_hand_written_line():
    (r,) = ProbeScanParser().feed(
        line("PSCAN,17,12.340000,70000.00,4500.000,12.500,-3.250,15.000,0.4500"), 2.0
    )
    assert (r.seq, r.t_sample, r.t_rx) == (17, 12.34, 2.0)
    assert (r.p_si, r.q_ci, r.dp_alpha, r.dp_beta) == (70000.0, 4500.0, 12.5, -3.25)
    assert r.T_total == pytest.approx(288.15, abs=1e-12) and r.rh == 0.45 and r.gap == 1


def test_empty_field_is_missing_channel():
    (r,) = ProbeScanParser().feed(line("PSCAN,1,0.01,70000.00,4500.000,,,,"), 0.0)
    assert math.isnan(r.dp_alpha) and math.isnan(r.T_total) and math.isnan(r.rh)


def test_sequence_counter():
    p = ProbeScanParser()
    seqs = [65533, 65534, 65535, 0, 1, 4, 4, 5, 100, 2]
    recs = p.feed(b"".join(ps.encode_pscan(s, s * 0.01, 7e4, 4e3, 1, 2, 280, 0.5) for s in seqs), 0.0)
    assert [r.gap for r in recs] == [1, 1, 1, 1, 1, 3, 0, 1, 95, (2 - 100) % 65536]
    c = p.counters
    assert (c["dropped_scans"], c["seq_duplicates"], c["seq_resets"]) == (2 + 94, 1, 1)


def test_round_trip_resolution():
    v = dict(
        seq=70000,
        t_sample=123456.7890123,
        p_si=101325.456,
        q_ci=12345.6789,
        dp_alpha=-1234.5678,
        dp_beta=0.0004,
        T_total=250.1234,
        rh=0.98765,
    )
    (r,) = ProbeScanParser().feed(ps.encode_pscan(**v), 0.0)
    assert r.seq == 70000 % 65536
    assert abs(r.t_sample - v["t_sample"]) <= 5e-7
    assert abs(r.p_si - v["p_si"]) <= 0.005 + 1e-9
    for k in ("q_ci", "dp_alpha", "dp_beta", "T_total"):
        assert abs(getattr(r, k) - v[k]) <= 5e-4 + 1e-9, k
    assert abs(r.rh - v["rh"]) <= 5e-5 + 1e-12


def test_wrong_field_count_and_bad_seq():
    p = ProbeScanParser()
    assert p.feed(line("PSCAN,1,0.01,70000.00"), 0.0) == []
    assert p.feed(line("PSCAN,-1,0.01,1,2,3,4,5,0.5"), 0.0) == []
    assert p.feed(line("PSCAN,x,0.01,1,2,3,4,5,0.5"), 0.0) == []
    assert p.counters["length_errors"] == 1 and p.counters["parse_errors"] == 2
