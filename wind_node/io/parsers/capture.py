"""Raw serial capture: every received byte with its host receive time.

File format (``.wcap``, little-endian)::

    magic   8 bytes  b"WCCAP\\x00\\x01\\n"   (format version 1)
    hlen    uint32   length of the JSON metadata that follows
    meta    hlen bytes, UTF-8 JSON object (e.g. {"source": "aimms", "port": ..., "baud": ...})
    records, repeated to end of file:
        t_rx   float64  host receive time of the chunk, s (time.time() unless given)
        n      uint32   chunk length
        data   n bytes  exactly as read from the port

The writer writes each record with one unbuffered ``write`` (so the bytes are in
the operating system as soon as they arrive: a crash of the process loses
nothing) and ``fsync``s at least every ``fsync_interval_s`` (1 s) while data
flows, and on close. A reader keeps every complete record of a truncated file
(e.g. after power loss) and reports the incomplete tail (``truncated``,
``trailing_bytes``). :func:`replay` feeds a capture through a callback at the
recorded timing (optionally scaled) or as fast as possible, so the same parser
sees the same bytes with the same receive times.
"""

from __future__ import annotations

import json
import os
import struct
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from wind_node.io.parsers.pacing import Pacer

if TYPE_CHECKING:
    from wind_node.io.parsers.framing import StreamParser

__all__ = [
    "MAGIC",
    "CaptureWriter",
    "CaptureReader",
    "read_capture",
    "replay",
    "parse_capture",
    "CaptureError",
]

MAGIC = b"WCCAP\x00\x01\n"
_REC = struct.Struct("<dI")
_HLEN = struct.Struct("<I")
MAX_CHUNK = 1 << 24  # a larger record length means a corrupt file


class CaptureError(ValueError):
    """Not a capture file, or its header is damaged."""


class CaptureWriter:
    """Append-only capture writer. Use as a context manager or call :meth:`close`.

    ``write(data, t_rx=None)`` stores one chunk (``t_rx`` defaults to ``time.time()``).
    """

    def __init__(
        self, path: str | os.PathLike, meta: dict[str, Any] | None = None, fsync_interval_s: float = 1.0
    ) -> None:
        self.path = os.fspath(path)
        self.fsync_interval_s = float(fsync_interval_s)
        hdr = json.dumps(meta or {}, sort_keys=True).encode("utf-8")
        self._f = open(self.path, "wb", buffering=0)
        self._f.write(MAGIC + _HLEN.pack(len(hdr)) + hdr)
        self._last_sync = time.monotonic()
        self._dirty = False
        self.bytes_written = 0
        self.records_written = 0

    def write(self, data: bytes, t_rx: float | None = None) -> None:
        if self._f is None:
            raise ValueError(f"capture {self.path} is closed")
        if not data:
            return
        if t_rx is None:
            t_rx = time.time()
        self._f.write(_REC.pack(t_rx, len(data)) + bytes(data))
        self.bytes_written += len(data)
        self.records_written += 1
        self._dirty = True
        now = time.monotonic()
        if now - self._last_sync >= self.fsync_interval_s:
            self.sync(now)

    def sync(self, now: float | None = None) -> None:
        """Force the written bytes to disk (also called by a 1 Hz timer if the owner has one)."""
        if self._f is not None and self._dirty:
            os.fsync(self._f.fileno())
            self._dirty = False
        self._last_sync = time.monotonic() if now is None else now

    def close(self) -> None:
        if self._f is not None:
            self.sync()
            self._f.close()
            self._f = None

    def __enter__(self) -> CaptureWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CaptureReader:
    """Iterate ``(t_rx, data)`` chunks of a capture file.

    After iterating: ``truncated`` (bool) and ``trailing_bytes`` (bytes of the
    incomplete final record that were not returned), ``records`` (count).
    Raises :class:`CaptureError` for a file that is not a capture.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC) + _HLEN.size)
            if len(head) < len(MAGIC) + _HLEN.size or head[: len(MAGIC)] != MAGIC:
                raise CaptureError(f"{self.path}: not a windcomp capture (bad magic)")
            (hlen,) = _HLEN.unpack_from(head, len(MAGIC))
            raw = f.read(hlen)
            if len(raw) != hlen:
                raise CaptureError(f"{self.path}: capture header truncated")
            try:
                self.meta: dict[str, Any] = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise CaptureError(f"{self.path}: capture header is not JSON ({e})") from None
            self._data_start = f.tell()
        self.truncated = False
        self.trailing_bytes = 0
        self.records = 0

    def __iter__(self) -> Iterator[tuple[float, bytes]]:
        self.truncated = False
        self.trailing_bytes = 0
        self.records = 0
        with open(self.path, "rb") as f:
            f.seek(self._data_start)
            while True:
                h = f.read(_REC.size)
                if not h:
                    return
                if len(h) < _REC.size:
                    self._trunc(len(h))
                    return
                t, n = _REC.unpack(h)
                if n > MAX_CHUNK:
                    self._trunc(len(h) + len(f.read()))  # corrupt length: stop here
                    return
                data = f.read(n)
                if len(data) < n:
                    self._trunc(len(h) + len(data))
                    return
                self.records += 1
                yield t, data

    def _trunc(self, n: int) -> None:
        self.truncated = True
        self.trailing_bytes = n


def read_capture(path: str | os.PathLike) -> tuple[list[tuple[float, bytes]], CaptureReader]:
    """All chunks of a capture and its reader (for ``meta``, ``truncated``)."""
    r = CaptureReader(path)
    return list(r), r


def replay(
    source: str | os.PathLike | CaptureReader,
    callback: Callable[[float, bytes], Any],
    realtime: bool = False,
    rate: float = 1.0,
    sleep: Callable[[float], Any] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
) -> CaptureReader:
    """Call ``callback(t_rx, data)`` for every chunk of a capture, in order.

    ``realtime``: reproduce the recorded intervals divided by ``rate`` (2.0 =
    twice as fast; ``pacing.Pacer``), else as fast as possible. ``t_rx`` passed on is the recorded
    receive time. Returns the reader (``records``, ``truncated``).
    """
    if not rate > 0:
        raise ValueError(f"replay rate must be > 0, got {rate}")
    reader = source if isinstance(source, CaptureReader) else CaptureReader(source)
    pacer = Pacer(rate, unit=1.0, clock=clock, sleep=sleep) if realtime else None
    for t, data in reader:
        if pacer is not None:
            pacer.wait(t)
        callback(t, data)
    return reader


def parse_capture(
    source: str | os.PathLike | CaptureReader, parser: StreamParser
) -> tuple[list, CaptureReader]:
    """Run a capture through ``parser`` (a StreamParser) as fast as possible;
    returns (records, reader). The parser's counters hold the statistics."""
    out: list = []
    reader = replay(source, lambda t, d: out.extend(parser.feed(d, t)))
    return out, reader
