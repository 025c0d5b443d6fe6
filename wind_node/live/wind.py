"""The wind node: the contract's input topics in, every output topic out, at the probe rate.

The node is wiring: rclpy subscriptions, timers and the in-process bus feed a
``wind_node.live.scheduler.Scheduler`` (pairing, readiness, max_wait, stream timeouts, clock
jumps, the input counts and the stream histories; every input reaches it through
``Scheduler.offer``); the batches it releases go to a ``wind_node.live.computation.Computation``
(decoding, the estimator, the covariance, the counts and CPU figures) and its outputs to the
publishers; /diagnostics is ``wind_node.live.wind_status.WindStatus``'s. None of those three
imports rclpy.

Subscriptions are raw (CDR bytes): a callback only reads the header stamp and queues the bytes;
decoding, the frame conversion, the estimator and the encoding of the outputs happen once per
batch of ready probe scans.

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

Outputs carry the covariance of ``Computation`` (``covariance``, refreshed every
``covariance_period_s``: see ``wind_node.live.computation``).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from rclpy.node import Node

from msgs_adapters.convert import OUTPUT_TOPICS, PROBE_TOPICS, air_to_columns
from msgs_adapters.one_sample import ONE_SAMPLE_MAX, output_payloads
from msgs_adapters.ros import drain, msg_class, quiet_subscription_events, subscriber_qos
from wind_node.io.config import WIND_DEFAULTS
from wind_node.live.computation import FP, Computation, as_arrays
from wind_node.live.diagnostics import Diagnostics
from wind_node.live.graph import QUIET, background
from wind_node.live.local_bus import INS_READ, PROBE_SCAN, LocalBus
from wind_node.live.params import check_wind_parameters, declare_parameters, node_kwargs
from wind_node.live.publishers import RawPublishers
from wind_node.live.scheduler import PROBE_LIST, STREAM_OF, USED, Scan, Scheduler, StreamInput
from wind_node.live.wind_status import WindStatus, add_latency
from wind_node.physics.installation import Installation

if TYPE_CHECKING:
    from rclpy.context import Context

    from wind_node.physics.covariance import InputSigmas

NS = 1_000_000_000


class _Batching:
    """When the DDS callbacks compute (module docstring): at most every ``min_interval`` s after
    the ``last`` batch (monotonic s); a scan under way is waited for up to ``coalesce`` s,
    polling every ``poll`` s."""

    __slots__ = ('min_interval', 'coalesce', 'poll', 'last')

    def __init__(self, min_interval: float, coalesce: float) -> None:
        self.min_interval = min_interval
        self.coalesce = coalesce
        self.poll = max(1e-5, coalesce / 8.0)
        self.last = 0.0


class WindNode(Node):
    """Live estimator node (see the module docstring): the rclpy and bus wiring around a
    ``Scheduler`` (pairing, readiness, counts, histories), a ``Computation`` (the estimator,
    covariance, counts) and the publishers.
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
        self.p = p = declare_parameters(self, WIND_DEFAULTS, params)
        check_wind_parameters(p, self.get_name())
        if p['covariance'] and sigmas is None:
            from wind_node.physics.covariance import InputSigmas

            sigmas = InputSigmas()
        # (starts loading the compiled estimator at once)
        self.comp = Computation(
            inst, sigmas if p['covariance'] else None, p['covariance_period_s'], time.monotonic()
        )
        for key, value in inst.to_dict().items():  # visible, read-only copies
            self.declare_parameter(f'installation.{key}', value)
        jump_ns = int(max(p['jump_threshold_s'], 2.0 * inst.ins_max_gap_s, 2.0 * inst.slow_max_gap_s) * NS)
        self.sched = Scheduler(
            int(round(float(inst.pressure_delay_s) * NS)),
            jump_ns,
            p['max_wait_s'],
            p['stream_timeout_s'],
            p['history_samples'],
            self.comp.codecs.decode,
        )
        self.status = WindStatus(self.get_name(), self.sched, self.comp, time.monotonic())
        self.batching = _Batching(p['min_batch_interval_s'], p['coalesce_s'])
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
        msgtypes = self.comp.codecs.msgtypes
        for topic in (*PROBE_LIST, *STREAM_OF):
            if bus is not None and bus.raw_publishers(topic):
                self.raw_local_topics.append(topic)
                continue
            if bus is not None and bus.publishers(topic):
                self.local_topics.append(topic)  # subscribed on the bus at the end of __init__
                continue
            msgtype = FP if topic in PROBE_TOPICS else msgtypes[topic]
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
        self.comp.warm_up()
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

    # ------------------------------------------------------------------ state
    @property
    def stats(self) -> dict[str, int]:
        """The output counts (a copy): computed, valid, nan, bad_payloads, batches, ... and the
        scheduler's computed_waiting and incomplete_scans."""
        return self.comp.stats(self.sched.counts)

    @property
    def flag_counts(self) -> dict[str, int]:
        """The estimator's flags of the outputs so far, by name (``estimator.FLAG_NAMES``)."""
        return self.comp.flag_counts

    @property
    def last(self) -> dict:
        """The latest valid output sample (summary lines): u, v, w, tas, alpha, beta, p_s, T_s
        (SI, physics frames) and the scan's stamp_ns; {} before the first. Built when asked."""
        with self._lock:
            return self.comp.last()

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
        self.sched.offer(topic, msgs, now, self.comp.codecs.stamps(topic, msgs))

    def _dds_cb(self, topic: str) -> Callable[[bytes], None]:
        """A raw subscription's callback (also a replay's payloads from the bus)."""
        stamps = self.comp.codecs.stamps
        offer = self.sched.offer

        def cb(raw: bytes) -> None:
            now = time.monotonic()
            msgs = [raw]
            st = stamps(topic, msgs)  # (outside the lock: reads no shared state)
            with self._lock:
                offer(topic, msgs, now, st)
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
        self.comp.counts['local_errors'] += 1
        self.get_logger().error(f'in-process {topic}: {exc!r}', throttle_duration_sec=5.0)

    def _drain_all(self, now: float) -> None:
        """Take what is waiting on every DDS input: one executor wake-up then serves a whole
        scan (each wake-up rebuilds the wait set, ~0.1 ms)."""
        for topic in self._dds_topics:
            msgs = drain(self.subs[topic])
            if msgs:
                self._offer_raw(topic, msgs, now)

    def _housekeeping(self) -> None:
        with self._lock:
            now = time.monotonic()
            self.comp.housekeeping(now)
            # take whatever the executor has not handed us yet, so that max_wait only counts
            # samples that really are late
            self._drain_all(now)
            self._process(now, stale_ok=True)

    def _maybe_process(self, now: float) -> bool:
        """Compute what is ready unless the last batch was under ``min_batch_interval_s`` ago
        (held: a later message or the housekeeping timer takes it). Called with the lock held."""
        b = self.batching
        if now - b.last < b.min_interval:
            return True
        return self._process(now, stale_ok=False)

    def _coalesce(self, now: float, done: bool) -> None:
        """The DDS messages of one scan arrive within a fraction of a millisecond from two
        driver threads; each would cost an executor wake-up (~0.1-0.2 ms of wait-set handling).
        When a scan is under way, wait for the rest here (polling the queues, lock released
        while sleeping) instead. Not used for in-process inputs (no wake-ups to save)."""
        if not self._dds_topics:
            return
        b = self.batching
        end = now + b.coalesce
        sched = self.sched
        while not done and sched.under_way() and time.monotonic() < end:
            time.sleep(b.poll)
            with self._lock:
                t = time.monotonic()
                self._drain_all(t)
                done = self._process(t, stale_ok=False)

    # ------------------------------------------------------------------ computing
    def _process(self, now: float, stale_ok: bool) -> bool:
        """Compute every ready scan; True when something was computed."""
        batch = self.sched.ready(now, stale_ok)
        if not batch:
            return False
        self.batching.last = now
        try:
            self._compute(batch)
        except Exception as exc:  # noqa: BLE001 - never die: the samples go out as NaN
            self.comp.counts['compute_errors'] += 1
            self.get_logger().error(f'batch of {len(batch)} scans failed: {exc!r}')
            try:
                self._publish_nan(batch)
            except Exception:  # noqa: BLE001
                pass
        return True

    def _compute(self, batch: list[Scan]) -> None:
        """A ready batch through the computation, its outputs to the publishers: only the
        outputs somebody receives are converted and encoded (the others are counted)."""
        comp, pubs = self.comp, self.pubs
        wanted = pubs.wanted_topics(OUTPUT_TOPICS)
        air, stamps = comp.compute(batch, self.sched, '/wind' in wanted or '/air_data/velocity' in wanted)
        bus = self.bus
        live = len(stamps) <= ONE_SAMPLE_MAX and not (
            bus is not None and any(bus.subscribers(t) for t in wanted)
        )
        if live:
            # a live scan: converted and encoded on Python floats (the same bytes), for the
            # graph's recorder in its own thread
            frames = pubs.frames
            pubs.publish_made(
                dict.fromkeys(OUTPUT_TOPICS, len(stamps)), lambda topics: output_payloads(air, topics, frames)
            )
        else:
            cols = air_to_columns(as_arrays(air), topics=wanted) if wanted else {}
            for topic in OUTPUT_TOPICS:
                if topic in cols:
                    pubs.publish_columns(topic, cols[topic])
                else:
                    pubs.skip(topic, len(stamps))
        comp.published(air, stamps)
        if live:
            QUIET.mark()  # the background jobs' turn, before the next scan

    def _publish_nan(self, batch: list[Scan]) -> None:
        """NaN outputs (counted) for scans whose computation failed: never silently dropped."""
        air = self.comp.nan_outputs(batch, self.delay_ns())
        for topic, cols in air_to_columns(air).items():
            self.pubs.publish_columns(topic, cols)
        self.comp.counted_nan(len(batch))

    # ------------------------------------------------------------------ diagnostics
    @background
    def _publish_diagnostics(self) -> None:
        # the node's counters are read under its lock; the percentiles, the graph queries
        # (publishers not heard) and the message (~1-2 ms of CPU on a busy graph) outside it,
        # so that the scan that arrives meanwhile is not held up by them
        with self._lock:
            statuses, lat, local = self.status.statuses(
                time.monotonic(), self._dds_probe, {*self.local_topics, *self.raw_local_topics}
            )
        values = statuses[0][4]
        add_latency(values, lat)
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

    def _unheard(self, topic: str) -> int:
        """DDS publishers of an in-process topic beyond this process's own drivers."""
        try:
            bus = self.bus
            return max(0, self.count_publishers(topic) - bus.publishers(topic) - bus.raw_publishers(topic))
        except Exception:  # noqa: BLE001 - context going down
            return 0

    def stop(self) -> None:
        """Compute whatever is still pending (the executor is stopped by then)."""
        try:
            with self._lock:
                now = time.monotonic() + 10 * max(self.sched.max_wait, self.sched.stream_timeout)
                self._process(now, stale_ok=True)
        except Exception:  # noqa: BLE001
            pass
