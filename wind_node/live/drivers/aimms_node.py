"""ROS driver node of the Aventech AIMMS-20 real-time output (binary, 19200 8N1), over pyserial.

What the packets carry, onto the contract topics where it is the contract's quantity, and the
AIMMS's own solution on ``/aimms/...`` so it can be compared with ours:

- met packet (ID 0): ``/aimms/wind`` (geometry_msgs/TwistWithCovarianceStamped, ``enu``: x = the
  east component, y = north, z = the vertical wind of the latest state packet within 1 s, else
  NaN; NaN when the packet's wind-valid bit is clear), ``/aimms/air_temperature``
  (sensor_msgs/Temperature, the AIMMS's air temperature, degC), ``/aimms/static_pressure``
  (sensor_msgs/FluidPressure), ``/aimms/relative_humidity``; with ``publish_humidity`` also the
  contract's ``/air/relative_humidity``;
- aircraft-state packet (ID 1): ``/aimms/flow`` (geometry_msgs/Vector3Stamped: x = TAS, y =
  angle of attack (not in the packet: NaN), z = sideslip), and with ``publish_ins`` the
  contract's ``/ins/imu`` (attitude only: rates unknown, covariance[0] = -1),
  ``/ins/velocity`` and ``/ins/fix``.

The UTC of both packets is whole seconds: stamps follow the sample clock with a 1 s tick
(``AimmsParser.make_sample_clock``). ``checksum`` selects the checksum variant (serial-formats.md
section 1.2: the algorithm is not confirmed).
"""

from __future__ import annotations

import math

from wind_node.io.parsers.aimms import CHECKSUM_VARIANTS, AimmsMet, AimmsParser, AimmsState
from wind_node.io.parsers.aimms_topics import (
    AIMMS_TOPICS,
    VERTICAL_WIND_MAX_AGE_NS,
    met_columns,
    state_columns,
)
from wind_node.io.parsers.framing import StreamParser
from wind_node.live.serial_driver import SerialDriver


class AimmsDriver(SerialDriver):
    """AIMMS-20 driver (see the module docstring)."""

    DRIVER = 'aimms-20'
    EXTRA_DEFAULTS = {'checksum': 'sum', 'publish_humidity': False, 'publish_ins': False}

    @classmethod
    def check_extra(cls, name: str, p: dict) -> None:
        if p['checksum'] not in CHECKSUM_VARIANTS:
            raise ValueError(
                f'{name}: parameter checksum must be one of {", ".join(CHECKSUM_VARIANTS)}, '
                f'not {p["checksum"]!r}'
            )

    def make_parser(self) -> StreamParser:
        return AimmsParser(checksum=self.p['checksum'])

    def setup(self) -> None:
        for topic, (msgtype, frame) in AIMMS_TOPICS.items():
            self.pubs.add(topic, msgtype, frame)
        if self.p['publish_humidity']:
            self.pubs.add('/air/relative_humidity')
        if self.p['publish_ins']:
            for topic in ('/ins/imu', '/ins/velocity', '/ins/fix'):
                self.pubs.add(topic)
        self.met_clock = AimmsParser.make_sample_clock()
        self.state_clock = AimmsParser.make_sample_clock()
        self.extra = {'met_packets': 0, 'state_packets': 0, 'wind_invalid': 0}
        self.reset()

    def reset(self) -> None:
        self.met_clock.reset()
        self.state_clock.reset()
        self._w = None  # (stamp_ns, vertical wind) of the last state packet

    def on_records(self, records: list) -> None:
        for r in records:
            if isinstance(r, AimmsMet):
                self._met(r)
            elif isinstance(r, AimmsState):
                self._state(r)

    def _met(self, r: AimmsMet) -> None:
        self.extra['met_packets'] += 1
        t_ns = self.stamp_ns(self.met_clock, r.t_sample, r.t_rx)
        if t_ns is None:  # its sample time was rejected (counted by the clock)
            return
        if not r.wind_valid:
            self.extra['wind_invalid'] += 1
        w = math.nan
        if self._w is not None and abs(t_ns - self._w[0]) <= VERTICAL_WIND_MAX_AGE_NS:
            w = self._w[1]
        cols = met_columns([t_ns], [r], [w])
        for topic, c in cols.items():
            self.pubs.publish_columns(topic, c)
        if self.p['publish_humidity']:
            rh = cols['/aimms/relative_humidity']
            self.pubs.publish_columns('/air/relative_humidity', rh)

    def _state(self, r: AimmsState) -> None:
        self.extra['state_packets'] += 1
        t_ns = self.stamp_ns(self.state_clock, r.t_sample, r.t_rx)
        if t_ns is None:
            return
        self._w = (t_ns, r.w_wind)
        cols = state_columns([t_ns], [r])
        self.pubs.publish_columns('/aimms/flow', cols['/aimms/flow'])
        if not self.p['publish_ins']:
            return
        for topic in ('/ins/imu', '/ins/velocity', '/ins/fix'):
            self.pubs.publish_columns(topic, cols[topic])

    def status_values(self) -> dict[str, object]:
        # copies first: the diagnostics may run in another thread than the reads
        out = {f'met {k}': v for k, v in dict(self.met_clock.counters).items()}
        out.update({f'state {k}': v for k, v in dict(self.state_clock.counters).items()})
        out.update(dict(self.extra))
        return out
