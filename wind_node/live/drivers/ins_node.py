"""ROS driver node of an INS/GNSS: VectorNav ASCII (``$VNINS``, ``$VNYMR``), NMEA 0183 (GGA,
RMC, VTG, HDT, HDG, PASHR) or NovAtel SPAN ASCII (INSPVA), over pyserial, onto ``/ins/imu``,
``/ins/velocity`` and ``/ins/fix``.

Which record goes where, and with which stamp: ``wind_node.io.parsers.ins_assembly`` (shared with
``windcomp import serial-capture``). ``geoid_separation_m`` (NMEA): the geoid separation used for a
GGA without one (0: its MSL altitude is carried as the ellipsoidal height; see the README).

The attitude is published as the INS gives it (heading misalignment is the wind node's
``heading_offset_deg``). Frames: NED/FRD in, ENU/FLU out (``msgs_adapters.convert``).
"""

from __future__ import annotations

import math

import numpy as np

from msgs_adapters.one_sample import ONE_SAMPLE_MAX, ins_payloads
from wind_node.io.parsers.framing import StreamParser
from wind_node.io.parsers.ins_assembly import (
    ATTITUDE_COLUMNS,
    FIX_COLUMNS,
    FORMATS,
    VELOCITY_COLUMNS,
    InsAssembler,
    ins_message_columns,
)
from wind_node.io.parsers.nmea import NmeaParser
from wind_node.io.parsers.novatel import NovatelParser
from wind_node.io.parsers.vectornav import VectorNavParser
from wind_node.live.local_bus import INS_READ
from wind_node.live.serial_driver import SerialDriver
from wind_node.physics.limits import LIMITS

IMU, VEL, FIX = '/ins/imu', '/ins/velocity', '/ins/fix'
GPS_EPOCH_UNIX = 315964800.0


class InsDriver(SerialDriver):
    """INS/GNSS driver (see the module docstring)."""

    DRIVER = 'ins'
    EXTRA_DEFAULTS = {
        'format': 'vectornav',
        'imu_source': 'vnymr',
        'pair_window_s': 0.004,
        'pashr_roll_sign': 1.0,
        'pashr_pitch_sign': 1.0,
        'accept_unchecked': False,
        'geoid_separation_m': 0.0,
        'rates_from_attitude': True,
    }

    RANGES = (
        ('pair_window_s', 0.0, 1.0, True),  # receive-time window of one sample's sentences
        (
            'geoid_separation_m',
            LIMITS['geoid_separation'].lo,
            LIMITS['geoid_separation'].hi,
            True,
        ),  # NmeaParser's
    )

    @classmethod
    def check_extra(cls, name: str, p: dict) -> None:
        if p['format'] not in FORMATS:
            raise ValueError(
                f'{name}: parameter format must be vectornav, nmea or novatel, not {p["format"]!r}'
            )
        if p['imu_source'] not in ('vnymr', 'vnins'):
            raise ValueError(f'{name}: parameter imu_source must be vnymr or vnins, not {p["imu_source"]!r}')
        for key in ('pashr_roll_sign', 'pashr_pitch_sign'):
            if p[key] not in (1.0, -1.0):
                raise ValueError(f'{name}: parameter {key} must be 1 or -1, not {p[key]!r}')

    def make_parser(self) -> StreamParser:
        fmt = self.p['format']
        if fmt == 'vectornav':
            return VectorNavParser(accept_unchecked=self.p['accept_unchecked'])
        if fmt == 'nmea':
            return NmeaParser(geoid_separation_m=self.p['geoid_separation_m'])
        if fmt == 'novatel':
            return NovatelParser()
        raise ValueError(f'{self.get_name()}: format must be vectornav, nmea or novatel, not {fmt!r}')

    def setup(self) -> None:
        p = self.p
        try:
            self.asm = InsAssembler(
                p['format'],
                self.stamp_ns,
                p['imu_source'],
                p['pair_window_s'],
                p['pashr_roll_sign'],
                p['pashr_pitch_sign'],
                p['rates_from_attitude'],
            )
        except ValueError as exc:
            raise ValueError(f'{self.get_name()}: {exc}') from None
        self.clock = self.asm.clock
        self.extra = self.asm.extra  # the counters on /diagnostics
        for topic in (IMU, VEL, FIX):
            self.pubs.add(topic)
        if self.pubs.bus is not None:
            self.pubs.bus.advertise(INS_READ)

    def reset(self) -> None:
        self.asm.reset()

    # ------------------------------------------------------------------ records
    def on_records(self, records: list) -> None:
        att, vel, fix = self.asm.rows(records)
        streams = {}
        if att:
            streams['attitude'] = _columns(att, ATTITUDE_COLUMNS)
        if vel:
            streams['velocity'] = _columns(vel, VELOCITY_COLUMNS)
        if fix:
            streams['fix'] = _columns(fix, FIX_COLUMNS)
        if not streams:
            return
        known_rates = streams.get('attitude', {}).pop('known_rates', None)
        known_vd = streams.get('velocity', {}).pop('known_vd', None)
        records = {IMU: streams.get('attitude'), VEL: streams.get('velocity'), FIX: streams.get('fix')}
        mine = unknown_as_nan(records, known_rates, known_vd)  # for the in-process subscribers
        # records (t_ns + NED/FRD columns) go to in-process subscribers as they are (the
        # in-process wind node takes the read as one, local_bus.INS_READ); message columns
        # (ENU/FLU) are made only when somebody listens on DDS or records raw
        bus = self.pubs.bus
        whole = bus is not None and bus.subscribers(INS_READ) > 0
        if whole:
            bus.deliver(INS_READ, mine)
            bus.hand_over()  # the scan it completes is computed now; this read's topics after
        local = not whole
        if not self.pubs.dds_wanted(*(t for t, r in records.items() if r)):
            for topic, rec in mine.items():
                if rec:
                    self.pubs.publish_columns(topic, None, record=rec, local=local)
            return
        if max(len(r['t_ns']) for r in records.values() if r) <= ONE_SAMPLE_MAX:
            # a live read: converted and encoded on Python floats (the same bytes), for the
            # graph's recorder later, in its thread
            frames = self.pubs.frames
            self.pubs.publish_made(
                {t: len(r['t_ns']) for t, r in records.items() if r},
                lambda topics: ins_payloads({t: records[t] for t in topics}, known_rates, known_vd, frames),
                records=mine if local else None,
            )
            return
        streams = {k: _as_arrays(v) for k, v in streams.items()}
        cols = ins_message_columns(streams, known_rates, known_vd)
        for topic in (IMU, VEL, FIX):
            if topic in cols:
                self.pubs.publish_columns(topic, cols[topic], record=mine[topic], local=local)

    def status_values(self) -> dict[str, object]:
        out = dict(self.clock.counters)
        out.update(dict(self.extra))
        return out


def unknown_as_nan(records: dict, known_rates: list | None, known_vd: list | None) -> dict:
    """A read's records as the in-process subscribers (the wind node) take them: a body rate or
    vertical velocity that the source did not give (``known_*`` 0) is NaN, unknown, as
    ``msgs_adapters.convert`` reads the messages' covariance -1 (REP-145); the messages keep
    0 there with that mark. The same dict when the source gave everything."""
    out = records
    if known_rates is not None and not all(known_rates):
        att = dict(records[IMU])
        for k in ('p', 'q', 'r'):
            att[k] = [x if known else math.nan for x, known in zip(att[k], known_rates)]
        out = {**out, IMU: att}
    if known_vd is not None and not all(known_vd):
        vel = dict(records[VEL])
        vel['v_d'] = [x if known else math.nan for x, known in zip(vel['v_d'], known_vd)]
        out = {**out, VEL: vel}
    return out


def _columns(rows, names):
    """Columns of record rows as lists (one or two samples a read live: numpy set-up would cost
    more than the values); ``_as_arrays`` where the message conversion needs arrays."""
    return dict(zip(names, map(list, zip(*rows))))


def _as_arrays(stream: dict) -> dict:
    return {
        k: np.asarray(v, dtype=np.int64 if k in ('t_ns', 'known_rates', 'known_vd') else float)
        for k, v in stream.items()
    }


def gps_week_tow(t_unix: float, leap_s: float = 18.0) -> tuple[int, float]:
    """GPS week and time of week (s) of a UTC time (``leap_s`` GPS - UTC leap seconds)."""
    g = t_unix - GPS_EPOCH_UNIX + leap_s
    week = int(g // 604800.0)
    return week, g - week * 604800.0
