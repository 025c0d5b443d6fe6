"""The wind node's computing, without ROS: a batch of ready probe scans in, the output columns out.

``Computation.compute(batch, sched, covariance)`` takes the scans a ``wind_node.live.scheduler
.Scheduler`` released (``Scheduler.ready``) and the scheduler's stream histories, and returns the
estimator's ``air`` columns (with the covariance columns and the flags) and the scans' stamps;
``Computation.published`` is called once they are out. Nothing here imports rclpy or reads a
message queue, so the rules below are unit-tested on a simulated flight against
``wind_node.physics.pipeline`` (tests/nodes/test_wind_computation.py).

Per batch: the queued input payloads are decoded in one call per topic (``Codecs``:
``msgs_adapters.ros.SmallCodec`` for a few messages, ``msgs_adapters.cdr.decode`` for batches),
converted to physics frames (``msgs_adapters.convert``) and the estimator
(``wind_node.physics.estimator``) runs once, on the scheduler's histories: a scan stamped t at
t - pressure_delay_s, interpolated between the two neighbouring samples of each stream, never
extrapolated (the alignment rule of ``wind_node.live.wind``: the same result as ``windcomp
process`` on the same messages); what a scan lacks is flagged and its outputs are NaN.

Estimator path: one in-process scan (a driver's read, ``Scan.whole``) with every history in the
compiled kernel's row order goes through ``estimator.estimate_scan`` (alignment and estimator in
one compiled call); anything else (several scans, CDR payloads, a window the compiled scan does
not take, a kernel not loaded yet) through ``estimator.align`` + ``estimate_aligned``, on Python floats for one scan. The
kernel is loaded from numba's cache at start, or, on a fresh install, compiled by a child process
started after the first output (or ``COMPILE_AFTER_S`` without one) while numpy serves.

Outputs carry the first-order covariance of ``wind_node.physics.pipeline.add_covariance`` (what
``windcomp process`` computes, with the installation's ``uncertainty`` sigmas), refreshed every
``covariance_period_s`` (``Covariance``); in between the latest one is used, NaN on NaN samples.

CPU figures (/diagnostics ``cpu_*_us_per_scan``): the phases decode, estimate, covariance and
publish are timed (``time.thread_time``, in whichever thread computes) on one live scan in
``TIMING_EVERY`` and on every batch of several scans (``PhaseTimes``).
"""

from __future__ import annotations

import struct
import time
from collections import deque
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from msgs_adapters import cdr
from msgs_adapters.ros import raw_stamp_ns, small_codec
from msgs_adapters.topics import topic_spec
from wind_node.live.scheduler import PROBE_LIST, PROBE_NAMES, STREAM_OF, Scan, Scheduler
from wind_node.physics import estimator, kernel_cache
from wind_node.physics.pipeline import COVARIANCE_KEYS, add_covariance

if TYPE_CHECKING:
    from collections.abc import Iterator, Sequence

    from wind_node.physics.covariance import InputSigmas
    from wind_node.physics.installation import Installation

FP = 'sensor_msgs/msg/FluidPressure'

# the order of ``WindNode.stats`` (and of its /diagnostics values)
STATS_KEYS = (
    'computed',
    'valid',
    'nan',
    'computed_waiting',
    'incomplete_scans',
    'bad_payloads',
    'batches',
    'duplicate_scans',
    'out_of_order_scans',
    'compute_errors',
    'local_errors',
)
SCHEDULER_COUNTS = ('computed_waiting', 'incomplete_scans')  # of STATS_KEYS: Scheduler.counts
NAN_COVARIANCE = [float('nan')] * len(COVARIANCE_KEYS)
COMPILE_AFTER_S = 10.0  # a fresh install's kernel compile starts by then without an output
TIMING_EVERY = 8  # live, one scan in this many has its computing phases timed (diagnostics)
DEFER_COVARIANCE_MAX = 4  # batches up to this size refresh the covariance after publishing
PHASES = ('decode', 'estimate', 'covariance', 'publish')


def as_arrays(cols: dict) -> dict:
    """``estimate_scan(lists=True)``'s one-element lists as arrays (other values as they are)."""
    return {k: np.array(v) if type(v) is list else v for k, v in cols.items()}


def _no_clock() -> float:
    return 0.0


# ---------------------------------------------------------------------- decoding of the inputs
def _decode(msgtype: str, raws: list, codec: object = None) -> dict | None:
    try:
        return codec.decode(raws) if codec is not None else cdr.decode(msgtype, raws)
    except (cdr.CdrError, ValueError, struct.error):
        return None


def _decode_each(msgtype: str, raws: list, keep_rows: bool = False) -> tuple[dict | None, int]:
    """Decode one by one; bad payloads are dropped (or NaN rows with ``keep_rows``)."""
    good, bad_idx = [], []
    for i, r in enumerate(raws):
        if _decode(msgtype, [r]) is None:
            bad_idx.append(i)
        else:
            good.append(r)
    if not keep_rows:
        return (cdr.decode(msgtype, good) if good else None), len(bad_idx)
    fill = cdr.decode(msgtype, good) if good else None
    out = {'fluid_pressure': np.full(len(raws), np.nan)}
    if fill is not None:
        mask = np.ones(len(raws), bool)
        mask[bad_idx] = False
        out['fluid_pressure'][mask] = fill['fluid_pressure']
    return out, len(bad_idx)


class Codecs:
    """The CDR side of the input topics: ``plausible[topic]`` (the check of a raw payload
    before it is queued), ``stamps`` (header stamps, ns), ``decode`` (the scheduler's
    ``Decoder``) and ``probe_values`` (the probe ports' payloads of a batch)."""

    def __init__(self) -> None:
        self.msgtypes = {t: topic_spec(t).msgtype for t in STREAM_OF}
        self._codecs = {t: small_codec(m) for t, m in self.msgtypes.items()}
        self._fp = small_codec(FP)
        self.plausible: dict[str, Callable[[bytes], bool]] = {t: self._fp.plausible for t in PROBE_LIST}
        self.plausible.update((t, c.plausible) for t, c in self._codecs.items())

    def stamps(self, topic: str, msgs: Sequence[bytes]) -> list[int | None]:
        """The header stamps (ns) of CDR payloads of ``topic``; None: not a plausible message."""
        check = self.plausible[topic]
        out = []
        for m in msgs:
            t = raw_stamp_ns(m)
            out.append(t if t is not None and check(m) else None)
        return out

    def decode(self, topic: str, raws: list) -> tuple[dict | None, int]:
        """The scheduler's ``decode``: one call for the batch, else one by one (bad dropped)."""
        msgtype = self.msgtypes[topic]
        cols = _decode(msgtype, raws, self._codecs[topic])
        if cols is None:
            return _decode_each(msgtype, raws)
        return cols, 0

    def probe_values(self, raws: list) -> tuple[dict, int]:
        """FluidPressure payloads in one call (``fluid_pressure``, Pa, one a payload: NaN for one
        that would not decode) and how many would not."""
        if not raws:
            return {'fluid_pressure': np.empty(0)}, 0
        dec = _decode(FP, raws, self._fp)
        if dec is None:
            return _decode_each(FP, raws, keep_rows=True)
        return dec, 0


# ---------------------------------------------------------------------- timing
class PhaseTimes:
    """CPU seconds of the computation per phase (``PHASES``: ``total``), in whichever thread
    computes; a batch of several scans is always timed, one live scan in ``TIMING_EVERY``
    (a system call a phase). ``clock`` is the current batch's clock (``time.thread_time``, or
    a clock that reads 0 when the batch is not timed)."""

    def __init__(self) -> None:
        self.total = dict.fromkeys(PHASES, 0.0)
        self._prev = dict(self.total)
        self._tick = 0
        self.scans = self._scans_prev = 0  # scans whose phases were timed
        self.clock: Callable[[], float] = _no_clock

    def start(self, n: int) -> Callable[[], float]:
        """The clock of a batch of ``n`` scans (counted as timed when it is)."""
        self._tick += 1
        if n > 1 or self._tick % TIMING_EVERY == 0:
            self.scans += n
            self.clock = time.thread_time
        else:
            self.clock = _no_clock
        return self.clock

    def per_scan(self) -> dict[str, float]:
        """``cpu_<phase>_us_per_scan`` (µs of CPU per timed scan) since the last call, which
        starts the next interval."""
        timed = max(1, self.scans - self._scans_prev)
        prev = self._prev
        out = {f'cpu_{k}_us_per_scan': 1e6 * (v - prev[k]) / timed for k, v in self.total.items()}
        self._prev = dict(self.total)
        self._scans_prev = self.scans
        return out


# ---------------------------------------------------------------------- covariance
class Covariance:
    """First-order covariance of the wind and air velocity (``add_covariance``), computed for a
    whole batch at most every ``period_s`` (s of ``clock``): at one sample a batch it costs more
    than the estimator itself, and it varies slowly (TAS, attitude, flow angles). In between, a
    sample carries the latest computed covariance (``last``: the COVARIANCE_KEYS values of the
    latest valid sample; NaN where the sample is invalid). Live (a batch of up to
    ``DEFER_COVARIANCE_MAX`` scans) a due refresh is computed after the batch is published
    (``refresh``), for the samples that follow: it costs more than the rest of a scan and would
    otherwise sit in every tenth scan's latency. The first batch always gets its own."""

    def __init__(
        self,
        inst: Installation,
        sigmas: InputSigmas,
        period_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.inst = inst
        self.sigmas = sigmas
        self.period = float(period_s)
        self.clock = clock
        self.last: list[float] | None = None
        self.pending: tuple[dict, dict] | None = None  # (aligned, air) of a deferred refresh
        self.time = 0.0  # clock of the latest refresh

    def fill(self, aligned: dict, air: dict) -> None:
        """The batch's covariance columns into ``air``: its own when a refresh is due and not
        deferred, else the latest one (a due refresh then waits for ``refresh``)."""
        due = self.last is None or self.clock() - self.time >= self.period
        if due and (self.last is None or len(air['t']) > DEFER_COVARIANCE_MAX):
            self._new(aligned, air)
            return
        if due:
            self.pending = (aligned, dict(air))
        flags = air['flags']
        if len(flags) == 1:  # live: one scan (one-element tuples: no numpy set-up)
            vals = NAN_COVARIANCE if int(flags[0]) & estimator.NAN_BITS else self.last
            cols = [(v,) for v in vals]
        else:
            bad = (flags & estimator.NAN_BITS) != 0
            cols = np.repeat(np.array(self.last)[:, None], len(bad), axis=1)
            cols[:, bad] = np.nan
        air.update(zip(COVARIANCE_KEYS, cols))

    def _new(self, aligned: dict, air: dict) -> None:
        """Fill the batch's covariance columns; its last valid sample becomes the latest one."""
        if type(aligned['t']) is list and not kernel_cache.warm("covariance_warm"):
            # estimate_scan's one-element lists, for the numpy propagation
            aligned, arrays = as_arrays(aligned), as_arrays(air)
            add_covariance(aligned, arrays, self.inst, self.sigmas)
            air.update({k: arrays[k] for k in COVARIANCE_KEYS})
        else:
            add_covariance(aligned, air, self.inst, self.sigmas)
        self.time = self.clock()
        good = np.flatnonzero(np.isfinite(air['var_u']))
        if good.size:
            i = int(good[-1])
            self.last = [float(air[k][i]) for k in COVARIANCE_KEYS]

    def refresh(self) -> None:
        """The refresh that ``fill`` deferred (called after publishing)."""
        pending, self.pending = self.pending, None
        if pending is not None:
            self._new(*pending)


# ---------------------------------------------------------------------- the computation
# modules numba imports once a process, when its registries are first built, for support the
# kernel does not use: scipy.linalg (its BLAS check, ~0.3-0.5 s of CPU) and cffi (typing of cffi
# functions, ~0.06-0.1 s)
_NUMBA_UNUSED = {'scipy.linalg': 'numba.np.arraymath', 'cffi': 'numba.core.typing.cffi_utils'}


@contextmanager
def _numba_lean() -> Iterator[None]:
    """While the kernel's cache loads (numba's typing and target registries are built then):
    the modules of ``_NUMBA_UNUSED`` are unimportable (numba then registers no BLAS functions
    and no cffi support in this process: a function that needed them would fail to compile
    and numpy would serve), and numba's scan of the installed distributions for
    ``numba_extensions`` entry points (~0.1 s of CPU with this host's ~260 distributions) is
    skipped (the kernel uses only numba's own types; the next compile in this process, if any,
    would still run it). Nothing is hidden that is already imported, or whose numba side is."""
    import sys

    try:
        import numba.core.entrypoints as entrypoints
    except ImportError:  # no numba: nothing loads
        entrypoints = None
    hidden = [m for m, by in _NUMBA_UNUSED.items() if m not in sys.modules and by not in sys.modules]
    for m in hidden:
        sys.modules[m] = None
    skip = entrypoints is not None and not getattr(entrypoints, '_already_initialized', True)
    if skip:
        entrypoints._already_initialized = True
    try:
        yield
    finally:
        if skip:
            entrypoints._already_initialized = False
        for m in hidden:
            if sys.modules.get(m, 0) is None:
                del sys.modules[m]


class Computation:
    """The estimator of the wind node's batches (module docstring), its covariance, its counts
    and CPU figures. ``inst``: the installation; ``sigmas``: the covariance's input
    uncertainties (None: no covariance); ``covariance_period_s``: its refresh period (s of
    ``clock``, monotonic); ``now``: the start time (``clock``). Not thread-safe: the caller
    serialises (the node's lock)."""

    def __init__(
        self,
        inst: Installation,
        sigmas: InputSigmas | None,
        covariance_period_s: float,
        now: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.inst = inst
        self.delay_s = float(inst.pressure_delay_s)
        self.codecs = Codecs()
        self.cov = None if sigmas is None else Covariance(inst, sigmas, covariance_period_s, clock)
        self.times = PhaseTimes()
        self.t_start = now
        # the output counts but the scheduler's; compute_errors and local_errors are the node's
        self.counts = dict.fromkeys((k for k in STATS_KEYS if k not in SCHEDULER_COUNTS), 0)
        self.flag_counts: dict[str, int] = {}
        self.latency_ns: deque = deque(maxlen=2000)  # probe stamp to published, wall ns
        self._last = None  # (air, index, probe stamp) of the latest valid sample: see ``last``
        self._last_wall = 0.0  # monotonic s when it was published
        self._mark = 0.0  # the clock at the end of ``compute`` (the publish phase's start)
        self.first_output: float | None = None  # time.monotonic() when the first outputs went out
        # load the fused estimator from numba's cache now, or (a fresh install: ~30 s to
        # compile) have a child process build the cache while numpy serves this run, started
        # after the first output (or COMPILE_AFTER_S without one) so that its minutes of CPU do
        # not slow the way there. (Loading the cache beside the running graph was tried again:
        # numba's registries hold the GIL for 80-160 ms at a time, and the first second's scans
        # were late or lost INS samples.)
        # (a fresh install, no cache to load: numba is not even imported in this run)
        self.compile_later = kernel_cache.surely_uncompiled()
        if not self.compile_later:
            from wind_node.physics import kernel

            self.compile_later = kernel.available() and not kernel.is_warm() and not kernel._cached()
        if not self.compile_later:
            with _numba_lean():
                kernel.warm_up_in_background()

    # ------------------------------------------------------------------ estimator path
    def start_compile(self) -> None:
        """Have a child process compile the kernel now (a fresh install; see ``__init__``)."""
        self.compile_later = False
        kernel_cache.start_compile()

    def housekeeping(self, now: float) -> None:
        """The periodic check (``now``: monotonic s): a fresh install's compile starts
        ``COMPILE_AFTER_S`` after the start at the latest."""
        if self.compile_later and now - self.t_start > COMPILE_AFTER_S:
            self.start_compile()

    def warm_up(self) -> None:
        """One throw-away sample through the estimator (and covariance), so that compiling or
        loading its kernel does not delay the first live scan."""
        t = np.array([0.0, 1.0])
        one = lambda v: np.full(2, float(v))  # noqa: E731
        streams = {
            'probe': {'t': t, 'p_si': one(8e4), 'q_ci': one(2e3), 'dp_alpha': one(0.0), 'dp_beta': one(0.0)},
            'attitude': {
                't': t,
                'roll': one(0),
                'pitch': one(0),
                'heading': one(0),
                'p': one(0),
                'q': one(0),
                'r': one(0),
            },
            'velocity': {'t': t, 'v_n': one(60), 'v_e': one(0), 'v_d': one(0)},
            'temperature': {'t': t, 'T_total': one(290)},
            'humidity': {'t': t, 'rh': one(0.5)},
        }
        try:
            aligned = estimator.align(streams, self.inst)
            air = estimator.estimate_aligned(aligned, self.inst)
            if self.cov is not None:
                add_covariance(aligned, air, self.inst, self.cov.sigmas)
        except Exception:  # noqa: BLE001 - a real scan will show the problem on /diagnostics
            pass

    # ------------------------------------------------------------------ one batch
    def probe_stream(self, batch: list[Scan]) -> dict:
        """The probe stream (``t_ns``, ``t`` s and the four pressures, Pa) of a batch: the
        payloads decoded in one call, NaN for a port that never came or would not decode."""
        n = len(batch)
        stamps = np.fromiter((b.stamp_ns for b in batch), np.int64, n)
        if all(b.whole for b in batch):  # in-process scans: the values themselves
            cols = dict(zip(PROBE_NAMES, np.array([b.values for b in batch], dtype=float).T))
        else:
            cols = dict(zip(PROBE_NAMES, self._port_values(batch).T))
        cols['t_ns'] = stamps
        cols['t'] = stamps / 1e9
        return cols

    def _port_values(self, batch: list[Scan]) -> np.ndarray:
        """(n, 4) pressures (Pa, PROBE_LIST order) of scans with CDR payloads or in-process
        values per port, NaN for a port that never came or would not decode."""
        n = len(batch)
        flat, where = [], []
        values = np.full((n, 4), np.nan)
        for i, scan in enumerate(batch):
            for k, r in enumerate(scan.values):
                if r is None:
                    continue
                if isinstance(r, float):  # in-process: the value itself
                    values[i, k] = r
                else:
                    flat.append(r)
                    where.append((i, k))
        dec, bad = self.codecs.probe_values(flat)
        self.counts['bad_payloads'] += bad
        if where:
            rows = np.array(where, dtype=np.int64)
            values[rows[:, 0], rows[:, 1]] = dec['fluid_pressure']
        return values

    def align_estimate(self, probe: dict, hist: Mapping) -> tuple[dict, dict]:
        """estimator.align + estimate_aligned of a batch of probe scans over the histories'
        windows (``hist``: the scheduler's ``History`` per stream; the Python paths: several
        scans, DDS payloads, or a window the compiled scan does not take)."""
        t_target = probe['t'] - self.delay_s
        streams = {'probe': probe}
        one = len(t_target) == 1
        if one:
            lo_t = hi_t = float(t_target[0])
        else:
            lo_t, hi_t = float(np.min(t_target)), float(np.max(t_target))
        for name, h in hist.items():
            streams[name] = h.window(lo_t, hi_t, lists=one)
        aligned = estimator.align(streams, self.inst)
        return aligned, estimator.estimate_aligned(aligned, self.inst)

    def compute(self, batch: list[Scan], sched: Scheduler, covariance: bool) -> tuple[dict, list[int]]:
        """The outputs of a batch of ready scans: (``air``, the scans' stamps in ns). ``air`` is
        the estimator's columns (physics frames, SI; one-element lists for one compiled scan),
        with the covariance columns when ``covariance`` (somebody receives them), and ``flags``
        (DUPLICATE_STAMP / OUT_OF_ORDER on the first scan against the previous batch). The
        queued inputs are decoded into ``sched``'s histories first."""
        tm = self.times.total
        clock = self.times.start(len(batch))
        c0 = clock()
        sched.decode_pending()
        res = None
        if len(batch) == 1 and batch[0].whole:
            # one in-process scan (live): alignment and estimator in one compiled call
            hists = sched.hist
            hist = {name: (h.data, h.n) for name, h in hists.items() if h.scan_rows}
            if len(hist) == len(hists):
                c1 = clock()
                res = estimator.estimate_scan(batch[0].stamp_ns, batch[0].values, hist, self.inst, lists=True)
        if res is None:
            probe = self.probe_stream(batch)
            stamps = probe['t_ns'].tolist()
            c1 = clock()
            aligned, air = self.align_estimate(probe, sched.hist)
        else:
            aligned, air = res
            stamps = [batch[0].stamp_ns]
        tm['decode'] += c1 - c0
        c2 = clock()
        tm['estimate'] += c2 - c1
        order = sched.computed(stamps[0], stamps[-1])  # duplicate or out-of-order scan
        if order:
            air['flags'][0] |= order
        if covariance and self.cov is not None:
            self.cov.fill(aligned, air)
        self._mark = c3 = clock()
        tm['covariance'] += c3 - c2
        return air, stamps

    def published(self, air: dict, stamps: list[int]) -> None:
        """After ``compute``'s outputs went out: the publish phase's CPU, the latencies (stamp
        to now, wall ns), a deferred covariance refresh, the counts, the latest valid sample."""
        tm = self.times.total
        clock = self.times.clock
        tm['publish'] += clock() - self._mark
        done = time.time_ns()
        if self.first_output is None:
            self.first_output = time.monotonic()
        if self.compile_later:
            self.start_compile()
        cov = self.cov
        if cov is not None and cov.pending is not None:
            c4 = clock()
            cov.refresh()
            tm['covariance'] += clock() - c4
        # bookkeeping on Python ints: one scan a batch live, where numpy calls cost most
        flags = air['flags']
        fl = flags.tolist()
        self.latency_ns.extend(done - s for s in stamps)
        n = len(stamps)
        nan_bits = estimator.NAN_BITS
        good = [i for i, f in enumerate(fl) if not f & nan_bits]
        if good:
            self._last = (air, good[-1], stamps[good[-1]])
            self._last_wall = time.monotonic()
        st = self.counts
        st['computed'] += n
        st['batches'] += 1
        st['nan'] += n - len(good)
        st['valid'] += len(good)
        if any(fl):
            st['duplicate_scans'] += sum(1 for f in fl if f & estimator.DUPLICATE_STAMP)
            st['out_of_order_scans'] += sum(1 for f in fl if f & estimator.OUT_OF_ORDER)
            for name, c in estimator.flag_counts(flags).items():
                self.flag_counts[name] = self.flag_counts.get(name, 0) + c

    def nan_outputs(self, batch: list[Scan], delay_ns: int) -> dict:
        """NaN outputs for scans whose computation failed (never silently dropped; counted by
        ``counted_nan`` once published). ``delay_ns``: the probe's pressure delay."""
        t_ns = np.fromiter((b.stamp_ns for b in batch), np.int64, len(batch)) - delay_ns
        nan = np.full(len(batch), np.nan)
        air = {'t_ns': t_ns, 't': t_ns / 1e9}
        for k in estimator.OUTPUT_KEYS[1:]:
            air[k] = nan
        return air

    def counted_nan(self, n: int) -> None:
        """``n`` NaN outputs of ``nan_outputs`` went out (computed and nan)."""
        self.counts['computed'] += n
        self.counts['nan'] += n

    # ------------------------------------------------------------------ state
    def stats(self, sched_counts: Mapping[str, int]) -> dict[str, int]:
        """The output counts (``STATS_KEYS``, a copy) with the scheduler's ``counts``."""
        counts = self.counts
        return {k: sched_counts[k] if k in sched_counts else counts[k] for k in STATS_KEYS}

    def last(self) -> dict:
        """The latest valid output sample: u, v, w, tas, alpha, beta, p_s, T_s (SI, physics
        frames) and the scan's stamp_ns; {} before the first. Built when asked."""
        if self._last is None:
            return {}
        air, i, stamp = self._last
        out = {k: float(air[k][i]) for k in ('u', 'v', 'w', 'tas', 'alpha', 'beta', 'p_s', 'T_s')}
        out['stamp_ns'] = stamp  # the probe scan's stamp
        out['age_s'] = time.monotonic() - self._last_wall  # since it was published (wall s)
        return out
