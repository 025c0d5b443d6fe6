"""ROS driver node of an INS/GNSS: VectorNav ASCII (``$VNINS``, ``$VNYMR``) or NMEA 0183 (GGA,
VTG, HDT, PASHR), over pyserial, onto ``/ins/imu``, ``/ins/velocity`` and ``/ins/fix``.

``format: vectornav``: ``$VNINS`` gives the stamp (GPS time of week through the sample clock),
the NED velocity (``/ins/velocity``) and the position (``/ins/fix``). The ``$VNYMR`` that follows
a ``$VNINS`` within ``pair_window_s`` of receive time is the same sample: its attitude, body
rates and specific force go to ``/ins/imu`` with the ``$VNINS`` stamp (an unpaired ``$VNYMR`` is
stamped on receipt and counted). With ``imu_source: vnins`` the IMU message is made from the
``$VNINS`` attitude alone (rates and acceleration unknown: zero, covariance[0] = -1, REP-145).

``format: nmea``: GGA -> ``/ins/fix`` (ellipsoidal height), VTG -> ``/ins/velocity`` (course and
speed; the vertical is unknown: 0 with covariance -1), PASHR -> ``/ins/imu`` attitude (roll and
pitch signs ``pashr_roll_sign``/``pashr_pitch_sign``; rates unknown). HDT alone is no attitude
and is only counted. Sentences without a time (VTG, HDT) take the stamp of the last timed sentence received
within ``pair_window_s``, else their receive time.

The attitude is published as the INS gives it (heading misalignment is the wind node's
``heading_offset_deg``). Frames: NED/FRD in, ENU/FLU out (``msgs_adapters.convert``).
"""
from __future__ import annotations

import math

import numpy as np

from msgs_adapters.convert import streams_to_columns
from msgs_adapters.one_sample import ONE_SAMPLE_MAX, ins_payloads
from wind_node.drivers.nmea import NmeaGGA, NmeaHDT, NmeaParser, NmeaPASHR, NmeaVTG
from wind_node.drivers.vectornav import VectorNavParser, VnINS, VnYMR
from wind_node.nodes.local_bus import INS_READ
from wind_node.nodes.serial_driver import SerialDriver

IMU, VEL, FIX = '/ins/imu', '/ins/velocity', '/ins/fix'
GPS_EPOCH_UNIX = 315964800.0


class InsDriver(SerialDriver):
    """INS/GNSS driver (see the module docstring)."""

    DRIVER = 'ins'
    EXTRA_DEFAULTS = {'format': 'vectornav', 'imu_source': 'vnymr', 'pair_window_s': 0.004,
                      'pashr_roll_sign': 1.0, 'pashr_pitch_sign': 1.0,
                      'accept_unchecked': False}

    def make_parser(self):
        fmt = self.p['format']
        if fmt == 'vectornav':
            return VectorNavParser(accept_unchecked=self.p['accept_unchecked'])
        if fmt == 'nmea':
            return NmeaParser()
        raise ValueError(f'{self.get_name()}: format must be vectornav or nmea, not {fmt!r}')

    def setup(self) -> None:
        if self.p['imu_source'] not in ('vnymr', 'vnins'):
            raise ValueError(f'{self.get_name()}: imu_source must be vnymr or vnins')
        for topic in (IMU, VEL, FIX):
            self.pubs.add(topic)
        if self.pubs.bus is not None:
            self.pubs.bus.advertise(INS_READ)
        if self.p['format'] == 'vectornav':
            self.clock = VectorNavParser.make_sample_clock()
        else:
            self.clock = NmeaParser.make_sample_clock()
        self.extra = {'imu_unpaired': 0, 'ins_without_ymr': 0, 'hdt_not_published': 0}
        self.reset()

    def reset(self) -> None:
        self.clock.reset()
        self._last = None  # (stamp_ns, t_rx, record) of the last timed sentence
        self._last_used = True

    # ------------------------------------------------------------------ records
    def on_records(self, records) -> None:
        att, vel, fix = [], [], []
        if self.p['format'] == 'vectornav':
            for r in records:
                self._vectornav(r, att, vel, fix)
        else:
            for r in records:
                self._nmea(r, att, vel, fix)
        streams = {}
        if att:
            streams['attitude'] = _columns(att, ('t_ns', 'roll', 'pitch', 'heading', 'p', 'q', 'r',
                                                 'a_x', 'a_y', 'a_z', 'known_rates'))
        if vel:
            streams['velocity'] = _columns(vel, ('t_ns', 'v_n', 'v_e', 'v_d', 'known_vd'))
        if fix:
            streams['fix'] = _columns(fix, ('t_ns', 'lat', 'lon', 'alt'))
        if not streams:
            return
        known_rates = streams.get('attitude', {}).pop('known_rates', None)
        known_vd = streams.get('velocity', {}).pop('known_vd', None)
        records = {IMU: streams.get('attitude'), VEL: streams.get('velocity'),
                   FIX: streams.get('fix')}
        # records (t_ns + NED/FRD columns) go to in-process subscribers as they are (the
        # in-process wind node takes the read as one, local_bus.INS_READ); message columns
        # (ENU/FLU) are made only when somebody listens on DDS or records raw
        bus = self.pubs.bus
        whole = bus is not None and bus.subscribers(INS_READ) > 0
        if whole:
            bus.deliver(INS_READ, records)
        local = not whole
        if not self.pubs.dds_wanted(*(t for t, r in records.items() if r)):
            for topic, rec in records.items():
                if rec:
                    self.pubs.publish_columns(topic, None, record=rec, local=local)
            return
        if max(len(r['t_ns']) for r in records.values() if r) <= ONE_SAMPLE_MAX:
            # a live read: converted and encoded on Python floats (the same bytes), for the
            # graph's recorder later, in its thread
            frames = self.pubs.frames
            self.pubs.publish_made(
                {t: len(r['t_ns']) for t, r in records.items() if r},
                lambda topics: ins_payloads({t: records[t] for t in topics}, known_rates,
                                            known_vd, frames),
                records=records if local else None)
            return
        streams = {k: _as_arrays(v) for k, v in streams.items()}
        known_rates = None if known_rates is None else np.asarray(known_rates)
        known_vd = None if known_vd is None else np.asarray(known_vd)
        cols = streams_to_columns(streams)
        if IMU in cols:
            unknown = known_rates == 0
            if unknown.any():
                for key in ('angular_velocity_covariance', 'linear_acceleration_covariance'):
                    c = np.array(cols[IMU][key], dtype=float)
                    c[unknown, 0] = -1.0
                    cols[IMU][key] = c
            self.pubs.publish_columns(IMU, cols[IMU], record=records[IMU], local=local)
        if VEL in cols:
            unknown = known_vd == 0
            if unknown.any():
                c = np.array(cols[VEL]['twist.covariance'], dtype=float)
                c[unknown, 14] = -1.0
                cols[VEL]['twist.covariance'] = c
            self.pubs.publish_columns(VEL, cols[VEL], record=records[VEL], local=local)
        if FIX in cols:
            self.pubs.publish_columns(FIX, cols[FIX], record=records[FIX], local=local)

    def _vectornav(self, r, att, vel, fix) -> None:
        if isinstance(r, VnINS):
            if not self._last_used:
                self.extra['ins_without_ymr'] += 1  # its attitude had no rates: not published
            t = self.stamp_ns(self.clock, r.t_sample, r.t_rx)
            self._last, self._last_used = (t, r.t_rx, r), False
            vel.append((t, r.v_n, r.v_e, r.v_d, 1))
            fix.append((t, r.lat, r.lon, r.alt))
            if self.p['imu_source'] == 'vnins':
                att.append((t, r.roll, r.pitch, r.yaw % (2 * math.pi), 0.0, 0.0, 0.0,
                            0.0, 0.0, 0.0, 0))
                self._last_used = True
        elif isinstance(r, VnYMR) and self.p['imu_source'] == 'vnymr':
            last = self._last
            if last is not None and not self._last_used and \
                    0.0 <= r.t_rx - last[1] <= self.p['pair_window_s']:
                t = last[0]
                self._last_used = True
            else:
                t = self.stamp_ns(None, math.nan, r.t_rx)
                self.extra['imu_unpaired'] += 1
            att.append((t, r.roll, r.pitch, r.yaw % (2 * math.pi), r.p, r.q, r.r,
                        r.a_x, r.a_y, r.a_z, 1))

    def _nmea(self, r, att, vel, fix) -> None:
        if isinstance(r, (NmeaGGA, NmeaPASHR)):
            t = self.stamp_ns(self.clock, r.t_sample, r.t_rx)
            self._last = (t, r.t_rx, r)
            if isinstance(r, NmeaGGA):
                fix.append((t, r.lat, r.lon, r.alt))
            else:
                att.append((t, self.p['pashr_roll_sign'] * r.roll,
                            self.p['pashr_pitch_sign'] * r.pitch, r.heading % (2 * math.pi),
                            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0))
            return
        last = self._last
        if last is not None and 0.0 <= r.t_rx - last[1] <= self.p['pair_window_s']:
            t = last[0]
        else:
            t = self.stamp_ns(None, math.nan, r.t_rx)
        if isinstance(r, NmeaVTG):
            vel.append((t, r.speed * math.cos(r.course), r.speed * math.sin(r.course), 0.0, 0))
        elif isinstance(r, NmeaHDT):
            # a heading alone is no attitude: roll and pitch would be invented
            self.extra['hdt_not_published'] += 1

    def status_values(self) -> dict:
        out = dict(self.clock.counters)
        out.update(self.extra)
        return out


def _columns(rows, names):
    """Columns of record rows as lists (one or two samples a read live: numpy set-up would cost
    more than the values); ``_as_arrays`` where the message conversion needs arrays."""
    return dict(zip(names, map(list, zip(*rows))))


def _as_arrays(stream: dict) -> dict:
    return {k: np.asarray(v, dtype=np.int64 if k in ('t_ns', 'known_rates', 'known_vd') else float)
            for k, v in stream.items()}


def gps_week_tow(t_unix: float, leap_s: float = 18.0) -> tuple[int, float]:
    """GPS week and time of week (s) of a UTC time (``leap_s`` GPS - UTC leap seconds)."""
    g = t_unix - GPS_EPOCH_UNIX + leap_s
    week = int(g // 604800.0)
    return week, g - week * 604800.0
