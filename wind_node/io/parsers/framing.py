"""Common parser interface for the serial drivers: buffering, counters, line framing.

Every parser is a :class:`StreamParser`. Its one entry point is::

    records = parser.feed(data, t_rx=None)   # bytes in, list of typed records out

``feed`` accepts any chunking of the byte stream (a frame split across reads is
reassembled) and never raises on any input: bad bytes are skipped and counted in
``parser.counters``. Records are ``NamedTuple``s in SI units (radians for angles,
except latitude/longitude in degrees and fields whose name ends in ``_deg``);
each carries ``t_rx`` (host receive time of the chunk that completed the frame,
s) and, where the device gives one, ``t_sample`` (device sample clock, s; NaN
when absent). :mod:`wind_node.io.parsers.stamping` maps ``t_sample`` to host time.

Counters (all parsers; extra parser-specific ones are listed in each module):

- ``bytes_rx``        bytes fed in
- ``frames_ok``       frames that passed framing + checksum and became a record
- ``checksum_errors`` frames whose checksum was wrong or missing (never emitted)
- ``resync_bytes``    bytes skipped while hunting for a frame start (garbage,
                      fragments of broken frames)
- ``unknown_ids``     valid frames of a type this parser does not decode
- ``length_errors``   valid frames whose length/field count does not fit the type
- ``parse_errors``    valid frames whose fields could not be decoded
- ``too_long``        frame starts with no end within the maximum length
- ``non_data``        valid frames that carry no data (e.g. command replies)
- ``internal_errors`` a bug in a decoder caught by the safety net (should stay 0)
- ``out_of_range``    valid frames carrying a value outside its physical range
                      (``wind_node.physics.limits``): that value is rejected (NaN in
                      the record, the frame's other values kept; the frame also counts
                      ``frames_ok``), or, for a time field such as the GPS week, the
                      whole frame is rejected (no record, not ``frames_ok``).
                      ``parser.rejected_fields`` counts the rejections by field.

Each frame ends in exactly one of frames_ok / checksum_errors / unknown_ids /
length_errors / parse_errors / too_long / non_data / out_of_range (whole frame).
"""

from __future__ import annotations

import binascii
import re
import time

from wind_node.physics.constants import DEG
from wind_node.physics.limits import LIMITS

__all__ = [
    "OutOfRange",
    "range_checks",
    "COUNTER_NAMES",
    "StreamParser",
    "LineParser",
    "xor8",
    "crc16_xmodem",
    "nmea_wrap",
    "ParseError",
]

COUNTER_NAMES = (
    "bytes_rx",
    "frames_ok",
    "checksum_errors",
    "resync_bytes",
    "unknown_ids",
    "length_errors",
    "parse_errors",
    "too_long",
    "non_data",
    "internal_errors",
    "out_of_range",
)


class ParseError(ValueError):
    """A frame passed its checksum but a field could not be decoded."""


class OutOfRange(ValueError):
    """A frame passed its checksum but a field that the whole frame depends on (a time field)
    is outside its physical range: the frame is rejected (``out_of_range``)."""

    def __init__(self, field: str, value: object) -> None:
        super().__init__(f"{field} = {value!r} out of range")
        self.field = field


def range_checks(record_cls: type, fields: dict[str, str]) -> tuple:
    """Compiled range checks of a record class: ``fields`` maps a record field to the name of
    its range in ``wind_node.physics.limits.LIMITS`` (the record's unit must be the table's).
    Stored as ``record_cls._checks``; :meth:`StreamParser._ranged` applies them."""
    out = []
    for f, name in fields.items():
        lim = LIMITS[name]
        out.append((record_cls._fields.index(f), f, float(lim.lo), float(lim.hi)))
    record_cls._checks = tuple(out)
    return record_cls._checks


def xor8(data: bytes) -> int:
    """8-bit XOR of all bytes (the NMEA checksum), without a per-byte Python loop."""
    n = len(data)
    if n == 0:
        return 0
    x = int.from_bytes(data, "little")
    k = 8
    while k < 8 * n:
        k <<= 1
    # Fold the big integer in halves; every half is a whole number of bytes.
    while k > 8:
        k >>= 1
        x = (x >> k) ^ (x & ((1 << k) - 1))
    return x


def crc16_xmodem(data: bytes) -> int:
    """CRC-16/XMODEM (poly 0x1021, init 0), as VectorNav's 4-digit checksum."""
    return binascii.crc_hqx(data, 0)


def nmea_wrap(body: str | bytes, crc16: bool = False) -> bytes:
    """``$body*hh\\r\\n`` with the XOR checksum (or ``*hhhh`` CRC-16/XMODEM)."""
    b = body.encode("ascii") if isinstance(body, str) else bytes(body)
    if crc16:
        return b"$" + b + b"*%04X\r\n" % crc16_xmodem(b)
    return b"$" + b + b"*%02X\r\n" % xor8(b)


class StreamParser:
    """Base class: byte buffer, counters and the never-raise guarantee.

    Subclasses implement ``_scan(buf, out, t_rx)`` which looks for frames in
    ``buf`` starting at ``self._pos``, appends records to ``out``, advances
    ``self._pos`` past every byte it has finished with (frame or garbage) and
    returns when it needs more data. ``sync`` is the frame start byte used by
    the safety net to skip ahead if a subclass raises.
    """

    sync: bytes = b"$"
    extra_counters: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES + self.extra_counters, 0)
        #: rejections by record field (``out_of_range`` counts frames)
        self.rejected_fields: dict[str, int] = {}
        self._buf = bytearray()
        self._pos = 0

    # -- public API --------------------------------------------------------------
    def feed(self, data: bytes, t_rx: float | None = None) -> list:
        """Add received bytes; return the records completed by them (maybe [])."""
        out: list = []
        if t_rx is None:
            t_rx = time.time()
        try:
            n = len(data)
            self._buf += data
        except TypeError:  # not bytes-like: nothing to parse, still never raise
            self.counters["internal_errors"] += 1
            return out
        self.counters["bytes_rx"] += n
        buf = self._buf
        self._pos = 0
        failed_at = -1
        while True:
            try:
                self._scan(buf, out, t_rx)
                break
            except Exception:  # safety net: a decoder bug must not kill the read loop
                self.counters["internal_errors"] += 1
                # Scanners advance past a frame before decoding it, so retry from
                # there; if the same position fails again, skip to the next sync.
                if self._pos == failed_at:
                    nxt = self._find(buf, self._pos + 1, len(buf))
                    nxt = len(buf) if nxt < 0 else nxt
                    self.counters["resync_bytes"] += nxt - self._pos
                    self._pos = nxt
                failed_at = self._pos
        if self._pos:
            del buf[: self._pos]
            self._pos = 0
        return out

    def flush(self) -> int:
        """End of stream: discard the incomplete tail (counted as resync bytes)."""
        n = len(self._buf)
        self.counters["resync_bytes"] += n
        self._buf.clear()
        return n

    def reset_counters(self) -> None:
        for k in self.counters:
            self.counters[k] = 0
        self.rejected_fields.clear()

    def _ranged(self, rec):
        """``rec`` with every value outside its physical range (the class's ``_checks``) set to
        NaN, counted; NaN (a missing value) passes. No numpy: one frame at a time."""
        checks = getattr(rec, "_checks", None)
        if not checks:
            return rec
        bad = None
        for i, name, lo, hi in checks:
            v = rec[i]
            if not lo <= v <= hi and v == v:  # +-inf and huge values fail, NaN passes
                if bad is None:
                    bad = {}
                bad[name] = NAN
        if bad is None:
            return rec
        self.counters["out_of_range"] += 1
        rf = self.rejected_fields
        for k in bad:
            rf[k] = rf.get(k, 0) + 1
        return rec._replace(**bad)

    def _reject(self, exc: OutOfRange) -> None:
        self.counters["out_of_range"] += 1
        self.rejected_fields[exc.field] = self.rejected_fields.get(exc.field, 0) + 1

    @property
    def pending(self) -> int:
        """Bytes buffered waiting for the rest of a frame."""
        return len(self._buf)

    def _find(self, buf: bytearray, a: int, b: int) -> int:
        """Index of the next frame start in ``buf[a:b]``, -1 if none."""
        return buf.find(self.sync, a, b)

    # -- subclass hook ------------------------------------------------------------
    def _scan(self, buf: bytearray, out: list, t_rx: float) -> None:  # pragma: no cover
        raise NotImplementedError


class LineParser(StreamParser):
    """``$<body>*<checksum>\\r\\n`` line framing shared by NMEA, VectorNav, PSCAN, NovAtel ASCII.

    A line starts at ``$`` and ends at LF (a CR before it is dropped), or at a
    CR directly followed by the next ``$`` (CR-only devices). Any other ``$``
    before the LF means the earlier start was a broken fragment: it is skipped
    and the scan restarts there. A line longer than ``max_len`` characters
    (``$`` to LF inclusive; NMEA's nominal limit is 82) counts ``too_long``.

    Subclasses set ``decoders``: a dict mapping the sentence key (see
    :meth:`_key`) to a method name taking ``(fields, t_rx)`` (from
    :meth:`_fields`: split on commas, ``fields[0]`` the address) and returning
    a record (counted ``frames_ok`` unless its class has ``non_data = True``),
    ``None`` for a frame the decoder counted itself (``non_data``,
    ``length_errors``, ...), or raising ValueError / IndexError (counted
    ``parse_errors``). Checksum rules: :meth:`_verify` (NMEA XOR here;
    VectorNav adds CRC-16, NovAtel uses CRC-32).
    """

    sync = b"$"
    #: the frame start character(s); more than one (NovAtel '#', '%') uses a regex search
    starts: bytes = b"$"
    max_len = 82
    decoders: dict[str, str] = {}
    #: a start character can also occur inside a line (NovAtel: '%' inside a header field); an
    #: inner one starts a new frame only when the line around it fails its checksum
    starts_inside_lines = False

    def __init__(self, max_len: int | None = None) -> None:
        super().__init__()
        if max_len is not None:
            if max_len < 8:
                raise ValueError(f"max_len must be >= 8, got {max_len}")
            self.max_len = int(max_len)
        self._dispatch = {k: getattr(self, v) for k, v in self.decoders.items()}
        self.sync = self.starts[:1]
        if len(self.starts) == 1:
            self._find = self._find_one
        else:
            self._re = re.compile(b"[" + re.escape(self.starts) + b"]")
            self._find = self._find_any

    def _find_one(self, buf: bytearray, a: int, b: int) -> int:
        return buf.find(self.sync, a, b)

    def _find_any(self, buf: bytearray, a: int, b: int) -> int:
        m = self._re.search(buf, a, b)
        return m.start() if m else -1

    def _fields(self, text: str) -> list:
        """Split a checked body into fields; ``[0]`` is the dispatch address."""
        return text.split(",")

    # NMEA: two hex digits (either case) = XOR of the body.
    def _verify(self, body: bytes, cs: bytes) -> bool:
        if len(cs) != 2:
            return False
        try:
            return int(cs, 16) == xor8(body)
        except ValueError:
            return False

    def _key(self, address: str) -> str:
        """Sentence key from the address field: talker-independent for standard
        sentences (``GPGGA`` -> ``GGA``), whole for proprietary ones (``PASHR``)."""
        if address[:1] == "P":
            return address
        return address[2:]

    def _scan(self, buf: bytearray, out: list, t_rx: float) -> None:
        c = self.counters
        n = len(buf)
        max_len = self.max_len
        find = self._find
        while True:
            pos = self._pos
            s = find(buf, pos, n)
            if s < 0:
                c["resync_bytes"] += n - pos
                self._pos = n
                return
            if s > pos:
                c["resync_bytes"] += s - pos
                self._pos = s
            # Search only within the maximum length: keeps garbage without LF linear.
            lim = s + max_len
            if lim > n:
                lim = n
            e = buf.find(b"\n", s + 1, lim)
            d = find(buf, s + 1, e if e >= 0 else lim)
            if d >= 0:  # a new start before this line ended
                if buf[d - 1] == 13:  # CR-only terminator: a complete line
                    self._pos = d
                    self._line(bytes(buf[s + 1 : d - 1]), out, t_rx)
                    continue
                if self.starts_inside_lines:
                    # a start character may sit inside a field (NovAtel's '%' in a header): the
                    # line from s is one frame when it ends within max_len and its checksum holds
                    if e < 0 and s + max_len > n:
                        return  # wait for the line end to decide
                    if e >= 0:
                        end = e - 1 if buf[e - 1] == 13 else e
                        line = bytes(buf[s + 1 : end])
                        star = line.rfind(b"*")
                        if star >= 0 and self._verify(line[:star], line[star + 1 :].rstrip()):
                            self._pos = e + 1
                            self._line(line, out, t_rx)
                            continue
                self._pos = d  # fragment of a broken line
                c["resync_bytes"] += d - s
                continue
            if e < 0:
                if s + max_len > n:
                    return  # wait for the rest of the line
                c["too_long"] += 1
                nxt = find(buf, lim, n)
                nxt = n if nxt < 0 else nxt
                c["resync_bytes"] += nxt - s
                self._pos = nxt
                continue
            self._pos = e + 1
            end = e - 1 if buf[e - 1] == 13 else e
            self._line(bytes(buf[s + 1 : end]), out, t_rx)

    def _line(self, line: bytes, out: list, t_rx: float) -> None:
        c = self.counters
        star = line.rfind(b"*")
        if star < 0 or not self._verify(line[:star], line[star + 1 :].rstrip()):
            c["checksum_errors"] += 1
            return
        try:
            fields = self._fields(line[:star].decode("ascii"))
            fn = self._dispatch.get(self._key(fields[0]))
            if fn is None:
                c["unknown_ids"] += 1
                return
            rec = fn(fields, t_rx)
        except OutOfRange as exc:
            self._reject(exc)
            return
        except (ValueError, IndexError, OverflowError):
            c["parse_errors"] += 1
            return
        if rec is not None:
            rec = self._ranged(rec)
            if not getattr(rec, "non_data", False):
                c["frames_ok"] += 1
            out.append(rec)


# -- field helpers shared by the ASCII decoders ---------------------------------------
NAN = float("nan")


def fnum(s: str) -> float:
    """Float field; empty -> NaN (a missing value, as nmea_navsat_driver)."""
    return float(s) if s else NAN


def frad(s: str) -> float:
    """Angle field in degrees -> rad; empty -> NaN."""
    return float(s) * DEG if s else NAN


def inum(s: str, default: int = -1) -> int:
    """Integer field; empty -> ``default``."""
    return int(s) if s else default


def fmt_num(x: float, decimals: int) -> str:
    """Format a number for an ASCII field; NaN -> empty field."""
    if x != x:
        return ""
    return f"{x:.{decimals}f}"
