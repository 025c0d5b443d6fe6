"""Every reference/fast pair of the package, in one place, held equal on shared inputs.

A "twin" is a second implementation of a rule written for speed (compiled, scalar, closed form,
struct-packed). The reference is the readable one, checked elsewhere against papers, analytic
cases, the simulator or peers' tools; the twin is checked here against the reference, so a change
of the rule made in one place and not the other fails here. ``TWINS`` (below) lists every pair:
its name, the reference, the fast twin, the live path or command that runs the twin, and the
input-maker that turns each of the shared cases of ``CASES`` (random flight, NaN values, empty,
one sample, heading across 360 deg, gaps in the INS) into the twin's arguments, with the
comparison its contract promises. After the registry come the twins' own longer checks (moved here
from tests/physics/test_kernel.py, tests/calibration/test_calibration_fast_paths.py and
tests/diagnosis/test_diagnosis_fast_paths.py, asserts and tolerances unchanged).

Elsewhere, deeper checks of registered pairs: tests/physics/test_alignment.py (align_stream_one and
estimate_scan on 3000 random live windows, align_batch on 400 random batches), tests/msgs_adapters/test_one_sample.py (payloads with
the INS driver's marks), tests/calibration/test_uncertainty.py (covariance_one over a flight),
tests/calibration/test_calibration_fast_paths.py (the methods forked into a child).
"""

from __future__ import annotations

import itertools
import math
import warnings
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from msgs_adapters import cdr, one_sample
from msgs_adapters.convert import OUTPUT_TOPICS, PROBE_TOPICS, air_to_columns, streams_to_columns
from msgs_adapters.ros import SMALL_BATCH, fixed_encoder, header_doubles_encoder, small_codec
from msgs_adapters.topics import TOPICS, topic_spec
from wind_node.physics import alignment, covariance, kernel
from wind_node.physics import estimator as est
from wind_node.physics.installation import Installation

needs_kernel = pytest.mark.skipif(
    not kernel.available(), reason=f"numba kernel: {kernel.unavailable_reason()}"
)

T0_NS = 1_700_000_000 * 10**9
INST = Installation(
    lever_arm=(3.2, -2.5, 0.6),
    alpha_gain=0.78,
    alpha_offset_deg=2.5,
    beta_gain=1.04,
    beta_offset_deg=-0.3,
    static_error_poly=(30.0, 0.09, -4e-6, 1e-12),
    heading_offset_deg=1.5,
    pressure_delay_s=0.004,
)
SIGMAS = covariance.InputSigmas(alpha_rel=0.07, heading_deg=0.05, v_d=0.02)


# --- the shared cases ------------------------------------------------------------------------


def _streams(
    seed: int, n: int, nan: float = 0.0, heading_across_north: bool = False, gap: bool = False
) -> dict[str, dict[str, np.ndarray]]:
    """Physics streams of a recording (probe at 100 Hz, INS jittered around it, temperature and
    humidity at 10 Hz, fix at 20 Hz), ``t`` (s) and ``t_ns``; ``nan``: that fraction of the INS,
    humidity and probe values NaN; ``heading_across_north``: heading and roll sweep across
    their wrap; ``gap``: 0.3 s without INS in the middle."""
    rng = np.random.default_rng(seed)
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * 10_000_000
    probe = {
        "t_ns": t_ns,
        "t": t_ns / 1e9,
        "p_si": rng.uniform(6e4, 9e4, n),
        "q_ci": rng.uniform(2e3, 4e3, n),
        "dp_alpha": rng.normal(0, 300, n),
        "dp_beta": rng.normal(0, 300, n),
    }
    ti_ns = np.sort(t_ns + 3_000_000 + rng.integers(-1_000_000, 1_000_000, n))
    if gap and n > 100:
        ti_ns = np.concatenate((ti_ns[: n // 2 - 15], ti_ns[n // 2 + 15 :]))
    m = ti_ns.size
    if heading_across_north:
        heading = np.mod(2 * np.pi - 0.2 + np.linspace(0, 0.4, m), 2 * np.pi)
        roll = np.mod(np.pi - 0.05 + np.linspace(0, 0.1, m) + np.pi, 2 * np.pi) - np.pi
    else:
        heading = np.mod(np.cumsum(rng.normal(0.01, 0.2, m)), 2 * np.pi)
        roll = rng.normal(0, 0.3, m)
    att = {
        "t_ns": ti_ns,
        "t": ti_ns / 1e9,
        "roll": roll,
        "pitch": rng.normal(0, 0.1, m),
        "heading": heading,
        **{k: rng.normal(0, 0.1, m) for k in ("p", "q", "r")},
        **{k: rng.normal(0, 1.0, m) for k in ("a_x", "a_y", "a_z")},
    }
    vel = {
        "t_ns": ti_ns.copy(),
        "t": ti_ns / 1e9,
        "v_n": rng.normal(0, 60, m),
        "v_e": rng.normal(0, 60, m),
        "v_d": rng.normal(0, 2, m),
    }
    slow_ns = t_ns[::10] + 1_000_000
    tem = {"t_ns": slow_ns, "t": slow_ns / 1e9, "T_total": rng.uniform(260, 300, slow_ns.size)}
    hum = {"t_ns": slow_ns.copy(), "t": slow_ns / 1e9, "rh": rng.uniform(0, 1, slow_ns.size)}
    fix_ns = t_ns[::5].copy()
    fix = {
        "t_ns": fix_ns,
        "t": fix_ns / 1e9,
        "alt": rng.uniform(0, 3e3, fix_ns.size),
        "lat": rng.uniform(40, 50, fix_ns.size),
        "lon": rng.uniform(0, 10, fix_ns.size),
    }
    streams = {
        "probe": probe,
        "attitude": att,
        "velocity": vel,
        "temperature": tem,
        "humidity": hum,
        "fix": fix,
    }
    if nan:
        for s in (probe, att, vel, hum):
            for k, v in s.items():
                if k not in ("t", "t_ns") and v.size:
                    v[rng.random(v.size) < nan] = np.nan
    return streams


def _single() -> dict:
    """One probe scan and of every other stream the samples either side of its time (stamp less
    the pressure delay): one sample whose outputs are all finite."""
    s = _streams(4, 21)
    s["probe"] = {k: v[10:11] for k, v in s["probe"].items()}
    t = float(s["probe"]["t"][0]) - INST.pressure_delay_s
    return {name: st if name == "probe" else _window(st, t) for name, st in s.items()}


CASES: dict[str, Callable[[], dict]] = {
    "random": lambda: _streams(1, 300),
    "nan": lambda: _streams(2, 300, nan=0.05),
    "empty": lambda: _streams(3, 0),
    "single": _single,
    "heading_across_north": lambda: _streams(5, 200, heading_across_north=True),
    "gaps": lambda: _streams(6, 300, gap=True),
}


def _aligned_air(streams: dict) -> tuple[dict, dict]:
    """The reference chain: numpy alignment and estimator."""
    with np.errstate(all="ignore"):
        al = est.align(streams, INST)
        return al, est.estimate_aligned(al, INST, backend="numpy")


def _same_float(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _finite(x) -> int:
    """How many finite values x holds (non-float values count whole)."""
    a = np.asarray(x)
    return int(np.isfinite(a).sum()) if a.dtype.kind == "f" else a.size


def _equal_columns(ref: dict, got: dict) -> int:
    """Every column equal bit for bit (NaN as NaN), the same keys and dtypes; the finite values."""
    assert set(got) == set(ref)
    for k, v in ref.items():
        if isinstance(v, str) or (isinstance(v, np.ndarray) and v.dtype == object):
            assert np.array_equal(np.asarray(got[k]), np.asarray(v)), k
            continue
        np.testing.assert_array_equal(np.asarray(got[k]), np.asarray(v), err_msg=k)
        assert np.asarray(got[k]).dtype == np.asarray(v).dtype, k
    return sum(_finite(v) for v in ref.values())


# --- input makers and comparisons of each pair -----------------------------------------------


def _estimator_inputs(streams):
    al, _ = _aligned_air(streams)
    return [(al,)]


def _one_time_inputs(streams):
    t = streams["probe"]["t"] - INST.pressure_delay_s
    return [
        (float(ti), streams[name], names, getattr(INST, gap), unwrap)
        for ti in t[::37]
        for name, names, gap, unwrap in est.ALIGNED_STREAMS
    ]


def _align_stream_at(t, stream, names, gap, unwrap):
    vals, ok = alignment.align_stream(np.array([t]), stream, names, gap, unwrap)
    return {k: float(v[0]) for k, v in vals.items()}, bool(ok[0])


def _one_equal(ref, got):
    if got is None:  # an unclean window (NaN angle): the live node takes the array path
        return 0
    assert got[1] is ref[1]
    for k, v in ref[0].items():
        assert _same_float(got[0][k], v), (k, got[0][k], v)
    return sum(_finite(v) for v in ref[0].values())


def _history(stream, names):
    """A stream as the live node's history keeps it: rows t + names (sorted unique stamps)."""
    t = np.asarray(stream["t"], dtype=float)
    if t.size == 0:
        return None
    return np.ascontiguousarray(np.vstack([t] + [np.asarray(stream[k], float) for k in names])), t.size


def _window(stream, t):
    """The live node's window at t: the last sample at or before t to the first at or after."""
    ts = stream["t"]
    lo = max(0, int(ts.searchsorted(t, "right")) - 1)
    hi = min(len(ts), int(ts.searchsorted(t, "left")) + 1)
    return {k: v[lo:hi] for k, v in stream.items()}


def _scan_inputs(streams):
    pr = streams["probe"]
    hist = {}
    for name, names, _gap, _unwrap in est.ALIGNED_STREAMS:
        h = _history(streams[name], names)
        if h is not None:
            hist[name] = h
    out = []
    for i in range(0, pr["t"].size, 29):
        probe = tuple(float(pr[k][i]) for k in ("p_si", "q_ci", "dp_alpha", "dp_beta"))
        out.append((int(pr["t_ns"][i]), probe, hist, streams))
    return out


def _scan_reference(t_ns, probe, hist, streams):
    """What the live node's Python path computes: align on the histories' windows, then the
    kernel on that one sample; None where the float path refuses the window too."""
    t = t_ns / 1e9 - INST.pressure_delay_s
    windows = {name: _window(streams[name], t) for name in hist}
    if est._align_streams_one(t, windows, INST) is None:
        return None
    one = {
        "t": np.array([t_ns / 1e9]),
        "t_ns": np.array([t_ns]),
        **{k: np.array([v]) for k, v in zip(("p_si", "q_ci", "dp_alpha", "dp_beta"), probe)},
    }
    two = {
        k: np.concatenate((v, v + (10**15 if k == "t_ns" else 1e6 if k == "t" else 0)))
        for k, v in one.items()
    }
    with np.errstate(all="ignore"):
        al = est.align({**windows, "probe": two}, INST)
    return al, est.estimate_aligned({k: v[:1] for k, v in al.items()}, INST, backend="numba")


def _scan_fast(t_ns, probe, hist, streams):
    return est.estimate_scan(t_ns, probe, hist, INST)


def _scan_equal(ref, got):
    if ref is None:
        assert got is None
        return 0
    assert got is not None
    for r, g in zip(ref, got):
        assert set(g) == set(r)
        for k in r:
            if k in ("flags", "t_ns"):
                assert int(g[k][0]) == int(r[k][0]), k
            else:
                assert _same_float(float(g[k][0]), float(r[k][0])), (k, g[k][0], r[k][0])
    return sum(_finite(v[:1]) for r in ref for k, v in r.items() if k not in ("flags", "t_ns"))


def _sample_inputs(streams):
    al, air = _aligned_air(streams)
    n = al["t"].size
    return [
        (
            {k: v[i : i + 1] for k, v in al.items() if isinstance(v, np.ndarray) and v.shape[:1] == (n,)},
            {k: v[i : i + 1] for k, v in air.items()},
        )
        for i in range(0, n, 23)
    ]


def _jacobians_reference(al, air):
    with np.errstate(all="ignore"):
        Jw, Ja = covariance.stacked_jacobians(al, air, INST)
    return Jw[:, :, 0], Ja[:, :, 0]


def _jacobians_fast(al, air):
    X = np.array([float(al[k][0]) for k in kernel.COV_ALIGNED])
    Y = np.array([float(air[k][0]) for k in kernel.COV_AIR])
    F, I = est.kernel_parameters(INST)  # noqa: E741
    Jw, Ja = np.empty((3, kernel.N_SOURCES)), np.empty((3, kernel.N_SOURCES))
    kernel.jacobians_one(X, Y, F, I, Jw, Ja)
    return Jw, Ja


def _jacobians_equal(ref, got):
    held = 0
    for r, g in zip(ref, got):
        assert r.shape == g.shape == (3, len(covariance.JACOBIAN_SOURCES))
        if not np.isfinite(r).all():  # an invalid sample: the covariance is NaN there anyway
            continue
        scale = np.abs(r).max(axis=0) + 1e-300
        assert (np.abs(g - r) / scale).max() <= 1e-11
        held += r.size
    return held


def _covariance_inputs(streams):
    return [_aligned_air(streams)]


def _covariance_reference(al, air):
    with np.errstate(all="ignore"):
        return covariance._covariance_elements_array(al, air, INST, SIGMAS, covariance.SOURCES)


def _covariance_fast(al, air):
    with np.errstate(all="ignore"):
        return covariance.covariance_elements_fast(al, air, INST, SIGMAS)


def _covariance_equal(ref, got, tol=1e-12):
    held = 0
    for r, g in zip(ref, got):
        for (i, j), x in r.items():
            y = g[i, j]
            np.testing.assert_array_equal(np.isnan(y), np.isnan(x), err_msg=f"NaNs of {(i, j)}")
            ok = np.isfinite(x)
            err = np.abs(y - x)[ok] / np.sqrt(np.abs(r[i, i] * r[j, j]))[ok]
            assert err.size == 0 or err.max() <= tol, f"{(i, j)}: {err.max():.3g}"
            held += err.size
    return held


def _covariance_one_fast(al, air):
    return covariance._covariance_one(al, air, INST, SIGMAS, covariance.SOURCES)


def _covariance_one_equal(ref, got):
    scale = abs(ref[0][0, 0][0]) + abs(ref[1][0, 0][0])
    for r, g in zip(ref, got):
        for ij, x in r.items():
            if math.isnan(x[0]):
                assert math.isnan(g[ij][0])
            else:
                assert abs(g[ij][0] - x[0]) <= 1e-13 * scale, (ij, g[ij][0], x[0])
    return sum(_finite(x[:1]) for r in ref for x in r.values())


def _payloads(msgtype, cols, frame):
    p = cdr.encode(msgtype, cols, frame)
    buf = cdr.as_u8(p.buffer).tobytes()
    return [buf[o : o + n] for o, n in zip(p.offsets.tolist(), p.lengths.tolist())]


def _records(s):
    return {k: (v.tolist() if k != "t" else v) for k, v in s.items() if k != "t"}


def _payload_inputs(streams):
    """The driver's and the wind node's records of the case, a few samples a read."""
    al, air = _aligned_air(streams)
    cw, ca = _covariance_fast(al, air) if air["t"].size else ({}, {})
    for key, ij in (
        ("var_u", (0, 0)),
        ("var_v", (1, 1)),
        ("var_w", (2, 2)),
        ("cov_uv", (0, 1)),
        ("cov_uw", (0, 2)),
        ("cov_vw", (1, 2)),
    ):
        if cw:
            air[key] = cw[ij]
    for key, ij in (
        ("var_ua_x", (0, 0)),
        ("var_ua_y", (1, 1)),
        ("var_ua_z", (2, 2)),
        ("cov_ua_xy", (0, 1)),
        ("cov_ua_xz", (0, 2)),
        ("cov_ua_yz", (1, 2)),
    ):
        if ca:
            air[key] = ca[ij]
    out = []
    n = streams["probe"]["t"].size
    for lo in range(0, max(n, 1), 97):
        sl = slice(lo, lo + one_sample.ONE_SAMPLE_MAX)
        part = {name: {k: v[sl] for k, v in s.items()} for name, s in streams.items()}
        out.append((part, {k: v[sl] for k, v in air.items()}))
    return out


def _payloads_reference(part, air):
    cols = {**streams_to_columns(part), **(air_to_columns(air) if air["t"].size else {})}
    return {t: _payloads(topic_spec(t).msgtype, c, topic_spec(t).frame_id) for t, c in cols.items()}


def _payloads_fast(part, air):
    out = one_sample.ins_payloads(
        {
            one_sample.IMU: _records(part["attitude"]),
            one_sample.VEL: _records(part["velocity"]),
            one_sample.FIX: _records(part["fix"]),
        }
    )
    scan = {
        **_records(part["probe"]),
        "temperature": _records(part["temperature"]),
        "humidity": _records(part["humidity"]),
    }
    topics = [
        t
        for t in (*PROBE_TOPICS, "/air/total_temperature", "/air/relative_humidity")
        if (
            scan.get("temperature")
            if t == "/air/total_temperature"
            else scan.get("humidity")
            if t == "/air/relative_humidity"
            else scan
        )["t_ns"]
    ]
    out.update(one_sample.probe_payloads(scan, topics))
    if air["t"].size:
        out.update(one_sample.output_payloads(air, OUTPUT_TOPICS))
    return out


def _payloads_equal(ref, got):
    ref = {t: p for t, p in ref.items() if p}
    got = {t: p for t, p in got.items() if p}
    assert set(got) == set(ref)
    for t in ref:
        assert got[t] == ref[t], t
    return sum(map(len, ref.values()))  # payloads: every value in them, NaN or not


def _encoded_inputs(streams):
    """(msgtype, frame_id, columns, payloads) of every contract topic with data in the case."""
    _, air = _aligned_air(streams)
    cols = {**streams_to_columns(streams), **(air_to_columns(air) if air["t"].size else {})}
    out = []
    for topic, c in cols.items():
        spec = TOPICS[topic]
        n = len(c["stamp_ns"])
        if n == 0:  # a read of no message
            out.append((spec.msgtype, spec.frame_id, c, _payloads(spec.msgtype, c, spec.frame_id)))
        for lo in range(0, n, 41):  # a few messages a read, and one
            sub = {k: v[lo : lo + 3] for k, v in c.items()}
            out.append((spec.msgtype, spec.frame_id, sub, _payloads(spec.msgtype, sub, spec.frame_id)))
            one = {k: v[lo : lo + 1] for k, v in c.items()}
            out.append((spec.msgtype, spec.frame_id, one, _payloads(spec.msgtype, one, spec.frame_id)))
    return out


def _decode_reference(msgtype, frame, cols, raws):
    return cdr.decode(msgtype, raws)


def _decode_fast(msgtype, frame, cols, raws):
    assert len(raws) <= SMALL_BATCH
    return small_codec(msgtype).decode(raws)


def _header_doubles_fast(msgtype, frame, cols, raws):
    enc = header_doubles_encoder(msgtype, frame)
    if enc is None:  # not a header-then-float64 type: cdr encodes it (the reference)
        return raws
    return enc.encode_columns(cols)


def _fixed_fast(msgtype, frame, cols, raws):
    enc = fixed_encoder(msgtype, frame)
    out = []
    for i in range(len(cols["stamp_ns"])):
        vals = []
        for col, w in enc.fields:
            v = cols.get(col)
            if v is None:
                vals.extend([0] * w)
            elif w > 1:
                vals.extend(np.asarray(v)[i].tolist())
            else:
                vals.append(np.asarray(v)[i].item())
        out.append(enc.encode(int(cols["stamp_ns"][i]), vals))
    return out


def _encoded_reference(msgtype, frame, cols, raws):
    return raws


def _bytes_equal(ref, got):
    assert list(got) == list(ref)
    return len(ref)  # payloads


@dataclass(frozen=True)
class Twin:
    """One reference/fast pair: ``make(case streams)`` gives the argument tuples, ``same(ref,
    got)`` asserts the contract between the results and returns how many finite values it held
    equal; ``used_by``: what runs the twin; ``per_sample``: why empty input is meaningless for it
    (one sample a call), else ''."""

    name: str
    reference: Callable
    fast: Callable
    make: Callable[[dict], list]
    same: Callable[[object, object], int]
    used_by: str
    compiled: bool = False
    per_sample: str = ""


def _estimate(backend):
    def run(a):
        with np.errstate(all="ignore"):
            return est.estimate_aligned(a, INST, backend=backend)

    return run


def _align(backend):
    def run(streams):
        with np.errstate(all="ignore"):
            return est.align(streams, INST, backend=backend)

    return run


def _aligned_bit_equal(ref, got):
    """The same keys, dtypes and shapes; floats bit for bit (signs of zero too), NaN where NaN
    (a NaN's sign bit is not a value: numpy's and the compiled code's differ)."""
    assert list(got) == list(ref)
    for k in ref:
        r, g = np.asarray(ref[k]), np.asarray(got[k])
        assert g.dtype == r.dtype and g.shape == r.shape, k
        if r.dtype.kind != "f":
            assert np.array_equal(g, r), k
            continue
        nan = np.isnan(r)
        assert np.array_equal(np.isnan(g), nan), k
        assert np.array_equal(g.view(np.int64)[~nan], r.view(np.int64)[~nan]), k
    return sum(_finite(v) for v in ref.values())


TWINS: list[Twin] = [
    Twin(
        "estimator: kernel.run vs the numpy functions",
        _estimate("numpy"),
        _estimate("numba"),
        _estimator_inputs,
        lambda r, g: assert_same(r, g),
        "estimate_aligned (auto: >= 1e6 samples or kernel warm): process, live node, diagnose",
        True,
    ),
    Twin(
        "batch alignment: kernel.align_batch vs align_stream",
        _align("numpy"),
        _align("numba"),
        lambda streams: [(streams,)],
        _aligned_bit_equal,
        "estimator.align where the kernel is warm: calibrate, diagnose",
        True,
    ),
    Twin(
        "alignment: align_stream_one (Python floats) vs align_stream",
        _align_stream_at,
        alignment.align_stream_one,
        _one_time_inputs,
        _one_equal,
        "estimator.align of one scan: the live node without the kernel",
        per_sample="one probe time a call",
    ),
    Twin(
        "live scan: kernel.scan (_align_rows + kernel) vs align + estimate_aligned",
        _scan_reference,
        _scan_fast,
        _scan_inputs,
        _scan_equal,
        "estimator.estimate_scan: the live node, every probe scan",
        True,
        per_sample="one probe scan a call",
    ),
    Twin(
        "Jacobians: kernel.jacobians_one vs covariance.stacked_jacobians",
        _jacobians_reference,
        _jacobians_fast,
        _sample_inputs,
        _jacobians_equal,
        "kernel.covariance_one: the live node's covariance refresh",
        True,
        per_sample="one aligned sample a call",
    ),
    Twin(
        "covariance: covariance._covariance_one (kernel) vs the Jacobian sum",
        _covariance_reference,
        _covariance_one_fast,
        _sample_inputs,
        _covariance_one_equal,
        "covariance_elements of one sample: the live node's covariance refresh",
        True,
        per_sample="one aligned sample a call",
    ),
    Twin(
        "covariance: covariance_elements_fast (closed form) vs the Jacobian sum",
        _covariance_reference,
        _covariance_fast,
        _covariance_inputs,
        _covariance_equal,
        "pipeline.add_covariance: windcomp process, campaign",
    ),
    Twin(
        "payloads: msgs_adapters.one_sample (ros.FixedEncoder) vs convert + cdr.encode",
        _payloads_reference,
        _payloads_fast,
        _payload_inputs,
        _payloads_equal,
        "drivers and wind node publishing a few samples a read",
    ),
    Twin(
        "decode: ros.SmallCodec vs cdr.decode",
        _decode_reference,
        _decode_fast,
        _encoded_inputs,
        _equal_columns,
        "live subscribers (nodes.publishers readers, display)",
    ),
    Twin(
        "encode: ros.FixedEncoder.encode_columns vs cdr.encode",
        _encoded_reference,
        _header_doubles_fast,
        _encoded_inputs,
        _bytes_equal,
        "nodes.publishers of header + float64 types",
    ),
    Twin(
        "encode: ros.FixedEncoder.encode vs cdr.encode",
        _encoded_reference,
        _fixed_fast,
        _encoded_inputs,
        _bytes_equal,
        "one_sample payloads",
    ),
]
# Dropped (issue 14): kernel.align_columns, the compiled twin of alignment.align_stream, which
# no command ran; diagnosis.segments._running_mean, now calibration.common.running_mean on an odd
# window (tests/diagnosis/test_components.py holds its window rule). Elsewhere in this module: kernel._exp/_log/_pow/_sincos/_tan vs numpy, und._jack_sums vs refits,
# diagnosis Blocks.mean vs np.bincount, Diagnosis._jacobian vs serial numpy differences,
# spectra.welch_linear vs scipy.signal.welch, locate.running_median vs scipy.ndimage.


def _twin_id(i: int, tw: Twin) -> str:
    return f"{i:02d}-{tw.name.split(':')[0]}"


# every twin on every case, but empty input for the twins called one sample at a time (no
# sample, no call: held by test_per_sample_twins_are_not_called_on_empty_input)
PAIRS = [
    pytest.param(tw, case, id=f"{_twin_id(i, tw)}-{case}")
    for i, tw in enumerate(TWINS)
    for case in CASES
    if not (case == "empty" and tw.per_sample)
]


@pytest.mark.parametrize("twin", [tw for tw in TWINS if tw.per_sample], ids=lambda tw: tw.per_sample)
def test_per_sample_twins_are_not_called_on_empty_input(twin):
    assert twin.make(CASES["empty"]()) == []


@pytest.mark.parametrize(("twin", "case"), PAIRS)
def test_twin_equals_reference_on_the_shared_cases(twin, case):
    if twin.compiled and kernel.warm_up() is None:
        pytest.skip(f"numba kernel unavailable: {kernel.unavailable_reason()}")
    streams = CASES[case]()
    args = twin.make(streams)
    held = 0
    for a in args:
        ref, got = twin.reference(*a), twin.fast(*a)
        held += twin.same(ref, got)
        if case == "empty":
            _same_layout(ref, got)
    if case == "empty":
        assert args, "the twin is not called on empty input"
    else:  # no call, or NaN everywhere, holds nothing equal
        assert held > 0, f"no finite value compared on {case}"


def _same_layout(ref, got) -> None:
    """The same keys, shapes and dtypes throughout (a topic without payloads as no topic)."""
    if isinstance(ref, dict):
        ref, got = ({k: v for k, v in d.items() if not (isinstance(v, list) and not v)} for d in (ref, got))
        assert set(got) == set(ref), sorted(set(got) ^ set(ref))
        for k, v in ref.items():
            _same_layout(v, got[k])
    elif isinstance(ref, (tuple, list)):
        assert len(got) == len(ref)
        for r, g in zip(ref, got):
            _same_layout(r, g)
    else:
        r, g = np.asarray(ref), np.asarray(got)
        assert (g.shape, g.dtype) == (r.shape, r.dtype), (g.shape, g.dtype, r.shape, r.dtype)


def test_every_twin_meets_data_on_the_cases():
    # an input-maker that gives nothing on every case would hold nothing equal
    for twin in TWINS:
        assert sum(len(twin.make(CASES[c]())) for c in ("random", "nan")) > 0, twin.name


# --- the estimator kernel against the numpy functions (was tests/physics/test_kernel.py) -----
# Contract: 1e-9 relative on TAS and wind (wind relative to |wind| + TAS), 1e-12 rad on the flow
# angles, identical flags and NaNs. The kernel is written separately (own exp/log/sin/cos, its own
# pass scheduling), so the two agreeing on random and hostile inputs is a real check of both.

AVENTECH = (0.525, 7.569, -1.347, 1.447, 2.085, 11.571, 0.132, -0.0436, 0.0463)  # Delene & Kruse Table 1
EFFECTS = dict(
    lever_arm=(3.2, -2.5, 0.6),
    alpha_gain=0.78,
    alpha_offset_deg=2.5,
    beta_gain=1.04,
    beta_offset_deg=-0.3,
    static_error_poly=(30.0, 0.09, -4e-6, 1e-12),
    static_error_beta_poly=(0.5, -10.0, -1.63),
    static_error_alpha_poly=(1.0, 2.0, 0.3),
    stagnation_loss=0.4,
    temperature_recovery=0.97,
)
MODELS = {
    "k_factor": {},
    "aventech": {"aventech_coefficients": AVENTECH},
    "radome": {"radome_alpha": (4.6049, 18.4376, 6.7646), "radome_beta": (-0.05288, 21.155, 0.5)},
}
HOSTILE = (np.nan, 0.0, -0.0, -1.0, -5e4, np.inf, -np.inf, 1e300, 1e-310, 5e-324, 1e7, -1e7)


def inputs(n, rng, hostile=0.0):
    """Aligned columns over the whole flight envelope (and beyond: q_ci up to Mach ~1, flow
    angles up to ~+-40 deg, low airspeeds); a fraction ``hostile`` of the values replaced by NaN,
    zeros, negatives, infinities, subnormals and huge numbers."""
    a = {"t": np.arange(n) * 0.01}
    a["p_si"] = rng.uniform(20000, 101000, n)
    a["q_ci"] = rng.uniform(50, 30000, n)
    a["dp_alpha"] = a["q_ci"] * 0.0789 * rng.normal(2.0, 3.0, n)
    a["dp_beta"] = a["q_ci"] * 0.0789 * rng.normal(0.0, 3.0, n)
    a["T_total"] = rng.uniform(220, 320, n)
    a["rh"] = rng.uniform(-0.1, 1.6, n)
    a["roll"] = rng.normal(0, 0.5, n)
    a["pitch"] = rng.normal(0, 0.3, n)
    a["heading"] = rng.uniform(0, 2 * np.pi, n)
    for k in ("p", "q", "r"):
        a[k] = rng.normal(0, 0.2, n)
    for k in ("v_n", "v_e"):
        a[k] = rng.normal(0, 100, n)
    a["v_d"] = rng.normal(0, 5, n)
    a["flags"] = (rng.random(n) < 0.02).astype(np.uint32) * np.uint32(est.NO_INS)
    if hostile:
        for k in ("p_si", "q_ci", "dp_alpha", "dp_beta", "rh", "roll", "pitch", "heading", "p", "v_n"):
            idx = rng.random(n) < hostile
            a[k][idx] = rng.choice(HOSTILE, idx.sum())
        # a temperature of -1e7 K makes kappa ~ 1 and (1+q/p)^((kappa-1)/kappa) - 1 lose 10 digits in
        # either path: only the non-physical values that stay well-conditioned
        idx = rng.random(n) < hostile
        a["T_total"][idx] = rng.choice((np.nan, 0.0, -1.0, np.inf, 5e-324), idx.sum())
    return a


def installations():
    for (model, kw), effects, moist in itertools.product(MODELS.items(), (False, True), (True, False)):
        kw = dict(kw, flow_angle_model=model, moist_air=moist)
        if effects:
            kw.update(EFFECTS)
        yield pytest.param(
            Installation(**kw),
            id=f"{model}-{'effects' if effects else 'plain'}-" f"{'moist' if moist else 'dry'}",
        )


def assert_same(ref, got):
    """The contract between the two paths (see above); the number of finite values held."""
    np.testing.assert_array_equal(got["flags"], ref["flags"])
    np.testing.assert_array_equal(got["t"], ref["t"])
    tas = np.abs(ref["tas"])
    held = 0
    for k in est.OUTPUT_KEYS:
        x, y = ref[k], got[k]
        np.testing.assert_array_equal(np.isnan(y), np.isnan(x), err_msg=f"NaNs of {k}")
        ok = ~np.isnan(x)
        x, y = x[ok], y[ok]
        held += _finite(x)
        if k in ("alpha", "beta"):
            err, tol = np.abs(y - x), 1e-12
        elif k in ("u", "v", "w", "ua_x", "ua_y", "ua_z"):
            err, tol = np.abs(y - x) / (np.abs(x) + tas[ok]), 1e-9
        elif k == "dps":  # dps crosses zero: relative to the dynamic pressure it corrects
            err, tol = np.abs(y - x) / (np.abs(x) + np.abs(ref["q_c"][ok])), 1e-9
        else:
            with np.errstate(invalid="ignore", divide="ignore"):
                err, tol = np.where(x == y, 0.0, np.abs(y - x) / np.abs(x)), 1e-9
        assert err.size == 0 or err.max() <= tol, f"{k}: worst difference {err.max():.3g} > {tol}"
    return held


@needs_kernel
@pytest.mark.parametrize("inst", installations())
@pytest.mark.parametrize("hostile", [0.0, 0.02, 0.3])
def test_kernel_equals_numpy_path(inst, hostile):
    # crc32, not hash(): str hashes are salted per process, the seed must not change between runs
    rng = np.random.default_rng(zlib.crc32(repr((inst.flow_angle_model, inst.moist_air, hostile)).encode()))
    a = inputs(20000, rng, hostile)
    for block in (est.BLOCK, 1000):
        ref = est.estimate_aligned(a, inst, block=block, backend="numpy")
        got = est.estimate_aligned(a, inst, block=block, backend="numba")
        assert_same(ref, got)
    # the sane samples are actually computed, not all flagged away
    assert hostile > 0 or np.count_nonzero(got["flags"] == 0) > 0.5 * len(got["flags"])


@needs_kernel
def test_hand_cases():
    inst = Installation(**EFFECTS)
    a = inputs(40, np.random.default_rng(1))
    a["q_ci"][0] = np.nan  # NaN input
    a["p_si"][1] = 0.0  # zero pressure
    a["p_si"][2] = -3.0  # negative pressure
    a["q_ci"][3] = 60.0  # ~10 m/s: low TAS
    a["dp_alpha"][4] = 50 * a["q_ci"][4]  # huge flow angle (past the stagnation-loss pole too)
    a["roll"][5] = 1e9  # attitude beyond the fast reduction: libm path
    a["heading"][6] = -np.inf
    ref = est.estimate_aligned(a, inst, backend="numpy")
    got = est.estimate_aligned(a, inst, backend="numba")
    assert_same(ref, got)
    assert got["flags"][0] & est.NAN_INPUT and got["flags"][1] & est.OUT_OF_RANGE
    assert got["flags"][2] & est.OUT_OF_RANGE and got["flags"][3] & est.LOW_TAS
    assert got["flags"][4] & est.NAN_BITS and got["flags"][6] & est.NAN_INPUT
    assert got["flags"][5] == 0 and np.isfinite(got["u"][5])
    assert np.isnan(got["u"][:5]).all() and np.isnan(got["dps"][:5]).all()
    # N = 1 (live) and N = 0
    for i in (7, 13):
        one = {k: v[i : i + 1] for k, v in a.items()}
        assert_same(
            est.estimate_aligned(one, inst, backend="numpy"), est.estimate_aligned(one, inst, backend="numba")
        )
    empty = est.estimate_aligned({k: v[:0] for k, v in a.items()}, inst, backend="numba")
    assert all(len(v) == 0 for v in empty.values())


@needs_kernel
def test_pass_count_changes_from_block_to_block():
    """The kernel guesses each block's number of solver passes from the block before; blocks that
    need fewer or more are computed again. Here the blocks alternate between 2 and more passes."""
    inst = Installation(static_error_poly=(30.0, 0.3, -4e-5, 0.0), moist_air=False)
    a = inputs(6000, np.random.default_rng(2))
    slow = (np.arange(6000) // 1000) % 2 == 1
    a["q_ci"][~slow] = 3000.0  # same q everywhere: dps settles in 2 passes
    ref = est.estimate_aligned(a, inst, block=1000, backend="numpy")
    F, I = est._packed(inst)  # noqa: E741
    outs = [np.empty(6000) for _ in kernel.OUT_ORDER]
    flags = np.empty(6000, dtype=np.uint32)
    redone = kernel.run([a[k] for k in kernel.IN_ORDER], outs, a["flags"], flags, F, I, 1000)
    assert redone >= 3
    got = dict(zip(kernel.OUT_ORDER, outs), flags=flags, t=a["t"])
    assert_same(ref, got)


@needs_kernel
@pytest.mark.parametrize("lo, hi", [(-745.0, 709.0), (-1.0, 1.0), (-1e-8, 1e-8)])
def test_exp(lo, hi):
    x = np.linspace(lo, hi, 20001)
    got = np.array([kernel._exp(v) for v in x])
    ref = np.exp(x)
    assert np.all(np.abs(got - ref) <= 2 * np.spacing(ref))
    special = [np.nan, np.inf, -np.inf, 710.0, -746.0, 0.0]
    with np.errstate(over="ignore"):
        np.testing.assert_array_equal([kernel._exp(v) for v in special], np.exp(special))


@needs_kernel
def test_log_and_pow():
    x = np.concatenate([np.geomspace(5e-324, 1e308, 4001), np.linspace(0.5, 2.5, 4001)])
    got = np.array([kernel._log(v) for v in x])
    ref = np.log(x)
    assert np.all(np.abs(got - ref) <= 2 * np.spacing(np.abs(ref)) + 1e-300)
    special = [0.0, -0.0, -1.0, np.inf, -np.inf, np.nan]
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal([kernel._log(v) for v in special], np.log(special))
        b = np.array([1.0, 1.02, 1.5, 1.9, 0.0, -0.0, -1.0, np.inf, -np.inf, np.nan, 5e-324])
        e = 0.2857
        ref = b**e
    got = np.array([kernel._pow(v, e) for v in b])
    ok = np.isfinite(ref) & (ref != 0)
    np.testing.assert_array_equal(got[~ok], ref[~ok])  # 0, inf, NaN exactly as numpy.power
    # exp(e log b) carries the rounding of e log b: 2 ulp + |e log b| ulp (1-2 ulp for Mach < 1)
    allowed = (2 + np.abs(e * np.log(b[ok]))) * np.spacing(ref[ok])
    assert np.all(np.abs(got[ok] - ref[ok]) <= allowed)


@needs_kernel
def test_sincos_and_tan():
    x = np.concatenate(
        [np.linspace(-8, 8, 20001), np.linspace(-9.9e5, 9.9e5, 2001), np.arange(-40, 41) * np.pi / 2]
    )
    sc = np.array([kernel._sincos(v) for v in x])
    for got, ref in ((sc[:, 0], np.sin(x)), (sc[:, 1], np.cos(x))):
        assert np.all(np.abs(got - ref) <= 2 * np.spacing(1.0) * np.maximum(np.abs(ref), 1e-3))
    t = np.linspace(-1.5, 1.5, 20001)
    got = np.array([kernel._tan(v) for v in t])
    assert np.all(np.abs(got - np.tan(t)) <= 4 * np.spacing(np.abs(np.tan(t))))
    assert all(np.isnan(kernel._sincos(v)).all() for v in (np.nan, np.inf, 2e6))  # callers use libm


@needs_kernel
def test_fallback_without_numba_warns_once(monkeypatch):
    inst = Installation()
    a = inputs(50, np.random.default_rng(3))
    ref = est.estimate_aligned(a, inst, backend="numpy")
    monkeypatch.setattr(
        kernel, "_state", {"error": "ModuleNotFoundError: No module named 'numba'", "warm": True}
    )
    monkeypatch.setattr(est, "_FALLBACK_WARNED", [])
    with pytest.warns(RuntimeWarning, match="numpy path"):
        got = est.estimate_aligned(a, inst)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once a process
        est.estimate_aligned(a, inst)
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k])
    with pytest.raises(RuntimeError, match="numba"):
        est.estimate_aligned(a, inst, backend="numba")


@needs_kernel
def test_kernel_failure_falls_back(monkeypatch):
    inst = Installation()
    a = inputs(50, np.random.default_rng(4))
    ref = est.estimate_aligned(a, inst, backend="numpy")

    def broken(*args):
        raise TypeError("Failed in nopython mode pipeline (step: nopython frontend)")

    monkeypatch.setattr(kernel, "kernel", broken)
    monkeypatch.setattr(kernel, "_state", {"error": None, "warm": True})
    monkeypatch.setattr(est, "_FALLBACK_WARNED", [])
    with pytest.warns(RuntimeWarning, match="TypeError"):
        got = est.estimate_aligned(a, inst)
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k])
    assert not kernel.available()  # not tried again in this process
    with pytest.raises(RuntimeError):
        est.estimate_aligned(a, inst, backend="numba")


@needs_kernel
def test_odd_dtypes_and_arguments():
    inst = Installation()
    a = inputs(100, np.random.default_rng(5))
    a32 = dict(a, p_si=a["p_si"].astype(np.float32))
    # auto: the numpy path with numpy's own float32 arithmetic, exactly
    ref = est.estimate_aligned(a32, inst, backend="numpy")
    got = est.estimate_aligned(a32, inst)
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k])
    # numba asked for: converted to float64
    conv = est.estimate_aligned(dict(a, p_si=a32["p_si"].astype(float)), inst, backend="numba")
    np.testing.assert_array_equal(est.estimate_aligned(a32, inst, backend="numba")["u"], conv["u"])
    strided = {k: np.repeat(v, 2)[::2] for k, v in a.items()}  # views, not contiguous
    assert_same(
        est.estimate_aligned(a, inst, backend="numpy"), est.estimate_aligned(strided, inst, backend="numba")
    )
    with pytest.raises(ValueError, match="backend"):
        est.estimate_aligned(a, inst, backend="fortran")
    with pytest.raises(ValueError, match="block"):
        est.estimate_aligned(a, inst, block=0)
    with pytest.raises(ValueError, match="p_si"):
        est.estimate_aligned(dict(a, p_si=a["p_si"].astype(object)), inst, backend="numba")


@needs_kernel
def test_input_flags_kept_and_inputs_untouched():
    inst = Installation()
    a = inputs(64, np.random.default_rng(6))
    a["flags"][:] = 0
    a["flags"][3] = est.NO_INS
    a["flags"][4] = est.DUPLICATE_STAMP
    before = {k: v.copy() for k, v in a.items()}
    got = est.estimate_aligned(a, inst, backend="numba")
    for k in a:
        np.testing.assert_array_equal(a[k], before[k])
    assert got["flags"][3] == est.NO_INS and np.isnan(got["u"][3]) and np.isnan(got["tas"][3])
    assert got["flags"][4] == est.DUPLICATE_STAMP and np.isfinite(got["u"][4])
    no_flags = {k: v for k, v in a.items() if k != "flags"}
    assert est.estimate_aligned(no_flags, inst, backend="numba")["flags"][3] == 0


@pytest.mark.parametrize("inst", installations())
def test_closed_form_covariance_equals_the_jacobian_sum(inst):
    """covariance.covariance_elements_fast (what `windcomp process` runs) against the reference
    covariance_elements (the per-source Jacobians summed), over the envelope and with hostile
    inputs: the same NaNs, every element within 1e-12 of sqrt(var_i var_j)."""
    unc = covariance
    # crc32, not hash(): the seed the same in every process
    rng = np.random.default_rng(zlib.crc32(repr((inst.flow_angle_model, inst.moist_air)).encode()))
    a = inputs(3000, rng, hostile=0.02)
    a["p"] = rng.normal(0, 0.2, a["t"].size)
    air = est.estimate_aligned(a, inst, backend="numpy")
    sig = unc.InputSigmas(alpha_rel=0.07, heading_deg=0.05, v_d=0.02)
    unc.COV_BLOCK, old = 1024, unc.COV_BLOCK  # several blocks
    try:
        with np.errstate(all="ignore"):
            ref = unc.covariance_elements(a, air, inst, sig)
            got = unc.covariance_elements_fast(a, air, inst, sig)
    finally:
        unc.COV_BLOCK = old
    good = (air["flags"] & est.NAN_BITS) == 0
    assert good.sum() > 2000
    for r, g in zip(ref, got):
        for (i, j), x in r.items():
            y = g[i, j]
            np.testing.assert_array_equal(np.isnan(y), np.isnan(x), err_msg=f"NaNs of {(i, j)}")
            ok = good & np.isfinite(x)
            err = np.abs(y - x)[ok] / np.sqrt(np.abs(r[i, i] * r[j, j]))[ok]
            assert err.max() <= 1e-12, f"{(i, j)}: {err.max():.3g}"
            assert i != j or (y[ok] > 0).all()


# --- calibration (was tests/calibration/test_calibration_fast_paths.py) ----------------------


def test_cluster_jackknife_from_sums_equals_refits():
    # the leave-one-cluster-out refit of a linearised instrumental fit, computed from per-cluster
    # sums at once, against an explicit refit without each cluster
    from wind_node.analysis.calibration.und import _cluster_sums, _jack_sums

    rng = np.random.default_rng(3)
    n, p = 400, 3
    Z = rng.normal(size=(n, p))
    J = Z + 0.3 * rng.normal(size=(n, p))
    r = rng.normal(size=n)
    clusters = rng.integers(0, 9, size=n) * 7 + 100  # arbitrary labels
    x = np.array([0.5, -1.0, 2.0])
    ZJ, Zr = _cluster_sums(clusters, Z, J, r)
    got = np.array(_jack_sums(ZJ, Zr, x))
    reps = []
    for c in np.unique(clusters):
        m = clusters != c
        reps.append(x - np.linalg.solve(Z[m].T @ J[m], Z[m].T @ r[m]))
    reps = np.array(reps)
    k = reps.shape[0]
    want = np.sqrt((k - 1) / k * np.sum((reps - reps.mean(0)) ** 2, axis=0))
    np.testing.assert_allclose(got, want, rtol=1e-10)


# --- diagnosis (was tests/diagnosis/test_diagnosis_fast_paths.py) ----------------------------
# Blocks.mean (a reshape-sum) against the scatter-add (np.bincount) definition of a block mean
# over valid, finite samples; the signatures (Diagnosis._jacobian: compiled estimator when loaded,
# threads over the parameters, block means of the run-to-run difference) against the reference
# computation done here step by step: the numpy estimator, each run's block means by np.bincount,
# the reference's linear map of each run, central differences of those (one-sided for the switch).


def _bincount_mean(blocks, x):
    good = blocks.sample_valid & np.isfinite(x)
    s = np.bincount(blocks.index, weights=np.where(good, x, 0.0), minlength=blocks.nb)
    c = np.bincount(blocks.index, weights=good.astype(float), minlength=blocks.nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = s / c
    m[~blocks.valid | (c == 0)] = np.nan
    return m


def test_block_means_equal_the_scatter_add_definition():
    from wind_node.analysis.diagnosis.data import Blocks

    rng = np.random.default_rng(4)
    for n, per_s in ((1001, 0.1), (1000, 0.1), (37, 1.0), (5, 1.0)):
        t = np.arange(n) * 0.01
        valid = rng.random(n) > 0.2
        valid[300:390] = False  # a block below half filled
        b = Blocks(t, valid, per_s)
        x = 1e5 + rng.normal(0.0, 50.0, n)
        m = b.mean(x)
        ref = _bincount_mean(b, x)
        assert np.array_equal(np.isnan(m), np.isnan(ref))
        ok = ~np.isnan(ref)
        assert np.allclose(m[ok], ref[ok], rtol=1e-14, atol=0.0)
        x[rng.random(n) < 0.1] = np.nan  # NaN samples count as missing
        m, ref = b.mean(x), _bincount_mean(b, x)
        assert np.array_equal(np.isnan(m), np.isnan(ref))
        ok = ~np.isnan(ref)
        assert np.allclose(m[ok], ref[ok], rtol=1e-14, atol=0.0)


def _reference_jacobian(d):
    """The signatures as computed before the fast path (numpy estimator, serial)."""
    from wind_node.analysis.diagnosis import effects as E

    jev, inst, blocks = d.jev, d.inst0, d.blocks

    def run(i):
        a = jev.align(i)
        out = est.estimate_aligned(a, i, backend="numpy")
        cols = jev._columns(a, out, i)
        for k, v in cols.items():
            bad = ~np.isfinite(v)
            cols[k] = np.where(bad, jev.base[k], v)
        return cols

    def lin(cols):
        bm = {k: _bincount_mean(blocks, v) for k, v in cols.items()}
        return d.ref.stack(d.ref.residual(bm, linear=True))

    cols = []
    for eid, p in d.meta:
        if E.EFFECTS[eid].switch:
            cols.append(lin(run(E.with_values(inst, [(p, 1.0)]))) - lin(run(inst)))
        else:
            h = p.step
            cols.append(
                (lin(run(E.shifted(inst, [p], [h]))) - lin(run(E.shifted(inst, [p], [-h])))) / (2.0 * h)
            )
    return np.stack(cols, axis=1)


def test_signatures_equal_the_serial_numpy_finite_differences():
    from wind_node.analysis.diagnosis import effects as E
    from wind_node.analysis.diagnosis.concealed import CASES as DIAGNOSIS_CASES
    from wind_node.analysis.diagnosis.concealed import file_installation, sim_config
    from wind_node.analysis.diagnosis.core import Diagnosis
    from wind_node.analysis.sim.simulate import simulate

    case = DIAGNOSIS_CASES["two_effects"]
    res = simulate(sim_config(case, 11, 0.12))
    inst = file_installation(case).replace(moist_air=False)  # the humidity switch too
    d = Diagnosis(res.streams, inst)
    d.jev = d._jacobian_source()
    J, meta = d._jacobian()
    d.meta = meta
    assert {eid for eid, _ in meta} == set(E.EFFECT_IDS)
    ref = _reference_jacobian(d)
    size = np.max(np.abs(ref), axis=0)
    assert np.all(size > 0)
    err = np.max(np.abs(J - ref), axis=0) / size
    # equal to the estimator paths' rounding (kernel vs numpy ~1e-14 relative of p_s ~ 1e5 Pa,
    # over steps of 0.005 s or 0.01 in a gain)
    assert np.max(err) < 1e-6, {m[1].name: f"{e:.1e}" for m, e in zip(meta, err)}


def test_welch_with_segments_detrended_at_once_equals_scipy():
    from scipy import signal

    from wind_node.analysis.spectra import welch_linear

    rng = np.random.default_rng(5)
    for n, nper in ((30001, 512), (4096 + 77, 256), (2048, 2048), (3001, 2048), (3000, 1024)):
        i = np.arange(n)
        x = rng.normal(0.0, 1.0, n) + 3.0 * np.sin(0.3 * i) + 1e-3 * i + 50.0
        f0, P0 = signal.welch(x, fs=100.0, nperseg=nper, detrend="linear")
        f1, P1 = welch_linear(x, 100.0, nper)
        assert np.array_equal(f0, f1)
        assert np.allclose(P1, P0, rtol=1e-10, atol=0.0)
        # rows (the calibration's u, v, w of a leg): each row as scipy's along the last axis
        X = np.vstack([x, rng.normal(0.0, 2.0, n), -x + rng.normal(0.0, 0.1, n)])
        f0, P0 = signal.welch(X, fs=20.0, nperseg=nper, detrend="linear")
        f1, P1 = welch_linear(X, 20.0, nper)
        assert np.array_equal(f0, f1) and P1.shape == P0.shape == (3, nper // 2 + 1)
        assert np.allclose(P1, P0, rtol=1e-10, atol=0.0)
    with pytest.raises(ValueError):
        welch_linear(np.zeros(100), 1.0, 128)


def test_running_median_equals_scipy_median_filter():
    from scipy import ndimage

    from wind_node.analysis.diagnosis.locate import running_median

    rng = np.random.default_rng(6)
    for n, w in ((257, 26), (40, 5), (11, 5), (3, 5)):
        x = rng.normal(0.0, 1.0, n)
        x[n // 2] = 40.0  # a line
        assert np.array_equal(running_median(x, w), ndimage.median_filter(x, size=2 * w + 1, mode="nearest"))
