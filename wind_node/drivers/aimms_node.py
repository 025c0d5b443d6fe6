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

import numpy as np

from msgs_adapters.convert import T0_C, streams_to_columns
from wind_node.drivers.aimms import AimmsMet, AimmsParser, AimmsState
from wind_node.nodes.serial_driver import SerialDriver

TWIST = 'geometry_msgs/msg/TwistWithCovarianceStamped'
AIMMS_TOPICS = {
    '/aimms/wind': (TWIST, 'enu'),
    '/aimms/air_temperature': ('sensor_msgs/msg/Temperature', 'probe'),
    '/aimms/static_pressure': ('sensor_msgs/msg/FluidPressure', 'probe'),
    '/aimms/relative_humidity': ('sensor_msgs/msg/RelativeHumidity', 'probe'),
    '/aimms/flow': ('geometry_msgs/msg/Vector3Stamped', 'base_link'),
}


class AimmsDriver(SerialDriver):
    """AIMMS-20 driver (see the module docstring)."""

    DRIVER = 'aimms-20'
    EXTRA_DEFAULTS = {'checksum': 'sum', 'publish_humidity': False, 'publish_ins': False}

    def make_parser(self):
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

    def on_records(self, records) -> None:
        for r in records:
            if isinstance(r, AimmsMet):
                self._met(r)
            elif isinstance(r, AimmsState):
                self._state(r)

    def _met(self, r: AimmsMet) -> None:
        self.extra['met_packets'] += 1
        t = np.array([self.stamp_ns(self.met_clock, r.t_sample, r.t_rx)], np.int64)
        valid = r.wind_valid
        if not valid:
            self.extra['wind_invalid'] += 1
        w = math.nan
        if self._w is not None and abs(int(t[0]) - self._w[0]) <= 1_000_000_000:
            w = self._w[1]
        nan = math.nan
        cov = np.zeros((1, 36))
        cov[:, 21] = cov[:, 28] = cov[:, 35] = -1.0
        z = np.zeros(1)
        self.pubs.publish_columns('/aimms/wind', {
            'stamp_ns': t, 'twist.twist.linear.x': np.array([r.wind_e if valid else nan]),
            'twist.twist.linear.y': np.array([r.wind_n if valid else nan]),
            'twist.twist.linear.z': np.array([w if valid else nan]),
            'twist.twist.angular.x': z, 'twist.twist.angular.y': z, 'twist.twist.angular.z': z,
            'twist.covariance': cov})
        self.pubs.publish_columns('/aimms/air_temperature', {
            'stamp_ns': t, 'temperature': np.array([r.temperature - T0_C]), 'variance': z})
        self.pubs.publish_columns('/aimms/static_pressure', {
            'stamp_ns': t, 'fluid_pressure': np.array([r.p_static]), 'variance': z})
        rh = {'stamp_ns': t, 'relative_humidity': np.array([r.rh]), 'variance': z}
        self.pubs.publish_columns('/aimms/relative_humidity', rh)
        if self.p['publish_humidity']:
            self.pubs.publish_columns('/air/relative_humidity', rh)

    def _state(self, r: AimmsState) -> None:
        self.extra['state_packets'] += 1
        t_ns = self.stamp_ns(self.state_clock, r.t_sample, r.t_rx)
        t = np.array([t_ns], np.int64)
        self._w = (t_ns, r.w_wind)
        self.pubs.publish_columns('/aimms/flow', {
            'stamp_ns': t, 'vector.x': np.array([r.tas]), 'vector.y': np.array([math.nan]),
            'vector.z': np.array([r.sideslip])})
        if not self.p['publish_ins']:
            return
        one = lambda x: np.array([x], float)  # noqa: E731
        streams = {
            'attitude': {'t_ns': t, 'roll': one(r.roll), 'pitch': one(r.pitch),
                         'heading': one(r.heading % (2 * math.pi)), 'p': one(0.0),
                         'q': one(0.0), 'r': one(0.0)},
            'velocity': {'t_ns': t, 'v_n': one(r.v_n), 'v_e': one(r.v_e), 'v_d': one(r.v_d)},
            'fix': {'t_ns': t, 'lat': one(r.lat), 'lon': one(r.lon), 'alt': one(r.alt)},
        }
        cols = streams_to_columns(streams)
        for key in ('angular_velocity_covariance', 'linear_acceleration_covariance'):
            c = np.array(cols['/ins/imu'][key], dtype=float)
            c[:, 0] = -1.0  # the packet has no rates or accelerations
            cols['/ins/imu'][key] = c
        for topic in ('/ins/imu', '/ins/velocity', '/ins/fix'):
            self.pubs.publish_columns(topic, cols[topic])

    def status_values(self) -> dict:
        out = {f'met {k}': v for k, v in self.met_clock.counters.items()}
        out.update(self.extra)
        return out
