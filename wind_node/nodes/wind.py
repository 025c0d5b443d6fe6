"""The wind node: the contract's input topics in, every output topic out, at the probe rate.

Subscriptions are raw (CDR bytes): a callback only reads the header stamp and queues the bytes;
decoding (one call per topic for everything pending: ``msgs_adapters.ros.SmallCodec`` for a few
messages, ``msgs_adapters.cdr.decode`` for batches), the frame
conversion (``msgs_adapters.convert``), the estimator (``wind_node.physics.estimator``) and the
encoding of the outputs happen once per batch of ready probe scans.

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

In-process inputs (``bus``, a ``wind_node.nodes.local_bus.LocalBus``, as ``windcomp run`` wires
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

Outputs carry the first-order covariance of ``wind_node.pipeline.add_covariance`` (what
``windcomp process`` computes, with the installation's ``uncertainty`` sigmas), refreshed every
``covariance_period_s``; in between the latest one is used, NaN on NaN samples.
"""
from __future__ import annotations

import struct
import threading
import time
from collections import deque
from contextlib import contextmanager

import numpy as np
from rclpy.node import Node

from msgs_adapters import cdr
from msgs_adapters.convert import OUTPUT_TOPICS, PROBE_TOPICS, air_to_columns, columns_to_streams
from msgs_adapters.one_sample import ONE_SAMPLE_MAX, output_payloads
from msgs_adapters.ros import drain, msg_class, quiet_subscription_events, small_codec, \
    subscriber_qos
from msgs_adapters.topics import topic_spec
from wind_node.config import WIND_DEFAULTS  # noqa: F401 - its parameters (the installation file's schema)
from wind_node.physics import estimator, kernel
from wind_node.pipeline import COVARIANCE_KEYS, add_covariance
from wind_node.physics.installation import Installation

from .common import Diagnostics, RawPublishers, declare_parameters, node_kwargs
from .local_bus import INS_READ, PROBE_SCAN

NS = 1_000_000_000
FP = 'sensor_msgs/msg/FluidPressure'

NAN_COVARIANCE = [float('nan')] * len(COVARIANCE_KEYS)
COMPILE_AFTER_S = 10.0  # a fresh install's kernel compile starts by then without an output
TIMING_EVERY = 8  # live, one scan in this many has its computing phases timed (diagnostics)
DEFER_COVARIANCE_MAX = 4  # batches up to this size refresh the covariance after publishing
PROBE_LIST = tuple(PROBE_TOPICS)  # static, dynamic, alpha, beta
PROBE_NAMES = tuple(PROBE_TOPICS[t] for t in PROBE_LIST)  # their probe-stream columns
STREAM_OF = {'/ins/imu': 'attitude', '/ins/velocity': 'velocity', '/ins/fix': 'fix',
             '/air/total_temperature': 'temperature', '/air/relative_humidity': 'humidity'}
WAITED = ('attitude', 'velocity', 'temperature', 'humidity')
# Streams the outputs depend on. The position (/ins/fix) only gives the estimator's aligned
# 'alt', 'lat', 'lon', which no output uses: not decoding it saves a fifth of the alignment
# work per scan. (tests/nodes compare every output with `windcomp process`, which does use it.)
USED = WAITED
# the row order of each stream's history that the compiled one-scan path takes (after t)
SCAN_LEAD = {name: names for name, names, _gap, _unwrap in estimator.ALIGNED_STREAMS}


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


class _Input:
    """Bookkeeping of one non-probe input topic."""

    __slots__ = ('topic', 'stream', 'msgtype', 'codec', 'raw', 'cols', 'last_stamp', 'ready_stamp',
                 'jump_stamp', 'last_arrival', 'count', 'count_prev', 'dups', 'backwards', 'jumps',
                 'max_gap', 'bad', 'late')

    def __init__(self, topic: str):
        self.topic = topic
        self.stream = STREAM_OF[topic]
        self.msgtype = topic_spec(topic).msgtype
        self.codec = small_codec(self.msgtype)
        self.raw: list[bytes] = []  # DDS payloads not decoded yet
        self.cols: list[dict] = []  # in-process message columns not converted yet
        self.last_stamp = None  # stamp (ns) of the most recent message
        self.ready_stamp = None  # newest stamp that counts for readiness (jumps confirmed)
        self.jump_stamp = None  # an unconfirmed forward jump
        self.last_arrival = None  # monotonic s
        self.count = self.count_prev = 0
        self.dups = self.backwards = self.jumps = self.bad = self.late = 0
        self.max_gap = 0


class _History:
    """The recent samples of one input stream: columns sorted by ``t``, equal stamps dropped (the
    first received wins, as ``alignment.clean_source``), at most ``cap`` samples kept. The columns
    are the float64 rows of one 2-D array (``data``, ``names``; samples along axis 1): row 0 is
    ``t``, then ``lead`` (the stream's ALIGNED_STREAMS columns, the row order the compiled one-scan
    path takes), then the others. Appending in order is O(new samples) (preallocated, compacted
    when full)."""

    def __init__(self, cap: int, lead: tuple = ()):
        self.cap = max(4, int(cap))
        self.lead = tuple(lead)
        self.names: list | None = None
        self.data: np.ndarray | None = None
        self.n = 0
        self.scan_rows = False  # rows start with t + lead: kernel.scan can take the history

    def _start(self, new: dict, m: int) -> None:
        keys = [k for k in new if k != 't']
        self.names = ['t'] + [k for k in self.lead if k in new] + [k for k in keys
                                                                 if k not in self.lead]
        self.scan_rows = all(k in new for k in self.lead)
        self.data = np.empty((len(self.names), 2 * self.cap + m))

    def append(self, new: dict) -> None:
        m = len(new['t'])
        if m == 0:
            return
        if self.data is None:
            self._start(new, m)
        data, n = self.data, self.n
        if m == 1 and 0 < n < data.shape[1]:
            # one live sample (the common case): one column store, no other numpy set-up
            col = [new[k][0] for k in self.names]
            if col[0] > data[0, n - 1]:
                data[:, n] = col
                self.n = n + 1
                return
        block = np.array([np.asarray(new[k], dtype=float) for k in self.names], dtype=float)
        t_new = block[0]
        in_order = (n == 0 or t_new[0] > data[0, n - 1]) and (
            m == 1 or bool(np.all(t_new[1:] > t_new[:-1])))
        if not in_order:
            self._merge_unordered(block)
            return
        if n + m > data.shape[1]:
            keep = min(n, self.cap)
            data[:, :keep] = data[:, n - keep:n]
            n = keep
            if n + m > data.shape[1]:  # a huge batch: grow
                self.data = data = np.concatenate((data[:, :n], np.empty((len(data), m))), axis=1)
        data[:, n:n + m] = block
        self.n = n + m

    def append_record(self, rec: dict) -> None:
        """A physics record (``t_ns`` int ns and the stream's columns, the README's data model):
        one sample in order (the live case) as one column store, else through ``append``."""
        ts = rec['t_ns']
        data, n = self.data, self.n
        if len(ts) == 1 and data is not None and 0 < n < data.shape[1]:
            t = int(ts[0]) / 1e9  # int / float rounds the int to a double first, as numpy does
            if t > data[0, n - 1] and len(rec) == len(self.names):
                data[:, n] = [t] + [rec[k][0] for k in self.names[1:]]
                self.n = n + 1
                return
        st = {k: v for k, v in rec.items() if k != 't_ns'}
        st['t'] = [int(t) / 1e9 for t in ts]
        self.append(st)

    def _merge_unordered(self, block: np.ndarray) -> None:
        cat = np.concatenate((self.data[:, :self.n], block), axis=1)
        order = np.argsort(cat[0], kind='stable')
        ts = cat[0][order]
        keep = np.ones(len(ts), bool)
        keep[1:] = ts[1:] != ts[:-1]
        idx = order[keep][-2 * self.cap:]
        self.data = np.concatenate((cat[:, idx], np.empty((len(cat), self.cap))), axis=1)
        self.n = len(idx)

    def window(self, lo_t: float, hi_t: float, lists: bool = False) -> dict:
        """The samples from the last one at or before ``lo_t`` to the first one at or after
        ``hi_t``: all that linear interpolation on [lo_t, hi_t] can use (``lists``: as Python
        lists, for the one-scan alignment on floats)."""
        n = self.n
        ts = self.data[0, :n]
        lo = max(0, int(ts.searchsorted(lo_t, 'right')) - 1)
        hi = min(n, int(ts.searchsorted(hi_t, 'left')) + 1)
        if lists:
            return dict(zip(self.names, self.data[:, lo:hi].tolist()))
        return dict(zip(self.names, self.data[:, lo:hi]))


class WindNode(Node):
    """Live estimator node (see the module docstring). ``inst``: the installation
    (``wind_node.config.load_config``); ``params``: the node's own parameters (WIND_DEFAULTS);
    ``sigmas``: the input uncertainties of the covariance (``wind_node.config.load_sigmas``;
    None: Mallaun Table 3)."""

    def __init__(self, inst: Installation, params=None, node_name: str = 'wind_node', *,
                 context=None, bus=None, sigmas=None):
        super().__init__(node_name, context=context, **node_kwargs())
        self.p = declare_parameters(self, WIND_DEFAULTS, params)
        self.inst = inst
        # load the fused estimator from numba's cache now, or (a fresh install: ~30 s to
        # compile) have a child process build the cache while numpy serves this run, started
        # after the first output (or COMPILE_AFTER_S without one) so that its minutes of CPU do
        # not slow the way there. (Loading the cache beside the running graph was tried again:
        # numba's registries hold the GIL for 80-160 ms at a time, and the first second's scans
        # were late or lost INS samples.)
        self._compile_later = kernel.available() and not kernel.is_warm() and \
            not kernel._cached()
        if not self._compile_later:
            with _numba_without_blas():
                kernel.warm_up_in_background()
        for key, value in inst.to_dict().items():  # visible, read-only copies
            self.declare_parameter(f'installation.{key}', value)
        p = self.p
        self.delay_s = float(inst.pressure_delay_s)
        self._delay_ns = int(round(self.delay_s * NS))
        self.jump_ns = int(max(p['jump_threshold_s'], 2.0 * inst.ins_max_gap_s,
                               2.0 * inst.slow_max_gap_s) * NS)
        self.max_wait = p['max_wait_s']
        self.stream_timeout = p['stream_timeout_s']
        self.min_interval = p['min_batch_interval_s']
        self.coalesce = p['coalesce_s']
        self.coalesce_poll = max(1e-5, p['coalesce_s'] / 8.0)
        # outputs go to DDS and to the bus's raw subscribers (a replay's recorder)
        self.pubs = RawPublishers(self, p['qos_depth'], bus=bus)
        for topic in OUTPUT_TOPICS:
            self.pubs.add(topic)
        qos = subscriber_qos(lossless=p['lossless'], depth=p['qos_depth'],
                             best_effort=p['best_effort_inputs'])
        self.inputs = {t: _Input(t) for t in STREAM_OF}
        self.fifos = {t: deque() for t in PROBE_LIST}  # (stamp_ns, raw, arrival)
        self.probe_bad = 0
        self.probe_count = 0
        self._fp_codec = small_codec(FP)
        self._lock = threading.Lock()
        self.bus = bus
        self.local_topics: list[str] = []  # taken in-process from the bus
        self.subs = {}  # DDS subscriptions
        self.raw_local_topics: list[str] = []  # raw payloads from the bus (a replay's player)
        for topic in PROBE_LIST:
            if bus is not None and bus.raw_publishers(topic):
                self.raw_local_topics.append(topic)
                continue
            if bus is not None and bus.publishers(topic):
                self.local_topics.append(topic)  # subscribed on the bus at the end of __init__
                continue
            self.subs[topic] = self.create_subscription(
                msg_class(FP), topic, self._probe_cb(topic), qos, raw=True,
                event_callbacks=quiet_subscription_events())
        for topic, inp in self.inputs.items():
            if bus is not None and bus.raw_publishers(topic):
                self.raw_local_topics.append(topic)
                continue
            if bus is not None and bus.publishers(topic):
                self.local_topics.append(topic)
                continue
            self.subs[topic] = self.create_subscription(
                msg_class(inp.msgtype), topic, self._input_cb(inp), qos, raw=True,
                event_callbacks=quiet_subscription_events())
        self._dds_probe = [t for t in PROBE_LIST if t in self.subs]
        self._dds_inputs = [(t, inp) for t, inp in self.inputs.items() if t in self.subs]
        self.scans: list[tuple] = []  # (stamp_ns, [raw|None]*4, arrival)
        self._fifo_dirty = False
        self.hist: dict[str, _History] = {}
        self.last_stamp = None
        self._last = None  # (air, index, probe stamp) of the latest valid sample: see ``last``
        self.t_start = time.monotonic()
        self.first_probe_arrival = None
        self._last_process = 0.0
        self.stats = {'computed': 0, 'valid': 0, 'nan': 0, 'computed_waiting': 0,
                      'incomplete_scans': 0, 'bad_payloads': 0, 'batches': 0,
                      'duplicate_scans': 0, 'out_of_order_scans': 0, 'compute_errors': 0,
                      'local_errors': 0}
        self.wait_missing = {s: 0 for s in WAITED}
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
        self.create_timer(max(p['check_period_s'], p['max_wait_s'] / 5.0) if every_local
                          else p['check_period_s'], self._housekeeping)
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)
        self._cov = None
        self._cov_last = None  # COVARIANCE_KEYS values of the latest valid sample
        self._cov_pending = None
        self._cov_time = 0.0
        if p['covariance']:
            from wind_node.calibration.uncertainty import InputSigmas
            self._cov = add_covariance
            self.sigmas = InputSigmas() if sigmas is None else sigmas
        self._warm_up()
        # last: a driver thread may deliver as soon as this is done
        self._local_pending = False
        if bus is not None and (self.local_topics or bus.publishers(PROBE_SCAN)
                                or bus.publishers(INS_READ)):
            bus.on_group_end(self._local_group_end)
        self.local_scans = bus is not None and bus.publishers(PROBE_SCAN) > 0
        self._scan_inputs = [(STREAM_OF[t], self.inputs[t]) for t in
                             ('/air/total_temperature', '/air/relative_humidity')]
        if self.local_scans:
            bus.subscribe(PROBE_SCAN, self._local_scan_cb)
        if bus is not None and bus.publishers(INS_READ):
            bus.subscribe(INS_READ, self._local_ins_cb)
        for topic in self.local_topics:
            bus.subscribe(topic, self._local_probe_cb(topic) if topic in self.fifos
                          else self._local_input_cb(self.inputs[topic]))
        for topic in self.raw_local_topics:
            bus.subscribe_raw(topic, self._local_raw_cb(topic))

    # ------------------------------------------------------------------ callbacks
    def _probe_cb(self, topic: str):
        fifo = self.fifos[topic]

        def cb(raw):
            now = time.monotonic()
            with self._lock:
                self._take_probe(fifo, [raw], now)
                self._drain_all(now)
                done = self._maybe_process(now)
            self._coalesce(now, done)
        return cb

    def _input_cb(self, inp: _Input):
        def cb(raw):
            now = time.monotonic()
            with self._lock:
                self._take(inp, [raw], now)
                self._drain_all(now)
                done = self._maybe_process(now)
            self._coalesce(now, done)
        return cb

    def _local_probe_cb(self, topic: str):
        fifo = self.fifos[topic]

        def cb(cols):
            # runs in a driver's read thread: never raise into it
            now = time.monotonic()
            with self._lock:
                try:
                    self._take_probe_columns(fifo, cols, now)
                    self._local_process(now)
                except Exception as exc:  # noqa: BLE001
                    self._local_error(topic, exc)
        return cb

    def _local_input_cb(self, inp: _Input):
        used = inp.stream in USED

        def cb(cols):
            now = time.monotonic()
            with self._lock:
                try:
                    self._take_columns(inp, cols, now)
                    if used:  # (a position sample makes no scan ready)
                        self._local_process(now)
                except Exception as exc:  # noqa: BLE001
                    self._local_error(inp.topic, exc)
        return cb

    def _local_ins_cb(self, records):
        """An INS driver's read from an in-process driver (``local_bus.INS_READ``): each
        topic's record as ``_take_columns`` takes it, one computation after them."""
        now = time.monotonic()
        with self._lock:
            try:
                for topic, rec in records.items():
                    if rec:
                        self._take_columns(self.inputs[topic], rec, now)
                self._local_process(now)
            except Exception as exc:  # noqa: BLE001
                self._local_error(INS_READ, exc)

    def _local_raw_cb(self, topic: str):
        """A CDR payload from the bus (a replay's player, in its thread): taken and batched as a
        DDS message would be (``_probe_cb`` / ``_input_cb``); never raises into the player."""
        cb = self._probe_cb(topic) if topic in self.fifos else self._input_cb(self.inputs[topic])

        def raw_cb(raw):
            try:
                cb(raw)
            except Exception as exc:  # noqa: BLE001
                with self._lock:
                    self._local_error(topic, exc)
        return raw_cb

    def _local_scan_cb(self, rec):
        """A probe driver's read from an in-process driver (``local_bus.PROBE_SCAN``): its
        temperature and humidity records first (as ``_take_columns`` takes them), then the
        scans, complete, needing no pairing, into the queue of scans in arrival order."""
        now = time.monotonic()
        with self._lock:
            try:
                for key, inp in self._scan_inputs:
                    sub = rec.get(key)
                    if sub is not None:
                        self._take_columns(inp, sub, now)
                if self.first_probe_arrival is None:
                    self.first_probe_arrival = now
                cols = [rec[k] for k in PROBE_NAMES]
                for i, t in enumerate(rec['t_ns']):
                    t = int(t)
                    if t < 0:
                        self.probe_bad += 4
                        continue
                    # a tuple of floats marks an in-process scan (``_probe_stream``)
                    self.scans.append((t, tuple(float(c[i]) for c in cols), now))
                    self.probe_count += 4
                self._local_process(now)
            except Exception as exc:  # noqa: BLE001
                self._local_error(PROBE_SCAN, exc)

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
        self.stats['local_errors'] += 1
        self.get_logger().error(f'in-process {topic}: {exc!r}', throttle_duration_sec=5.0)

    def _drain_all(self, now: float) -> None:
        """Take what is waiting on every DDS input: one executor wake-up then serves a whole
        scan (each wake-up rebuilds the wait set, ~0.1 ms)."""
        for topic in self._dds_probe:
            msgs = drain(self.subs[topic])
            if msgs:
                self._take_probe(self.fifos[topic], msgs, now)
        for topic, inp in self._dds_inputs:
            msgs = drain(self.subs[topic])
            if msgs:
                self._take(inp, msgs, now)

    def _take_probe_columns(self, fifo, cols, now: float) -> None:
        """In-process ``sensor_msgs/FluidPressure`` columns: (stamp, value) into the fifo."""
        if self.first_probe_arrival is None:
            self.first_probe_arrival = now
        for t, v in zip(cols['stamp_ns'], cols['fluid_pressure']):
            t = int(t)
            if t < 0:
                self.probe_bad += 1
                continue
            fifo.append((t, float(v), now))
            self.probe_count += 1
        self._fifo_dirty = True

    def _take_columns(self, inp: _Input, cols, now: float) -> None:
        """In-process samples of a non-probe input, as a physics record (``t_ns`` and the
        stream's columns: into its history at once) or as message columns (``stamp_ns``...:
        converted at the next computation, ``_decode_inputs``), with the stamp bookkeeping of
        ``_take``."""
        key = 't_ns' if 't_ns' in cols else 'stamp_ns'
        stamps = [int(t) for t in cols[key]]
        bad = [t < 0 for t in stamps]
        if any(bad):
            keep = np.flatnonzero(~np.array(bad))
            inp.bad += len(stamps) - len(keep)
            cols = {k: np.asarray(v)[keep] for k, v in cols.items()}
            stamps = [stamps[i] for i in keep]
        if not stamps:
            return
        for t in stamps:
            self._note_stamp(inp, t)
        inp.last_arrival = now
        if inp.stream not in USED:
            return  # counted and checked, but no output depends on it
        if key == 't_ns':
            self._history(inp.stream).append_record(cols)
        else:
            inp.cols.append(cols)

    def _take_probe(self, fifo, msgs: list, now: float) -> None:
        if self.first_probe_arrival is None:
            self.first_probe_arrival = now
        check = self._fp_codec.plausible
        for m in msgs:
            t = _stamp(m)
            if t is None or not check(m):
                self.probe_bad += 1
                continue
            fifo.append((t, m, now))
            self.probe_count += 1
        self._fifo_dirty = True

    def _take(self, inp: _Input, msgs: list, now: float) -> None:
        check = inp.codec.plausible
        for m in msgs:
            t = _stamp(m)
            if t is None or not check(m):
                inp.bad += 1
                continue
            self._note_stamp(inp, t)
            inp.raw.append(m)
        if msgs:
            inp.last_arrival = now

    def _note_stamp(self, inp: _Input, t: int) -> None:
        """Stamp bookkeeping of one input sample: duplicates, backward steps, clock jumps,
        gaps, late samples, and the stamp that counts for readiness."""
        jump = self.jump_ns
        prev = inp.last_stamp
        if prev is None:
            inp.ready_stamp = t
        else:
            dt = t - prev
            if dt == 0:
                inp.dups += 1
            elif dt < 0:
                inp.backwards += 1
                if dt < -jump:
                    inp.jumps += 1
            elif dt > inp.max_gap:
                inp.max_gap = dt
            if dt > jump:
                # a stamp far ahead: a glitch, or a clock that jumped; it counts for
                # readiness once the next sample confirms the new time line
                inp.jumps += 1
                inp.jump_stamp = t
            elif inp.jump_stamp is not None and 0 < t - inp.jump_stamp <= jump:
                inp.ready_stamp = t
                inp.jump_stamp = None
            else:
                inp.ready_stamp = t
                if dt < 0:
                    inp.jump_stamp = None
        if self.last_stamp is not None and t < self.last_stamp - self.delay_ns():
            inp.late += 1  # a sample for a time already computed
        inp.last_stamp = t
        inp.count += 1

    def delay_ns(self) -> int:
        return self._delay_ns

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
        if not self._dds_probe and not self._dds_inputs:
            return
        end = now + self.coalesce
        while not done and self._scan_under_way() and time.monotonic() < end:
            time.sleep(self.coalesce_poll)
            with self._lock:
                t = time.monotonic()
                self._drain_all(t)
                done = self._process(t, stale_ok=False)

    def _scan_under_way(self) -> bool:
        """A scan is partly here (some ports) or complete but waiting for a stream that
        delivers (its next sample is due within milliseconds)."""
        if any(self.fifos.values()):
            return True
        return bool(self.scans)

    # ------------------------------------------------------------------ pairing + readiness
    def _pair(self, now: float, stale_ok: bool) -> None:
        # only when a probe sample came since the last pass (or for the max_wait rule)
        if not (self._fifo_dirty or stale_ok):
            return
        self._fifo_dirty = False
        fifos = [self.fifos[t] for t in PROBE_LIST]
        while True:
            heads = [f[0] if f else None for f in fifos]
            present = [h for h in heads if h is not None]
            if not present:
                return
            s = min(h[0] for h in present)
            if len(present) == 4 and all(h[0] == s for h in heads):
                raws = [f.popleft()[1] for f in fifos]
                self.scans.append((s, raws, max(h[2] for h in heads)))
                continue
            if len(present) < 4:
                arrival = min(h[2] for h in present if h[0] == s)
                if not (stale_ok and now - arrival > self.max_wait):
                    return  # the other ports of this scan may still come
            raws = [f.popleft()[1] if (f and f[0][0] == s) else None for f in fifos]
            self.stats['incomplete_scans'] += 1
            self.scans.append((s, raws, min(h[2] for h in present if h[0] == s)))

    def _waiting_for(self, t_ns: int, now: float) -> list:
        out = []
        for inp in self.inputs.values():
            if inp.stream not in WAITED:
                continue
            if inp.ready_stamp is not None and inp.ready_stamp >= t_ns:
                continue
            seen = inp.last_arrival if inp.last_arrival is not None else (
                self.first_probe_arrival if self.first_probe_arrival is not None else now)
            if now - seen > self.stream_timeout:
                continue  # silent stream: not waited for (the estimator flags it)
            out.append(inp.stream)
        return out

    def _process(self, now: float, stale_ok: bool) -> bool:
        """Compute every ready scan; True when something was computed."""
        self._pair(now, stale_ok)
        if not self.scans:
            return False
        delay = self.delay_ns()
        ready = 0
        waited = 0
        for stamp, _raws, arrival in self.scans:
            missing = self._waiting_for(stamp - delay, now)
            if missing:
                if stale_ok and now - arrival > self.max_wait:
                    waited += 1
                    for s in missing:
                        self.wait_missing[s] += 1
                else:
                    break
            ready += 1
        if not ready:
            return False
        batch = self.scans[:ready]
        del self.scans[:ready]
        self._last_process = now
        self.stats['computed_waiting'] += waited
        try:
            self._compute(batch)
        except Exception as exc:  # noqa: BLE001 - never die: the samples go out as NaN
            self.stats['compute_errors'] += 1
            self.get_logger().error(f'batch of {len(batch)} scans failed: {exc!r}')
            try:
                self._publish_nan(batch)
            except Exception:  # noqa: BLE001
                pass
        return True

    def _publish_nan(self, batch) -> None:
        """NaN outputs (counted) for scans whose computation failed: never silently dropped."""
        t_ns = np.fromiter((b[0] for b in batch), np.int64, len(batch)) - self.delay_ns()
        nan = np.full(len(batch), np.nan)
        air = {'t_ns': t_ns, 't': t_ns / 1e9}
        for k in estimator.OUTPUT_KEYS[1:]:
            air[k] = nan
        for topic, cols in air_to_columns(air).items():
            self.pubs.publish_columns(topic, cols)
        self.stats['computed'] += len(batch)
        self.stats['nan'] += len(batch)

    # ------------------------------------------------------------------ computing
    def _decode_inputs(self) -> None:
        """Decode every queued input message into the stream histories."""
        for inp in self.inputs.values():
            if inp.cols:  # in-process message columns (records went to the history at once)
                pending, inp.cols = inp.cols, []
                for cols in pending:
                    st = columns_to_streams({inp.topic: cols}).get(inp.stream)
                    if st:
                        self._merge(inp.stream, st)
            if not inp.raw:
                continue
            if inp.stream not in USED:
                inp.raw.clear()  # counted and checked, but no output depends on it
                continue
            raws, inp.raw = inp.raw, []
            cols = _decode(inp.msgtype, raws, inp.codec)
            if cols is None:
                cols, bad = _decode_each(inp.msgtype, raws)
                inp.bad += bad
                if cols is None:
                    continue
            st = columns_to_streams({inp.topic: cols}).get(inp.stream)
            if st:
                self._merge(inp.stream, st)

    def _merge(self, name: str, new: dict) -> None:
        self._history(name).append(new)

    def _history(self, name: str) -> _History:
        h = self.hist.get(name)
        if h is None:
            h = self.hist[name] = _History(self.p['history_samples'], SCAN_LEAD.get(name, ()))
        return h

    def _probe_stream(self, batch) -> dict:
        n = len(batch)
        stamps = np.fromiter((b[0] for b in batch), np.int64, n)
        if all(type(b[1]) is tuple for b in batch):  # in-process scans: the values themselves
            values = np.array([b[1] for b in batch], dtype=float).T
            cols = dict(zip(PROBE_NAMES, values))
            cols['t_ns'] = stamps
            cols['t'] = stamps / 1e9
            return cols
        cols = {}
        flat, where = [], []
        values = np.full((n, 4), np.nan)
        for i, (_s, raws, _a) in enumerate(batch):
            for k, r in enumerate(raws):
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
            self.stats['bad_payloads'] += bad
        if where:
            rows = np.array(where, dtype=np.int64)
            values[rows[:, 0], rows[:, 1]] = dec['fluid_pressure']
        for k, topic in enumerate(PROBE_LIST):
            cols[PROBE_TOPICS[topic]] = values[:, k]
        cols['t_ns'] = stamps
        cols['t'] = stamps / 1e9
        return cols

    def _compute(self, batch) -> None:
        tm = self.timing
        # the phases' CPU (a system call each) on one live scan in TIMING_EVERY, every batch
        self._timing_tick += 1
        timed = len(batch) > 1 or self._timing_tick % TIMING_EVERY == 0
        clock = time.thread_time if timed else _no_clock
        if timed:
            self._timed_scans += len(batch)
        c0 = clock()
        self._decode_inputs()
        res = None
        if len(batch) == 1 and type(batch[0][1]) is tuple:
            # one in-process scan (live): alignment and estimator in one compiled call
            hist = {name: (h.data, h.n) for name, h in self.hist.items() if h.scan_rows}
            if len(hist) == len(self.hist):
                c1 = clock()
                res = estimator.estimate_scan(batch[0][0], batch[0][1], hist, self.inst,
                                              lists=True)
        if res is None:
            probe = self._probe_stream(batch)
            stamps = probe['t_ns'].tolist()
            c1 = clock()
            aligned, air = self._align_estimate(probe)
        else:
            aligned, air = res
            stamps = [batch[0][0]]
        tm['decode'] += c1 - c0
        c2 = clock()
        tm['estimate'] += c2 - c1
        flags = air['flags']
        if self.last_stamp is not None:
            if stamps[0] == self.last_stamp:
                flags[0] |= estimator.DUPLICATE_STAMP
            elif stamps[0] < self.last_stamp:
                flags[0] |= estimator.OUT_OF_ORDER
        self.last_stamp = int(stamps[-1])
        # only the outputs somebody receives are converted and encoded (the others are counted)
        pubs = self.pubs
        wanted = pubs.wanted_topics(OUTPUT_TOPICS)
        if self._cov is not None and ('/wind' in wanted or '/air_data/velocity' in wanted):
            self._covariance(aligned, air)
        c3 = clock()
        tm['covariance'] += c3 - c2
        bus = self.bus
        if len(stamps) <= ONE_SAMPLE_MAX and not (
                bus is not None and any(bus.subscribers(t) for t in wanted)):
            # a live scan: converted and encoded on Python floats (the same bytes), for the
            # graph's recorder in its own thread
            frames = pubs.frames
            pubs.publish_made(dict.fromkeys(OUTPUT_TOPICS, len(stamps)),
                              lambda topics: output_payloads(air, topics, frames))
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
        st = self.stats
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
        for name, h in self.hist.items():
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
            out = {k: float(air[k][i]) for k in ('u', 'v', 'w', 'tas', 'alpha', 'beta', 'p_s',
                                                 'T_s')}
            out['stamp_ns'] = stamp  # the probe scan's stamp
            return out

    def _warm_up(self) -> None:
        """One throw-away sample through the estimator (and covariance), so that compiling or
        loading its kernel does not delay the first live scan."""
        t = np.array([0.0, 1.0])
        one = lambda v: np.full(2, float(v))  # noqa: E731
        streams = {'probe': {'t': t, 'p_si': one(8e4), 'q_ci': one(2e3), 'dp_alpha': one(0.0),
                             'dp_beta': one(0.0)},
                   'attitude': {'t': t, 'roll': one(0), 'pitch': one(0), 'heading': one(0),
                                'p': one(0), 'q': one(0), 'r': one(0)},
                   'velocity': {'t': t, 'v_n': one(60), 'v_e': one(0), 'v_d': one(0)},
                   'temperature': {'t': t, 'T_total': one(290)},
                   'humidity': {'t': t, 'rh': one(0.5)}}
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
        n_new = st['computed'] - self._computed_prev
        rate = n_new / dt
        self._computed_prev = st['computed']
        lat = np.array(self.latency_ns, dtype=float) / 1e6
        self.latency_ns.clear()
        values = dict(st)
        values['rate_hz'] = rate
        values['pending_scans'] = len(self.scans)
        values['probe_messages'] = self.probe_count
        values['probe_bad_payloads'] = self.probe_bad
        values['probe_delivery'] = 'DDS' if self._dds_probe else 'in-process'
        values['estimator_path'] = kernel.serving()  # numpy while the kernel compiles or loads
        timed = self._timed_scans - self._timed_prev
        for k, v in self.timing.items():  # CPU of this node's computing, per (timed) scan
            values[f'cpu_{k}_us_per_scan'] = 1e6 * (v - self._timing_prev[k]) / max(1, timed)
        self._timing_prev = dict(self.timing)
        self._timed_prev = self._timed_scans
        for name, c in self.flag_counts.items():
            values[f'flag {name}'] = c
        for s, c in self.wait_missing.items():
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
        for inp in self.inputs.values():
            n = inp.count - inp.count_prev
            inp.count_prev = inp.count
            silent = inp.last_arrival is None or now - inp.last_arrival > self.stream_timeout
            lvl = 'ok'
            text = f'{n / dt:.1f} Hz'
            if inp.last_arrival is None:
                lvl, text = ('error' if inp.stream in WAITED else 'warn'), 'no message yet'
            elif silent:
                lvl, text = 'error' if inp.stream in WAITED else 'warn', \
                    f'silent for {now - inp.last_arrival:.1f} s'
            is_local = inp.topic in self.local_topics or inp.topic in self.raw_local_topics
            if is_local:
                local.add(inp.topic)
            statuses.append([f'{self.get_name()}: input {inp.topic}', lvl, text, inp.topic, {
                'rate_hz': n / dt, 'messages': inp.count, 'duplicate_stamps': inp.dups,
                'backward_stamps': inp.backwards, 'clock_jumps': inp.jumps,
                'max_gap_s': inp.max_gap / NS, 'bad_payloads': inp.bad,
                'late_samples': inp.late, 'delivery': 'in-process' if is_local else 'DDS',
                'unheard_publishers': 0}])
            inp.max_gap = 0
        return statuses, lat, local

    def _unheard(self, topic: str) -> int:
        """DDS publishers of an in-process topic beyond this process's own drivers."""
        try:
            bus = self.bus
            return max(0, self.count_publishers(topic) - bus.publishers(topic)
                       - bus.raw_publishers(topic))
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
                now = time.monotonic() + 10 * max(self.max_wait, self.stream_timeout)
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
