"""ROS driver node of the probe transducers' ``$PSCAN`` stream (100 Hz), over pyserial.

Publishes every scan on the four ``/probe/*`` topics with one identical stamp (the scan's sample
clock mapped to host time), and the scan's housing temperature and humidity on
``/air/total_temperature`` and ``/air/relative_humidity`` (when the scan carries them and
``publish_temperature`` / ``publish_humidity``). A missing pressure channel is published as NaN
(the scan stays paired; the wind node flags it); missing temperature or humidity is not
published. Port, reconnection, capture, replay and diagnostics: ``wind_node.nodes.serial_driver``.
"""
from __future__ import annotations

import math

from msgs_adapters.convert import PROBE_TOPICS, T0_C
from wind_node.drivers.probe_scan import ProbeScanParser
from wind_node.nodes.serial_driver import SerialDriver

T_TOPIC = '/air/total_temperature'
RH_TOPIC = '/air/relative_humidity'


class ProbeDriver(SerialDriver):
    """``$PSCAN`` driver (see the module docstring)."""

    DRIVER = 'probe scan'
    EXTRA_DEFAULTS = {'publish_temperature': True, 'publish_humidity': True, 'max_line': 128}

    def make_parser(self):
        return ProbeScanParser(max_len=self.p['max_line'])

    def setup(self) -> None:
        for topic in PROBE_TOPICS:
            self.pubs.add(topic)
        if self.p['publish_temperature']:
            self.pubs.add(T_TOPIC)
        if self.p['publish_humidity']:
            self.pubs.add(RH_TOPIC)
        self.clock = ProbeScanParser.make_sample_clock()

    def reset(self) -> None:
        self.clock.reset()

    def on_records(self, records) -> None:
        # Columns built directly (one scan per read at 100 Hz: numpy set-up would dominate);
        # the only conversion is the temperature's K -> degC of sensor_msgs/Temperature.
        t_ns = [self.stamp_ns(self.clock, r.t_sample, r.t_rx) for r in records]
        pubs = self.pubs
        for topic, name in PROBE_TOPICS.items():
            pubs.publish_columns(topic, {'stamp_ns': t_ns,
                                         'fluid_pressure': [getattr(r, name) for r in records]})
        if self.p['publish_temperature']:
            ok = [(t, r.T_total - T0_C) for t, r in zip(t_ns, records) if math.isfinite(r.T_total)]
            if ok:
                pubs.publish_columns(T_TOPIC, {'stamp_ns': [t for t, _ in ok],
                                               'temperature': [v for _, v in ok]})
        if self.p['publish_humidity']:
            ok = [(t, r.rh) for t, r in zip(t_ns, records) if math.isfinite(r.rh)]
            if ok:
                pubs.publish_columns(RH_TOPIC, {'stamp_ns': [t for t, _ in ok],
                                                'relative_humidity': [v for _, v in ok]})

    def status_values(self) -> dict:
        return dict(self.clock.counters)
