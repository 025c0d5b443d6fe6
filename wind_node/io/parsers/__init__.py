"""Serial drivers: bytes -> typed records (no ROS).

Parsers (all :class:`~wind_node.io.parsers.framing.StreamParser`: ``feed(bytes, t_rx) -> list``,
``counters`` dict): :class:`~wind_node.io.parsers.aimms.AimmsParser`,
:class:`~wind_node.io.parsers.nmea.NmeaParser`, :class:`~wind_node.io.parsers.vectornav.VectorNavParser`,
:class:`~wind_node.io.parsers.probe_scan.ProbeScanParser`,
:class:`~wind_node.io.parsers.novatel.NovatelParser` (ASCII logs). Raw captures:
:mod:`wind_node.io.parsers.capture`; sample-clock stamping: :mod:`wind_node.io.parsers.stamping`.
"""

from wind_node.io.parsers.aimms import AimmsParser
from wind_node.io.parsers.framing import COUNTER_NAMES, StreamParser
from wind_node.io.parsers.nmea import NmeaParser
from wind_node.io.parsers.novatel import NovatelParser
from wind_node.io.parsers.probe_scan import ProbeScanParser
from wind_node.io.parsers.vectornav import VectorNavParser

PARSERS = {
    "aimms": AimmsParser,
    "nmea": NmeaParser,
    "vectornav": VectorNavParser,
    "pscan": ProbeScanParser,
    "novatel": NovatelParser,
}

__all__ = [
    "AimmsParser",
    "NmeaParser",
    "NovatelParser",
    "VectorNavParser",
    "ProbeScanParser",
    "StreamParser",
    "COUNTER_NAMES",
    "PARSERS",
]
