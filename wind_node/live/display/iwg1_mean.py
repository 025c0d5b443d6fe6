"""The 1-s means an IWG1 packet carries, from every sample of the graph's topics (no ROS).

An IWG1 record is one second of data, as NCAR's nimbus broadcasts it ("1 per second ascii string",
brdcast.cc) from its 1-Hz (averaged) record: the packet of second S (time tag S, whole seconds)
holds the mean of the samples stamped in [S, S+1). Linear quantities are arithmetic means of the
finite samples; headings and longitude are circular means; wind speed and direction, ground speed
and track come from the mean vector (a wind veering through north averages correctly). Quantities
derived from several inputs (pressure altitude, Mach number, indicated airspeed, dew point, drift)
are computed from the 1-s means of their inputs.

A second is complete ``SETTLE_S`` (wall time) after the clock topic (/wind; any topic when /wind
is silent for ``CLOCK_SILENT_S``) first carried a stamp at or past its end; a topic with no sample
in that second holds its latest earlier second for up to 1.5 of its own sample intervals, at most
``hold_s`` seconds of sample time (a slow stream, e.g. 0.5-Hz humidity; a stream of 1 Hz or more
holds nothing), then its fields are empty.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from msgs_adapters.convert import columns_to_streams
from wind_node.live.display import compute
from wind_node.physics import airdata

NS = 1_000_000_000
# A second is complete SETTLE_S of wall time after the first clock stamp at or past its end came
# in (over DDS the wind node's topics of one batch arrive a moment apart, and the executor may
# take /wind of the next second before the flow of this one). Later samples are counted as late.
SETTLE_S = 0.3
# /wind silent this long (wall s): the seconds are completed by the other topics' stamps
CLOCK_SILENT_S = 1.5
CLOCK_TOPIC = '/wind'
# Below this ground speed (m/s) the track (and so the drift) is undefined: empty, as NCAR's TKAT
# and DRFTA are NaN on the ground (IDEAS-4 rf02, parked).
MIN_TRACK_SPEED = 0.5

# Topic -> {quantity: 'lin' | 'ang'} it contributes ('ang': degrees, circular mean).
QUANTITIES: dict[str, dict[str, str]] = {
    '/wind': {'u': 'lin', 'v': 'lin', 'w': 'lin'},
    '/air_data/flow': {'tas': 'lin', 'alpha_deg': 'lin', 'beta_deg': 'lin'},
    '/air_data/static_pressure': {'p_s': 'lin'},
    '/air_data/dynamic_pressure': {'q_c': 'lin'},
    '/air_data/static_temperature': {'T_s_c': 'lin'},
    '/air/total_temperature': {'T_total_c': 'lin'},
    '/air/relative_humidity': {'rh': 'lin'},
    '/ins/imu': {'roll_deg': 'lin', 'pitch_deg': 'lin', 'heading_deg': 'ang'},
    '/ins/velocity': {'v_e': 'lin', 'v_n': 'lin', 'v_u': 'lin'},
    '/ins/fix': {'lat': 'lin', 'lon': 'ang', 'alt_m': 'lin'},
}
TOPICS: tuple[str, ...] = tuple(QUANTITIES)


def quantities(topic: str, cols: dict) -> dict[str, np.ndarray]:
    """Per-sample quantities of one topic's decoded message columns (``msgs_adapters.cdr``):
    SI and degrees, the physics' signs (roll right wing down, pitch nose up, heading clockwise
    from true north; ENU velocities, w and v_u up)."""
    f = lambda k: np.asarray(cols[k], dtype=float)  # noqa: E731
    if topic == '/wind':
        return {
            'u': f('twist.twist.linear.x'),
            'v': f('twist.twist.linear.y'),
            'w': f('twist.twist.linear.z'),
        }
    if topic == '/air_data/flow':
        return {
            'tas': f('vector.x'),
            'alpha_deg': np.degrees(f('vector.y')),
            'beta_deg': np.degrees(f('vector.z')),
        }
    if topic == '/air_data/static_pressure':
        return {'p_s': f('fluid_pressure')}
    if topic == '/air_data/dynamic_pressure':
        return {'q_c': f('fluid_pressure')}
    if topic == '/air_data/static_temperature':
        return {'T_s_c': f('temperature')}
    if topic == '/air/total_temperature':
        return {'T_total_c': f('temperature')}
    # The inputs through the one frame conversion of the project (msgs_adapters.convert).
    s = columns_to_streams({topic: cols})
    if topic == '/air/relative_humidity':
        return {'rh': s['humidity']['rh']}
    if topic == '/ins/imu':
        a = s['attitude']
        return {
            'roll_deg': np.degrees(a['roll']),
            'pitch_deg': np.degrees(a['pitch']),
            'heading_deg': np.degrees(a['heading']),
        }
    if topic == '/ins/velocity':
        v = s['velocity']
        return {
            'v_e': np.asarray(v['v_e'], float),
            'v_n': np.asarray(v['v_n'], float),
            'v_u': -np.asarray(v['v_d'], float),
        }
    if topic == '/ins/fix':
        x = s['fix']
        return {'lat': x['lat'], 'lon': x['lon'], 'alt_m': x['alt']}
    raise KeyError(topic)


class _Bin:
    """Sums of one topic's quantities over one second."""

    __slots__ = ('sums', 'counts')

    def __init__(self) -> None:
        self.sums: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    def add(self, name: str, kind: str, x: np.ndarray) -> None:
        ok = np.isfinite(x)
        n = int(ok.sum())
        if not n:
            return
        x = x[ok]
        if kind == 'ang':
            r = np.radians(x)
            add = np.array([np.sin(r).sum(), np.cos(r).sum()])
        else:
            add = float(x.sum())
        self.sums[name] = self.sums.get(name, 0.0) + add
        self.counts[name] = self.counts.get(name, 0) + n

    def mean(self, name: str, kind: str) -> float | None:
        n = self.counts.get(name, 0)
        if not n:
            return None
        s = self.sums[name]
        if kind == 'ang':
            if math.hypot(s[0], s[1]) < 1e-9 * n:  # opposite directions cancel: undefined
                return None
            return math.degrees(math.atan2(s[0], s[1]))
        return s / n


class SecondMeans:
    """Per-topic bins of whole seconds; ``take()`` gives the IWG1 samples of the seconds completed
    since the last call (oldest first)."""

    def __init__(
        self,
        hold_s: float = 5.0,
        keep_s: float = 30.0,
        clock: Callable[[], float] = time.monotonic,
        settle_s: float = SETTLE_S,
    ) -> None:
        self.hold_s = float(hold_s)
        self.keep_s = float(keep_s)
        self._clock = clock
        self.settle_s = float(settle_s)
        # (clock second reached, wall time it was first reached): /wind's and any topic's
        self._advances = {True: deque(maxlen=64), False: deque(maxlen=64)}
        self._bins: dict[str, dict[int, _Bin]] = {t: {} for t in TOPICS}
        self._newest_ns: dict[str, int] = {}
        self._interval_s: dict[str, float] = {}  # topic -> its sample interval (s of stamps)
        self._clock_rx: float | None = None  # when the clock topic last came in (wall)
        self._sent: int | None = None  # last second handed out
        self.samples = 0  # finite-or-not samples taken in
        self.late = 0  # samples of a second already handed out
        self.resets = 0  # stamps that jumped back (replay restarted)

    def add(
        self, topic: str, stamps_ns: np.ndarray, q: dict[str, np.ndarray], rx: np.ndarray | None = None
    ) -> None:
        """Samples of ``topic``: header stamps (ns), their quantities (``quantities``) and the
        wall time each was received (``clock()``; now when None)."""
        kinds = QUANTITIES[topic]
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        if not stamps_ns.size:
            return
        secs = stamps_ns // NS
        if self._sent is not None and int(secs.min()) < self._sent - 10:
            self._reset()
        self.samples += int(stamps_ns.size)
        if self._sent is not None:
            fresh = secs > self._sent
            self.late += int((~fresh).sum())
        else:
            fresh = np.ones(secs.shape, bool)
        bins = self._bins[topic]
        for sec in np.unique(secs[fresh]):
            sel = secs == sec
            b = bins.get(int(sec))
            if b is None:
                b = bins[int(sec)] = _Bin()
            for name, kind in kinds.items():
                b.add(name, kind, np.asarray(q[name], float)[sel])
        newest = int(stamps_ns.max())
        prev = self._newest_ns.get(topic)
        steps = np.diff(np.sort(stamps_ns)) if stamps_ns.size > 1 else np.array([newest - (prev or newest)])
        steps = steps[steps > 0]
        if steps.size:  # the topic's own rate decides how long a missing second may be held
            self._interval_s[topic] = float(np.median(steps)) / NS
        if prev is None or newest > prev:
            self._newest_ns[topic] = newest
        rx = np.full(secs.shape, self._clock()) if rx is None else np.asarray(rx, float)
        if topic == CLOCK_TOPIC:
            self._clock_rx = float(rx.max())
        for alive in (True, False):
            c = self.clock_ns(alive)
            if c is None:
                continue
            adv = self._advances[alive]
            prev = adv[-1][0] if adv else c // NS - 1
            # each clock second this topic's samples reached, at the time the first came in
            for sec in range(max(prev + 1, c // NS - 63), c // NS + 1):
                hit = np.flatnonzero(secs >= sec)
                adv.append((sec, float(rx[hit[0]]) if hit.size else float(rx.max())))

    def _reset(self) -> None:
        self.resets += 1
        for b in self._bins.values():
            b.clear()
        self._newest_ns.clear()
        self._clock_rx = None
        self._sent = None
        for adv in self._advances.values():
            adv.clear()

    def clock_ns(self, clock_alive: bool = True) -> int | None:
        """Newest stamp of the clock topic (None before it came), or of any topic when the clock
        topic is not alive."""
        if clock_alive:
            return self._newest_ns.get(CLOCK_TOPIC)
        return max(self._newest_ns.values(), default=None)

    def clock_alive(self) -> bool:
        """True while the clock topic (/wind) came in within ``CLOCK_SILENT_S`` (wall time): a
        /wind that stopped held every packet back for ``hold_s`` (5 s) before."""
        return self._clock_rx is not None and self._clock() - self._clock_rx <= min(
            self.hold_s, CLOCK_SILENT_S
        )

    def take(self, clock_alive: bool | None = None, limit: int = 2) -> tuple[list[dict], int]:
        """(samples of the newest ``limit`` completed seconds not handed out yet, oldest first;
        the number of completed seconds skipped because more than ``limit`` were due).
        ``clock_alive`` None: ``self.clock_alive()``."""
        if clock_alive is None:
            clock_alive = self.clock_alive()
        ready = self._clock() - self.settle_s
        reached = [sec for sec, t in self._advances[clock_alive] if t <= ready]
        if not reached:
            return [], 0
        last_done = reached[-1] - 1
        first = last_done if self._sent is None else self._sent + 1
        due = [s for s in self._seconds() if first <= s <= last_done]
        skipped = max(0, len(due) - limit)
        out = [self.sample(s) for s in due[-limit:]] if due else []
        if self._sent is None or last_done > self._sent:
            self._sent = last_done
        self._prune()
        return out, skipped

    def _seconds(self) -> list[int]:
        return sorted(set().union(*(b.keys() for b in self._bins.values())))

    def _prune(self) -> None:
        if self._sent is None:
            return
        keep_from = self._sent - int(math.ceil(self.keep_s))
        for bins in self._bins.values():
            for s in [s for s in bins if s < keep_from]:
                del bins[s]

    def _mean(self, topic: str, sec: int) -> dict[str, float | None]:
        """The topic's means for ``sec``, else of its latest earlier second within its hold: a
        slow stream's (0.5-Hz humidity) 1.5 of its intervals, at most ``hold_s``; a stream of 1 Hz
        or more holds nothing (a 100-Hz /wind that stopped was sent as current for 5 s)."""
        bins = self._bins[topic]
        b = bins.get(sec)
        if b is None:
            hold = min(self.hold_s, 1.5 * self._interval_s.get(topic, self.hold_s))
            earlier = [s for s in bins if sec - hold <= s < sec] if hold >= 1.0 else []
            b = bins[max(earlier)] if earlier else None
        kinds = QUANTITIES[topic]
        if b is None:
            return dict.fromkeys(kinds)
        return {name: b.mean(name, kind) for name, kind in kinds.items()}

    def sample(self, sec: int) -> dict[str, Any]:
        """The IWG1 sample dict (``iwg1.format_iwg1`` keys) of second ``sec``."""
        m: dict[str, float | None] = {}
        for topic in TOPICS:
            m.update(self._mean(topic, sec))
        return derive(sec, m)


def derive(sec: int, m: dict[str, float | None]) -> dict[str, Any]:
    """IWG1 fields from the 1-s means ``m`` (None = no data) of second ``sec``."""

    def ok(*keys: str) -> bool:
        return all(m.get(k) is not None and math.isfinite(m[k]) for k in keys)

    out: dict[str, Any] = {'t': float(sec)}
    for key in (
        'lat',
        'alt_m',
        'tas',
        'alpha_deg',
        'beta_deg',
        'T_s_c',
        'T_total_c',
        'w',
        'pitch_deg',
        'roll_deg',
        'v_u',
    ):
        out[key] = m.get(key)
    out['wgs84_alt_m'] = out.pop('alt_m')
    out['vert_velocity'] = out.pop('v_u')
    if ok('lon'):
        out['lon'] = ((m['lon'] + 180.0) % 360.0) - 180.0
    if ok('lat', 'lon'):  # the Sun seen from the mean position at the middle of the second
        out['solar_zenith_deg'], out['sun_az_grd_deg'] = compute.solar_zenith_azimuth(
            sec + 0.5, m['lat'], m['lon']
        )
    if ok('heading_deg'):
        out['true_hdg_deg'] = m['heading_deg'] % 360.0
    if ok('p_s'):
        out['p_s_hpa'] = m['p_s'] / 100.0
        out['press_alt_ft'] = compute.pressure_altitude_ft(m['p_s'])
    if ok('q_c'):
        out['q_c_hpa'] = m['q_c'] / 100.0
        out['ias_kn'] = compute.indicated_airspeed_kn(m['q_c'])
    if ok('q_c', 'p_s'):
        kappa = airdata.KAPPA_DRY
        if ok('rh', 'T_s_c'):  # the moist-air kappa the wind node uses (airdata.moist_gas)
            kappa = float(airdata.moist_gas(m['rh'], m['T_s_c'] + airdata.T0_C, m['p_s'])[1])
        out['mach'] = float(airdata.mach(m['q_c'], m['p_s'], kappa))
    if ok('rh', 'T_s_c'):
        out['dew_point_c'] = compute.dew_point_c(m['rh'], m['T_s_c'])
    if ok('u', 'v'):
        out['wind_speed'] = compute.wind_speed(m['u'], m['v'])
        out['wind_dir_deg'] = compute.wind_direction_from_deg(m['u'], m['v'])
    if ok('v_e', 'v_n'):
        gs = math.hypot(m['v_e'], m['v_n'])
        out['grnd_spd'] = gs
        if gs >= MIN_TRACK_SPEED:
            out['track_deg'] = math.degrees(math.atan2(m['v_e'], m['v_n'])) % 360.0
            if 'true_hdg_deg' in out:
                # Drift angle: track minus true heading, (-180, 180], positive: track to the right.
                out['drift_deg'] = -((out['true_hdg_deg'] - out['track_deg'] + 180.0) % 360.0 - 180.0)
    return out
