"""The estimator: probe, INS and meteorological streams in, wind and air data out.

``estimate(streams, inst)`` = ``align`` (every input at the probe's physical times) followed by
``estimate_aligned`` (pressures -> flow angles -> TAS -> wind), which works on blocks of samples
so that N = 1 (live) and N = 10^7 (batch) run the same code with bounded temporaries.
``estimate_aligned`` has two paths with the same results: the compiled per-sample loop of
:mod:`.kernel` (numba; ~3x faster, no temporaries) by default, and the numpy functions of the
physics modules, which stay the readable reference, are what calibration and diagnosis call piece
by piece, and take over when numba is missing or for inputs the kernel does not take.

Streams are the physics-frame dicts documented in the README ("Internal data model"): ``probe``
(t, p_si, q_ci, dp_alpha, dp_beta), ``temperature`` (t, T_total), ``humidity`` (t, rh), ``attitude``
(t, roll, pitch, heading, p, q, r), ``velocity`` (t, v_n, v_e, v_d), optional ``fix`` (t, lat, lon, alt).

Every output sample exists (nothing is dropped); a sample that cannot be computed has NaN values
and non-zero ``flags`` (bits below).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from wind_node.physics import flow_angles, kernel_cache
from wind_node.physics.alignment import align_stream, align_stream_one, clean_source
from wind_node.physics.constants import DEG, MW_OVER_MD, R_DRY
from wind_node.physics.limits import LIMITS
from wind_node.physics.static_error import solve_air_data
from wind_node.physics.wind import wind_met

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation


class _LazyKernel:
    """The :mod:`.kernel` module, imported on first use: importing numba costs 0.4-2 s, more than
    the numpy path's whole estimate of a 30-minute recording (``windcomp process`` never asks)."""

    def __getattr__(self, name):
        from wind_node.physics import kernel as module

        return getattr(module, name)


kernel = _LazyKernel()

# Flag bits of the ``flags`` output (0 = valid). NaN_BITS make the sample NaN.
NO_INS = 1 << 0  # no attitude or velocity within ins_max_gap_s
NO_TEMPERATURE = 1 << 1
HUMIDITY_ASSUMED = 1 << 2  # no humidity within slow_max_gap_s: RH 0.5 assumed (as NCAR nimbus)
LOW_TAS = 1 << 3
OUT_OF_RANGE = 1 << 4  # non-positive pressure, flow angle beyond max_flow_angle_deg
NAN_INPUT = 1 << 5
DUPLICATE_STAMP = 1 << 6  # same probe stamp as the previous scan (computed, but flagged)
OUT_OF_ORDER = 1 << 7  # probe stamp earlier than the previous scan (computed, but flagged)
NAN_BITS = NO_INS | NO_TEMPERATURE | LOW_TAS | OUT_OF_RANGE | NAN_INPUT
# out_of_range beyond the inputs' own: Mach at or above 1, a static source error over 100 hPa,
# moist air with more than 10 % water vapour, a corrected static pressure above 120 kPa (the
# kernel's _chunk_wind takes the same four)
MACH_MAX = LIMITS["mach"].hi
PS_MAX = LIMITS["p_si"].hi  # a corrected static pressure above any on Earth (with margin)
DPS_MAX = LIMITS["static_source_error"].hi  # installation.STATIC_ERROR_MAX_PA
R_MOIST_MAX = R_DRY / (1.0 + (MW_OVER_MD - 1.0) * LIMITS["vapour_fraction"].hi)
# q = rho v^2 / 2 with rho = p / (R T) in the warmest air: q_ci / p_si under this times min_tas^2
# is slower than min_tas whatever the temperature (low_tas of a TAS that is not computed)
Q_SLOW_PER_PA = 0.5 / (R_DRY * LIMITS["T_total"].hi)
FLAG_NAMES = {
    NO_INS: "no_ins",
    NO_TEMPERATURE: "no_temperature",
    HUMIDITY_ASSUMED: "humidity_assumed",
    LOW_TAS: "low_tas",
    OUT_OF_RANGE: "out_of_range",
    NAN_INPUT: "nan_input",
    DUPLICATE_STAMP: "duplicate_stamp",
    OUT_OF_ORDER: "out_of_order",
}

ALIGNED_KEYS = (
    "t",
    "p_si",
    "q_ci",
    "dp_alpha",
    "dp_beta",
    "T_total",
    "rh",
    "roll",
    "pitch",
    "heading",
    "p",
    "q",
    "r",
    "v_n",
    "v_e",
    "v_d",
    "alt",
    "lat",
    "lon",
)
OUTPUT_KEYS = (
    "t",
    "u",
    "v",
    "w",
    "tas",
    "alpha",
    "beta",
    "p_s",
    "q_c",
    "T_s",
    "mach",
    "ua_x",
    "ua_y",
    "ua_z",
    "alpha_i",
    "beta_i",
    "dps",
)
BLOCK = 16384
# numpy's estimate of 1e6 samples takes ~0.7 s CPU on this host, the kernel's ~0.27 s after importing
# numba (~0.65 s) and loading it from numba's cache (~1.0-1.3 s): break-even ~4e6 samples alone,
# ~1.4e6 with the alignment (tools/bench_estimator.py, 2e6 samples, 07:00 UTC 2026-12-21)
AUTO_KERNEL_MIN_SAMPLES = 1_000_000
BACKENDS = ("auto", "numpy", "numba")


# The aligned streams: (stream, columns, longest gap bridged, angle columns unwrapped)
ALIGNED_STREAMS = (
    ("attitude", ("roll", "pitch", "heading", "p", "q", "r"), "ins_max_gap_s", ("heading", "roll")),
    ("velocity", ("v_n", "v_e", "v_d"), "ins_max_gap_s", ()),
    ("temperature", ("T_total",), "slow_max_gap_s", ()),
    ("humidity", ("rh",), "slow_max_gap_s", ()),
    ("fix", ("alt", "lat", "lon"), "slow_max_gap_s", ()),
)


def align(
    streams: Mapping[str, Mapping[str, ArrayLike]], inst: Installation, backend: str = "auto"
) -> dict[str, np.ndarray]:
    """All inputs at the probe's physical times t = stamp - pressure_delay_s (dict of arrays).

    Heading is corrected for ``heading_offset_deg`` (true = INS - offset). Includes ``flags`` with
    the alignment bits set. backend: ``"numpy"`` alignment.align_stream per stream (the
    reference), ``"numba"`` kernel.align_batch (one compiled pass a stream, the same numbers),
    ``"auto"`` (default) the compiled one when the kernel is already warm in this process (as
    :func:`estimate_aligned` decides: importing numba costs more than it saves on one flight).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, not {backend!r}")
    probe = streams.get("probe") or {}
    if "t" not in probe:
        raise ValueError("no probe stream: the recording has no /probe/* pressures")
    stamp = np.asarray(probe["t"], dtype=float)
    t = stamp - inst.pressure_delay_s
    n = t.size
    flags = np.zeros(n, dtype=np.uint32)
    if n > 1:
        dt = np.diff(stamp)
        flags[1:][dt == 0] |= DUPLICATE_STAMP
        flags[1:][dt < 0] |= OUT_OF_ORDER
    out = {"t": t}
    if "t_ns" in probe:  # exact integer stamps survive for the output messages
        out["t_ns"] = np.asarray(probe["t_ns"], dtype=np.int64) - np.int64(round(inst.pressure_delay_s * 1e9))
    for k in ("p_si", "q_ci", "dp_alpha", "dp_beta"):
        out[k] = np.asarray(probe[k], dtype=float)
    one = _align_streams_one(float(t[0]), streams, inst) if n == 1 else None
    if one is not None:
        return _aligned_one(out, one, inst)
    if n > 1 and (backend == "numba" or (backend == "auto" and kernel_cache.warm())):
        rows = _align_kernel(t, streams, inst, flags, strict=backend == "numba")
        if rows is not None:
            out.update(zip(kernel.BATCH_KEYS, rows))
            out["flags"] = flags
            return out
    aligned = [
        align_stream(t, streams.get(name), names, getattr(inst, gap), unwrap=unwrap)
        for name, names, gap, unwrap in ALIGNED_STREAMS
    ]
    (att, ok_att), (vel, ok_vel), (tem, ok_tem), (hum, ok_hum), (fix, _) = aligned
    att["roll"] = np.mod(att["roll"] + np.pi, 2.0 * np.pi) - np.pi
    att["heading"] = np.mod(att["heading"] - inst.heading_offset_deg * DEG, 2.0 * np.pi)
    flags[~(ok_att & ok_vel)] |= NO_INS
    flags[~ok_tem] |= NO_TEMPERATURE
    bad_rh = ~ok_hum | ~np.isfinite(hum["rh"])
    hum["rh"] = np.where(bad_rh, 0.5, hum["rh"])
    flags[bad_rh] |= HUMIDITY_ASSUMED
    for d in (att, vel, tem, hum, fix):
        out.update(d)
    out["flags"] = flags
    return out


def _batch_columns(stream, names, unwrap):
    """A stream as kernel.align_batch takes it: (stamps, tuple of the columns, n) with the stamps
    sorted, unique and finite as alignment.clean_source leaves them and the ``unwrap`` columns
    unwrapped (copies, where unwrapping changes them; the others the caller's arrays where they
    are clean and contiguous), or None when a column does not match the stamps."""
    if not stream or "t" not in stream or len(stream["t"]) == 0:
        z = np.zeros(1)
        return z, (z,) * len(names), 0
    # float64, contiguous, writeable: the one array type the compiled walk is built for (a
    # read-only column, as np.frombuffer gives, would be a new type: a compile of its own)
    ts = np.require(stream["t"], dtype=float, requirements=("C", "W"))
    cols = [np.require(stream[k], dtype=float, requirements=("C", "W")) for k in names]
    if ts.ndim != 1 or any(c.shape != ts.shape for c in cols):
        return None
    if not kernel.clean_stamps(ts):
        idx = clean_source(ts)
        ts = ts[idx]
        cols = [c[idx] for c in cols]
    for i, k in enumerate(names):
        if k in unwrap and kernel.unwrap_changes(cols[i]):
            u = np.empty_like(cols[i])
            kernel.unwrap_finite(cols[i], u)
            cols[i] = u
    return ts, tuple(cols), ts.size


def _align_kernel(t, streams, inst, flags, strict):
    """kernel.align_batch of the streams at times t: the BATCH_KEYS rows (flags updated in
    place), or None when the numpy path must do it (kernel unavailable, odd columns)."""
    if not kernel.available():
        if strict:
            raise RuntimeError(f"backend='numba': {kernel.unavailable_reason()}")
        return None
    args = []
    for name, names, _gap, unwrap in ALIGNED_STREAMS:
        h = _batch_columns(streams.get(name), names, unwrap)
        if h is None:
            return None
        args.extend(h)
    A = np.empty((len(kernel.BATCH_KEYS), t.size))
    try:
        kernel.align_batch(np.ascontiguousarray(t), *args, _scan_params(inst), A, flags)
    except Exception as exc:  # a compile failure: numpy takes over
        if strict:
            raise
        kernel.disable(f"{type(exc).__name__}: {exc}".splitlines()[0])
        return None
    return A


def _align_streams_one(t, streams, inst):
    """:func:`align_stream` of every aligned stream for one target time (the live node's case),
    on Python floats (``alignment.align_stream_one``, the same numbers): [(values, valid)] in
    ALIGNED_STREAMS order, or None when a source window is not clean (then the array path
    does it)."""
    out = []
    for name, names, gap, unwrap in ALIGNED_STREAMS:
        res = align_stream_one(t, streams.get(name), names, getattr(inst, gap), unwrap)
        if res is None:
            return None
        out.append(res)
    return out


_TWO_PI = 2.0 * math.pi


def _aligned_one(out, one, inst):
    """The rest of :func:`align` for one sample, on Python floats (Python's float ``%`` is
    numpy's ``mod``: same remainder, same sign of zero), with every column a row of one array."""
    (att, ok_att), (vel, ok_vel), (tem, ok_tem), (hum, ok_hum), (fix, _) = one
    flags = 0
    att["roll"] = (att["roll"] + math.pi) % _TWO_PI - math.pi
    att["heading"] = (att["heading"] - inst.heading_offset_deg * DEG) % _TWO_PI
    if not (ok_att and ok_vel):
        flags |= NO_INS
    if not ok_tem:
        flags |= NO_TEMPERATURE
    if not ok_hum or not math.isfinite(hum["rh"]):
        hum["rh"] = 0.5
        flags |= HUMIDITY_ASSUMED
    vals = {k: float(out[k][0]) for k in ("t", "p_si", "q_ci", "dp_alpha", "dp_beta")}
    for d in (att, vel, tem, hum, fix):
        vals.update(d)
    rows = np.array(list(vals.values()), dtype=float)[:, None]
    res = dict(zip(vals, rows))
    if "t_ns" in out:
        res["t_ns"] = out["t_ns"]
    res["flags"] = np.array([flags], dtype=np.uint32)
    return res


def estimate_aligned(
    a: Mapping[str, ArrayLike], inst: Installation, block: int = BLOCK, backend: str = "auto"
) -> dict[str, np.ndarray]:
    """Wind and air data from aligned inputs (see :func:`align`); returns the ``air`` columns.

    block: samples per solver block (the static-error passes stop when the whole block has
    converged). backend: ``"numba"`` the compiled loop of :mod:`.kernel`, ``"numpy"`` the reference
    functions of airdata/flow_angles/static_error/wind, ``"auto"`` (default) the kernel when numba
    works and every input column is a 1-D float64 array of the probe's length, else numpy (with one
    warning a process when numba is missing or fails). Both give the same results to rounding.
    "auto" also keeps to numpy for fewer than AUTO_KERNEL_MIN_SAMPLES samples until the kernel is
    warm: importing numba and loading the kernel (~0.6 s) costs more than numpy on a short flight.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, not {backend!r}")
    if int(block) != block or block < 1:
        raise ValueError(f"block must be a positive whole number of samples, not {block!r}")
    block = int(block)
    n = len(a["t"])
    out = dict(zip(OUTPUT_KEYS, np.empty((len(OUTPUT_KEYS), n))))  # one allocation, rows contiguous
    out["t"][:] = a["t"]
    if "t_ns" in a:
        out["t_ns"] = a["t_ns"]
    flags_in = np.asarray(a.get("flags", np.zeros(n, dtype=np.uint32)), dtype=np.uint32)
    flags = None
    if backend == "numba" or (backend == "auto" and (n >= AUTO_KERNEL_MIN_SAMPLES or kernel_cache.warm())):
        flags = _estimate_kernel(a, inst, block, out, flags_in, strict=backend == "numba")
    if flags is None:
        flags = np.array(flags_in, copy=True)
        _estimate_numpy(a, inst, block, out, flags)
    out["flags"] = flags
    return out


def estimate_scan(
    t_ns: int,
    probe: tuple[float, float, float, float],
    histories: Mapping[str, tuple[np.ndarray, int]],
    inst: Installation,
    lists: bool = False,
) -> tuple[dict, dict] | None:
    """:func:`align` and :func:`estimate_aligned` of one probe scan in one compiled call
    (``kernel.scan``; the live node's case): the same numbers as the two functions give for it.

    t_ns: the scan's stamp (int, ns); probe: (p_si, q_ci, dp_alpha, dp_beta) (Pa);
    histories: {stream: (rows, n)} for the streams of ALIGNED_STREAMS that have samples, rows a
    C-contiguous float64 2-D array whose first rows are t (s, sorted, unique) and the stream's
    ALIGNED_STREAMS columns (physics frames, SI), n the samples in it. Returns (aligned, air) as
    :func:`align` and :func:`estimate_aligned` return them (one-sample rows), or None when the
    kernel is not available and warm or a window is not clean (the caller takes those paths).
    ``lists``: the float columns as one-element lists instead (``t_ns`` and ``flags`` stay
    arrays): 36 numpy row views cost more than the compiled scan itself.
    """
    if not kernel_cache.warm("scan_warm"):
        return None
    F, I = _packed(inst)  # noqa: E741
    G = _scan_params(inst)
    args = []
    for name in kernel.SCAN_STREAMS:
        h = histories.get(name)
        args.extend(h if h is not None else _NO_HISTORY[name])
    t = t_ns / 1e9 - inst.pressure_delay_s  # int / float rounds the int first, as numpy does
    A = np.empty((len(ALIGNED_KEYS), 1))
    O = np.empty((len(OUTPUT_KEYS), 1))  # noqa: E741
    FL = np.empty(2, dtype=np.uint32)
    try:
        status = kernel.scan(t, probe, *args, G, F, I, A, O, FL)
    except Exception as exc:  # a compile failure: the Python paths take over
        kernel.disable(f"{type(exc).__name__}: {exc}".splitlines()[0])
        return None
    if status != kernel.SCAN_OK:
        return None
    t_out = np.array([t_ns - int(round(inst.pressure_delay_s * 1e9))], dtype=np.int64)
    if lists:
        aligned = {k: [v] for k, v in zip(ALIGNED_KEYS, A[:, 0].tolist())}
        air = {k: [v] for k, v in zip(OUTPUT_KEYS, O[:, 0].tolist())}
    else:
        aligned = dict(zip(ALIGNED_KEYS, A))
        air = dict(zip(OUTPUT_KEYS, O))
    aligned["t_ns"] = t_out
    aligned["flags"] = FL[0:1]
    air["t_ns"] = t_out
    air["flags"] = FL[1:2]
    return aligned, air


_NO_HISTORY = {name: (np.zeros((1 + len(names), 1)), 0) for name, names, _g, _u in ALIGNED_STREAMS}
_SCAN_PARAMS: list = []


def _scan_params(inst):
    """kernel.scan's G array for an Installation (the last one cached by identity)."""
    last = _SCAN_PARAMS
    if last and last[0] is inst:
        return last[1]
    G = np.array(
        [
            inst.ins_max_gap_s,
            inst.slow_max_gap_s,
            inst.heading_offset_deg * DEG,
            NO_INS,
            NO_TEMPERATURE,
            HUMIDITY_ASSUMED,
        ],
        dtype=float,
    )
    _SCAN_PARAMS[:] = [inst, G]
    return G


def _kernel_columns(a, n, strict):
    """The kernel's input columns as C-contiguous float64 (n,), or None when one does not fit.

    A strided float64 view is copied (the same numbers); other dtypes go to the numpy path, whose
    arithmetic they would change, unless the kernel was asked for (strict): then real numbers are
    converted and anything else is a ValueError.
    """
    cols = []
    for k in kernel.IN_ORDER:
        x = a[k]
        if not (isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == (n,)):
            if not strict:
                return None
            x = np.asarray(x)
            if x.dtype.kind not in "biuf" or x.shape != (n,):
                raise ValueError(
                    f"backend='numba' needs column {k!r} as {n} real numbers, "
                    f"got shape {x.shape} dtype {x.dtype}"
                )
        cols.append(np.ascontiguousarray(x, dtype=np.float64))
    return cols


_PACKED = {}
_PACKED_LAST: list = []
_FALLBACK_WARNED = []


def _packed(inst):
    """The kernel's parameter arrays for an Installation, cached (the live node calls at 100 Hz;
    the last one is found by identity first, as hashing the dataclass costs ~20 us)."""
    last = tuple(_PACKED_LAST)  # one read: another thread may replace the pair meanwhile
    if last and last[0] is inst:
        return last[1]
    bits = (NAN_INPUT, OUT_OF_RANGE, LOW_TAS, NAN_BITS)
    try:
        hit = _PACKED.get(inst)
    except TypeError:  # an Installation built with lists is not hashable
        return kernel.pack(inst, bits)
    if hit is None:
        if len(_PACKED) > 64:
            _PACKED.clear()
        hit = _PACKED[inst] = kernel.pack(inst, bits)
    _PACKED_LAST[:] = [inst, hit]
    return hit


def kernel_parameters(inst: Installation) -> tuple[np.ndarray, np.ndarray]:
    """The compiled kernel's (F, I) parameter arrays of an Installation (``kernel.pack`` with the
    estimator's flag bits), cached."""
    return _packed(inst)


def _estimate_kernel(a, inst, block, out, flags_in, strict):
    """Fill ``out`` with the numba kernel and return the flags; None when numpy must do it."""
    if not kernel.available():
        if strict:
            raise RuntimeError(f"backend='numba': {kernel.unavailable_reason()}")
        _warn_fallback(kernel.unavailable_reason())
        return None
    n = len(out["t"])
    if flags_in.shape != (n,):
        if strict:
            raise ValueError(f"flags has shape {flags_in.shape}, the probe {n} samples")
        return None
    cols = _kernel_columns(a, n, strict)
    if cols is None:
        return None
    F, I = _packed(inst)  # noqa: E741
    flags = np.empty(n, dtype=np.uint32)
    try:
        kernel.run(
            cols, [out[k] for k in kernel.OUT_ORDER], np.ascontiguousarray(flags_in), flags, F, I, block
        )
    except Exception as exc:  # a compile failure must not stop the estimator: numpy takes over
        if strict:
            raise
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0]
        kernel.disable(reason)
        _warn_fallback(reason)
        return None
    return flags


def _warn_fallback(reason):
    if not _FALLBACK_WARNED:
        _FALLBACK_WARNED.append(reason)
        warnings.warn(
            f"numba estimator kernel unavailable ({reason}); using the numpy path " f"(~3x slower)",
            RuntimeWarning,
            stacklevel=4,
        )


def _estimate_numpy(a, inst, block, out, flags):
    """The reference path: the physics modules' numpy functions on blocks of samples; fills
    ``out`` and updates ``flags`` in place."""
    n = len(out["t"])
    max_ang = inst.max_flow_angle_deg * DEG
    lever = tuple(inst.lever_arm)
    for i0 in range(0, n, block):
        s = slice(i0, min(n, i0 + block))
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            p_si, q_ci = a["p_si"][s], a["q_ci"][s]
            ad = solve_air_data(
                p_si, q_ci, a["dp_alpha"][s], a["dp_beta"][s], a["T_total"][s], a["rh"][s], inst
            )
            alpha, beta = flow_angles.corrected_angles(ad["alpha_i"], ad["beta_i"], inst)
            tas = ad["tas"]
            ta, tb = np.tan(alpha), np.tan(beta)
            ua = tas / np.sqrt(1.0 + ta * ta + tb * tb)
            u, v, w = wind_met(
                tas,
                alpha,
                beta,
                a["roll"][s],
                a["pitch"][s],
                a["heading"][s],
                a["v_n"][s],
                a["v_e"][s],
                a["v_d"][s],
                a["p"][s],
                a["q"][s],
                a["r"][s],
                lever,
                body_air=(ua, ua * tb, ua * ta),
            )
            f = flags[s]
            # NaN anywhere in the inputs or results shows in the sum; the causes are told apart below
            finite_out = np.isfinite(u + v + w + tas)
            raw_nan = ~np.isfinite(p_si + q_ci + a["dp_alpha"][s] + a["dp_beta"][s])
            f |= raw_nan.view(np.uint8) * np.uint32(NAN_INPUT)
            rng = (p_si <= 0) | (ad["p_s"] <= 0) | (np.abs(alpha) > max_ang) | (np.abs(beta) > max_ang)
            # computed air data that no physics here describes (MACH_MAX .. PS_MAX; NaN passes)
            rng |= (ad["mach"] >= MACH_MAX) | (np.abs(ad["dps"]) > DPS_MAX) | (ad["R"] > R_MOIST_MAX)
            rng |= ad["p_s"] > PS_MAX
            f |= rng.view(np.uint8) * np.uint32(OUT_OF_RANGE)
            # low TAS: a TAS computed and slow, or none computed from pressures that are surely
            # slow (q_ci under min_tas's in the thinnest air: taxiing, the flow-angle ratios
            # blow up); a TAS missing for another reason (temperature, angles) is not "low"
            slow = (q_ci < Q_SLOW_PER_PA * inst.min_tas**2 * p_si) & ~raw_nan & ~(tas == tas)
            f |= ((tas < inst.min_tas) | slow).view(np.uint8) * np.uint32(LOW_TAS)
            f |= (~finite_out & ((f & NAN_BITS) == 0)).view(np.uint8) * np.uint32(NAN_INPUT)
            vals = {
                "u": u,
                "v": v,
                "w": w,
                "tas": tas,
                "alpha": alpha,
                "beta": beta,
                "p_s": ad["p_s"],
                "q_c": ad["q_c"],
                "T_s": ad["T_s"],
                "mach": ad["mach"],
                "ua_x": ua,
                "ua_y": ua * tb,
                "ua_z": ua * ta,
                "alpha_i": ad["alpha_i"],
                "beta_i": ad["beta_i"],
                "dps": ad["dps"],
            }
        bad = (f & NAN_BITS) != 0
        any_bad = bad.any()
        for k, val in vals.items():
            dst = out[k][s]
            dst[...] = val
            if any_bad:
                dst[bad] = np.nan


def estimate(
    streams: Mapping[str, Mapping[str, ArrayLike]], inst: Installation, block: int = BLOCK
) -> dict[str, np.ndarray]:
    """Align the streams and estimate wind and air data at every probe sample."""
    return estimate_aligned(align(streams, inst), inst, block=block)


def flag_counts(flags: ArrayLike) -> dict[str, int]:
    """{flag name: number of samples with that bit} for the bits that occur."""
    flags = np.asarray(flags, dtype=np.uint32)
    if flags.size <= 8:  # a live scan or two: Python ints (the array form costs ~16 numpy calls)
        fl = flags.ravel().tolist()
        counts = ((name, sum(1 for f in fl if f & bit)) for bit, name in FLAG_NAMES.items())
        return {name: c for name, c in counts if c}
    return {
        name: int(np.count_nonzero(flags & bit)) for bit, name in FLAG_NAMES.items() if np.any(flags & bit)
    }
