"""``windcomp play BAG [--rate R] [--loop]``: republish a recording with its recorded timing.

The payloads of the bag are published raw (no decoding, no re-serialisation) at their log times
(the header stamps), scaled by ``rate``; ``rate`` 0 plays as fast as the graph takes it. With
``clock`` the player publishes ``/clock`` (rosgraph_msgs/Clock) with the recorded time, so nodes
started with ``use_sim_time`` follow the recording.

Flow control for fast replays: publishers are RELIABLE KEEP_ALL and the graph's readers KEEP_ALL,
so no message is overwritten: a reader that falls behind (a recorder in another process, a slow
disk) holds the player back, as DDS blocks its ``publish`` (a publication that times out is tried
again, counted as ``publish_retries``; ``qos_depth`` then plays no part). With ``pace_topic``
(e.g. ``/wind``) the player also stays at most
``pace_window_s`` of recorded time ahead of the newest stamp seen on that topic (it moves on after
``pace_timeout_s`` without progress, so a gap in the recording cannot stall it).

With a ``bus`` (``windcomp run --replay``: ``local_bus.LocalBus``) each payload first goes to the
in-process raw subscribers of its topic (the wind node, the recorder), synchronously in the
player's thread, so the graph in this process cannot fall behind and needs no pacing; DDS then
carries it only when a reader is matched there (another process).

Reading and pacing (rate, loop, start delay) are ``replay.Replay``'s, shared with the drivers'
fallback; this node adds the publishers, /clock, the pacing on ``pace_topic`` and diagnostics.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

from rclpy.node import Node

from msgs_adapters import cdr
from msgs_adapters.ros import clock_payload, drain, msg_class, publisher_qos, raw_stamp_ns, subscriber_qos
from msgs_adapters.topics import CLOCK_QOS, CLOCK_TOPIC, DIAGNOSTICS_TOPIC, OUTPUT_TOPICS, TOPICS, rclpy_qos
from wind_node.live.diagnostics import Diagnostics
from wind_node.live.graph import background
from wind_node.live.params import declare_parameters, node_kwargs
from wind_node.live.publishers import MatchedReaders
from wind_node.live.replay import NS, BagItem, bag_replay, bag_topic_types

if TYPE_CHECKING:
    from rclpy.context import Context

    from wind_node.live.local_bus import LocalBus


def check_pace(bag: object, topics: Mapping[str, object], topic: str, window_s: float) -> None:
    """ValueError (one line) for a pace topic that neither the bag (``topics``: its topics) nor
    the wind node carries (never heard: the replay held back a timeout each window) or a window
    that is not a finite number of seconds > 0 (<= 0 never releases, NaN fails int())."""
    if not topic:
        return
    outputs = [t for t in OUTPUT_TOPICS if t != DIAGNOSTICS_TOPIC]  # stamped on the recorded time
    if not (math.isfinite(window_s) and window_s > 0):
        raise ValueError(f'pace window must be a finite number of seconds > 0, not {window_s}')
    if topic not in topics and topic not in outputs:
        raise ValueError(
            f'{bag}: pace topic {topic} is neither in the bag ({", ".join(sorted(topics)) or "no topic"}) '
            f'nor a wind node output ({", ".join(outputs)})'
        )


def rclpy_ok(context: object) -> bool:
    """True while the rclpy context is up (a failed publish is then worth another try)."""
    try:
        return bool(context.ok())
    except Exception:  # noqa: BLE001
        return False


PLAYER_DEFAULTS = {
    'bag': '',
    'rate': 1.0,
    'loop': False,
    'topics': [''],  # [''] = every topic of the bag
    'exclude': [CLOCK_TOPIC],
    'clock': True,
    'clock_period_s': 0.01,  # recorded time between /clock messages
    'wait_for_subscribers_s': 2.0,
    'min_subscribers': 1,  # per topic, before playing starts (e.g. 2: the wind node and a recorder)
    'start_delay_s': 0.0,
    'pace_topic': '',
    'pace_window_s': 1.0,
    'pace_timeout_s': 0.5,
    'qos_depth': 5000,
    'diagnostics_period_s': 1.0,
    'exact_bytes': False,  # True: the stored payload bytes (slower); False: re-encoded values
}


class PlayerNode(Node):
    """Publishes the messages of a bag at their recorded times (see the module docstring)."""

    TIMERS_ANY_THREAD = True  # its diagnostics only read counters

    def __init__(
        self,
        node_name: str = 'player',
        params: Mapping[str, Any] | None = None,
        *,
        context: Context | None = None,
        bus: LocalBus | None = None,
        start: bool = True,
    ) -> None:
        super().__init__(node_name, context=context, **node_kwargs())
        self.bus = bus
        self.p = declare_parameters(self, PLAYER_DEFAULTS, params)
        p = self.p
        if not p['bag']:
            raise ValueError(f'{node_name}: parameter bag is empty')
        if not p['rate'] >= 0:  # NaN too
            raise ValueError(f'{node_name}: rate must be >= 0 (0 = as fast as possible)')
        types = bag_topic_types(p['bag'])
        check_pace(p['bag'], types, p['pace_topic'], p['pace_window_s'])
        wanted = [t for t in p['topics'] if t]
        missing = [t for t in wanted if t not in types]
        if missing:
            raise ValueError(f'{p["bag"]}: no topic {", ".join(missing)} in the bag')
        self.topics = [t for t in (wanted or sorted(types)) if t not in p['exclude']]
        self.types = {t: types[t] for t in self.topics}
        self.pubs = {}
        for t in self.topics:
            if not cdr.known_msgtype(self.types[t]):
                self.get_logger().warn(f'{t}: unknown type {self.types[t]!r}; not played')
                continue
            try:
                cls = msg_class(self.types[t])
            except ValueError:
                self.get_logger().warn(f'{t}: no rclpy class for {self.types[t]}; not played')
                continue
            self.pubs[t] = self.create_publisher(cls, t, publisher_qos(p['qos_depth'], keep_all=True))
        self.clock_pub = (
            self.create_publisher(msg_class('rosgraph_msgs/msg/Clock'), CLOCK_TOPIC, rclpy_qos(CLOCK_QOS))
            if p['clock']
            else None
        )
        self.pace_t = -1
        self.pace_wall = time.monotonic()
        self.pace_heard = False  # a message seen on pace_topic (else: warned once, see _pace)
        self._pace_warned = False
        if p['pace_topic']:
            pace_type = types.get(p['pace_topic']) or TOPICS[p['pace_topic']].msgtype
            self._pace_sub = self.create_subscription(
                msg_class(pace_type), p['pace_topic'], self._on_pace, subscriber_qos(True), raw=True
            )
        if bus is not None:
            for t in self.pubs:
                bus.advertise_raw(t)
            if self.clock_pub is not None:
                bus.advertise_raw(CLOCK_TOPIC)
        self._matched = MatchedReaders()  # with a bus: DDS readers of each topic, cached
        self.counts = {t: 0 for t in self.pubs}
        self.published = 0
        self.publish_retries = 0
        self.loops = 0
        self.done = threading.Event()
        self.error = ''
        self.first_ns = self.last_ns = None
        self.diag = Diagnostics(self)
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='player', daemon=True)
        if start:
            self._thread.start()

    def start(self) -> None:
        """Start playing (a player made with ``start=False``; once)."""
        if not self._thread.is_alive() and not self.done.is_set():
            self._thread.start()

    def _on_pace(self, raw) -> None:
        for m in drain(self._pace_sub, raw):
            t = raw_stamp_ns(m)
            if t is not None:
                self.pace_heard = True
            if t is not None and t > self.pace_t:
                self.pace_t = t
                self.pace_wall = time.monotonic()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(5.0)

    def _wait_subscribers(self) -> None:
        deadline = time.monotonic() + self.p['wait_for_subscribers_s']
        while time.monotonic() < deadline and not self._stop.is_set():
            need = self.p['min_subscribers']
            bus = self.bus
            if all(
                pub.get_subscription_count() + (bus.raw_subscribers(t) if bus else 0) >= need
                for t, pub in self.pubs.items()
            ):
                break
            time.sleep(0.02)

    def _run(self) -> None:
        p = self.p
        try:
            self._wait_subscribers()
            replay = bag_replay(
                p['bag'],
                list(self.pubs),
                p['rate'],
                exact=p['exact_bytes'],
                loop=p['loop'],
                start_delay_s=p['start_delay_s'],
                sleep=self._stop.wait,
                stopped=self._stop.is_set,
            )
            for one in replay.passes():
                self._play_pass(one)
                self.loops += 1
        except Exception as exc:  # noqa: BLE001 - reported on /diagnostics and by `windcomp play`
            self.error = f'{type(exc).__name__}: {exc}'.splitlines()[0]
            self.get_logger().error(f'playback failed: {self.error}')
        finally:
            self.done.set()

    def _play_pass(self, items: Iterator[BagItem]) -> None:
        """Publish one pass's messages as ``Replay`` releases them (paced on their log times)."""
        p = self.p
        rate = p['rate']
        period = int(p['clock_period_s'] * NS)
        window = int(p['pace_window_s'] * NS)
        next_clock = None
        pubs = self.pubs
        for topic, _type, log_ns, data in items:
            if next_clock is None:
                next_clock = log_ns
                if self.first_ns is None:
                    self.first_ns = log_ns
            if self.clock_pub is not None and log_ns >= next_clock:
                self._publish(CLOCK_TOPIC, self.clock_pub, clock_payload(log_ns))
                next_clock = log_ns + period - period // 10  # stamps jitter by a few us
            if p['pace_topic'] and rate == 0:
                self._pace(log_ns, window)
            if not self._publish(topic, pubs[topic], data):
                return
            self.counts[topic] += 1
            self.published += 1
            self.last_ns = log_ns

    def _publish(self, topic: str, pub, data) -> bool:
        """Publish (in-process raw subscribers first, see the module docstring), trying again
        while DDS holds the player back (KEEP_ALL history full beyond its blocking time); False
        when stopped meanwhile. Safe because the player publishes from its own thread: a blocked
        publication holds back only the player, never the executor that runs the readers it
        waits for."""
        bus = self.bus
        if bus is not None:
            bus.deliver_raw(topic, data)
            if not self._matched.count(topic, pub):
                return True  # nobody on DDS: a publication would reach nobody (VOLATILE)
        while True:
            try:
                pub.publish(data)
                return True
            except Exception:  # noqa: BLE001 - rclpy raises RCLError on a write timeout
                if not rclpy_ok(self.context):
                    raise
                self.publish_retries += 1
                if self._stop.wait(0.005):
                    return False

    def _pace(self, log_ns: int, window: int) -> None:
        """Hold back while the graph's output is more than ``window`` ns behind ``log_ns``."""
        timeout = self.p['pace_timeout_s']
        while not self._stop.is_set():
            if self.pace_t >= 0 and log_ns - self.pace_t <= window:
                return
            if self.pace_t < 0 and self.published < 1000:
                return  # nothing to pace against yet
            if time.monotonic() - self.pace_wall > timeout:
                self.pace_wall = time.monotonic()
                # a whole window free (log_ns - window freed one stamp a timeout: a crawl)
                self.pace_t = max(self.pace_t, log_ns)
                if not self.pace_heard and not self._pace_warned:
                    self._pace_warned = True
                    self.get_logger().warn(
                        f'pace topic {self.p["pace_topic"]}: nothing received in {timeout} s; '
                        f'playing {self.p["pace_window_s"]} s of recording every {timeout} s'
                    )
                return
            time.sleep(0.0005)

    @background
    def _publish_diagnostics(self) -> None:
        level = 'error' if self.error else ('ok' if not self.done.is_set() else 'warn')
        msg = self.error or ('playing' if not self.done.is_set() else 'playback finished')
        values = {
            'bag': self.p['bag'],
            'rate': self.p['rate'],
            'published': self.published,
            'publish_retries': self.publish_retries,
            'loops': self.loops,
        }
        values.update({f'published {t}': n for t, n in self.counts.items()})
        try:
            self.diag.publish([(f'{self.get_name()}: player', level, msg, self.p['bag'], values)])
        except Exception:  # noqa: BLE001
            pass
