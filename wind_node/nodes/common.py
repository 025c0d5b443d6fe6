"""Plumbing shared by the graph's nodes: one context + one executor + a spin thread, parameters,
raw publishers, diagnostics.

``Graph`` owns an ``rclpy.Context`` (its own domain id), a ``SingleThreadedExecutor`` and the
thread that spins it; nodes are added to it and destroyed with it, in the order the ROS 2 notes
(section 7) require: executor shutdown, join the spin thread, destroy the nodes, shut the context.
The EventsExecutor of rclpy 7.1.6 did not deliver in-process messages here (it spun at 100 % CPU
with nothing received), so the graph uses the SingleThreadedExecutor and drains each subscription
in its callback (``msgs_adapters.ros.drain``) to keep the per-message cost low.

The nodes' periodic work (rclpy timers) runs in one plain thread, ``Ticker`` ('graph-ticks'),
not in the executor: a wake-up of rclpy's Python executor rebuilds its wait set, ~0.13 ms warm
and ~1 ms of CPU on the cold caches of a 100 Hz graph, and the timers of the wind node, the
recorder and the display woke it ~35 times a second (measured: 2.5 % of a core for an idle
graph with its recorder). The executor then wakes only for DDS messages. A node lets its timers
go there by ``TIMERS_ANY_THREAD = True`` (they may then run beside its subscription callbacks).
"""
from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from typing import Any, Mapping, NamedTuple

from msgs_adapters import cdr
import numpy as np

from msgs_adapters.ros import diagnostic_array, header_doubles_encoder, msg_class, publisher_qos
from msgs_adapters.topics import DIAGNOSTICS_TOPIC, topic_spec

from .local_bus import Deferred

_log = logging.getLogger(__name__)


def _ensure_env() -> None:
    # DDS discovery stays on this machine (the project's loopback-only rule).
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


class _Tick:
    __slots__ = ('period', 'callback', 'owner', 'due', 'logged')

    def __init__(self, period: float, callback, owner, due: float) -> None:
        self.period, self.callback, self.owner, self.due = period, callback, owner, due
        self.logged = -1e9  # when its last exception was logged (monotonic s)


class Ticker:
    """Periodic callbacks in one thread (``start``, ``stop``), each every ``period`` seconds of
    wall time (``time.monotonic``), as an rclpy timer on the system clock: late by more than a
    period, a callback runs once and keeps its phase (no burst of missed calls). A callback that
    raises is counted (``errors``, ``last_error``) and logged (at most every ``LOG_EVERY_S`` a
    callback) and keeps its schedule: the graph goes on. Callbacks of different owners run one
    after another, never at the same time."""

    LOG_EVERY_S = 10.0

    def __init__(self, name: str = 'graph-ticks') -> None:
        self.name = name
        self._ticks: list[_Tick] = []
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stopped = False
        self._thread: threading.Thread | None = None
        self.errors = 0
        self.last_error = ''

    def add(self, period_s: float, callback, owner=None) -> None:
        period = float(period_s)
        if not period > 0.0:
            raise ValueError(f'tick period {period_s!r} s is not positive')
        with self._lock:
            self._ticks.append(_Tick(period, callback, owner, time.monotonic() + period))
        self._wake.set()

    def remove(self, owner) -> None:
        """Drop the callbacks of ``owner`` (one running now finishes)."""
        with self._lock:
            self._ticks = [t for t in self._ticks if t.owner is not owner]

    def adopt_timers(self, node) -> int:
        """Move the rclpy timers of ``node`` here (same periods and callbacks); returns how many."""
        n = 0
        for timer in list(node.timers):
            period = timer.timer_period_ns / 1e9
            callback = timer.callback
            node.destroy_timer(timer)
            self.add(period, callback, owner=node)
            n += 1
        return n

    def start(self) -> 'Ticker':
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        self._stopped = True
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        while not self._stopped:
            self._wake.clear()  # before the look at the ticks: an add() from now on wakes the wait
            now = time.monotonic()
            with self._lock:
                due = [t for t in self._ticks if t.due <= now]
                for t in due:  # next call on the period's grid, skipping missed ones
                    t.due += t.period * (int((now - t.due) / t.period) + 1)
                nxt = min((t.due for t in self._ticks), default=now + 1.0)
            for t in due:
                if self._stopped:
                    return
                try:
                    t.callback()
                except Exception as exc:  # noqa: BLE001 - a periodic job never stops the graph
                    self.errors += 1
                    self.last_error = f'{type(exc).__name__}: {exc}'.splitlines()[0][:160]
                    if now - t.logged >= self.LOG_EVERY_S:
                        t.logged = now
                        _log.exception('periodic callback %r (%d errors so far)', t.callback,
                                       self.errors)
            delay = nxt - time.monotonic()
            if delay > 0:
                self._wake.wait(delay)


class Graph:
    """One rclpy context, one SingleThreadedExecutor and its spin thread, and the ``Ticker``
    that runs the nodes' timers.

    ``with Graph(domain_id=12) as g: g.add(node_factory(g.context)); g.start(); ...``.
    """

    def __init__(self, domain_id: int | None = None):
        _ensure_env()
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self.context = Context()
        kwargs = {'context': self.context, 'signal_handler_options': SignalHandlerOptions.NO}
        if domain_id is not None:
            if not 0 <= int(domain_id) <= 232:
                raise ValueError(f'ROS domain id {domain_id} outside 0..232')
            kwargs['domain_id'] = int(domain_id)
        rclpy.init(**kwargs)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.ticker = Ticker()
        self.nodes: list = []
        self._thread: threading.Thread | None = None
        self._closed = False
        self.error: BaseException | None = None

    def add(self, node):
        """Own ``node``; it is spun by the executor unless it says ``NEEDS_EXECUTOR = False``
        (driver nodes only publish, from their own threads). The timers it made in its
        constructor run in ``ticker`` if it says ``TIMERS_ANY_THREAD = True`` (its timer
        callbacks may run at the same time as its subscription callbacks); a node with a
        ``use_ticker(ticker)`` method is handed the ticker (a driver's diagnostics)."""
        if getattr(node, 'TIMERS_ANY_THREAD', False):
            self.ticker.adopt_timers(node)
        if hasattr(node, 'use_ticker'):  # periodic work it would otherwise do in its own thread
            node.use_ticker(self.ticker)
        if getattr(node, 'NEEDS_EXECUTOR', True):
            self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def start(self) -> 'Graph':
        if self._thread is None:
            self._thread = threading.Thread(target=self._spin, name='ros-spin', daemon=True)
            self._thread.start()
            self.ticker.start()
        return self

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass
        except BaseException as exc:  # noqa: BLE001 - reported by close()/alive()
            self.error = exc
            _log.exception('executor stopped')

    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        import rclpy
        try:
            self.executor.shutdown(timeout_sec=5.0)
        except Exception:  # noqa: BLE001
            _log.exception('executor shutdown')
        if self._thread is not None:
            self._thread.join(10.0)
        self.ticker.stop()
        # Nodes stop after the executor, sources first (order added, CLOSE_LAST ones at the
        # end): a recorder then drains its queues alone, after the last output was published.
        for node in sorted(self.nodes, key=lambda n: bool(getattr(n, 'CLOSE_LAST', False))):
            for meth in ('stop', 'close'):
                fn = getattr(node, meth, None)
                if fn is not None:
                    try:
                        fn()
                    except Exception:  # noqa: BLE001 - shutting down anyway
                        _log.exception('%s of %s', meth, node.get_name())
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        try:
            rclpy.shutdown(context=self.context)
        except Exception:  # noqa: BLE001 - already shut down
            pass

    def __enter__(self) -> 'Graph':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def node_kwargs() -> dict:
    """Keyword arguments of every graph node: no parameter services (each adds six services to
    the executor's wait set, and there is no ``ros2 param`` here)."""
    return {'start_parameter_services': False}


def declare_parameters(node, defaults: Mapping[str, Any], overrides: Mapping[str, Any] | None):
    """Declare ``defaults`` on ``node`` with values from ``overrides``; return the final dict.

    ValueError (one line) for an unknown parameter or a value of the wrong kind.
    """
    overrides = dict(overrides or {})
    name = node.get_name()
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise ValueError(f'{name}: unknown parameter(s) {", ".join(unknown)} '
                         f'(known: {", ".join(sorted(defaults))})')
    out = {}
    for key, default in defaults.items():
        value = overrides.get(key, default)
        value = _coerce(name, key, value, default)
        node.declare_parameter(key, value)
        out[key] = node.get_parameter(key).value
    return out


def _coerce(node, key, value, default):
    bad = ValueError(f'{node}: parameter {key} must be like {default!r}, got {value!r}')
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise bad
        return value
    if isinstance(default, (list, tuple)):
        if not isinstance(value, (list, tuple)):
            raise bad
        if default and all(isinstance(x, str) for x in default) or (not default and all(
                isinstance(x, str) for x in value)):
            if not all(isinstance(x, str) for x in value):
                raise bad
            return list(value)
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            raise bad
        return [float(x) for x in value]
    return value


class MatchedReaders:
    """The matched DDS reader count of publishers, asked at most every ``ttl_s`` per topic on a
    publishing path (a graph query per message costs as much as the rest of a small
    publication): a reader that has just matched is seen within that time, as if discovery had
    taken it longer. 0.25 s: the live graph's 14 topics asked every 50 ms cost ~0.5 % of a core
    (~20 us a query on the cold caches of a 100 Hz graph); discovery itself takes longer."""

    def __init__(self, ttl_s: float = 0.25):
        self.ttl_s = ttl_s
        self._hit: dict[str, tuple[float, int]] = {}  # topic -> (monotonic s, readers)

    def count(self, topic: str, pub) -> int:
        now = time.monotonic()
        hit = self._hit.get(topic)
        if hit is not None and now - hit[0] < self.ttl_s:
            return hit[1]
        return self.fresh(topic, pub, now)

    def fresh(self, topic: str, pub, now: float | None = None) -> int:
        """Asked now (and remembered for ``count``)."""
        n = pub.get_subscription_count()
        self._hit[topic] = (time.monotonic() if now is None else now, n)
        return n


class Listeners(NamedTuple):
    """Who takes a topic's messages (``RawPublishers._table``)."""
    readers: int  # matched DDS readers
    raw: int  # in-process raw subscribers
    record: int  # in-process subscribers of records or columns
    eager: int  # raw subscribers that need the payloads at once (no ``Deferred``)
    takers: tuple  # the others' ``take_deferred`` callables


class RawPublishers:
    """Raw CDR publishers of one node, keyed by topic; encodes columns with ``msgs_adapters.cdr``.

    Message type and frame come from the contract (``msgs_adapters.topics``) unless given.
    With a ``bus`` (``wind_node.nodes.local_bus.LocalBus``), every message also goes to the
    in-process subscribers of its topic (as a record or as columns, see ``publish_columns``),
    before its DDS publication.
    """

    def __init__(self, node, depth: int = 100, bus=None):
        self.node = node
        self.depth = depth
        self.bus = bus
        self.pubs: dict[str, Any] = {}
        self.types: dict[str, str] = {}
        self.frames: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._matched = MatchedReaders()
        self._snap = None  # (expiry, bus version, table): see _table
        self._plans: dict = {}  # publish_made's plans, valid with the table they came from

    def add(self, topic: str, msgtype: str | None = None, frame_id: str | None = None):
        spec = topic_spec(topic)
        if msgtype is None:
            if spec is None:
                raise ValueError(f'{topic}: not a contract topic; give its message type')
            msgtype = spec.msgtype
        if frame_id is None:
            frame_id = spec.frame_id if spec is not None else ''
        if topic not in self.pubs:
            self.pubs[topic] = self.node.create_publisher(
                msg_class(msgtype), topic, publisher_qos(self.depth),
                event_callbacks=quiet_publisher_events())
            self.types[topic] = msgtype
            self.frames[topic] = frame_id
            self.counts[topic] = 0
            self._snap = None
            if self.bus is not None:
                self.bus.advertise(topic)
        return self.pubs[topic]

    def publish_raw(self, topic: str, payload: bytes) -> None:
        bus = self.bus
        if bus is not None and bus.subscribers(topic):
            try:
                cols = cdr.decode(self.types[topic], [payload])
            except (cdr.CdrError, ValueError):
                cols = None  # a damaged payload: DDS subscribers get it as it is
            if cols is not None:
                bus.deliver(topic, cols)
        if bus is not None and bus.raw_subscribers(topic):
            bus.deliver_raw(topic, payload)
        self.pubs[topic].publish(payload)
        self.counts[topic] += 1

    def publish_columns(self, topic: str, columns: Mapping[str, Any] | None,
                        record: Mapping[str, Any] | None = None, local: bool = True) -> int:
        """Encode N messages from ``columns`` and publish them in order; returns N (also when
        no subscriber is matched: then nothing is encoded, as nothing would be delivered).

        ``record``: the same N samples as a physics record of the README's data model (``t_ns``
        and the stream's columns, physics frames): what the in-process subscribers get instead
        of the message columns (no frame conversion there and back). ``columns`` may then be
        None when ``dds_wanted(topic)`` said no DDS subscriber: the messages are only counted.
        ``local=False``: not for the in-process subscribers of records or columns (the caller
        delivered them otherwise). The encoded messages also go to the bus's raw subscribers of
        the topic (the graph's recorder), after their DDS publication.

        A few messages of a header-plus-doubles type go through ``HeaderDoublesEncoder``
        (byte-identical to ``cdr.encode``, 3x faster for one message); batches through ``cdr``.
        """
        bus = self.bus
        who = self._table()[topic]
        if local and who.record:
            bus.deliver(topic, record if record is not None else columns)
        raw_local = columns is not None and who.raw
        dds = columns is not None and who.readers > 0
        if not (dds or raw_local):
            # VOLATILE: a message published while no reader is matched reaches nobody, so the
            # encoding (most of a publication's cost) is skipped; counted as published.
            n = len(columns['stamp_ns'] if columns is not None else record['t_ns'])
            self.counts[topic] += n
            return n
        fast = header_doubles_encoder(self.types[topic], self.frames[topic])
        if fast is not None and len(columns['stamp_ns']) <= 16:
            payloads = fast.encode(columns)
        else:
            p = cdr.encode(self.types[topic], columns, self.frames[topic])
            buf = cdr.as_u8(p.buffer).tobytes()
            payloads = [buf[o:o + n] for o, n in zip(p.offsets.tolist(), p.lengths.tolist())]
        return self._send(topic, payloads, dds, raw_local)

    def publish_made(self, counts: Mapping[str, int], make, records=None) -> None:
        """Publish one read's messages of several topics, whose payloads ``make(topics)``
        returns ({topic: [payload, ...]}, ``msgs_adapters.one_sample``), made only for the topics
        somebody takes: at once for DDS readers and eager raw subscribers, later (one
        ``local_bus.Deferred``) when the only takers are raw subscribers that take one (the
        graph's recorder and display: no encoding for them in a driver's read), handed once to
        each. ``counts``: {topic: messages}, in publication order, each counted as published;
        ``records``: {topic: physics record} for the in-process subscribers of records,
        delivered first."""
        table = self._table()
        bus = self.bus
        if records:
            for topic, rec in records.items():
                if rec is not None and table[topic].record:
                    bus.deliver(topic, rec)
        key = tuple(counts)
        plan = self._plans.get(key)
        if plan is None:  # the same for every read of a driver while the table holds
            now = [t for t in counts if table[t].readers or table[t].eager]
            later = [t for t in counts if table[t].takers and t not in now]
            takers: list = []
            for t in later:
                takers.extend(tk for tk in table[t].takers if tk not in takers)
            plan = self._plans[key] = (now, later, takers)
        now, later, takers = plan
        pays = make(now) if now else {}
        if later:
            deferred = Deferred(make, later, counts)
            for tk in takers:
                tk(deferred)
        for topic, n in counts.items():
            got = pays.get(topic)
            if got is not None:
                who = table[topic]
                self._send(topic, got, who.readers > 0, who.raw)
                continue
            self.counts[topic] += n

    def _send(self, topic: str, payloads: list, dds: bool, raw_local) -> int:
        if dds:  # rclpy's Publisher.publish(bytes) without its per-message checks
            handle = self.pubs[topic].handle
            with handle:
                for raw in payloads:
                    handle.publish_raw(raw)
        if raw_local:  # the in-process raw subscribers (the graph's recorder), after DDS
            bus = self.bus
            for raw in payloads:
                bus.deliver_raw(topic, raw)
        self.counts[topic] += len(payloads)
        return len(payloads)

    def _table(self) -> dict:
        """{topic: Listeners} of every topic, rebuilt at most every ``MatchedReaders.ttl_s``
        (and at once when the bus's subscriptions change): a publication asks it several
        times."""
        snap = self._snap
        bus = self.bus
        now = time.monotonic()
        if snap is not None and now < snap[0] and (bus is None or bus.version == snap[1]):
            return snap[2]
        version = bus.version if bus is not None else 0
        table = {}
        for topic, pub in self.pubs.items():
            readers = self._matched.count(topic, pub)
            if bus is None:
                table[topic] = Listeners(readers, 0, 0, 0, ())
            else:
                table[topic] = Listeners(readers, bus.raw_subscribers(topic),
                                         bus.subscribers(topic), bus.eager_raw_subscribers(topic),
                                         bus.deferred_takers(topic))
        self._snap = (now + self._matched.ttl_s, version, table)
        self._plans = {}
        return table

    def subscribers(self, topic: str) -> int:
        """DDS readers matched now (asked afresh; the publishing path sees the same count)."""
        self._snap = None
        return self._matched.fresh(topic, self.pubs[topic])

    def heard(self, topic: str) -> bool:
        """True when ``topic`` has a DDS reader now (asked afresh) or an in-process raw one."""
        bus = self.bus
        return bool((bus is not None and bus.raw_subscribers(topic)) or self.subscribers(topic))

    def dds_wanted(self, *topics: str) -> bool:
        """True when one of ``topics`` has a DDS subscriber or an in-process raw one (message
        columns are needed)."""
        table = self._table()
        for t in topics:
            who = table.get(t)
            if who is not None and (who.readers or who.raw):
                return True
        return False

    def wanted_topics(self, topics) -> list:
        """Those of ``topics`` whose messages would reach somebody, in their order."""
        table = self._table()
        return [t for t in topics if any(table[t])]

    def skip(self, topic: str, n: int) -> None:
        """Count ``n`` messages of ``topic`` that nobody was there to receive (VOLATILE: a
        publication would have reached nobody either); nothing is encoded."""
        self.counts[topic] += int(n)


class Diagnostics:
    """/diagnostics publisher of one node: ``publish(statuses)`` with the node's clock stamp."""

    def __init__(self, node):
        self.node = node
        self.pub = node.create_publisher(msg_class('diagnostic_msgs/msg/DiagnosticArray'),
                                         DIAGNOSTICS_TOPIC, publisher_qos(10),
                                         event_callbacks=quiet_publisher_events())

    def publish(self, statuses) -> None:
        stamp = self.node.get_clock().now().nanoseconds
        self.pub.publish(diagnostic_array(stamp, statuses))


def quiet_publisher_events():
    """Publisher event callbacks without rclpy's defaults: each default handler is one more
    waitable in the executor's wait set, rebuilt on every wake-up. (Subscriptions keep theirs:
    the incompatible-QoS warning belongs to the reader.)"""
    from rclpy.event_handler import PublisherEventCallbacks
    return PublisherEventCallbacks(use_default_callbacks=False)


def wall_ns() -> int:
    return time.time_ns()


def install_stop_handlers(stop: threading.Event) -> None:
    """SIGINT/SIGTERM set ``stop`` (the main loop ends within its 0.2-s wait and the graph is
    closed); a second signal, when closing hangs (a stuck disk), exits at once."""
    def handler(signum, frame):
        if stop.is_set():
            print('windcomp: second signal: exiting now (the bag may need windcomp recover)',
                  file=sys.stderr, flush=True)
            os._exit(130 if signum == signal.SIGINT else 143)
        stop.set()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
