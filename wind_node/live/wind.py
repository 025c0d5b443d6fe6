"""The wind node: the contract's input topics in, every output topic out, at the probe rate.

Subscriptions are raw (CDR bytes): a callback only reads the header stamp and queues the bytes;
decoding (one call per topic for everything pending: ``msgs_adapters.ros.SmallCodec`` for a few
messages, ``msgs_adapters.cdr.decode`` for batches), the frame
conversion (``msgs_adapters.convert``), the estimator (``wind_node.physics.estimator``) and the
encoding of the outputs happen once per batch of ready probe scans.

The scheduling below (pairing, readiness, max_wait, stream timeouts, clock jumps, the input counts
and the stream histories) is ``wind_node.live.scheduler.Scheduler``, without ROS; every input
reaches it through ``Scheduler.offer``. This node wires it to rclpy and the bus and computes,
encodes and publishes the batches it releases.

Alignment rule (the same result as ``windcomp process`` on the same messages): the four
``/probe/*`` pressures pair into a scan by identical stamp; a scan stamped t is computed at
t - pressure_delay_s once every waited stream (attitude ``/ins/imu``, velocity ``/ins/velocity``,
temperature, humidity) has delivered a sample stamped at or after that time, because the estimator
interpolates linearly between the two neighbouring samples and never extrapolates. A stream that
has been silent for ``stream_timeout_s`` is not waited for. A scan still waiting ``max_wait_s``
(wall time) after it arrived is computed with what is there: the estimator then flags the missing
inputs and the outputs are NaN (never a stale value presented as fresh); both are counted on
/diagnostics. Scans leave in arrival order.

A stream's stamp that jumps more than ``jump_threshold_s`` ahead of its predecessor counts for
readiness only once the next sample confirms the new time line (a single glitched stamp cannot make
every later scan look ready). The position (``/ins/fix``) is checked and counted but not decoded:
no output depends on it.

Batching: everything pending is handled in one pass, at most every ``min_batch_interval_s`` from
the subscription callbacks plus a housekeeping timer (``check_period_s``) that also applies the
``max_wait_s`` rule, so a fast replay costs one estimator call per batch, not per sample. Live,
a callback that sees a scan under way polls the queues for up to ``coalesce_s`` for the rest of
it, which saves the executor wake-ups of the scan's other messages.

In-process inputs (``bus``, a ``wind_node.live.local_bus.LocalBus``, as ``windcomp run`` wires
it): a topic that a driver of the same process publishes is taken from the bus, in the driver's
read thread (no DDS subscription for it, no executor wake-up, no CDR decoding), as a physics
record (``t_ns`` + the stream's columns; a probe driver's read, with its temperature and
humidity, as one record, an INS driver's read as one) or as message columns;
everything else (readiness, the estimator) is the same code. What is ready is computed at once
(no ``min_batch_interval_s`` hold), once per driver read (``LocalBus.group``: an INS read's
attitude, velocity and position are one hand-over); with every input in-process the housekeeping
timer runs every max(``check_period_s``, ``max_wait_s`` / 5), as only the max_wait rule needs it.
The node's state is guarded by one lock, as the drivers' threads and the executor both reach it.
A DDS publisher of such a topic outside the process is then not heard: /diagnostics says so.

Outputs carry the first-order covariance of ``wind_node.physics.pipeline.add_covariance`` (what
``windcomp process`` computes, with the installation's ``uncertainty`` sigmas), refreshed every
``covariance_period_s``; in between the latest one is used, NaN on NaN samples.
"""

from __future__ import annotations

import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np
from rclpy.node import Node

from msgs_adapters import cdr
from msgs_adapters.convert import OUTPUT_TOPICS, PROBE_TOPICS, air_to_columns
from msgs_adapters.one_sample import ONE_SAMPLE_MAX, output_payloads
from msgs_adapters.ros import drain, msg_class, quiet_subscription_events, small_codec, subscriber_qos
from msgs_adapters.topics import topic_spec
from wind_node.io.config import WIND_DEFAULTS
from wind_node.live.diagnostics import Diagnostics
from wind_node.live.local_bus import INS_READ, PROBE_SCAN, LocalBus
from wind_node.live.params import declare_parameters, node_kwargs
from wind_node.live.publishers import RawPublishers
from wind_node.live.scheduler import (
    PROBE_LIST,
    PROBE_NAMES,
    STREAM_OF,
    USED,
    WAITED,
    Scan,
    Scheduler,
    StreamInput,
)
from wind_node.physics import estimator, kernel
from wind_node.physics.installation import Installation
from wind_node.physics.pipeline import COVARIANCE_KEYS, add_covariance

if TYPE_CHECKING:
    from rclpy.context import Context

    from wind_node.physics.covariance import InputSigmas

NS = 1_000_000_000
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
NAN_COVARIANCE = [float('nan')] * len(COVARIANCE_KEYS)
COMPILE_AFTER_S = 10.0  # a fresh install's kernel compile starts by then without an output
TIMING_EVERY = 8  # live, one scan in this many has its computing phases timed (diagnostics)
DEFER_COVARIANCE_MAX = 4  # batches up to this size refresh the covariance after publishing


@contextmanager
def _numba_without_blas():
    """numba looks for BLAS once a process, when its registries are first built, by importing
    scipy.linalg (~0.5 s of CPU, a fifth of a warm start): the kernel uses no BLAS (no np.dot,
    no linalg), so while it loads, scipy.linalg is made unimportable (numba then registers no
    BLAS functions in this process: one that needed them would fail to compile and numpy would
    serve). Nothing is hidden when scipy.linalg or numba's registries are already imported."""
    import sys

    hide = 'scipy.linalg' not in sys.modules and 'numba.np.arraymath' not in sys.modules
    if hide:
        sys.modules['scipy.linalg'] = None
    try:
        yield
    finally:
        if hide and sys.modules.get('scipy.linalg', 0) is None:
            del sys.modules['scipy.linalg']


def _arrays(cols: dict) -> dict:
    """``estimate_scan(lists=True)``'s one-element lists as arrays (other values as they are)."""
    return {k: np.array(v) if type(v) is list else v for k, v in cols.items()}


class WindNode(Node):
    """Live estimator node (see the module docstring): the rclpy and bus wiring around a
    ``Scheduler`` (pairing, readiness, counts, histories), the estimator and the publishers.
    ``inst``: the installation (``wind_node.io.config.load_config``); ``params``: the node's own
    parameters (WIND_DEFAULTS); ``sigmas``: the input uncertainties of the covariance
    (``wind_node.io.config.load_sigmas``; None: Mallaun Table 3)."""

    def __init__(
        self,
        inst: Installation,
        params: dict | None = None,
        node_name: str = 'wind_node',
        *,
        context: Context | None = None,
        bus: LocalBus | None = None,
        sigmas: InputSigmas | None = None,
    ) -> None:
        super().__init__(node_name, context=context, **node_kwargs())
        self.p = declare_parameters(self, WIND_DEFAULTS, params)
        self.inst = inst
        # load the fused estimator from numba's cache now, or (a fresh install: ~30 s to
        # compile) have a child process build the cache while numpy serves this run, started
        # after the first output (or COMPILE_AFTER_S without one) so that its minutes of CPU do
        # not slow the way there. (Loading the cache beside the running graph was tried again:
        # numba's registries hold the GIL for 80-160 ms at a time, and the first second's scans
        # were late or lost INS samples.)
        self._compile_later = kernel.available() and not kernel.is_warm() and not kernel._cached()
        if not self._compile_later:
            with _numba_without_blas():
                kernel.warm_up_in_background()
        for key, value in inst.to_dict().items():  # visible, read-only copies
            self.declare_parameter(f'installation.{key}', value)
        p = self.p
        self.delay_s = float(inst.pressure_delay_s)
        jump_ns = int(max(p['jump_threshold_s'], 2.0 * inst.ins_max_gap_s, 2.0 * inst.slow_max_gap_s) * NS)
        self._msgtypes = {t: topic_spec(t).msgtype for t in STREAM_OF}
        self._codecs = {t: small_codec(m) for t, m in self._msgtypes.items()}
        self._fp_codec = small_codec(FP)
        # the plausibility check of a raw payload (before it is queued)
        self._plausible = {t: self._fp_codec.plausible for t in PROBE_LIST}
        self._plausible.update((t, c.plausible) for t, c in self._codecs.items())
        self.sched = Scheduler(
            int(round(self.delay_s * NS)),
            jump_ns,
            p['max_wait_s'],
            p['stream_timeout_s'],
            p['history_samples'],
            self._decode_raw,
        )
        self.min_interval = p['min_batch_interval_s']
        self.coalesce = p['coalesce_s']
        self.coalesce_poll = max(1e-5, p['coalesce_s'] / 8.0)
        # outputs go to DDS and to the bus's raw subscribers (a replay's recorder)
        self.pubs = RawPublishers(self, p['qos_depth'], bus=bus)
        for topic in OUTPUT_TOPICS:
            self.pubs.add(topic)
        qos = subscriber_qos(
            lossless=p['lossless'], depth=p['qos_depth'], best_effort=p['best_effort_inputs']
        )
        self._lock = threading.Lock()
        self.bus = bus
        self.local_topics: list[str] = []  # taken in-process from the bus
        self.subs = {}  # DDS subscriptions
        self.raw_local_topics: list[str] = []  # raw payloads from the bus (a replay's player)
        for topic in (*PROBE_LIST, *STREAM_OF):
            if bus is not None and bus.raw_publishers(topic):
                self.raw_local_topics.append(topic)
                continue
            if bus is not None and bus.publishers(topic):
                self.local_topics.append(topic)  # subscribed on the bus at the end of __init__
                continue
            msgtype = FP if topic in PROBE_TOPICS else self._msgtypes[topic]
            self.subs[topic] = self.create_subscription(
                msg_class(msgtype),
                topic,
                self._dds_cb(topic),
                qos,
                raw=True,
                event_callbacks=quiet_subscription_events(),
            )
        self._dds_topics = list(self.subs)  # probe ports first
        self._dds_probe = any(t in self.subs for t in PROBE_LIST)
        self._last = None  # (air, index, probe stamp) of the latest valid sample: see ``last``
        self.t_start = time.monotonic()
        self._last_process = 0.0
        self._stats = {
            'computed': 0,
            'valid': 0,
            'nan': 0,
            'bad_payloads': 0,
            'batches': 0,
            'duplicate_scans': 0,
            'out_of_order_scans': 0,
            'compute_errors': 0,
            'local_errors': 0,
        }
        self.flag_counts: dict[str, int] = {}
        self.latency_ns: deque = deque(maxlen=2000)
        # CPU seconds of the computation per phase, in whichever thread computes (diagnostics:
        # cpu_*_us_per_scan; benchmarks)
        self.timing = {'decode': 0.0, 'estimate': 0.0, 'covariance': 0.0, 'publish': 0.0}
        self._timing_prev = dict(self.timing)
        self._timing_tick = 0
        self._timed_scans = self._timed_prev = 0  # scans whose phases were timed
        self._computed_prev = 0
        self._diag_prev = time.monotonic()
        self.diag = Diagnostics(self)
        # every input in-process as records: no batch is held back, only the max_wait rule
        # needs the timer (raw payloads are batched as over DDS)
        every_local = bus is not None and not self.subs and not self.raw_local_topics
        # with DDS inputs, the housekeeping takes from their subscriptions: it must not run
        # beside the executor's callbacks (out-of-order takes), so its timers stay there
        self.TIMERS_ANY_THREAD = not self.subs
        self.create_timer(
            max(p['check_period_s'], p['max_wait_s'] / 5.0) if every_local else p['check_period_s'],
            self._housekeeping,
        )
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)
        self._cov = None
        self._cov_last = None  # COVARIANCE_KEYS values of the latest valid sample
        self._cov_pending = None
        self._cov_time = 0.0
        if p['covariance']:
            from wind_node.physics.covariance import InputSigmas

            self._cov = add_covariance
            self.sigmas = InputSigmas() if sigmas is None else sigmas
        self._warm_up()
        # last: a driver thread may deliver as soon as this is done
        self._local_pending = False
        if bus is not None and (self.local_topics or bus.publishers(PROBE_SCAN) or bus.publishers(INS_READ)):
            bus.on_group_end(self._local_group_end)
        self.local_scans = bus is not None and bus.publishers(PROBE_SCAN) > 0
        if self.local_scans:
            bus.subscribe(PROBE_SCAN, self._local_cb(PROBE_SCAN))
        if bus is not None and bus.publishers(INS_READ):
            bus.subscribe(INS_READ, self._local_ins_cb)
        for topic in self.local_topics:
            bus.subscribe(topic, self._local_cb(topic))
        for topic in self.raw_local_topics:
            bus.subscribe_raw(topic, self._local_raw_cb(topic))

    # ------------------------------------------------------------------ the scheduler's state
    @property
    def stats(self) -> dict[str, int]:
        """The output counts (a copy): computed, valid, nan, bad_payloads, batches, ... and the
        scheduler's computed_waiting and incomplete_scans."""
        counts = self.sched.counts
        return {k: counts[k] if k in counts else self._stats[k] for k in STATS_KEYS}

    @property
    def inputs(self) -> dict[str, StreamInput]:
        """The scheduler's bookkeeping of each non-probe input topic (counts of bad payloads,
        duplicates, jumps...)."""
        return self.sched.inputs

    @property
    def fifos(self) -> dict[str, deque]:
        """The probe ports' samples not yet paired into scans."""
        return self.sched.fifos

    @property
    def scans(self) -> list[Scan]:
        """The scans waiting to be computed."""
        return self.sched.scans

    @property
    def probe_bad(self) -> int:
        """Probe port samples without a time or a plausible payload."""
        return self.sched.probe_bad

    def delay_ns(self) -> int:
        """The probe's pressure delay (ns): a scan stamped t is computed at t - delay."""
        return self.sched.delay_ns

    # ------------------------------------------------------------------ callbacks
    def _offer_raw(self, topic: str, msgs: list, now: float) -> None:
        """CDR payloads of ``topic`` to the scheduler, with their header stamps (None: not a
        plausible message)."""
        check = self._plausible[topic]
        stamps = []
        for m in msgs:
            t = _stamp(m)
            stamps.append(t if t is not None and check(m) else None)
        self.sched.offer(topic, msgs, now, stamps)

    def _dds_cb(self, topic: str) -> Callable[[bytes], None]:
        """A raw subscription's callback (also a replay's payloads from the bus)."""
        check = self._plausible[topic]
        offer = self.sched.offer

        def cb(raw: bytes) -> None:
            now = time.monotonic()
            t = _stamp(raw)
            with self._lock:
                offer(topic, [raw], now, [t if t is not None and check(raw) else None])
                self._drain_all(now)
                done = self._maybe_process(now)
            self._coalesce(now, done)

        return cb

    def _local_cb(self, topic: str) -> Callable[[dict], None]:
        """An in-process driver's columns or records of ``topic`` (or a ``PROBE_SCAN`` read),
        in the driver's read thread: never raises into it."""
        # (a position sample makes no scan ready)
        process = topic == PROBE_SCAN or topic in PROBE_TOPICS or STREAM_OF[topic] in USED

        def cb(cols: dict) -> None:
            now = time.monotonic()
            with self._lock:
                try:
                    self.sched.offer(topic, cols, now)
                    if process:
                        self._local_process(now)
                except Exception as exc:  # noqa: BLE001
                    self._local_error(topic, exc)

        return cb

    def _local_ins_cb(self, records: dict) -> None:
        """An INS driver's read from an in-process driver (``local_bus.INS_READ``): each
        topic's record to the scheduler, one computation after them."""
        now = time.monotonic()
        with self._lock:
            try:
                for topic, rec in records.items():
                    if rec:
                        self.sched.offer(topic, rec, now)
                self._local_process(now)
            except Exception as exc:  # noqa: BLE001
                self._local_error(INS_READ, exc)

    def _local_raw_cb(self, topic: str) -> Callable[[bytes], None]:
        """A CDR payload from the bus (a replay's player, in its thread): taken and batched as a
        DDS message would be (``_dds_cb``); never raises into the player."""
        cb = self._dds_cb(topic)

        def raw_cb(raw: bytes) -> None:
            try:
                cb(raw)
            except Exception as exc:  # noqa: BLE001
                with self._lock:
                    self._local_error(topic, exc)

        return raw_cb

    def _local_process(self, now: float) -> None:
        """After an in-process delivery (lock held): compute what is ready now (no batching
        hold: nothing is gained by waiting), or, inside a driver's ``bus.group()`` (one read's
        records), once at the group's end (``_local_group_end``)."""
        if self.bus.grouped():
            self._local_pending = True
        else:
            self._process(now, stale_ok=False)

    def _local_group_end(self) -> None:
        if not self._local_pending:
            return
        now = time.monotonic()
        with self._lock:
            try:
                self._local_pending = False
                self._process(now, stale_ok=False)
            except Exception as exc:  # noqa: BLE001 - runs in a driver's read thread
                self._local_error('group', exc)

    def _local_error(self, topic: str, exc: BaseException) -> None:
        self._stats['local_errors'] += 1
        self.get_logger().error(f'in-process {topic}: {exc!r}', throttle_duration_sec=5.0)

    def _drain_all(self, now: float) -> None:
        """Take what is waiting on every DDS input: one executor wake-up then serves a whole
        scan (each wake-up rebuilds the wait set, ~0.1 ms)."""
        for topic in self._dds_topics:
            msgs = drain(self.subs[topic])
            if msgs:
                self._offer_raw(topic, msgs, now)

    def _decode_raw(self, topic: str, raws: list) -> tuple[dict | None, int]:
        """The scheduler's ``decode``: one call for the batch, else one by one (bad dropped)."""
        msgtype = self._msgtypes[topic]
        cols = _decode(msgtype, raws, self._codecs[topic])
        if cols is None:
            return _decode_each(msgtype, raws)
        return cols, 0

    def _start_compile(self) -> None:
        self._compile_later = False
        kernel.warm_up_in_background()

    def _housekeeping(self) -> None:
        with self._lock:
            now = time.monotonic()
            if self._compile_later and now - self.t_start > COMPILE_AFTER_S:
                self._start_compile()
            # take whatever the executor has not handed us yet, so that max_wait only counts
            # samples that really are late
            self._drain_all(now)
            self._process(now, stale_ok=True)

    def _maybe_process(self, now: float) -> bool:
        """Compute what is ready unless the last batch was under ``min_batch_interval_s`` ago
        (held: a later message or the housekeeping timer takes it). Called with the lock held."""
        if now - self._last_process < self.min_interval:
            return True
        return self._process(now, stale_ok=False)

    def _coalesce(self, now: float, done: bool) -> None:
        """The DDS messages of one scan arrive within a fraction of a millisecond from two
        driver threads; each would cost an executor wake-up (~0.1-0.2 ms of wait-set handling).
        When a scan is under way, wait for the rest here (polling the queues, lock released
        while sleeping) instead. Not used for in-process inputs (no wake-ups to save)."""
        if not self._dds_topics:
            return
        end = now + self.coalesce
        sched = self.sched
        while not done and sched.under_way() and time.monotonic() < end:
            time.sleep(self.coalesce_poll)
            with self._lock:
                t = time.monotonic()
                self._drain_all(t)
                done = self._process(t, stale_ok=False)

    def _process(self, now: float, stale_ok: bool) -> bool:
        """Compute every ready scan; True when something was computed."""
        batch = self.sched.ready(now, stale_ok)
        if not batch:
            return False
        self._last_process = now
        try:
            self._compute(batch)
        except Exception as exc:  # noqa: BLE001 - never die: the samples go out as NaN
            self._stats['compute_errors'] += 1
            self.get_logger().error(f'batch of {len(batch)} scans failed: {exc!r}')
            try:
                self._publish_nan(batch)
            except Exception:  # noqa: BLE001
                pass
        return True

    def _publish_nan(self, batch: list[Scan]) -> None:
        """NaN outputs (counted) for scans whose computation failed: never silently dropped."""
        t_ns = np.fromiter((b.stamp_ns for b in batch), np.int64, len(batch)) - self.delay_ns()
        nan = np.full(len(batch), np.nan)
        air = {'t_ns': t_ns, 't': t_ns / 1e9}
        for k in estimator.OUTPUT_KEYS[1:]:
            air[k] = nan
        for topic, cols in air_to_columns(air).items():
            self.pubs.publish_columns(topic, cols)
        self._stats['computed'] += len(batch)
        self._stats['nan'] += len(batch)

    # ------------------------------------------------------------------ computing
    def _probe_stream(self, batch: list[Scan]) -> dict:
        """The probe stream (``t_ns``, ``t`` s and the four pressures, Pa) of a batch: the
        payloads decoded in one call, NaN for a port that never came or would not decode."""
        n = len(batch)
        stamps = np.fromiter((b.stamp_ns for b in batch), np.int64, n)
        if all(b.whole for b in batch):  # in-process scans: the values themselves
            values = np.array([b.values for b in batch], dtype=float).T
            cols = dict(zip(PROBE_NAMES, values))
            cols['t_ns'] = stamps
            cols['t'] = stamps / 1e9
            return cols
        cols = {}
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
        dec = _decode(FP, flat, self._fp_codec) if flat else {'fluid_pressure': np.empty(0)}
        if dec is None:
            dec, bad = _decode_each(FP, flat, keep_rows=True)
            self._stats['bad_payloads'] += bad
        if where:
            rows = np.array(where, dtype=np.int64)
            values[rows[:, 0], rows[:, 1]] = dec['fluid_pressure']
        for k, topic in enumerate(PROBE_LIST):
            cols[PROBE_TOPICS[topic]] = values[:, k]
        cols['t_ns'] = stamps
        cols['t'] = stamps / 1e9
        return cols

    def _compute(self, batch: list[Scan]) -> None:
        tm = self.timing
        # the phases' CPU (a system call each) on one live scan in TIMING_EVERY, every batch
        self._timing_tick += 1
        timed = len(batch) > 1 or self._timing_tick % TIMING_EVERY == 0
        clock = time.thread_time if timed else _no_clock
        if timed:
            self._timed_scans += len(batch)
        c0 = clock()
        sched = self.sched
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
            probe = self._probe_stream(batch)
            stamps = probe['t_ns'].tolist()
            c1 = clock()
            aligned, air = self._align_estimate(probe)
        else:
            aligned, air = res
            stamps = [batch[0].stamp_ns]
        tm['decode'] += c1 - c0
        c2 = clock()
        tm['estimate'] += c2 - c1
        flags = air['flags']
        order = sched.computed(stamps[0], stamps[-1])  # duplicate or out-of-order scan
        if order:
            flags[0] |= order
        # only the outputs somebody receives are converted and encoded (the others are counted)
        pubs = self.pubs
        wanted = pubs.wanted_topics(OUTPUT_TOPICS)
        if self._cov is not None and ('/wind' in wanted or '/air_data/velocity' in wanted):
            self._covariance(aligned, air)
        c3 = clock()
        tm['covariance'] += c3 - c2
        bus = self.bus
        if len(stamps) <= ONE_SAMPLE_MAX and not (
            bus is not None and any(bus.subscribers(t) for t in wanted)
        ):
            # a live scan: converted and encoded on Python floats (the same bytes), for the
            # graph's recorder in its own thread
            frames = pubs.frames
            pubs.publish_made(
                dict.fromkeys(OUTPUT_TOPICS, len(stamps)), lambda topics: output_payloads(air, topics, frames)
            )
        else:
            cols = air_to_columns(_arrays(air), topics=wanted) if wanted else {}
            for topic in OUTPUT_TOPICS:
                if topic in cols:
                    pubs.publish_columns(topic, cols[topic])
                else:
                    pubs.skip(topic, len(stamps))
        tm['publish'] += clock() - c3
        done = time.time_ns()
        if self._compile_later:
            self._start_compile()
        if self._cov_pending is not None:
            c4 = clock()
            self._refresh_covariance()
            tm['covariance'] += clock() - c4
        # bookkeeping on Python ints: one scan a batch live, where numpy calls cost most
        st_ns = stamps
        fl = flags.tolist()
        self.latency_ns.extend(done - s for s in st_ns)
        n = len(st_ns)
        nan_bits = estimator.NAN_BITS
        good = [i for i, f in enumerate(fl) if not f & nan_bits]
        if good:
            self._last = (air, good[-1], st_ns[good[-1]])
        st = self._stats
        st['computed'] += n
        st['batches'] += 1
        st['nan'] += n - len(good)
        st['valid'] += len(good)
        if any(fl):
            st['duplicate_scans'] += sum(1 for f in fl if f & estimator.DUPLICATE_STAMP)
            st['out_of_order_scans'] += sum(1 for f in fl if f & estimator.OUT_OF_ORDER)
            for name, c in estimator.flag_counts(flags).items():
                self.flag_counts[name] = self.flag_counts.get(name, 0) + c

    def _align_estimate(self, probe: dict):
        """estimator.align + estimate_aligned of a batch of probe scans over the histories'
        windows (the Python paths: several scans, DDS payloads, or a window the compiled scan
        does not take)."""
        t_target = probe['t'] - self.delay_s
        streams = {'probe': probe}
        one = len(t_target) == 1
        if one:
            lo_t = hi_t = float(t_target[0])
        else:
            lo_t, hi_t = float(np.min(t_target)), float(np.max(t_target))
        for name, h in self.sched.hist.items():
            streams[name] = h.window(lo_t, hi_t, lists=one)
        aligned = estimator.align(streams, self.inst)
        return aligned, estimator.estimate_aligned(aligned, self.inst)

    @property
    def last(self) -> dict:
        """The latest valid output sample (summary lines): u, v, w, tas, alpha, beta, p_s, T_s
        (SI, physics frames) and the scan's stamp_ns; {} before the first. Built when asked."""
        with self._lock:
            if self._last is None:
                return {}
            air, i, stamp = self._last
            out = {k: float(air[k][i]) for k in ('u', 'v', 'w', 'tas', 'alpha', 'beta', 'p_s', 'T_s')}
            out['stamp_ns'] = stamp  # the probe scan's stamp
            return out

    def _warm_up(self) -> None:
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
            if self._cov is not None:
                self._cov(aligned, air, self.inst, self.sigmas)
        except Exception:  # noqa: BLE001 - a real scan will show the problem on /diagnostics
            pass

    def _covariance(self, aligned: dict, air: dict) -> None:
        """First-order covariance of the wind and air velocity (``add_covariance``), computed
        for a whole batch at most every ``covariance_period_s``: at one sample a batch it costs
        more than the estimator itself, and it varies slowly (TAS, attitude, flow angles).
        In between, a sample carries the latest computed covariance (NaN where invalid).
        Live (a batch of a few scans) the refresh is computed after the batch is published
        (``_refresh_covariance``), for the samples that follow: it costs more than the rest of
        a scan and would otherwise sit in every tenth scan's latency."""
        now = time.monotonic()
        period = self.p['covariance_period_s']
        due = self._cov_last is None or now - self._cov_time >= period
        if due and (self._cov_last is None or len(air['t']) > DEFER_COVARIANCE_MAX):
            self._new_covariance(aligned, air)
            return
        if due:
            self._cov_pending = (aligned, dict(air))
        flags = air['flags']
        if len(flags) == 1:  # live: one scan (one-element tuples: no numpy set-up)
            vals = NAN_COVARIANCE if int(flags[0]) & estimator.NAN_BITS else self._cov_last
            cols = [(v,) for v in vals]
        else:
            bad = (flags & estimator.NAN_BITS) != 0
            cols = np.repeat(np.array(self._cov_last)[:, None], len(bad), axis=1)
            cols[:, bad] = np.nan
        air.update(zip(COVARIANCE_KEYS, cols))

    def _new_covariance(self, aligned: dict, air: dict) -> None:
        """Fill the batch's covariance columns; its last valid sample becomes the latest one."""
        if type(aligned['t']) is list and not kernel.covariance_warm():
            # estimate_scan's one-element lists, for the numpy propagation
            aligned, arrays = _arrays(aligned), _arrays(air)
            self._cov(aligned, arrays, self.inst, self.sigmas)
            air.update({k: arrays[k] for k in COVARIANCE_KEYS})
        else:
            self._cov(aligned, air, self.inst, self.sigmas)
        self._cov_time = time.monotonic()
        good = np.flatnonzero(np.isfinite(air['var_u']))
        if good.size:
            i = int(good[-1])
            self._cov_last = [float(air[k][i]) for k in COVARIANCE_KEYS]

    def _refresh_covariance(self) -> None:
        """The covariance refresh that ``_covariance`` deferred (called after publishing)."""
        pending, self._cov_pending = self._cov_pending, None
        if pending is not None:
            self._new_covariance(*pending)

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        # the node's counters are read under its lock; the percentiles, the graph queries
        # (publishers not heard) and the message (~1-2 ms of CPU on a busy graph) outside it,
        # so that the scan that arrives meanwhile is not held up by them
        with self._lock:
            statuses, lat, local = self._diagnostic_statuses()
        values = statuses[0][4]
        if lat.size:
            values['latency_median_ms'] = float(np.median(lat))
            values['latency_p99_ms'] = float(np.percentile(lat, 99))
        if not self._dds_probe and self.bus is not None:
            values['probe_unheard_publishers'] = sum(self._unheard(t) for t in PROBE_LIST)
        for st in statuses[1:]:
            vals = st[4]
            unheard = self._unheard(st[3]) if st[3] in local else 0
            vals['unheard_publishers'] = unheard
            if unheard and st[1] == 'ok':
                st[1] = 'warn'
                st[2] = f'{st[2]}; {unheard} publisher(s) outside this process not heard'
        try:
            self.diag.publish([tuple(st) for st in statuses])
        except Exception:  # noqa: BLE001 - context going down
            pass

    def _diagnostic_statuses(self):
        """([name, level, message, hardware id, values] of the outputs and of each input, the
        latencies (ms) since the last call, the in-process input topics); lock held."""
        now = time.monotonic()
        dt = max(1e-6, now - self._diag_prev)
        self._diag_prev = now
        st = self.stats
        sched = self.sched
        n_new = st['computed'] - self._computed_prev
        rate = n_new / dt
        self._computed_prev = st['computed']
        lat = np.array(self.latency_ns, dtype=float) / 1e6
        self.latency_ns.clear()
        values = dict(st)
        values['rate_hz'] = rate
        values['pending_scans'] = len(sched.scans)
        values['probe_messages'] = sched.probe_count
        values['probe_bad_payloads'] = sched.probe_bad
        values['probe_delivery'] = 'DDS' if self._dds_probe else 'in-process'
        values['estimator_path'] = kernel.serving()  # numpy while the kernel compiles or loads
        timed = self._timed_scans - self._timed_prev
        for k, v in self.timing.items():  # CPU of this node's computing, per (timed) scan
            values[f'cpu_{k}_us_per_scan'] = 1e6 * (v - self._timing_prev[k]) / max(1, timed)
        self._timing_prev = dict(self.timing)
        self._timed_prev = self._timed_scans
        for name, c in self.flag_counts.items():
            values[f'flag {name}'] = c
        for s, c in sched.wait_missing.items():
            values[f'computed without {s}'] = c
        if rate <= 0:
            level, msg = 'warn', 'no probe scans computed'
        elif st['nan'] and self._nan_prev() < st['nan']:
            level, msg = 'warn', f'{rate:.1f} Hz, some outputs NaN ({self._flag_text()})'
        else:
            level, msg = 'ok', f'{rate:.1f} Hz'
        self._nan_seen = st['nan']
        statuses = [[f'{self.get_name()}: outputs', level, msg, 'wind_node', values]]
        local = set()
        for c in sched.input_counts(now):
            topic, n, silent_s = c.pop('topic'), c.pop('new'), c.pop('silent_s')
            waited = c.pop('stream') in WAITED
            lvl = 'ok'
            text = f'{n / dt:.1f} Hz'
            if silent_s is None:
                lvl, text = ('error' if waited else 'warn'), 'no message yet'
            elif silent_s > sched.stream_timeout:
                lvl, text = 'error' if waited else 'warn', f'silent for {silent_s:.1f} s'
            is_local = topic in self.local_topics or topic in self.raw_local_topics
            if is_local:
                local.add(topic)
            statuses.append(
                [
                    f'{self.get_name()}: input {topic}',
                    lvl,
                    text,
                    topic,
                    {
                        'rate_hz': n / dt,
                        **c,
                        'delivery': 'in-process' if is_local else 'DDS',
                        'unheard_publishers': 0,
                    },
                ]
            )
        return statuses, lat, local

    def _unheard(self, topic: str) -> int:
        """DDS publishers of an in-process topic beyond this process's own drivers."""
        try:
            bus = self.bus
            return max(0, self.count_publishers(topic) - bus.publishers(topic) - bus.raw_publishers(topic))
        except Exception:  # noqa: BLE001 - context going down
            return 0

    def _nan_prev(self) -> int:
        return getattr(self, '_nan_seen', 0)

    def _flag_text(self) -> str:
        return ', '.join(f'{k} {v}' for k, v in sorted(self.flag_counts.items())) or 'none'

    def stop(self) -> None:
        """Compute whatever is still pending (the executor is stopped by then)."""
        try:
            with self._lock:
                now = time.monotonic() + 10 * max(self.sched.max_wait, self.sched.stream_timeout)
                self._process(now, stale_ok=True)
        except Exception:  # noqa: BLE001
            pass


def _no_clock() -> float:
    return 0.0


def _stamp(raw) -> int | None:
    if len(raw) < 12:
        return None
    sec = int.from_bytes(raw[4:8], 'little' if raw[1] & 1 else 'big', signed=True)
    nsec = int.from_bytes(raw[8:12], 'little' if raw[1] & 1 else 'big')
    if sec < 0 or nsec >= NS:
        return None
    return sec * NS + nsec


def _decode(msgtype: str, raws: list, codec=None):
    try:
        return codec.decode(raws) if codec is not None else cdr.decode(msgtype, raws)
    except (cdr.CdrError, ValueError, struct.error):
        return None


def _decode_each(msgtype: str, raws: list, keep_rows: bool = False):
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
