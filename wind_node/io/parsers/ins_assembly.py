"""INS/GNSS records -> rows of the attitude, velocity and fix streams (no ROS).

One implementation for the live INS driver node (``wind_node.live.drivers.ins_node``) and the offline
``windcomp import serial-capture`` (``wind_node.commands.serial_capture``), so a capture gives the
same messages either way.

``format: vectornav``: ``$VNINS`` gives the stamp (GPS time of week through the sample clock),
the NED velocity and the position. The ``$VNYMR`` that follows a ``$VNINS`` within
``pair_window_s`` of receive time is the same sample: its attitude, body rates and specific force
take the ``$VNINS`` stamp (an unpaired ``$VNYMR`` is stamped on receipt and counted). With
``imu_source: vnins`` the attitude comes from the ``$VNINS`` alone (no rates: see below).

``format: nmea``: GGA -> fix (ellipsoidal height: MSL altitude + geoid separation; a GGA without
the separation carries the parser's ``geoid_separation_m``, 0 by default, i.e. its MSL altitude;
a GGA of fix quality 0, or from 0 satellites, is published as NaN, counted ``fix_invalid``, as
gpsd drops it; an empty satellite count keeps the position); VTG -> velocity (course and
speed; the vertical unknown; speed 0 gives a zero velocity whatever the course); RMC -> velocity
only while the receiver has sent no VTG (receivers without VTG), ``rmc_invalid`` for status V;
PASHR -> attitude (signs ``pashr_roll_sign``/``pashr_pitch_sign``; no rates). HDT and HDG
alone are no attitude: counted (``hdt_not_published``, ``hdg_not_published``;
``hdg_without_variation`` when an HDG gives no true heading). Sentences without a time (VTG, HDT,
HDG) take the stamp of the last timed sentence received within ``pair_window_s``, else their
receive time.

``format: novatel`` (SPAN ASCII): INSPVA -> attitude (roll, pitch, azimuth as the heading: the
aerospace angles for an IMU mounted along the vehicle frame [UNCONFIRMED for other mountings];
no rates), velocity (north, east, and down = -up) and fix (ellipsoidal height), one stamp
(GPS seconds of week through the sample clock). RAWIMU counts need the IMU's scale factors: counted
``rawimu_not_published``.

**Rates from the attitude** (``rates_from_attitude``, default on): an attitude without body rates
(``vnins``, PASHR, INSPVA) gets the rates of its own series, the rotation from the previous
attitude sample to it over the step of their device times (the sentences' GPS time of week or
UTC, not the host's stamps; ``frames.body_rates_over_step``: the mean rate of the step, half a
step late; ``RatesFromAttitude``), and ``known_rates`` 2: the messages carry them as rates
(covariance 0: not given) and the acceleration as unknown (covariance -1). The first two
samples, one after a step of more than ``RATE_STEP_MAX_S``, unlike the step before it (a clock
jump, one sample's time off), or after a device time that goes back, a time repeated (the
earlier sample kept), and a rate outside LIMITS (an attitude that jumped) keep their rates
unknown (``known_rates`` 0). Counted: ``rates_from_attitude``, ``rates_unknown``,
``rates_out_of_range``.

A record whose sample time the stamping rejects (``stamp`` returns None) is dropped, with the
``$VNYMR`` paired to it (``ymr_of_rejected_ins``); the stamping counts it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from msgs_adapters.convert import streams_to_columns
from msgs_adapters.one_sample import RATES_FROM_ATTITUDE, RATES_GIVEN, RATES_UNKNOWN
from wind_node.io.parsers.nmea import NmeaGGA, NmeaHDG, NmeaHDT, NmeaParser, NmeaPASHR, NmeaRMC, NmeaVTG
from wind_node.io.parsers.novatel import NovatelINSPVA, NovatelParser, NovatelRawImu
from wind_node.io.parsers.vectornav import VectorNavParser, VnINS, VnYMR
from wind_node.physics.frames import body_rates_over_step
from wind_node.physics.limits import value_in_range

__all__ = [
    "InsAssembler",
    "RatesFromAttitude",
    "ATTITUDE_COLUMNS",
    "VELOCITY_COLUMNS",
    "FIX_COLUMNS",
    "ins_message_columns",
]

ATTITUDE_COLUMNS = ('t_ns', 'roll', 'pitch', 'heading', 'p', 'q', 'r', 'a_x', 'a_y', 'a_z', 'known_rates')
VELOCITY_COLUMNS = ('t_ns', 'v_n', 'v_e', 'v_d', 'known_vd')
FIX_COLUMNS = ('t_ns', 'lat', 'lon', 'alt')
TWO_PI = 2 * math.pi
# a longer step's mean rate is no body rate (10 Hz: half a step, 50 ms, is 9 deg of a 0.5-Hz roll;
# 5 % for a time field's rounding)
RATE_STEP_MAX_S = 0.105
# a step taken only within this factor of the one before (an INS samples at a steady rate)
STEP_RATIO = 1.5

Stamp = Callable[[object, float, float], int | None]
FORMATS = {'vectornav': VectorNavParser, 'nmea': NmeaParser, 'novatel': NovatelParser}


class RatesFromAttitude:
    """Body rates (FRD, rad/s) of an attitude series sample by sample (module docstring). The
    step is the device's own sample times (GPS time of week, UTC of day), not the host's stamps:
    a stamp carries the read's latency, and 1 ms of jitter on a 10-ms step is a 10 % rate. A step
    is taken only when it is like the one before (within STEP_RATIO): a clock that jumps ahead,
    or one sample's time off, would make a rate of the right rotation over the wrong time; a
    time that repeats (a time field coarser than the samples) keeps the earlier sample; a rate
    outside LIMITS (p, q, r) is an attitude that jumped (a re-alignment), not a turn."""

    def __init__(self, counters: dict, max_step_s: float = RATE_STEP_MAX_S) -> None:
        self.max_step_s = float(max_step_s)
        self.counters = counters
        for key in ('rates_from_attitude', 'rates_unknown', 'rates_out_of_range'):
            counters.setdefault(key, 0)
        self._last: tuple | None = None
        self._step: float | None = None

    def reset(self) -> None:
        self._last = None
        self._step = None

    def step(self, t_device_s: float, roll: float, pitch: float, heading: float) -> tuple | None:
        """The next attitude sample (its device time, s; rad): its (p, q, r), or None (unknown:
        no previous sample on the device's clock a regular step before it)."""
        last = self._last
        if last is not None and t_device_s == last[0]:
            self.counters['rates_unknown'] += 1  # the same time again: keep the first of it
            return None
        self._last = (t_device_s, roll, pitch, heading)
        step = t_device_s - last[0] if last is not None else math.nan
        before, self._step = self._step, (step if step > 0.0 else None)
        regular = before is not None and 1.0 / STEP_RATIO <= step / before <= STEP_RATIO
        if regular and step <= self.max_step_s:
            rates = body_rates_over_step(step, *last[1:], roll, pitch, heading)
            if all(value_in_range(k, x) for k, x in zip('pqr', rates)):
                self.counters['rates_from_attitude'] += 1
                return tuple(float(x) for x in rates)
            self.counters['rates_out_of_range'] += 1
        self.counters['rates_unknown'] += 1
        return None


class InsAssembler:
    """Rows of the INS streams from parser records (see the module docstring).

    ``stamp(clock, t_sample, t_rx)`` -> header stamp (ns) or None (rejected); ``clock`` is
    :attr:`clock` for timed sentences, None for a receive-time stamp."""

    def __init__(
        self,
        fmt: str,
        stamp: Stamp,
        imu_source: str = 'vnymr',
        pair_window_s: float = 0.004,
        pashr_roll_sign: float = 1.0,
        pashr_pitch_sign: float = 1.0,
        rates_from_attitude: bool = True,
    ) -> None:
        if fmt not in FORMATS:
            raise ValueError(f'format must be one of {", ".join(FORMATS)}, not {fmt!r}')
        if imu_source not in ('vnymr', 'vnins'):
            raise ValueError('imu_source must be vnymr or vnins')
        self.fmt = fmt
        self.stamp = stamp
        self.imu_source = imu_source
        self.pair_window_s = float(pair_window_s)
        self.roll_sign = float(pashr_roll_sign)
        self.pitch_sign = float(pashr_pitch_sign)
        self.clock = FORMATS[fmt].make_sample_clock()
        self.extra = {
            'imu_unpaired': 0,
            'ins_without_ymr': 0,
            'ymr_of_rejected_ins': 0,
            'hdt_not_published': 0,
            'hdg_not_published': 0,
            'hdg_without_variation': 0,
            'fix_invalid': 0,
            'rmc_invalid': 0,
            'rmc_velocity': 0,
            'rawimu_not_published': 0,
        }
        self.rates = RatesFromAttitude(self.extra) if rates_from_attitude else None
        self.reset()

    def reset(self) -> None:
        """Forget stream state (after a reconnect or a replay)."""
        self.clock.reset()
        self._last = None  # (stamp_ns or None, t_rx, record) of the last timed sentence
        self._last_used = True
        self._vtg_seen = False
        if self.rates is not None:
            self.rates.reset()

    def rows(self, records: Sequence[tuple]) -> tuple[list, list, list]:
        """(attitude, velocity, fix) rows of ``records`` (columns ``*_COLUMNS``)."""
        att, vel, fix = [], [], []
        one = {'vectornav': self._vectornav, 'nmea': self._nmea, 'novatel': self._novatel}[self.fmt]
        for r in records:
            one(r, att, vel, fix)
        return att, vel, fix

    def _without_rates(self, t: int, t_device: float, roll: float, pitch: float, heading: float) -> tuple:
        """The attitude row of a source that gives no rates: those of its series where known."""
        got = None if self.rates is None else self.rates.step(t_device, roll, pitch, heading)
        if got is None:
            return (t, roll, pitch, heading, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, RATES_UNKNOWN)
        return (t, roll, pitch, heading, *got, 0.0, 0.0, 0.0, RATES_FROM_ATTITUDE)

    def _vectornav(self, r, att, vel, fix) -> None:
        if isinstance(r, VnINS):
            if not self._last_used:
                self.extra['ins_without_ymr'] += 1  # its attitude had no rates: not published
            t = self.stamp(self.clock, r.t_sample, r.t_rx)
            self._last, self._last_used = (t, r.t_rx, r), False
            if t is None:
                return
            vel.append((t, r.v_n, r.v_e, r.v_d, 1))
            fix.append((t, r.lat, r.lon, r.alt))
            if self.imu_source == 'vnins':
                att.append(self._without_rates(t, r.t_sample, r.roll, r.pitch, r.yaw % TWO_PI))
                self._last_used = True
        elif isinstance(r, VnYMR) and self.imu_source == 'vnymr':
            last = self._last
            if last is not None and not self._last_used and 0.0 <= r.t_rx - last[1] <= self.pair_window_s:
                t = last[0]
                self._last_used = True
                if t is None:
                    self.extra['ymr_of_rejected_ins'] += 1
                    return
            else:
                t = self.stamp(None, math.nan, r.t_rx)
                self.extra['imu_unpaired'] += 1
                if t is None:
                    return
            att.append((t, r.roll, r.pitch, r.yaw % TWO_PI, r.p, r.q, r.r, r.a_x, r.a_y, r.a_z, RATES_GIVEN))

    def _novatel(self, r, att, vel, fix) -> None:
        if isinstance(r, NovatelINSPVA):
            t = self.stamp(self.clock, r.t_sample, r.t_rx)
            if t is None:
                return
            att.append(self._without_rates(t, r.t_sample, r.roll, r.pitch, r.azimuth % TWO_PI))
            vel.append((t, r.v_n, r.v_e, -r.v_u, 1))
            fix.append((t, r.lat, r.lon, r.height))
        elif isinstance(r, NovatelRawImu):
            self.extra['rawimu_not_published'] += 1

    def _nmea(self, r, att, vel, fix) -> None:
        if isinstance(r, (NmeaGGA, NmeaPASHR, NmeaRMC)):
            t = self.stamp(self.clock, r.t_sample, r.t_rx)
            self._last = None if t is None else (t, r.t_rx, r)
            if t is None:
                return
            if isinstance(r, NmeaGGA):
                if r.quality == 0 or r.n_sat == 0:  # "fix not valid": its position is no measurement
                    self.extra['fix_invalid'] += 1
                    fix.append((t, math.nan, math.nan, math.nan))
                else:
                    fix.append((t, r.lat, r.lon, r.alt))
            elif isinstance(r, NmeaRMC):
                if not self._vtg_seen:
                    if r.valid:
                        self.extra['rmc_velocity'] += 1
                        vel.append((t,) + _ground_velocity(r.speed, r.course) + (0.0, 0))
                    else:
                        self.extra['rmc_invalid'] += 1
            else:
                roll, pitch = self.roll_sign * r.roll, self.pitch_sign * r.pitch
                att.append(self._without_rates(t, r.t_sample, roll, pitch, r.heading % TWO_PI))
            return
        if not isinstance(r, (NmeaVTG, NmeaHDT, NmeaHDG)):
            return
        last = self._last
        if last is not None and 0.0 <= r.t_rx - last[1] <= self.pair_window_s:
            t = last[0]
        else:
            t = self.stamp(None, math.nan, r.t_rx)
        if isinstance(r, NmeaVTG):
            self._vtg_seen = True
            if t is not None:
                vel.append((t,) + _ground_velocity(r.speed, r.course) + (0.0, 0))
        elif isinstance(r, NmeaHDT):
            # a heading alone is no attitude: roll and pitch would be invented
            self.extra['hdt_not_published'] += 1
        else:
            self.extra['hdg_not_published'] += 1
            if r.heading != r.heading:
                self.extra['hdg_without_variation'] += 1


def _ground_velocity(speed: float, course: float) -> tuple[float, float]:
    """(v_n, v_e) of a speed and course over ground; at rest the course is undefined (often an
    empty field) and the velocity is zero."""
    if speed == 0.0:
        return 0.0, 0.0
    return speed * math.cos(course), speed * math.sin(course)


def ins_message_columns(
    streams: dict[str, dict[str, np.ndarray]],
    known_rates: np.ndarray | None = None,
    known_vd: np.ndarray | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Message columns of /ins/imu, /ins/velocity, /ins/fix from INS streams (arrays): an unknown
    rate, acceleration or vertical velocity gets covariance -1 (REP-145; ``known_rates`` 2:
    rates from the attitude, acceleration unknown)."""
    cols = streams_to_columns(streams)
    if '/ins/imu' in cols and known_rates is not None:
        known = np.asarray(known_rates)
        for key, unknown in (
            ('angular_velocity_covariance', known == RATES_UNKNOWN),
            ('linear_acceleration_covariance', known != RATES_GIVEN),
        ):
            if unknown.any():
                c = np.array(cols['/ins/imu'][key], dtype=float)
                c[unknown, 0] = -1.0
                cols['/ins/imu'][key] = c
    if '/ins/velocity' in cols and known_vd is not None:
        unknown = np.asarray(known_vd) == 0
        if unknown.any():
            c = np.array(cols['/ins/velocity']['twist.covariance'], dtype=float)
            c[unknown, 14] = -1.0
            cols['/ins/velocity']['twist.covariance'] = c
    return cols
