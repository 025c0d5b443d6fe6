"""Raw CDR publishers of a node (``RawPublishers``) and their matched-reader counts."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any, NamedTuple

from msgs_adapters import cdr
from msgs_adapters.ros import header_doubles_encoder, msg_class, publisher_qos
from msgs_adapters.topics import topic_spec
from wind_node.live.local_bus import Deferred, LocalBus

if TYPE_CHECKING:
    from rclpy.event_handler import PublisherEventCallbacks
    from rclpy.node import Node
    from rclpy.publisher import Publisher


class MatchedReaders:
    """The matched DDS reader count of publishers, asked at most every ``ttl_s`` per topic on a
    publishing path (a graph query per message costs as much as the rest of a small
    publication): a reader that has just matched is seen within that time, as if discovery had
    taken it longer. 0.25 s: the live graph's 14 topics asked every 50 ms cost ~0.5 % of a core
    (~20 us a query on the cold caches of a 100 Hz graph); discovery itself takes longer.
    For the first ``start_s`` after it is made, a topic without a reader is asked every
    ``start_ttl_s`` instead: the readers of the processes already up match then (Fast DDS: at
    once, or at their next participant announcement, up to 3 s later), and the first output
    reaches them within ``start_ttl_s`` of the match, not 0.25 s (~1 % of a core meanwhile)."""

    def __init__(self, ttl_s: float = 0.25, start_ttl_s: float = 0.02, start_s: float = 6.0) -> None:
        self.ttl_s = ttl_s
        self.start_ttl_s = start_ttl_s
        self.start_until = time.monotonic() + start_s
        self._hit: dict[str, tuple[float, int]] = {}  # topic -> (monotonic s, readers)

    def ttl(self, now: float, readers: int = 0) -> float:
        """How long a count of ``readers`` asked at ``now`` (monotonic s) is kept."""
        return self.start_ttl_s if readers == 0 and now < self.start_until else self.ttl_s

    def count(self, topic: str, pub: Publisher) -> int:
        """Matched readers of ``pub`` (``topic``'s), at most ``ttl`` old."""
        now = time.monotonic()
        hit = self._hit.get(topic)
        if hit is not None and now - hit[0] < self.ttl(now, hit[1]):
            return hit[1]
        return self.fresh(topic, pub, now)

    def fresh(self, topic: str, pub: Publisher, now: float | None = None) -> int:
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
    With a ``bus`` (``wind_node.live.local_bus.LocalBus``), every message also goes to the
    in-process subscribers of its topic (as a record or as columns, see ``publish_columns``),
    before its DDS publication.
    """

    def __init__(self, node: Node, depth: int = 100, bus: LocalBus | None = None) -> None:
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

    def add(self, topic: str, msgtype: str | None = None, frame_id: str | None = None) -> Publisher:
        """The publisher of ``topic`` (made once; type and frame from the contract unless given)."""
        spec = topic_spec(topic)
        if msgtype is None:
            if spec is None:
                raise ValueError(f'{topic}: not a contract topic; give its message type')
            msgtype = spec.msgtype
        if frame_id is None:
            frame_id = spec.frame_id if spec is not None else ''
        if topic not in self.pubs:
            self.pubs[topic] = self.node.create_publisher(
                msg_class(msgtype), topic, publisher_qos(self.depth), event_callbacks=quiet_publisher_events()
            )
            self.types[topic] = msgtype
            self.frames[topic] = frame_id
            self.counts[topic] = 0
            self._snap = None
            if self.bus is not None:
                self.bus.advertise(topic)
        return self.pubs[topic]

    def publish_raw(self, topic: str, payload: bytes) -> None:
        """Publish one CDR payload as it is (the bus's subscribers get it decoded or raw too)."""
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

    def publish_columns(
        self,
        topic: str,
        columns: Mapping[str, Any] | None,
        record: Mapping[str, Any] | None = None,
        local: bool = True,
    ) -> int:
        """Encode N messages from ``columns`` and publish them in order; returns N (also when
        no subscriber is matched: then nothing is encoded, as nothing would be delivered).

        ``record``: the same N samples as a physics record of the README's data model (``t_ns``
        and the stream's columns, physics frames): what the in-process subscribers get instead
        of the message columns (no frame conversion there and back). ``columns`` may then be
        None when ``dds_wanted(topic)`` said no DDS subscriber: the messages are only counted.
        ``local=False``: not for the in-process subscribers of records or columns (the caller
        delivered them otherwise). The encoded messages also go to the bus's raw subscribers of
        the topic (the graph's recorder), after their DDS publication.

        A few messages of a header-plus-doubles type go through ``FixedEncoder.encode_columns``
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
            payloads = fast.encode_columns(columns)
        else:
            p = cdr.encode(self.types[topic], columns, self.frames[topic])
            buf = cdr.as_u8(p.buffer).tobytes()
            payloads = [buf[o : o + n] for o, n in zip(p.offsets.tolist(), p.lengths.tolist())]
        return self._send(topic, payloads, dds, raw_local)

    def publish_made(
        self,
        counts: Mapping[str, int],
        make: Callable[[list[str]], dict[str, list[bytes]]],
        records: Mapping[str, Mapping[str, Any] | None] | None = None,
    ) -> None:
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
        """{topic: Listeners} of every topic, rebuilt at most every ``MatchedReaders.ttl``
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
                table[topic] = Listeners(
                    readers,
                    bus.raw_subscribers(topic),
                    bus.subscribers(topic),
                    bus.eager_raw_subscribers(topic),
                    bus.deferred_takers(topic),
                )
        unheard = any(not who.readers for who in table.values())
        self._snap = (now + self._matched.ttl(now, 0 if unheard else 1), version, table)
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

    def wanted_topics(self, topics: Iterable[str]) -> list[str]:
        """Those of ``topics`` whose messages would reach somebody, in their order."""
        table = self._table()
        return [t for t in topics if any(table[t])]

    def skip(self, topic: str, n: int) -> None:
        """Count ``n`` messages of ``topic`` that nobody was there to receive (VOLATILE: a
        publication would have reached nobody either); nothing is encoded."""
        self.counts[topic] += int(n)


def quiet_publisher_events() -> PublisherEventCallbacks:
    """Publisher event callbacks without rclpy's defaults: each default handler is one more
    waitable in the executor's wait set, rebuilt on every wake-up. (Subscriptions keep theirs:
    the incompatible-QoS warning belongs to the reader.)"""
    from rclpy.event_handler import PublisherEventCallbacks

    return PublisherEventCallbacks(use_default_callbacks=False)
