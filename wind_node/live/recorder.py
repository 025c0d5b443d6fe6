"""``windcomp record OUT [--topics T ...]``: the graph's recorder (``ros2 bag record`` equivalent).

Subscriptions are raw (the CDR bytes are written as received, never re-serialised) and lossless
(RELIABLE KEEP_ALL, or BEST_EFFORT where the publishers offer nothing else). Topics are
discovered every ``discovery_period_s``: every topic of the graph, or those listed. The log time of
a message is its header stamp (INTERFACE.md "Recordings"), the receive time for a message without
one. The bag (``wind_node.io.bag.BagWriter``, rosbag2 + MCAP) is flushed and fsync'ed every
``chunk_seconds`` (0.5 s) of wall time, so a power cut or SIGKILL loses less than the last second;
``windcomp recover OUT`` makes such a bag readable again.

A write error (full disk, I/O error) stops the recording, never the graph: the recorder says so
at once (stderr and /diagnostics, level ERROR, then every 5 s), the file keeps its whole chunks
(cut back to the last one: ``windcomp recover OUT`` completes it once there is room), later
messages are counted as dropped and nothing more is buffered; ``windcomp record`` and
``windcomp run --record`` then exit with status 1.

One clock a bag: with ``clock`` (a replay: the player's recorded time), messages of topics
outside ``clock_topics`` (/diagnostics, other DDS publishers, unstamped messages) are
logged at the replay's current time, not at their wall-clock stamps; the bag's ``custom_data``
(metadata.yaml and the MCAP ``rosbag2`` metadata) names the clock: ``log_time_clock``.

With a ``bus`` and ``local_topics`` ({topic: message type}; ``windcomp run``), those topics are
taken raw from the in-process publishers (``local_bus.LocalBus.subscribe_raw``: the drivers, the
wind node, a replay's player), never over DDS, so each message is written once. The publisher's
thread only queues the payload, or a ``local_bus.Deferred`` that makes it (a live read's messages
are then encoded here, in a batch, not in the driver's read); the recorder writes the queue every
0.1 s (``_poll``), so encoding, a chunk's compression and fsync never hold up a driver or the
wind node (a queue grown beyond
``LOCAL_QUEUE_MAX`` is written by the publisher's thread itself: a fast replay cannot outrun it).
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from rclpy.node import Node

from msgs_adapters import cdr
from msgs_adapters.ros import adapted_qos, drain, msg_class, qos_spec_of_profile, raw_stamp_ns, subscriber_qos
from msgs_adapters.topics import INPUT_TOPICS, TOPICS, topic_spec
from wind_node.io.bag import BagWriteError
from wind_node.live.diagnostics import Diagnostics
from wind_node.live.graph import background
from wind_node.live.local_bus import Deferred
from wind_node.live.params import declare_parameters, node_kwargs

if TYPE_CHECKING:
    from rclpy.context import Context

    from wind_node.live.local_bus import LocalBus

RECORDER_DEFAULTS = {
    'out': '',
    'topics': [''],  # [''] = every topic
    'exclude': ['/rosout', '/parameter_events'],
    'compression': 'zstd',
    'chunk_seconds': 0.5,  # flush + fsync period (wall time): a power cut loses less than 1 s
    'discovery_period_s': 0.25,
    'lossless': True,
    'presubscribe_contract': True,  # subscribe the contract's topics before any publisher appears
}


IN_PROCESS = 'in-process'  # self.subs marker of a topic taken from the LocalBus


def full_topic_name(name: str, node_name: str = 'recorder') -> str:
    """``name`` as ROS resolves it for a node in the root namespace (``wind`` -> ``/wind``,
    which discovery reports); ValueError (one line) for a name that is not a ROS topic name
    (it would match nothing: an empty bag)."""
    from rclpy.exceptions import NameValidationException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name

    try:
        full = expand_topic_name(name, node_name, '/')
        validate_full_topic_name(full)
    except NameValidationException as exc:  # 'Invalid topic name: REASON:' + a caret diagram
        reason = str(exc).splitlines()[0].removeprefix('Invalid topic name: ').rstrip(':')
        raise ValueError(f'not a ROS topic name: {name!r} ({reason})') from None
    except ValueError as exc:  # rcl's 'topic name ... is invalid: REASON, at FILE:LINE'
        reason = str(exc).partition(' is invalid: ')[2].rpartition(', at ')[0] or str(exc)
        raise ValueError(f'not a ROS topic name: {name!r} ({reason})') from None
    return full


def check_recorder_parameters(name: str, p: Mapping[str, Any]) -> tuple[list[str], set[str]]:
    """(the topics to record, resolved; [] = every one, the topics excluded, resolved) of the
    recorder parameters ``p``; ValueError (one line starting with ``name``, naming the
    parameter) otherwise. Checked before the bag is created: a refusal leaves no file."""
    import math

    if not p['out']:
        raise ValueError(f'{name}: parameter out is empty')
    lists = {}
    for key in ('topics', 'exclude'):
        try:
            lists[key] = [full_topic_name(t, name) for t in p[key] if t]
        except ValueError as exc:
            raise ValueError(f'{name}: parameter {key}: {exc}') from None
    if p['compression'] not in ('zstd', 'lz4', 'none'):
        raise ValueError(f'{name}: parameter compression must be zstd, lz4 or none, not {p["compression"]!r}')
    for key, hi in (('chunk_seconds', 3600.0), ('discovery_period_s', 3600.0)):
        v = p[key]
        if not (math.isfinite(v) and 0.0 < v <= hi):
            raise ValueError(f'{name}: parameter {key} = {v!r} is out of range (0 < {key} <= {hi})')
    return lists['topics'], set(lists['exclude'])


def recorder_parameters(name: str, params: Mapping[str, Any] | None) -> dict[str, Any]:
    """``params`` with RECORDER_DEFAULTS filled in, coerced and checked as the node does,
    without a node (``windcomp run --record`` refuses a bad section before anything starts)."""
    from wind_node.live.params import coerce_parameter

    params = dict(params or {})
    unknown = sorted(set(params) - set(RECORDER_DEFAULTS))
    if unknown:
        raise ValueError(
            f'{name}: unknown parameter(s) {", ".join(unknown)} (known: {", ".join(sorted(RECORDER_DEFAULTS))})'
        )
    p = {k: coerce_parameter(name, k, params.get(k, d), d) for k, d in RECORDER_DEFAULTS.items()}
    check_recorder_parameters(name, p)
    return p


def stamped_first(msgtype: str) -> bool:
    """True when the first field of ``msgtype`` is a time: ``std_msgs/Header`` or a
    ``builtin_interfaces/Time`` (rosgraph_msgs/Clock)."""
    try:
        fields = cdr.TYPESTORE.fielddefs[msgtype][1]
    except KeyError:
        return False
    if not fields:
        return False
    _name, (kind, detail) = fields[0]
    return int(kind) == 2 and detail in ('std_msgs/msg/Header', 'builtin_interfaces/msg/Time')


class RecorderNode(Node):
    """Writes every message of the recorded topics into a bag (see the module docstring)."""

    CLOSE_LAST = True  # Graph.close: after every publisher has stopped
    TIMERS_ANY_THREAD = True  # _poll / _discover beside the DDS callbacks: self._lock

    def __init__(
        self,
        node_name: str = 'recorder',
        params: Mapping[str, Any] | None = None,
        *,
        context: Context | None = None,
        bus: LocalBus | None = None,
        local_topics: Mapping[str, str] | None = None,
        clock: Callable[[], int | None] | None = None,
        clock_topics: Iterable[str] = (),
        clock_name: str = '',
    ) -> None:
        super().__init__(node_name, context=context, **node_kwargs())
        self.p = declare_parameters(self, RECORDER_DEFAULTS, params)
        # before the bag writer: a refused parameter leaves no bag behind
        self.wanted, self.exclude = check_recorder_parameters(node_name, self.p)
        from wind_node.io.bag import BagWriter

        # clock(): the replay's current time (ns) or None; clock_topics (the replayed topics and
        # what the wind node computes from them) keep their stamps, every other message is
        # logged at clock()
        self._replay_clock = clock
        self._own_clock_topics = set(clock_topics)
        custom = {
            'log_time_clock': clock_name
            or ('replay' if clock is not None else 'header stamps (receive time without one)')
        }
        self.writer = BagWriter(
            self.p['out'],
            compression=self.p['compression'],
            chunk_seconds=self.p['chunk_seconds'],
            custom_data=custom,
        )
        self.failed = ''  # the error that stopped the recording ('' while recording)
        self.dropped = 0  # messages received after the recording stopped
        self.restamped = 0  # messages logged on the replay's clock instead of their stamps
        self.diag = Diagnostics(self)
        self._last_diag = 0.0
        self.subs: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.unstamped: dict[str, int] = {}
        self._stamped: dict[str, bool] = {}
        self._lock = threading.Lock()
        # (topic, payload) or a Deferred (a publication of several topics) from in-process
        # publishers
        self._local_queue: deque = deque()
        self._take_deferred = self._queue_deferred  # one callable for all topics (the bus's key)
        self._closed = False
        self.errors = 0
        self.last_error = ''
        self.encoded_here = 0  # in-process messages whose publisher left the encoding to us
        for topic, msgtype in (local_topics or {}).items() if bus is not None else ():
            if topic in self.exclude or (self.wanted and topic not in self.wanted):
                continue
            self._subscribe(topic, msgtype, None, None, bus=bus)
        if self.p['presubscribe_contract']:
            for topic in TOPICS:
                if topic in self.exclude or (self.wanted and topic not in self.wanted):
                    continue
                if topic in self.subs:
                    continue  # in-process
                if TOPICS[topic].qos.reliability == 'best_effort' and topic not in INPUT_TOPICS:
                    continue  # /clock: found by discovery, with its publisher's QoS
                self._subscribe(
                    topic, TOPICS[topic].msgtype, None, subscriber_qos(lossless=self.p['lossless'])
                )
        self._discover()
        self.create_timer(self.p['discovery_period_s'], self._discover)
        self.create_timer(0.1, self._poll)

    @background
    def _discover(self) -> None:
        if self._closed:
            return
        own = {self.get_name()}
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.exclude:
                continue
            if self.wanted and topic not in self.wanted:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos or all(i.node_name in own for i in infos):
                continue  # nobody publishes it (yet)
            msgtype = types[0]
            if not cdr.known_msgtype(msgtype):
                self.get_logger().warn(f'{topic}: unknown type {msgtype}; not recorded')
                self.subs[topic] = None
                continue
            qos, offered = adapted_qos(self, topic, lossless=self.p['lossless'])
            self._subscribe(topic, msgtype, [qos_spec_of_profile(q) for q in offered] or None, qos)

    def _subscribe(self, topic: str, msgtype: str, offered, qos, bus=None) -> None:
        """Add ``topic`` to the bag (with the ``offered`` QoS specs, else the contract's) and
        subscribe to it raw (over DDS, or on ``bus``)."""
        spec = topic_spec(topic)
        frame = spec.frame_id if spec is not None and spec.msgtype == msgtype else ''
        with self._lock:
            try:
                self.writer.add_topic(topic, msgtype, qos=offered, frame_id=frame)
            except BagWriteError as exc:  # the disk is full: subscribed all the same (counted)
                self._stop_recording(exc)
        self._stamped[topic] = stamped_first(msgtype)
        self.counts[topic] = 0
        self.unstamped[topic] = 0
        if bus is not None:
            self.subs[topic] = IN_PROCESS
            bus.subscribe_raw(
                topic, lambda raw, topic=topic: self._queue(topic, raw), take_deferred=self._take_deferred
            )
            return
        self.subs[topic] = self.create_subscription(
            msg_class(msgtype), topic, self._callback(topic), qos, raw=True
        )

    def _callback(self, topic: str):
        def cb(raw):
            self._write(topic, drain(self.subs[topic], raw))

        return cb

    def _write(self, topic: str, msgs: list) -> None:
        now = time.time_ns()
        with self._lock:
            if self._closed:
                return
            self._write_locked(topic, msgs, now)

    def _write_locked(self, topic: str, msgs, now: int) -> None:
        if self.failed:
            self.dropped += len(msgs)
            return
        try:
            self._write_checked(topic, msgs, now)
        except BagWriteError as exc:
            self._stop_recording(exc)
            self.dropped += len(msgs)

    def _stop_recording(self, exc: Exception) -> None:
        """The recording failed (full disk...): say so at once; the graph goes on."""
        if self.failed:
            return
        self.failed = str(exc).splitlines()[0]
        print(
            f'recorder: ERROR: {self.failed}; the graph goes on without recording',
            file=sys.stderr,
            flush=True,
        )
        self._publish_failure()

    def _publish_failure(self) -> None:
        self._last_diag = time.monotonic()
        try:
            self.diag.publish(
                [
                    (
                        f'{self.get_name()}: recorder',
                        'error',
                        f'recording STOPPED: {self.failed}',
                        self.p['out'],
                        {'kept': self.writer.kept_messages, 'dropped': self.dropped},
                    )
                ]
            )
        except Exception:  # noqa: BLE001 - shutting down
            pass

    def _write_checked(self, topic: str, msgs, now: int) -> None:
        if topic not in self._own_clock_topics and self._replay_clock is not None:
            t = self._replay_clock()
            if t is not None:  # not of the replayed graph: logged on the replay's clock
                self.writer.write_raw_many(topic, [int(t)] * len(msgs), msgs)
                self.counts[topic] += len(msgs)
                self.restamped += len(msgs)
                return
        stamped = self._stamped[topic]
        if stamped and len(msgs) > 1:
            stamps = list(map(raw_stamp_ns, msgs))
            if all(stamps):
                try:  # one writer call for them all
                    self.writer.write_raw_many(topic, stamps, msgs)
                    self.counts[topic] += len(msgs)
                    return
                except BagWriteError:
                    raise
                except Exception:  # noqa: BLE001 - one by one below: the bad one is counted
                    pass
        for m in msgs:
            t = raw_stamp_ns(m) if stamped else None
            if not t:
                t = now
                self.unstamped[topic] += 1
            try:
                self.writer.write_raw(topic, t, m)
            except BagWriteError:
                raise
            except Exception as exc:  # noqa: BLE001 - count, never lose the rest
                self.errors += 1
                self.last_error = str(exc)
                continue
            self.counts[topic] += 1

    LOCAL_QUEUE_MAX = 20000  # in-process payloads waiting for _poll before the producer writes

    def _queue(self, topic: str, raw: bytes) -> None:
        """An in-process payload (any thread): queued for ``_poll`` (deque appends are atomic)."""
        q = self._local_queue
        q.append((topic, raw))
        if len(q) > self.LOCAL_QUEUE_MAX:
            self._write_queued()

    def _queue_deferred(self, deferred: Deferred) -> None:
        """An in-process publication to encode here (any thread): queued for ``_poll``."""
        q = self._local_queue
        q.append(deferred)
        if len(q) > self.LOCAL_QUEUE_MAX:
            self._write_queued()

    def _write_queued(self) -> None:
        q = self._local_queue
        subs = self.subs
        with self._lock:
            if self._closed:
                return
            by_topic: dict[str, list] = {}  # each topic's messages, in their order
            for _ in range(len(q)):
                item = q.popleft()
                if type(item) is tuple:
                    topic, raw = item
                    got = by_topic.get(topic)
                    if got is None:
                        by_topic[topic] = [raw]
                    else:
                        got.append(raw)
                    continue
                # a publication encoded here, not by its publisher: every topic of it that is
                # recorded, made in one call (it may carry the display's topics too)
                mine = [t for t in item.topics if subs.get(t) is IN_PROCESS]
                try:
                    made = item.payloads_of(mine)
                except Exception as exc:  # noqa: BLE001 - count, never lose the rest
                    self.errors += 1
                    self.last_error = f'{",".join(mine)}: {type(exc).__name__}: {exc}'[:160]
                    continue
                for topic in mine:
                    msgs = made[topic]
                    self.encoded_here += len(msgs)
                    got = by_topic.get(topic)
                    if got is None:
                        by_topic[topic] = list(msgs)
                    else:
                        got.extend(msgs)
            now = time.time_ns()
            for topic, msgs in by_topic.items():
                self._write_locked(topic, msgs, now)

    @background
    def _poll(self) -> None:
        self._write_queued()
        with self._lock:
            if not self._closed and not self.failed:
                try:
                    self.writer.poll()
                except BagWriteError as exc:
                    self._stop_recording(exc)
        if self.failed and time.monotonic() - self._last_diag >= 5.0:
            self._publish_failure()

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        """Take what is still queued (call with the executor stopped), write everything pending
        and the bag's summary (idempotent)."""
        self._write_queued()
        if not self._closed:
            for topic, sub in list(self.subs.items()):
                if sub is not None and sub is not IN_PROCESS:
                    try:
                        self._write(topic, drain(sub))
                    except Exception:  # noqa: BLE001 - subscription already gone
                        pass
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self.writer.close()
            except BagWriteError as exc:
                self._stop_recording(exc)

    stop = close
