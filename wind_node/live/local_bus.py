"""In-process delivery of records between the nodes of one process.

rclpy has no intra-process communication (rclcpp's bypasses DDS for nodes in one process); without
it every driver message costs a CDR encoding, a DDS publication, an executor wake-up in the wind
node (~0.1-0.2 ms of wait-set handling in Python) and a decoding. ``LocalBus`` is the rclpy
stand-in used by ``windcomp run``: a driver's ``RawPublishers`` hands what it publishes straight
to the in-process subscribers, synchronously, in the driver's read thread: a physics record
(``t_ns`` and the stream's columns in the physics frames, the README's data model) where the
driver has one, else the message columns it would encode (ROS frames; ``msgs_adapters.convert``
turns them into streams). DDS still carries every message to every other subscriber (recorder,
display, other processes); with no DDS subscriber the encoding is skipped.

A node that subscribes on the bus for a topic does not subscribe to it over DDS (it would get every
message twice); ``publishers`` (the in-process ones) lets it tell, against the DDS graph's count,
that a publisher outside the process is not heard.

Raw payloads (``*_raw``), or a ``Deferred`` that makes them when asked (for subscribers that take
one, once a publication of several topics: the graph's recorder and display): a replay (``windcomp
run --replay``) hands the recording's CDR payloads as they are from the player to the wind node and
the recorder, and the wind node's encoded outputs to the recorder: what the DDS hop would carry,
without the DDS publication and take of each of the ~2.5 M messages of a 30-minute flight. The raw
subscribers of a topic take it only from the bus; the publisher still publishes on DDS for anybody
else.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping

# A probe driver's read as one record (t_ns, p_si, q_ci, dp_alpha, dp_beta, and the records of its
# 'temperature' and 'humidity' when it publishes them): one delivery a scan instead of one for each
# of its six topics, whose own records it then does not deliver on the bus (DDS and raw
# subscribers still get every message; a bag replay delivers the topics one by one).
PROBE_SCAN = 'probe scan'
# An INS driver's read as one record: {'/ins/imu': record, '/ins/velocity': ..., '/ins/fix': ...}
# (each a physics record or None), with the same rule for the topics' own records.
INS_READ = 'ins read'


class LocalBus:
    """Topic -> in-process subscriber callbacks ``cb(columns)``. Thread-safe registration;
    ``deliver`` runs the callbacks in the caller's thread, in registration order."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: dict[str, tuple[Callable, ...]] = {}
        self._pubs: dict[str, int] = {}
        self._group_end: tuple[Callable, ...] = ()
        self._local = threading.local()  # group depth of the delivering thread
        self._raw_subs: dict[str, tuple[Callable, ...]] = {}
        self._raw_pubs: dict[str, int] = {}
        self._takers: dict[str, tuple[Callable, ...]] = {}
        self.version = 0  # changes with every subscription (publishers' cached listener tables)

    def advertise(self, topic: str) -> None:
        """Note one in-process publisher of ``topic`` (a driver's ``RawPublishers.add``)."""
        with self._lock:
            self._pubs[topic] = self._pubs.get(topic, 0) + 1

    def publishers(self, topic: str) -> int:
        return self._pubs.get(topic, 0)

    def subscribe(self, topic: str, callback: Callable[[Mapping], None]) -> None:
        with self._lock:
            self._subs[topic] = self._subs.get(topic, ()) + (callback,)
            self.version += 1

    def subscribers(self, topic: str) -> int:
        return len(self._subs.get(topic, ()))

    def deliver(self, topic: str, columns: Mapping) -> None:
        """Hand ``columns`` (one or more messages of ``topic``) to its in-process subscribers."""
        for cb in self._subs.get(topic, ()):
            cb(columns)

    def group(self) -> _Group:
        """The deliveries inside (one read of a driver: an INS sample's attitude, velocity and
        position) are one hand-over: a subscriber that defers its work while ``grouped()``
        does it once in its ``on_group_end`` callback, called when the outermost group of the
        delivering thread ends (also when it ends by an exception). (A plain context manager
        object, not a generator one: it is entered 200 times a second.)"""
        return _Group(self)

    def grouped(self) -> bool:
        """True inside a ``group()`` of the calling thread."""
        return getattr(self._local, 'depth', 0) > 0

    def hand_over(self) -> None:
        """Inside a ``group()``: the read's in-process records are all delivered, so the
        group-end callbacks run now (the wind node's scan), before the driver's own topic
        publications, not after them. They run again at the group's end, where a subscriber
        finds nothing left to do (an ``on_group_end`` callback must allow a second call)."""
        if self.grouped():
            self._end_of_group()

    def _end_of_group(self) -> None:
        for cb in self._group_end:
            cb()

    def on_group_end(self, callback: Callable[[], None]) -> None:
        with self._lock:
            self._group_end = self._group_end + (callback,)

    # ---------------------------------------------------------------- raw CDR payloads
    def advertise_raw(self, topic: str) -> None:
        """Note one in-process publisher of ``topic``'s raw payloads (the replay's player)."""
        with self._lock:
            self._raw_pubs[topic] = self._raw_pubs.get(topic, 0) + 1

    def raw_publishers(self, topic: str) -> int:
        return self._raw_pubs.get(topic, 0)

    def subscribe_raw(
        self,
        topic: str,
        callback: Callable[[bytes], None],
        take_deferred: Callable[[Deferred], None] | None = None,
    ) -> None:
        """``callback(payload)`` for every CDR payload of ``topic`` published on the bus.
        ``take_deferred(deferred)``: where nobody needs the payloads at once, the publisher
        makes none and hands this callable a :class:`Deferred` instead, once a publication
        (the same callable for all the subscriber's topics; the Deferred may carry topics of
        other subscribers too): a recorder that writes later, so that the publisher need not
        encode in its own thread."""
        with self._lock:
            self._raw_subs[topic] = self._raw_subs.get(topic, ()) + (callback,)
            if take_deferred is not None:
                self._takers[topic] = self._takers.get(topic, ()) + (take_deferred,)
            self.version += 1

    def raw_subscribers(self, topic: str) -> int:
        return len(self._raw_subs.get(topic, ()))

    def eager_raw_subscribers(self, topic: str) -> int:
        """Raw subscribers of ``topic`` that need the payloads themselves, at once."""
        return len(self._raw_subs.get(topic, ())) - len(self._takers.get(topic, ()))

    def deferred_takers(self, topic: str) -> tuple:
        """The ``take_deferred`` callables of ``topic``'s raw subscribers."""
        return self._takers.get(topic, ())

    def deliver_raw(self, topic: str, payload: bytes) -> None:
        """Hand one CDR payload of ``topic`` to its raw subscribers, in the caller's thread."""
        for cb in self._raw_subs.get(topic, ()):
            cb(payload)


class _Group:
    """``LocalBus.group()``'s context manager."""

    __slots__ = ('bus', 'depth')

    def __init__(self, bus: LocalBus) -> None:
        self.bus = bus

    def __enter__(self) -> LocalBus:
        local = self.bus._local
        self.depth = depth = getattr(local, 'depth', 0)
        local.depth = depth + 1
        return self.bus

    def __exit__(self, *exc) -> None:
        bus = self.bus
        bus._local.depth = self.depth
        if self.depth == 0:
            bus._end_of_group()


class Deferred:
    """The payloads of one publication of several topics, each topic's made when first asked
    for (in the asking thread: the graph's recorder, writing every 0.1 s, makes a read's
    payloads there, in a batch, instead of the driver in its read; the display only those it
    shows). ``make(topics)`` returns {topic: [payload, ...]}; the publisher must not change what
    ``make`` reads afterwards."""

    __slots__ = ('_make', '_topics', '_out', '_counts')

    def __init__(self, make: Callable, topics: list, counts: Mapping[str, int]) -> None:
        self._make = make
        self._topics = topics
        self._out: dict = {}  # topic -> its payloads, once made
        self._counts = counts  # {topic: messages}: known before they are made

    @property
    def topics(self) -> list:
        """The topics whose payloads this Deferred makes."""
        return self._topics

    def count(self, topic: str) -> int:
        """How many messages of ``topic`` this publication has (without making them)."""
        return self._counts.get(topic, 0)

    def payloads(self, topic: str) -> list:
        """The payloads of ``topic`` (made on the first call for it; [] for another topic)."""
        got = self._out.get(topic)
        if got is None:
            got = self.payloads_of([topic])[topic]
        return got

    def payloads_of(self, topics: list) -> dict:
        """{topic: payloads} of ``topics`` (those not made yet made in one call; [] for a topic
        it does not carry)."""
        out = self._out
        todo = [t for t in topics if t not in out and t in self._topics]
        if todo:
            made = self._make(todo)
            for t in todo:
                out[t] = made.get(t, [])
        return {t: out.get(t, []) for t in topics}
