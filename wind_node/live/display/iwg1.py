"""NCAR/EOL IWG1 ASCII packets: format, parse, and a 1 Hz UDP sender.

IWG1 (eol.ucar.edu/raf/Software/IWG1_Def.html) is a fixed-order CSV of 33 fields; a field
this system does not compute is left empty.  Units are the definition's: degrees, m, feet
(Press_Alt), m/s, knots (Indicated_Airspeed), °C, mbar (= hPa); signs: pitch nose up, roll right
wing down, vertical speeds up positive.  A packet is one second: its fields are the 1-s means of
the samples stamped in that second (`iwg1_mean`), its time tag that second, UTC, in the ISO-8601
basic form ``20131001T201000`` that NCAR's senders write (nimbus, nc2iwg1) and NCAR's readers
match (``(........)T(..)(..)(..)``, NCAR/MTP readiwg.py).  The definition says "ISO-8601
formatted date and time" and shows no fraction; a 1-s record needs none, so none is sent.
"""

from __future__ import annotations

import datetime as _dt
import logging
import math
import re
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

# (IWG1 short name, key of the sample dict or None, printf format). Order is the standard's.
FIELDS: tuple[tuple[str, str | None, str], ...] = (
    ('Lat', 'lat', '%.6f'),
    ('Lon', 'lon', '%.6f'),
    ('GPS_MSL_Alt', None, ''),
    ('WGS_84_Alt', 'wgs84_alt_m', '%.1f'),
    ('Press_Alt', 'press_alt_ft', '%.1f'),
    ('Radar_Alt', None, ''),
    ('Grnd_Spd', 'grnd_spd', '%.3f'),
    ('True_Airspeed', 'tas', '%.3f'),
    ('Indicated_Airspeed', 'ias_kn', '%.2f'),
    ('Mach_Number', 'mach', '%.4f'),
    ('Vert_Velocity', 'vert_velocity', '%.3f'),
    ('True_Hdg', 'true_hdg_deg', '%.3f'),
    ('Track', 'track_deg', '%.3f'),
    ('Drift', 'drift_deg', '%.3f'),
    ('Pitch', 'pitch_deg', '%.4f'),
    ('Roll', 'roll_deg', '%.4f'),
    ('Side_slip', 'beta_deg', '%.4f'),
    ('Angle_of_Attack', 'alpha_deg', '%.4f'),
    ('Ambient_Temp', 'T_s_c', '%.3f'),
    ('Dew_Point', 'dew_point_c', '%.3f'),
    ('Total_Temp', 'T_total_c', '%.3f'),
    ('Static_Press', 'p_s_hpa', '%.3f'),
    ('Dynamic_Press', 'q_c_hpa', '%.3f'),
    ('Cabin_Pressure', None, ''),
    ('Wind_Speed', 'wind_speed', '%.3f'),
    ('Wind_Dir', 'wind_dir_deg', '%.2f'),
    ('Vert_Wind_Spd', 'w', '%.3f'),
    ('Solar_Zenith', 'solar_zenith_deg', '%.3f'),
    ('Sun_Elev_AC', None, ''),
    ('Sun_Az_Grd', 'sun_az_grd_deg', '%.3f'),
    ('Sun_Az_AC', None, ''),
)
FIELD_NAMES: tuple[str, ...] = tuple(f[0] for f in FIELDS)
N_FIELDS = 2 + len(FIELDS)  # 'IWG1', time, 31 values = 33
# Fields whose range is [0, 360): a value that rounds to 360 is sent as 0.
_DIRECTIONS = ('True_Hdg', 'Track', 'Wind_Dir', 'Sun_Az_Grd')

_log = logging.getLogger(__name__)


def format_time(t: float) -> str:
    """Epoch seconds (UTC) → the second they fall in, ISO-8601 basic: ``20131001T201000``."""
    d = _dt.datetime(1970, 1, 1, tzinfo=_dt.UTC) + _dt.timedelta(seconds=math.floor(t))
    return d.strftime('%Y%m%dT%H%M%S')


def _fmt(fmt: str, x: Any) -> str:
    if x is None:
        return ''
    try:
        x = float(x)
    except (TypeError, ValueError):
        return ''
    return fmt % x if math.isfinite(x) else ''


def format_iwg1(sample: dict[str, Any]) -> str:
    """One IWG1 line (ends in CR LF) from a sample dict.

    Keys (missing/None/NaN → empty field): ``t`` (epoch s, required; the packet is tagged with
    the second it falls in), ``lat``, ``lon`` (deg), ``wgs84_alt_m``, ``press_alt_ft``,
    ``grnd_spd``, ``tas`` (m/s), ``ias_kn`` (knots), ``mach``, ``vert_velocity`` (m/s, up),
    ``true_hdg_deg``, ``track_deg`` (deg true), ``drift_deg`` (track minus heading),
    ``pitch_deg`` (nose up), ``roll_deg`` (right wing down), ``beta_deg``, ``alpha_deg``,
    ``T_s_c``, ``dew_point_c``, ``T_total_c`` (°C), ``p_s_hpa``, ``q_c_hpa`` (hPa = mbar),
    ``wind_speed`` (m/s), ``wind_dir_deg`` (FROM, deg true), ``w`` (vertical wind, m/s, up),
    ``solar_zenith_deg``, ``sun_az_grd_deg`` (deg true).
    """
    t = sample.get('t')
    if t is None or not math.isfinite(float(t)):
        raise ValueError('IWG1 sample needs a finite time tag t')
    parts = ['IWG1', format_time(float(t))]
    for name, key, fmt in FIELDS:
        val = _fmt(fmt, sample.get(key)) if key else ''
        if name in _DIRECTIONS and val and float(val) >= 360.0:
            val = fmt % 0.0  # 359.9999 rounds to 360.000: the standard's range is [0, 360)
        parts.append(val)
    return ','.join(parts) + '\r\n'


_TIME_RE = re.compile(r'^(\d{4})-?(\d{2})-?(\d{2})T(\d{2}):?(\d{2}):?(\d{2})(\.\d+)?(Z|[+-]00:?00)?$')


def parse_time(text: str) -> float:
    """ISO-8601 UTC (basic or extended, optional fraction and Z) → epoch seconds."""
    m = _TIME_RE.match(text.strip())
    if not m:
        raise ValueError(f'IWG1: bad time tag {text!r}')
    y, mo, d, h, mi, s = (int(g) for g in m.groups()[:6])
    frac = float(m.group(7)) if m.group(7) else 0.0
    try:
        base = _dt.datetime(y, mo, d, h, mi, s, tzinfo=_dt.UTC)
    except ValueError as exc:
        raise ValueError(f'IWG1: bad time tag {text!r}: {exc}') from None
    return base.timestamp() + frac


def parse_iwg1(line: str | bytes) -> dict[str, Any]:
    """Parse one IWG1 line → {'t': epoch s, 'time': str, <short name>: float|None, ...}.

    Custom fields appended after the 33 standard ones are returned as a list under
    ``'extra'``.  Raises ValueError on anything that is not an IWG1 packet.
    """
    if isinstance(line, bytes):
        try:
            line = line.decode('ascii')
        except UnicodeDecodeError:
            raise ValueError('IWG1: packet is not ASCII') from None
    parts = line.rstrip('\r\n').split(',')
    if parts[0] != 'IWG1':
        raise ValueError(f'IWG1: packet starts with {parts[0][:10]!r}, not IWG1')
    if len(parts) < N_FIELDS:
        raise ValueError(f'IWG1: {len(parts)} fields, expected at least {N_FIELDS}')
    out: dict[str, Any] = {'time': parts[1], 't': parse_time(parts[1])}
    for name, text in zip(FIELD_NAMES, parts[2:N_FIELDS]):
        text = text.strip()
        if text == '':
            out[name] = None
            continue
        try:
            out[name] = float(text)
        except ValueError:
            raise ValueError(f'IWG1: field {name} is not a number: {text!r}') from None
    out['extra'] = parts[N_FIELDS:]
    return out


class IWG1Sender:
    """Sends the latest sample as IWG1 over UDP at `rate_hz` (default 1 Hz).

    `source()` returns a sample dict (see `format_iwg1`), a list of them (each sent in order;
    the display's 1-s means hand over the seconds completed since the last call), or None; a
    packet is sent only when its time tag is new, so a stopped graph goes quiet instead of
    repeating old values.  Socket errors are counted and logged once, never raised.
    """

    def __init__(
        self,
        source: Callable[[], dict[str, Any] | None],
        host: str = '127.0.0.1',
        port: int = 31000,
        rate_hz: float = 1.0,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f'iwg1 rate must be > 0, got {rate_hz}')
        self._source = source
        self.host, self.port, self.rate_hz = host, int(port), float(rate_hz)
        infos = socket.getaddrinfo(host, self.port, type=socket.SOCK_DGRAM)
        if not infos:
            raise ValueError(f'IWG1: cannot resolve {host!r}')
        family, _, _, _, self._addr = infos[0]
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        if family == socket.AF_INET:
            # A deployment may aim at its display network's broadcast address.
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        self.sent = 0
        self.errors = 0
        self.last_line: str | None = None
        self._last_t: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='iwg1-sender', daemon=True)

    def start(self) -> IWG1Sender:
        self._thread.start()
        return self

    def send_once(self) -> bool:
        """Send the new sample(s) now; True if one was sent."""
        try:
            got = self._source()
        except Exception:  # noqa: BLE001 — a bad source must not stop the feed
            self._format_error()
            return False
        sent = False
        for sample in got if isinstance(got, list) else [got]:
            sent = self._send(sample) or sent
        return sent

    def _format_error(self) -> None:
        self.errors += 1
        if self.errors == 1:
            _log.exception('IWG1: cannot format sample')

    def _send(self, sample: dict[str, Any] | None) -> bool:
        try:
            if sample is None or sample.get('t') is None or sample['t'] == self._last_t:
                return False
            line = format_iwg1(sample)
        except Exception:  # noqa: BLE001 — a bad sample must not stop the feed
            self._format_error()
            return False
        self.sent += 1  # counted before it can be received (readers of the counter)
        try:
            self._sock.sendto(line.encode('ascii'), self._addr)
        except OSError as exc:
            self.sent -= 1
            self.errors += 1
            if self.errors == 1:
                _log.warning('IWG1: send to %s:%d failed: %s', self.host, self.port, exc)
            return False
        self._last_t = sample['t']
        self.last_line = line
        return True

    def _run(self) -> None:
        # Polled ten times a period, so that a second is sent within 0.1 period of completing;
        # at most one packet a 0.9 period: a replay faster than real time still gets ~rate_hz.
        period = 1.0 / self.rate_hz
        last_sent = -math.inf
        while not self._stop.wait(0.1 * period):
            if time.monotonic() - last_sent < 0.9 * period:
                continue
            if self.send_once():
                last_sent = time.monotonic()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._sock.close()
