"""Serial drivers: bytes -> typed records (no ROS).

Parsers (all :class:`~wind_node.drivers.framing.StreamParser`: ``feed(bytes, t_rx) -> list``,
``counters`` dict): :class:`~wind_node.drivers.aimms.AimmsParser`,
:class:`~wind_node.drivers.nmea.NmeaParser`, :class:`~wind_node.drivers.vectornav.VectorNavParser`,
:class:`~wind_node.drivers.probe_scan.ProbeScanParser`,
:class:`~wind_node.drivers.novatel.NovatelParser` (ASCII logs). Raw captures:
:mod:`wind_node.drivers.capture`; sample-clock stamping: :mod:`wind_node.drivers.stamping`.
"""

from .aimms import AimmsParser
from .framing import COUNTER_NAMES, StreamParser
from .nmea import NmeaParser
from .novatel import NovatelParser
from .probe_scan import ProbeScanParser
from .vectornav import VectorNavParser

PARSERS = {
    "aimms": AimmsParser,
    "nmea": NmeaParser,
    "vectornav": VectorNavParser,
    "pscan": ProbeScanParser,
    "novatel": NovatelParser,
}

__all__ = ["AimmsParser", "NmeaParser", "NovatelParser", "VectorNavParser", "ProbeScanParser", "StreamParser", "COUNTER_NAMES", "PARSERS"]
