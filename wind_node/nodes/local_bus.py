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

Raw payloads (``*_raw``): a replay (``windcomp run --replay``) hands the recording's CDR payloads
as they are from the player to the wind node and the recorder, and the wind node's encoded outputs
to the recorder: what the DDS hop would carry, without the DDS publication and take of each of
the ~2.5 M messages of a 30-minute flight. The raw subscribers of a topic take it only from the
bus; the publisher still publishes on DDS for anybody else.
"""
from __future__ import annotations

import threading
from contextlib import contextmanager
from typing import Callable, Mapping

# A whole probe scan as one record (t_ns, p_si, q_ci, dp_alpha, dp_beta): one delivery a scan
# instead of one for each of the four /probe/* topics (which a bag replay still delivers).
PROBE_SCAN = 'probe scan'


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

    def advertise(self, topic: str) -> None:
        """Note one in-process publisher of ``topic`` (a driver's ``RawPublishers.add``)."""
        with self._lock:
            self._pubs[topic] = self._pubs.get(topic, 0) + 1

    def publishers(self, topic: str) -> int:
        return self._pubs.get(topic, 0)

    def subscribe(self, topic: str, callback: Callable[[Mapping], None]) -> None:
        with self._lock:
            self._subs[topic] = self._subs.get(topic, ()) + (callback,)

    def subscribers(self, topic: str) -> int:
        return len(self._subs.get(topic, ()))

    def deliver(self, topic: str, columns: Mapping) -> None:
        """Hand ``columns`` (one or more messages of ``topic``) to its in-process subscribers."""
        for cb in self._subs.get(topic, ()):
            cb(columns)

    @contextmanager
    def group(self):
        """The deliveries inside (one read of a driver: an INS sample's attitude, velocity and
        position) are one hand-over: a subscriber that defers its work while ``grouped()``
        does it once in its ``on_group_end`` callback, called when the outermost group of the
        delivering thread ends (also when it ends by an exception)."""
        depth = getattr(self._local, 'depth', 0)
        self._local.depth = depth + 1
        try:
            yield self
        finally:
            self._local.depth = depth
            if depth == 0:
                for cb in self._group_end:
                    cb()

    def grouped(self) -> bool:
        """True inside a ``group()`` of the calling thread."""
        return getattr(self._local, 'depth', 0) > 0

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

    def subscribe_raw(self, topic: str, callback: Callable[[bytes], None]) -> None:
        """``callback(payload)`` for every CDR payload of ``topic`` published on the bus."""
        with self._lock:
            self._raw_subs[topic] = self._raw_subs.get(topic, ()) + (callback,)

    def raw_subscribers(self, topic: str) -> int:
        return len(self._raw_subs.get(topic, ()))

    def deliver_raw(self, topic: str, payload: bytes) -> None:
        """Hand one CDR payload of ``topic`` to its raw subscribers, in the caller's thread."""
        for cb in self._raw_subs.get(topic, ()):
            cb(payload)
