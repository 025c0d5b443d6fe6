"""Short run of tools/fuzz_parsers.py (the full run is a benchmark script)."""

import importlib.util
import pathlib

_PATH = pathlib.Path(__file__).resolve().parents[2] / "tools" / "fuzz_parsers.py"


def _load():
    spec = importlib.util.spec_from_file_location("fuzz_parsers", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fuzz_short_run():
    fz = _load()
    results = fz.run(frames=20_000, seed=7)
    assert [r["kind"] for r in results] == list(fz.KINDS)
    for r in results:
        assert r["ok"], fz._fmt(r)
        assert r["expected"] > 2000 and r["recovered"] >= r["expected"] - r["missed_explained"]
        assert r["counters"]["checksum_errors"] > 0 and r["counters"]["resync_bytes"] > 0
        assert r["counters"]["internal_errors"] == 0
        if r["kind"] != "aimms":  # line framing: nothing may be lost at all
            assert r["recovered"] == r["expected"]


def test_aligner_detects_a_loss():
    # The checker itself must be able to fail: drop one expected frame.
    fz = _load()
    al = fz._Aligner()
    al.add_expected([("P", i) for i in range(10)])
    al.begin_read(False)
    for i in range(10):
        if i != 4:
            al.output(("P", i))
    al.end_read()
    al.finish()
    assert al.missed_unexplained == 1 and al.recovered == 9


def test_out_of_range_frames_never_pass_as_valid():
    """Valid-checksum frames carrying out-of-range values (every range-checked field of every
    format, the time fields too): none passes as valid."""
    fz = _load()
    total = 0
    for kind in fz.KINDS:
        r = fz.fuzz_out_of_range(kind, per_field=3, seed=7)
        assert r["passed"] == 0 and r["internal_errors"] == 0, fz._fmt_oor(r)
        assert r["rejected_parser"] > 0 and r["fed"] > 50
        if kind in ("vectornav", "pscan", "novatel"):
            assert r["rejected_stamp"] > 0
        total += r["fed"]
    assert total > 500


def test_out_of_range_checker_can_fail(monkeypatch):
    # without the VNINS range checks the same frames pass: the count is real
    fz = _load()
    from wind_node.io.parsers import vectornav

    monkeypatch.setattr(vectornav.VnINS, "_checks", ())
    r = fz.fuzz_out_of_range("vectornav", per_field=3, seed=7)
    assert r["passed"] > 50


def test_records_with_fields_set_to_nan_are_keyed():
    """A corrupted frame that passes its checksum can carry an out-of-range value, which the
    parser sets to NaN (counted): the fuzzer's record keys must take it (a 10^6-frame run ended
    in ValueError on round(nan) before)."""
    import math
    import random

    fz = _load()
    for kind, (cls, mkpool, keyf, _rich) in fz.SPEC.items():
        frame, _key = mkpool(random.Random(3))[0]
        recs = cls().feed(frame, 0.0)
        assert recs, kind
        rec = recs[0]
        floats = {f: math.nan for f, v in zip(rec._fields, rec) if isinstance(v, float)}
        assert floats, kind
        assert keyf(rec._replace(**floats)) is not None, kind
