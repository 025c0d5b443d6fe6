"""The display's view of the graph: latest values, stream health, trace history.

Fed from the ROS callback thread (`ingest`), read by the web, IWG1 and test threads
(`snapshot`, `history`, `iwg1_sample`).  All under one short lock: the callback never
waits on a browser or a socket.

Times: `t` fields are header stamps (s, float, the sample's acquisition time); ages
are measured from the local receipt clock (monotonic), so a replay of an old
recording still shows live health.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from itertools import repeat
from typing import TYPE_CHECKING, Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from msgs_adapters import cdr
from wind_node.live.display import compute, iwg1_mean
from wind_node.live.display.params import CONTRACT_TOPICS, DisplayParams

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

_TYPESTORE = None
_TS_LOCK = threading.Lock()


def typestore() -> Typestore:
    """The shared rosbags Jazzy typestore (built once)."""
    global _TYPESTORE
    with _TS_LOCK:
        if _TYPESTORE is None:
            _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
        return _TYPESTORE


def stamp_s(header: Any) -> float:
    return float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


class _TopicStats:
    """Receipt rate/age/rejected counters of one subscribed topic."""

    __slots__ = ('count', 'rejected', 'last_rx', 'times', 'nominal_hz')

    def __init__(self) -> None:
        self.count = 0
        self.rejected = 0
        self.last_rx: float | None = None
        self.times: deque[float] = deque()
        self.nominal_hz = 0.0  # last non-zero rate: scales the age thresholds

    def hit(self, now: float, window: float, n: int = 1) -> None:
        """``n`` messages received at ``now`` (s)."""
        self.count += n
        self.last_rx = now
        if n == 1:
            self.times.append(now)
        else:
            self.times.extend(repeat(now, n))
        while self.times and now - self.times[0] > window:
            self.times.popleft()
        if len(self.times) >= 2 and self.times[-1] > self.times[0]:
            # Rate between arrivals only (no trailing silence): the stream's normal rate.
            self.nominal_hz = (len(self.times) - 1) / (self.times[-1] - self.times[0])

    def rate(self, now: float, window: float) -> float:
        while self.times and now - self.times[0] > window:
            self.times.popleft()
        n = len(self.times)
        if n < 2:
            return 0.0
        span = max(now - self.times[0], self.times[-1] - self.times[0])
        return (n - 1) / span if span > 0 else 0.0


_LEVELS = {0: 'ok', 1: 'warn', 2: 'error', 3: 'error'}
_RANK = {'ok': 0, 'warn': 1, 'error': 2}
# Diagnostic keys counted as rejected input (summed): the wind node's bad_payloads, the
# drivers' checksum/length/parse errors, anything named "rejected".
_REJECT_WORDS = ('reject', 'bad', 'error', 'too_long')
_POINT_KEYS = ('u', 'v', 'w', 'tas')
_PAIR_WAIT_S = 0.5
_PEND_MAX = 256
_RATE_WINDOW_S = 5.0


# the topic each value group of the page comes from (its handler's)
_GROUP_TOPIC = {
    'wind': '/wind',
    'flow': '/air_data/flow',
    'static_pressure': '/air_data/static_pressure',
    'dynamic_pressure': '/air_data/dynamic_pressure',
    'static_temperature': '/air_data/static_temperature',
    'total_temperature': '/air/total_temperature',
    'fix': '/ins/fix',
}
# a trace sample more than this ahead of its topic's last, or 1 s behind, is off the timeline;
# this many in a row (consistent among themselves) start a new one
TRACE_JUMP_AHEAD_S = 60.0
TRACE_NEW_TIMELINE = 3


class DisplayState:
    """Thread-safe aggregate of the decoded display topics."""

    MEANS_FLUSH_S = 0.5  # the IWG1 means decode what came in at most this often
    MEANS_PENDING_MAX = 200_000  # payloads waiting for the means (~20 s of the ten topics)

    def __init__(
        self,
        params: DisplayParams | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.p = params or DisplayParams()
        self._clock = clock
        self._wall = wall
        self._lock = threading.Lock()
        self._ts = typestore()
        topics = list(CONTRACT_TOPICS) + [
            t for t in self.p.foxglove_topic_types() if t not in CONTRACT_TOPICS
        ]
        self._stats = {t: _TopicStats() for t in topics}
        self._groups: dict[str, dict[str, Any]] = {}
        self._rx: dict[str, float] = {}  # group → receipt time (monotonic)
        self._diag: dict[str, dict[str, Any]] = {}  # status name → row (+ 'rx', 'hw')
        maxlen = max(1, int(math.ceil(self.p.history_s * self.p.history_rate_hz)))
        self._points: deque[list] = deque(maxlen=maxlen)
        self._point_seq = 0
        self._last_point_t: float | None = None
        self._pend: dict[float, dict] = {}  # stamp → partial trace point
        self._last_seen: dict[str, float] = {}  # topic → last stamp (jump detection)
        self._odd: dict[str, list[float]] = {}  # topic → stamps off its timeline, in a row
        self.trace_dropped = 0  # isolated stamps off the timeline, not traced
        self._epoch = 0
        self._version = 0  # bumped on every accepted sample
        self._period = 1.0 / self.p.history_rate_hz
        # Every sample of the IWG1 topics, as 1-s means (only when IWG1 is sent).
        self._means = (
            iwg1_mean.SecondMeans(hold_s=self.p.stale_s, clock=clock) if self.p.iwg1_enable else None
        )
        self._pending_means: dict[str, list] = {}  # topic -> [(receipt time, payloads)]
        self._pending_n = 0
        self._last_means_flush = -math.inf
        self.iwg1_rejected = 0  # payloads the means could not decode
        self.iwg1_dropped = 0  # pending batches dropped (nobody took the means)
        self.iwg1_skipped = 0  # completed seconds not sent (replay faster than real time)
        self._handlers = {
            '/wind': self._on_wind,
            '/air_data/flow': self._on_flow,
            '/air_data/static_pressure': self._on_static_pressure,
            '/air_data/dynamic_pressure': self._on_dynamic_pressure,
            '/air_data/static_temperature': self._on_static_temperature,
            '/air/total_temperature': self._on_total_temperature,
            '/ins/fix': self._on_fix,
            '/diagnostics': self._on_diagnostics,
        }

    # ---------------------------------------------------------------- ingest
    @property
    def topics(self) -> list[str]:
        """Every topic whose receipt rate/age the state tracks."""
        return list(self._stats)

    def note(self, topic: str, n: int = 1) -> None:
        """Count ``n`` messages of a topic that are not decoded (rate and age only)."""
        st = self._stats.get(topic)
        if st is not None and n > 0:
            now = self._clock()
            with self._lock:
                st.hit(now, _RATE_WINDOW_S, n)

    def ingest_means(self, topic: str, raws: Sequence[bytes]) -> None:
        """Every payload of ``raws`` (a list of CDR payloads of ``topic``) into the IWG1 1-s means,
        decoded at once (msgs_adapters.cdr); garbage is counted (``iwg1_rejected``)."""
        self.ingest_means_of({topic: raws})

    def ingest_means_of(self, per_topic: Mapping[str, Sequence[bytes]]) -> None:
        """``{topic: [payload, ...]}`` into the 1-s means. Kept with their receipt time and
        decoded in batches (``_flush_means``, at most every MEANS_FLUSH_S, when the IWG1 sender
        asks): one vectorised decode a topic for ~half a second of messages, since the cost of
        ``cdr.decode`` is mostly per call."""
        if self._means is None:
            return
        now = self._clock()
        with self._lock:
            for topic, raws in per_topic.items():
                if topic in iwg1_mean.QUANTITIES and raws:
                    chunks = self._pending_means.setdefault(topic, [])
                    chunks.append((now, list(raws)))
                    self._pending_n += len(raws)
            if self._pending_n > self.MEANS_PENDING_MAX:  # no sender asking: keep it bounded
                self._pending_means.clear()
                self._pending_n = 0
                self.iwg1_dropped += 1

    def _flush_means(self) -> None:
        with self._lock:
            pending, self._pending_means = self._pending_means, {}
            self._pending_n = 0
        decoded = []
        # all topics into the means in one hold of the lock, the clock topic (/wind) last
        for topic, chunks in sorted(pending.items(), key=lambda kv: kv[0] == iwg1_mean.CLOCK_TOPIC):
            raws = [r for _t, rs in chunks for r in rs]
            rx = np.concatenate([np.full(len(rs), t) for t, rs in chunks])
            got = self._decode_means(topic, raws)
            if len(got) == 1 and got[0][1].size == rx.size:
                decoded.append(got[0] + (rx,))
            else:  # decoded one by one after a bad payload: receipt times approximate
                decoded += [d + (None,) for d in got]
        if decoded:
            with self._lock:
                for topic, stamps, q, rx in decoded:
                    self._means.add(topic, stamps, q, rx)

    def _decode_means(self, topic: str, raws: Sequence[bytes]) -> list:
        try:
            cols = cdr.decode(CONTRACT_TOPICS[topic], [bytes(r) for r in raws])
            return [(topic, cols['stamp_ns'], iwg1_mean.quantities(topic, cols))]
        except Exception:  # noqa: BLE001 - one bad payload: decode them one by one
            if len(raws) > 1:
                return [d for r in raws for d in self._decode_means(topic, [r])]
            with self._lock:
                self.iwg1_rejected += 1
            return []

    def ingest_raw(self, topic: str, raw: bytes, means: bool = True) -> bool:
        """Decode one CDR message and take it in; False (and counted) if it is garbage.
        ``means``: also into the IWG1 1-s means (the node hands those over in batches instead)."""
        if means:
            self.ingest_means(topic, [raw])
        stats = self._stats.get(topic)
        if stats is None or topic not in self._handlers:
            return False
        try:
            msg = self._ts.deserialize_cdr(bytes(raw), CONTRACT_TOPICS[topic])
        except Exception:  # noqa: BLE001 — any garbage frame is counted, never fatal
            with self._lock:
                stats.rejected += 1
            return False
        return self.ingest(topic, msg)

    def ingest(self, topic: str, msg: Any) -> bool:
        """Take in one decoded message (rosbags or rclpy object of the contract type)."""
        handler = self._handlers.get(topic)
        if handler is None:
            return False
        now = self._clock()
        try:
            with self._lock:
                handler(msg, now)
                self._stats[topic].hit(now, _RATE_WINDOW_S)
                self._version += 1
        except Exception:  # noqa: BLE001 — malformed content: count, go on
            with self._lock:
                self._stats[topic].rejected += 1
            return False
        return True

    def _set(self, group: str, now: float, **vals: object) -> None:
        self._groups[group] = vals
        self._rx[group] = now

    def _on_wind(self, msg: Any, now: float) -> None:
        t = stamp_s(msg.header)
        lin = msg.twist.twist.linear
        u, v, w = float(lin.x), float(lin.y), float(lin.z)
        cov = msg.twist.covariance
        unc = compute.wind_uncertainty(u, v, float(cov[0]), float(cov[7]), float(cov[14]), float(cov[1]))
        speed = compute.wind_speed(u, v)
        self._set(
            'wind', now, t=t, u=u, v=v, w=w, speed=speed, dir_deg=compute.wind_direction_from_deg(u, v), **unc
        )
        self._trace('wind', t, now, u=u, v=v, w=w)

    def _on_flow(self, msg: Any, now: float) -> None:
        vec = msg.vector
        t = stamp_s(msg.header)
        self._set(
            'flow',
            now,
            t=t,
            tas=float(vec.x),
            alpha_deg=math.degrees(float(vec.y)),
            beta_deg=math.degrees(float(vec.z)),
        )
        self._trace('flow', t, now, tas=float(vec.x))

    def _on_static_pressure(self, msg: Any, now: float) -> None:
        p = float(msg.fluid_pressure)
        self._set(
            'static_pressure',
            now,
            t=stamp_s(msg.header),
            p_s_hpa=p / 100.0,
            press_alt_m=compute.pressure_altitude_m(p),
        )

    def _on_dynamic_pressure(self, msg: Any, now: float) -> None:
        self._set('dynamic_pressure', now, t=stamp_s(msg.header), q_c_hpa=float(msg.fluid_pressure) / 100.0)

    def _on_static_temperature(self, msg: Any, now: float) -> None:
        self._set('static_temperature', now, t=stamp_s(msg.header), T_s_c=float(msg.temperature))

    def _on_total_temperature(self, msg: Any, now: float) -> None:
        self._set('total_temperature', now, t=stamp_s(msg.header), T_total_c=float(msg.temperature))

    def _on_fix(self, msg: Any, now: float) -> None:
        self._set(
            'fix',
            now,
            t=stamp_s(msg.header),
            lat=float(msg.latitude),
            lon=float(msg.longitude),
            alt_m=float(msg.altitude),
        )

    def _on_diagnostics(self, msg: Any, now: float) -> None:
        # Several nodes publish /diagnostics, each its own statuses: merge by name.
        for st in msg.status:
            rate = age = rejected = None
            for kv in st.values:
                key = str(kv.key).lower()
                x = _num(kv.value)
                if not math.isfinite(x):
                    continue
                toks = set(re.split(r'[^a-z0-9]+', key))
                if 'hz' in toks or 'frequency' in toks:
                    rate = x if rate is None else rate
                elif 'age' in toks:
                    age = x if age is None else age
                elif any(w in key for w in _REJECT_WORDS):
                    rejected = (rejected or 0.0) + x
            self._diag[str(st.name)] = {
                'name': str(st.name),
                'source': 'diagnostics',
                'level': _LEVELS.get(_level(st.level), 'error'),
                'message': str(st.message),
                'rate_hz': rate,
                'age_s': age,
                'rejected': rejected,
                'hw': str(st.hardware_id),
                'rx': now,
            }

    # Trace points pair /wind and /air_data/flow of one stamp.  They arrive separately, in
    # either order and in batches (the wind node publishes a batch per topic), so partial
    # points wait by stamp; a point is emitted when both halves are in, every older partial
    # point first (so the trace stays in stamp order), or unpaired after _PAIR_WAIT_S.
    def _trace(self, topic: str, t: float, now: float, **vals: float) -> None:
        if not math.isfinite(t):
            return
        last = self._last_seen.get(topic)
        if last is not None and not (last - 1.0 <= t <= last + TRACE_JUMP_AHEAD_S):
            # off the timeline: one or two samples are a bad stamp (dropped, counted: one wiped
            # 300 s of trace before); TRACE_NEW_TIMELINE in a row are a new one (a replay that
            # restarted, a clock reset or jump)
            odd = self._odd.setdefault(topic, [])
            if odd and not (odd[-1] - 1.0 <= t <= odd[-1] + TRACE_JUMP_AHEAD_S):
                odd.clear()
            odd.append(t)
            if len(odd) < TRACE_NEW_TIMELINE:
                self.trace_dropped += 1
                return
            self._odd.pop(topic, None)
            if t > last:  # a jump ahead: the trace goes on after a gap
                last = None
        else:
            self._odd.pop(topic, None)
        if last is not None and t < last - 1.0:
            # This topic jumped back (replay restarted, clock reset): start a new trace.
            self._points.clear()
            self._pend.clear()
            self._last_seen.clear()
            self._last_point_t = None
            self._epoch += 1
        self._last_seen[topic] = t
        p = self._pend.get(t)
        if p is None:
            if not self._accept(t):
                return
            p = self._pend[t] = {'t': t, 'rx': now}
        p.update(vals)
        if all(k in p for k in _POINT_KEYS):
            for older in [s for s in self._pend if s < t]:
                self._emit(self._pend.pop(older))
            self._emit(self._pend.pop(t))
        elif len(self._pend) > _PEND_MAX:
            self._emit(self._pend.pop(min(self._pend)))

    def _accept(self, t: float) -> bool:
        """Decimation to history_rate_hz, decided on the first arrival of a stamp."""
        last = self._last_point_t
        if last is not None and t - last < 0.999 * self._period:
            return False
        self._last_point_t = t
        return True

    def _emit(self, p: dict) -> None:
        self._point_seq += 1
        self._points.append([self._point_seq, p['t']] + [p.get(k, math.nan) for k in _POINT_KEYS])

    def _flush_pending(self, now: float) -> None:
        if not self._pend:
            return
        late = [s for s, p in self._pend.items() if now - p['rx'] > _PAIR_WAIT_S]
        if late:
            newest = max(late)
            for s in sorted(x for x in self._pend if x <= newest):
                self._emit(self._pend.pop(s))

    # ---------------------------------------------------------------- readers
    @property
    def version(self) -> int:
        return self._version

    @property
    def point_seq(self) -> int:
        with self._lock:
            self._flush_pending(self._clock())
            return self._point_seq

    def _red_after(self, st: _TopicStats) -> float:
        """Age (s) from which a stream shows red: ``age_error_s``, or 5 of its sample periods."""
        period = 1.0 / st.nominal_hz if st.nominal_hz > 0 else 0.0
        return max(self.p.age_error_s, 5.0 * period)

    def snapshot(self, since_seq: int | None = None) -> dict[str, Any]:
        """JSON-ready latest state; `points` holds trace points with seq > since_seq."""
        now = self._clock()
        with self._lock:
            self._flush_pending(now)
            groups = {}
            for name, vals in self._groups.items():
                g = {k: compute.finite(v) for k, v in vals.items()}
                g['age_s'] = now - self._rx[name]
                # stale when its stream shows red, at most stale_s: a 100-Hz wind shown as
                # current 5 s after it stopped, while its chip said NO DATA at 3 s, was an
                # audit's finding
                st = self._stats.get(_GROUP_TOPIC.get(name, ''))
                limit = self._red_after(st) if st is not None else self.p.stale_s
                g['stale'] = g['age_s'] > min(self.p.stale_s, limit)
                groups[name] = g
            pts = []
            if since_seq is not None:
                for pt in reversed(self._points):
                    if pt[0] <= since_seq:
                        break
                    pts.append([pt[0]] + [compute.finite(x) for x in pt[1:]])
                pts.reverse()
            return {
                'epoch': self._epoch,
                'seq': self._point_seq,
                'server_time': self._wall(),
                'groups': groups,
                'streams': self._streams(now),
                'points': pts,
            }

    def history(self) -> dict[str, Any]:
        """All trace points in the ring: [[seq, t, u, v, w, tas], ...] (None for NaN)."""
        with self._lock:
            self._flush_pending(self._clock())
            pts = [[p[0]] + [compute.finite(x) for x in p[1:]] for p in self._points]
            return {
                'epoch': self._epoch,
                'seq': self._point_seq,
                'window_s': self.p.trace_window_s,
                'history_s': self.p.history_s,
                'rate_hz': self.p.history_rate_hz,
                'points': pts,
            }

    def _streams(self, now: float) -> list[dict[str, Any]]:
        """Health rows: one per topic (receipt rate/age here, merged with the diagnostics
        statuses about that topic), then the other diagnostics statuses."""
        p = self.p
        by_topic: dict[str, list[dict]] = {}
        others = []
        for d in self._diag.values():
            topic = (
                d['hw']
                if d['hw'] in self._stats
                else next((w for w in d['name'].split() if w in self._stats), None)
            )
            if topic is not None and topic != '/diagnostics':
                by_topic.setdefault(topic, []).append(d)
            else:
                others.append(d)
        rows = []
        for topic, st in self._stats.items():
            if topic == '/diagnostics':
                continue
            diags = [d for d in by_topic.get(topic, ()) if now - d['rx'] <= p.stale_s]
            if not (st.count or st.rejected or diags or topic in p.expected_topics):
                continue
            age = None if st.last_rx is None else now - st.last_rx
            rate = st.rate(now, _RATE_WINDOW_S)
            period = 1.0 / st.nominal_hz if st.nominal_hz > 0 else 0.0
            if age is None:
                level, msg = 'error', 'no message yet'
            elif age > self._red_after(st):
                level, msg = 'error', f'silent for {age:.0f} s'
            elif age > max(p.age_warn_s, 2.5 * period):
                level, msg = 'warn', 'late'
            else:
                level, msg = 'ok', ''
            rejected = float(st.rejected) + sum(d['rejected'] or 0.0 for d in diags)
            # The worst of our own view and the graph's statuses, with its reason.
            cands = [(level, msg)] + [(d['level'], d['message']) for d in diags]
            level = max(cands, key=lambda c: _RANK[c[0]])[0]
            msg = next((m for lv, m in cands if lv == level and m), '')
            rows.append(
                {
                    'name': topic,
                    'source': 'topic',
                    'level': level,
                    'rate_hz': rate,
                    'age_s': age,
                    'rejected': rejected,
                    'message': msg,
                }
            )
        for d in others:
            r = {k: d[k] for k in ('name', 'source', 'level', 'message', 'rate_hz', 'age_s', 'rejected')}
            silent = now - d['rx']
            if silent > p.stale_s:
                r['level'] = 'error'
                r['message'] = f'no diagnostics for {silent:.0f} s'
            rows.append(r)
        return rows

    def iwg1_sample(self) -> dict[str, Any] | None:
        """The IWG1 sample (``iwg1.format_iwg1`` keys) of the newest second completed since the
        last call: the 1-s means of its samples (``iwg1_mean``), or None (nothing new; IWG1 off).
        Called by the IWG1 sender at its rate: seconds completed between two calls but older
        than the newest are counted in ``iwg1_skipped`` (a replay faster than real time)."""
        if self._means is None:
            return None
        now = self._clock()
        if now - self._last_means_flush >= self.MEANS_FLUSH_S:
            self._last_means_flush = now
            self._flush_means()
        with self._lock:
            got, skipped = self._means.take(limit=1)
            self.iwg1_skipped += skipped
            return got[-1] if got else None

    def counts(self) -> dict[str, dict[str, int]]:
        """Received/rejected counts per decoded topic (for tests and benchmarks)."""
        with self._lock:
            return {t: {'received': s.count, 'rejected': s.rejected} for t, s in self._stats.items()}


def _level(level: int | bytes | bytearray) -> int:
    # rosbags gives the `byte` level as int; rclpy as a 1-byte bytes object.
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 2
    return int(level)


def _num(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan
