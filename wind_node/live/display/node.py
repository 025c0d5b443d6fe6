"""The display node: subscribes (raw CDR) to the graph's topics and feeds three sinks —
the cabin web page, the IWG1 UDP feed and the Foxglove WebSocket server.

Use from the graph:  ``h = start_display(ctx, {'web_port': 8080}); ...; h.stop()``.
Standalone:          ``windcomp display [--config CFG] [--web-port N] ...``.

The ROS callbacks only decode (rosbags) and update `DisplayState` under a short lock (in
``windcomp run``, the graph's own topics come from its in-process publishers instead, queued and
taken every 0.1 s: ``DisplayNode._take_local``);
browsers, sockets and viewers are served from their own threads, so none of them can
slow the graph.  Subscriptions are BEST_EFFORT (compatible with reliable and best-effort
publishers): the display may skip a sample under load, the recorder never does.
"""

from __future__ import annotations

import importlib
import logging
import threading
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from msgs_adapters.ros import drain, quiet_subscription_events, raw_stamp_ns
from wind_node.live.display.foxglove_bridge import FoxgloveBridge
from wind_node.live.display.iwg1 import IWG1Sender
from wind_node.live.display.iwg1_mean import QUANTITIES as MEAN_TOPICS
from wind_node.live.display.options import (  # noqa: F401
    add_display_options,
    display_params_from_args,
    params_from_config,
)
from wind_node.live.display.params import CONTRACT_TOPICS, DISPLAY_TOPICS, DisplayParams, _coerce
from wind_node.live.display.state import DisplayState
from wind_node.live.display.web import WebDisplay
from wind_node.live.graph import Ticker, background
from wind_node.live.local_bus import Deferred

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import Executor

    from wind_node.live.local_bus import LocalBus

_log = logging.getLogger(__name__)


def _msg_class(msgtype: str) -> type:
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


class DisplayNode(Node):
    """rclpy node of the display; the sinks start with it and stop in `close()`.

    `params`: a mapping of `DisplayParams` names; ROS parameter overrides of the context
    (e.g. ``--params-file``) take precedence over it.
    """

    TIMERS_ANY_THREAD = True  # _take_local beside the DDS callbacks: the state is locked
    LOCAL_PERIOD_S = 0.1  # the in-process topics' queue is taken this often (the page's rate)
    LOCAL_QUEUE_MAX = 20000  # beyond: the oldest are skipped (a display may skip under load)

    def __init__(
        self,
        node_name: str = 'display',
        params: Mapping[str, Any] | None = None,
        *,
        context: Context | None = None,
        bus: LocalBus | None = None,
        local_topics: Iterable[str] = (),
        **node_kwargs: Any,
    ) -> None:
        super().__init__(node_name, context=context, **node_kwargs)
        # bus: the topics of ``local_topics`` come from the in-process publishers of
        # ``windcomp run`` (raw payloads, or the ``local_bus.Deferred`` that makes them),
        # queued by the publisher's thread and taken here every LOCAL_PERIOD_S: no DDS
        # publication and executor wake-up a message
        self._bus = bus
        self._local = set(local_topics) if bus is not None else set()
        self._queue: deque = deque(maxlen=self.LOCAL_QUEUE_MAX)
        self._take_deferred = self._queue.append  # one callable for all topics (the bus's key)
        self._on_bus: set = set()  # the topics subscribed on the bus
        self.web: WebDisplay | None = None
        self.iwg1: IWG1Sender | None = None
        self.foxglove: FoxgloveBridge | None = None
        where = 'display'  # the server being started, for its error
        try:
            self.params = p = self._declare(DisplayParams.from_mapping(params))
            self.state = DisplayState(p)
            if p.foxglove_enable:
                where = f'Foxglove server {p.foxglove_host}:{p.foxglove_port}'
                self.foxglove = FoxgloveBridge(p.foxglove_topic_types(), p.foxglove_host, p.foxglove_port)
            self._subscribe()
            # The servers start last: once a browser can connect, the node is complete.
            if p.web_enable:
                where = f'web display {p.web_host}:{p.web_port}'
                self.web = WebDisplay(self.state, p).start()
            if p.iwg1_enable:
                where = f'IWG1 destination {p.iwg1_host}:{p.iwg1_port}'
                self.iwg1 = IWG1Sender(
                    self.state.iwg1_sample, p.iwg1_host, p.iwg1_port, p.iwg1_rate_hz
                ).start()
        except OSError as exc:
            self._abort()
            raise ValueError(f'{where}: cannot open a server socket: {exc}') from None
        except BaseException:
            self._abort()
            raise
        self.get_logger().info(self.describe())

    def _abort(self) -> None:
        # A node that failed to start leaves nothing behind in the caller's context.
        self.close_sinks()
        Node.destroy_node(self)

    def _subscribe(self) -> None:
        p = self.params
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=p.qos_depth,
            reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE,
        )
        # Every contract topic (health rows) plus any extra Foxglove topic.
        fox_types = p.foxglove_topic_types()
        self._subs = []
        for topic in self.state.topics:
            msgtype = fox_types.get(topic) or CONTRACT_TOPICS[topic]
            try:
                cls = _msg_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                raise ValueError(f'display: no ROS 2 message type {msgtype!r} for {topic}') from None
            if topic in self._local:
                self._bus.subscribe_raw(
                    topic,
                    lambda raw, t=topic: self._queue.append((t, raw)),
                    take_deferred=self._take_deferred,
                )
                self._on_bus.add(topic)
                continue
            holder: list = []
            sub = self.create_subscription(
                cls,
                topic,
                self._make_callback(topic, holder),
                qos,
                raw=True,
                event_callbacks=quiet_subscription_events(),
            )
            holder.append(sub)
            self._subs.append(sub)
        if self._local:
            self.create_timer(self.LOCAL_PERIOD_S, self._take_local)

    def _declare(self, p: DisplayParams) -> DisplayParams:
        values = {}
        for key, default in p.as_dict().items():
            desc = ParameterDescriptor(dynamic_typing=True)
            if isinstance(default, list):
                desc = ParameterDescriptor(type=ParameterType.PARAMETER_STRING_ARRAY)
            val = self.declare_parameter(key, default, desc).value
            values[key] = _coerce(key, default, val)
        return DisplayParams.from_mapping(values)

    @background
    def _take_local(self) -> None:
        """Everything the in-process publishers queued since the last call: every message
        counted (rates, ages; one count a topic a batch), the newest of each shown topic
        decoded (the page shows the latest values and traces at ``history_rate_hz``, 5 Hz, from
        10 batches a second), and every message of a topic that a Foxglove viewer subscribes to
        logged; a queued publication nobody needs as bytes is never made."""
        q = self._queue
        items = [q.popleft() for _ in range(len(q))]
        if not items:
            return
        on_bus = self._on_bus
        if self.iwg1 is not None:
            self._take_means(items, on_bus)
        counted: dict = {}  # topic -> messages
        newest: dict = {}  # shown topic -> (queue index, payload or Deferred)
        groups: dict = {}  # publications of one plan (the same topics list): taken together
        for i, item in enumerate(items):
            if type(item) is tuple:
                topic = item[0]
                counted[topic] = counted.get(topic, 0) + 1
                newest[topic] = (i, item[1])
                continue
            g = groups.get(id(item.topics))
            if g is None:
                g = groups[id(item.topics)] = ([t for t in item.topics if t in on_bus], [])
            g[1].append((i, item))
        for topics, pubs in groups.values():
            for t in topics:
                counted[t] = counted.get(t, 0) + sum([d.count(t) for _i, d in pubs])
                if t in DISPLAY_TOPICS:
                    for i, d in reversed(pubs):  # the last one that has the topic
                        if d.count(t):
                            if i > newest.get(t, (-1,))[0]:
                                newest[t] = (i, d)
                            break
        state = self.state
        for topic, (_i, item) in newest.items():
            if topic not in DISPLAY_TOPICS:
                continue
            if isinstance(item, Deferred):
                try:
                    raws = item.payloads(topic)
                except Exception:  # noqa: BLE001 - a publication that cannot be made is skipped
                    _log.exception('display: %s', topic)
                    continue
                if not raws:
                    continue
                raw = raws[-1]
            else:
                raw = item
            state.ingest_raw(topic, raw, means=False)  # counts it (the means took every one)
            counted[topic] -= 1
        bridge = self.foxglove
        if bridge is not None:
            self._log_to_foxglove(bridge, items, [t for t in on_bus if bridge.wants(t)])
        for topic, n in counted.items():
            state.note(topic, n)

    def _take_means(self, items: list[tuple[str, bytes] | Deferred], on_bus: set[str]) -> None:
        """Every message of the IWG1 topics in ``items`` into the 1-s means, a batch a topic."""
        per: dict = {}
        for item in items:
            if type(item) is tuple:
                if item[0] in MEAN_TOPICS:
                    per.setdefault(item[0], []).append(item[1])
                continue
            for t in item.topics:
                if t in MEAN_TOPICS and t in on_bus and item.count(t):
                    try:
                        per.setdefault(t, []).extend(item.payloads(t))
                    except Exception:  # noqa: BLE001 - a publication that cannot be made
                        _log.exception('display: %s', t)
        self.state.ingest_means_of(per)

    @staticmethod
    def _log_to_foxglove(
        bridge: FoxgloveBridge, items: list[tuple[str, bytes] | Deferred], topics: list[str]
    ) -> None:
        """Every message of ``topics`` (subscribed by a Foxglove viewer) in ``items``, in order."""
        if not topics:
            return
        wanted = set(topics)
        for item in items:
            if type(item) is tuple:
                if item[0] in wanted:
                    bridge.log(item[0], item[1], raw_stamp_ns(item[1]))
                continue
            for t in item.topics:
                if t in wanted:
                    try:
                        raws = item.payloads(t)
                    except Exception:  # noqa: BLE001
                        _log.exception('display: %s', t)
                        continue
                    for r in raws:
                        bridge.log(t, r, raw_stamp_ns(r))

    def _make_callback(self, topic: str, holder: list) -> Callable[[bytes], None]:
        state = self.state
        take = (
            (lambda _topic, _raw: state.ingest_raw(_topic, _raw, means=False))
            if topic in DISPLAY_TOPICS
            else (lambda _topic, _raw: state.note(_topic))
        )
        fox = self.foxglove if (self.foxglove and topic in self.foxglove.channels) else None
        means = self.params.iwg1_enable and topic in MEAN_TOPICS

        def callback(raw: bytes) -> None:
            # Take every waiting message in one wake-up (the executor's per-wake-up cost
            # dominates at 100-200 Hz).
            raws = drain(holder[0], raw)
            for r in raws:
                take(topic, r)
                if fox is not None:
                    fox.log(topic, r, raw_stamp_ns(r))
            if means:
                state.ingest_means(topic, raws)  # all of them, decoded at once

        return callback

    def describe(self) -> str:
        parts = []
        if self.web:
            parts.append(f'web {self.web.url}')
        if self.iwg1:
            parts.append(f'IWG1 udp://{self.iwg1.host}:{self.iwg1.port} ' f'at {self.iwg1.rate_hz:g} Hz')
        if self.foxglove:
            parts.append(f'foxglove ws://{self.params.foxglove_host}:{self.foxglove.port}')
        return 'display: ' + (', '.join(parts) if parts else 'all sinks disabled')

    def close_sinks(self) -> None:
        for sink in (self.iwg1, self.web, self.foxglove):
            if sink is not None:
                try:
                    sink.stop()
                except Exception:  # noqa: BLE001 — stop the others regardless
                    _log.exception('display: stopping %r failed', sink)
        self.iwg1 = self.web = self.foxglove = None

    def destroy_node(self) -> None:
        self.close_sinks()
        return super().destroy_node()


class DisplayHandle:
    """What `start_display` returns: the node, the bound ports, and `stop()`."""

    def __init__(
        self,
        node: DisplayNode,
        executor: Executor | None = None,
        thread: threading.Thread | None = None,
        stop_event: threading.Event | None = None,
        ticker: Ticker | None = None,
        own_ticker: bool = False,
    ) -> None:
        self.node = node
        self.state = node.state
        self._executor = executor
        self._thread = thread
        self._stop_event = stop_event
        self._ticker = ticker
        self._own_ticker = own_ticker
        self._stopped = False

    @property
    def web_url(self) -> str | None:
        return self.node.web.url if self.node.web else None

    @property
    def web_port(self) -> int | None:
        return self.node.web.port if self.node.web else None

    @property
    def foxglove_port(self) -> int | None:
        return self.node.foxglove.port if self.node.foxglove else None

    @property
    def iwg1_sender(self) -> IWG1Sender | None:
        return self.node.iwg1

    def stop(self) -> None:
        """Stop the sinks and (if it owns one) the spin thread; then destroy the node.

        Call before `rclpy.shutdown(context=...)`.
        """
        if self._stopped:
            return
        self._stopped = True
        if self._ticker is not None:
            if self._own_ticker:
                self._ticker.stop()
            else:
                self._ticker.remove(self.node)
        if self._stop_event is not None:
            self._stop_event.set()
        if self._thread is not None:
            self._executor.wake()  # out of its wait now
            self._thread.join(timeout=10.0)
        self.node.close_sinks()
        if self._executor is not None:
            self._executor.remove_node(self.node)
            if self._thread is not None:
                self._executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()


def start_display(
    context: Context,
    params: Mapping[str, Any] | None = None,
    *,
    node_name: str = 'display',
    executor: Executor | None = None,
    bus: LocalBus | None = None,
    local_topics: Iterable[str] = (),
    ticker: Ticker | None = None,
) -> DisplayHandle:
    """Create the display node on `context` and serve it.

    With `executor=None` the node gets its own SingleThreadedExecutor in a daemon thread
    (so a busy display never delays the wind node's callbacks); otherwise it is added to
    the given executor, which the caller spins.  Raises ValueError on bad parameters or a
    port that cannot be bound.  `bus`, `local_topics`: those topics from the in-process
    publishers of a `LocalBus` (``windcomp run``), the others over DDS. The node's timer (the
    bus topics' queue) runs in a `wind_node.live.graph.Ticker`: `ticker`, else, with its own
    executor, one of its own ('<node_name>-ticks'; not the graph's, so that a recorder held up by
    its disk never holds up the display), so that the executor wakes only for DDS messages
    (every wake-up of rclpy's executor costs ~1 ms of CPU on a busy graph's cold caches).
    """
    node = DisplayNode(node_name, params, context=context, bus=bus, local_topics=local_topics)
    own_ticker = ticker is None and executor is None and len(list(node.timers)) > 0
    if own_ticker:
        ticker = Ticker(f'{node_name}-ticks').start()
    if ticker is not None and node.TIMERS_ANY_THREAD:
        ticker.adopt_timers(node)
    if executor is not None:
        executor.add_node(node)
        return DisplayHandle(node, executor, ticker=ticker)
    own = SingleThreadedExecutor(context=context)
    own.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set() and context.ok():
            try:
                own.spin_once(timeout_sec=1.0)  # stop() wakes it
            except Exception:  # noqa: BLE001 — shutdown races; a callback never raises
                if stop.is_set() or not context.ok():
                    break
                _log.exception('display: spin error')

    th = threading.Thread(target=spin, name=f'{node_name}-spin', daemon=True)
    th.start()
    return DisplayHandle(node, own, th, stop, ticker=ticker, own_ticker=own_ticker)
