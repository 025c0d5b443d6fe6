"""ROS driver node of the probe transducers' ``$PSCAN`` stream (100 Hz), over pyserial.

Publishes every scan on the four ``/probe/*`` topics with one identical stamp (the scan's sample
clock mapped to host time), and the scan's housing temperature and humidity on
``/air/total_temperature`` and ``/air/relative_humidity`` (when the scan carries them and
``publish_temperature`` / ``publish_humidity``). A missing pressure channel is published as NaN
(the scan stays paired; the wind node flags it); missing temperature or humidity is not
published. Port, reconnection, capture, replay and diagnostics: ``wind_node.live.serial_driver``.
"""

from __future__ import annotations

from msgs_adapters.convert import PROBE_TOPICS, T0_C
from msgs_adapters.one_sample import ONE_SAMPLE_MAX, probe_payloads
from wind_node.io.parsers.framing import StreamParser
from wind_node.io.parsers.probe_scan import ProbeScanParser, scan_record
from wind_node.live.local_bus import PROBE_SCAN
from wind_node.live.serial_driver import SerialDriver

T_TOPIC = '/air/total_temperature'
RH_TOPIC = '/air/relative_humidity'


class ProbeDriver(SerialDriver):
    """``$PSCAN`` driver (see the module docstring)."""

    DRIVER = 'probe scan'
    EXTRA_DEFAULTS = {'publish_temperature': True, 'publish_humidity': True, 'max_line': 128}

    RANGES = (('max_line', 8, 65536, True),)  # the parser's own floor: 8

    def make_parser(self) -> StreamParser:
        return ProbeScanParser(max_len=self.p['max_line'])

    def setup(self) -> None:
        for topic in PROBE_TOPICS:
            self.pubs.add(topic)
        if self.p['publish_temperature']:
            self.pubs.add(T_TOPIC)
        if self.p['publish_humidity']:
            self.pubs.add(RH_TOPIC)
        self.clock = ProbeScanParser.make_sample_clock()
        if self.pubs.bus is not None:
            self.pubs.bus.advertise(PROBE_SCAN)

    def reset(self) -> None:
        self.clock.reset()

    def on_records(self, records: list) -> None:
        # Columns built directly (one scan per read at 100 Hz: numpy set-up would dominate);
        # the only conversion is the temperature's K -> degC of sensor_msgs/Temperature.
        # In-process subscribers get records (t_ns + SI values): the in-process wind node the
        # whole read as one (local_bus.PROBE_SCAN), the temperature and humidity inside it.
        t_ns = [self.stamp_ns(self.clock, r.t_sample, r.t_rx) for r in records]
        if None in t_ns:  # a scan whose sample time the stamping rejected: that scan only
            kept = [(t, r) for t, r in zip(t_ns, records) if t is not None]
            if not kept:
                return
            t_ns, records = [t for t, _ in kept], [r for _, r in kept]
        pubs = self.pubs
        bus = pubs.bus
        whole = bus is not None and bus.subscribers(PROBE_SCAN) > 0
        scan = scan_record(t_ns, records, self.p['publish_temperature'], self.p['publish_humidity'])
        extra = [
            (topic, scan[k]) for topic, k in ((T_TOPIC, 'temperature'), (RH_TOPIC, 'humidity')) if k in scan
        ]  # (topic, record) of the temperature and humidity
        if whole:  # the in-process wind node takes the read as one record
            bus.deliver(PROBE_SCAN, scan)
            bus.hand_over()  # the scan computed now if its INS is in; this read's topics after
        if (whole or bus is None) and len(t_ns) <= ONE_SAMPLE_MAX:
            # a live read: what DDS readers or the recorder take, encoded on Python floats
            # (for the graph's recorder later, in its thread)
            # temperature and humidity first: a scan is computed as soon as its inputs are there
            counts = {t: len(rec['t_ns']) for t, rec in extra}
            counts.update(dict.fromkeys(PROBE_TOPICS, len(t_ns)))
            frames = pubs.frames
            pubs.publish_made(counts, lambda topics: probe_payloads(scan, topics, frames))
            return
        for topic, rec in extra:
            stamps = rec['t_ns']
            if topic == T_TOPIC:
                cols = (
                    {'stamp_ns': stamps, 'temperature': [v - T0_C for v in rec['T_total']]}
                    if pubs.dds_wanted(T_TOPIC)
                    else None
                )
            else:
                cols = {'stamp_ns': stamps, 'relative_humidity': rec['rh']}
            pubs.publish_columns(topic, cols, record=rec, local=not whole)
        if whole and not pubs.dds_wanted(*PROBE_TOPICS):  # nobody else: only counted
            for topic in PROBE_TOPICS:
                pubs.skip(topic, len(t_ns))
            return
        for topic, name in PROBE_TOPICS.items():
            pubs.publish_columns(topic, {'stamp_ns': t_ns, 'fluid_pressure': scan[name]}, local=not whole)

    def status_values(self) -> dict[str, object]:
        return dict(self.clock.counters)
