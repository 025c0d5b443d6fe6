"""Vectorised rosbag2/MCAP reader: a whole topic at once as numpy columns.

The summary section's ChunkIndex records locate every chunk and its MessageIndex records;
those give (log time, offset) of each message of a channel as one array. Chunks are decompressed
in batches of about ``BATCH_BYTES`` and all messages of a channel in a batch are decoded by
``msgs_adapters.cdr`` in one go. Without indexes (unchunked files, files without a summary when
``allow_truncated``) the records are walked one by one: still correct, slower.

Each topic's columns are those of ``cdr.decode`` plus ``log_time_ns`` (int64, the MCAP log time;
equal to ``stamp_ns`` in bags this project writes, the receive time in ``ros2 bag record``
bags), ordered by log time (stable: equal stamps keep their recorded order, none is dropped).
"""

from __future__ import annotations

import logging
import math
import os
import stat
import struct
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from msgs_adapters import cdr
from wind_node.io.bag import records as rec
from wind_node.io.bag.errors import BagError
from wind_node.io.bag.metadata import parse_qos_yaml, read_metadata

BATCH_BYTES = 16 << 20  # uncompressed chunk data decoded at once: speed vs peak memory
_OP_LENGTH = np.dtype([('op', 'u1'), ('length', '<u8')])  # start of every record
_MAX_TIME = 2**63 - 1
_CRC_AT = rec.RECORD_PREFIX + 24  # the chunk record's uncompressed_crc (after 3 u64)
log = logging.getLogger('wind_node.io.bag')


class DamagedChunk(NamedTuple):
    """A chunk whose content cannot be trusted (CRC mismatch, broken compression, index that
    does not match its data): its messages are skipped, the others read as usual."""

    path: str
    offset: int
    start_ns: int  # log time of its first and last message (from the chunk index)
    end_ns: int
    reason: str

    def line(self) -> str:
        """The one-line warning: which file, where, why, and the span of log time lost."""
        t0 = time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(self.start_ns / 1e9))
        return (
            f'{self.path}: damaged chunk at offset {self.offset} ({self.reason}): skipped '
            f'its messages logged {self.start_ns} to {self.end_ns} ns ({t0} UTC, '
            f'{(self.end_ns - self.start_ns) / 1e9:.3f} s)'
        )


@dataclass
class ChunkRef:
    """A chunk of an MCAP file: where its record and its message indexes are (file offsets)."""

    offset: int
    length: int
    start: int
    end: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    data_offset: int  # file offset of the compressed data
    index_offsets: dict[int, int] | None  # channel id -> MessageIndex offset; None: no index
    index_end: int  # end of its message indexes (= offset + length without any)
    crc: int = -1  # CRC32 of the uncompressed data (0: none written; -1: in the record)


@dataclass
class McapSource:
    """The parsed layout of one MCAP file."""

    path: Path
    schemas: dict[int, rec.Schema] = field(default_factory=dict)
    channels: dict[int, rec.Channel] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    loose: list[tuple[int, int]] = field(default_factory=list)  # (offset, length) of messages
    statistics: rec.Statistics | None = None
    complete: bool = True  # False: no valid footer (read with allow_truncated)
    size: int = 0
    fd: int = -1
    damaged: dict[int, DamagedChunk] = field(default_factory=dict)  # by chunk offset
    summary_damaged: bool = False  # its summary failed its CRC: read from the data section
    header_repaired: bool = False  # its Header's length field was damaged (read around)
    metadata_index: list[tuple[int, int, str]] = field(default_factory=list)  # offset, length, name

    def mark_damaged(self, chunk: ChunkRef, reason: str) -> None:
        """Note ``chunk`` as damaged and warn once (logging: on stderr without a handler)."""
        if chunk.offset not in self.damaged:
            d = DamagedChunk(str(self.path), chunk.offset, chunk.start, chunk.end, reason)
            self.damaged[chunk.offset] = d
            log.warning(d.line())

    def pread(self, length: int, offset: int) -> bytes:
        data = os.pread(self.fd, length, offset)
        if len(data) != length:
            raise BagError(f'{self.path}: file ends inside a record at offset {offset}')
        return data

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def truncated_error(path: Path) -> BagError:
    in_bag = (path.parent / 'metadata.yaml').exists() or path.stem.rsplit('_', 1)[0] == path.parent.name
    return BagError(
        f'{path}: truncated MCAP file (no valid footer; was the recorder killed?); '
        f'run `windcomp recover {path.parent if in_bag else path}`'
    )


def open_source(path: Path, allow_truncated: bool = False) -> McapSource:
    """Parse the layout of the MCAP file ``path`` (its summary, else a record scan)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError as exc:
        raise BagError(f'{path}: cannot open ({exc.strerror})') from None
    mode = os.fstat(fd)
    if not stat.S_ISREG(mode.st_mode):  # a directory opens fine and fails at the first read
        os.close(fd)
        kind = 'a directory' if stat.S_ISDIR(mode.st_mode) else 'not a regular file'
        raise BagError(f'{path}: {kind}, not an MCAP file')
    src = McapSource(Path(path), size=mode.st_size, fd=fd)
    try:
        _parse_layout(src, allow_truncated)
    except OSError as exc:  # an I/O error of the disk
        src.close()
        raise BagError(f'{path}: cannot read ({exc.strerror or exc})') from None
    except BaseException:
        src.close()
        raise
    return src


def header_end(fd: int, size: int) -> tuple[int, bool] | None:
    """(byte offset of the data section, whether the Header record's length field was damaged)
    of the MCAP file open as ``fd`` of ``size`` bytes; None when it has no Header record.

    A length that cuts the Header's two strings (profile, library), or leads past the end of
    the file or to no record (a flipped bit), is replaced by the one the strings give, when that
    leads to a record. (A longer one that leads to a record is kept: later MCAP versions may
    add fields.)
    """
    body = 8 + rec.RECORD_PREFIX
    head = os.pread(fd, body + 4, 0)
    if len(head) < body or head[:8] != rec.MAGIC or head[8] != rec.OP_HEADER:
        return None

    def leads_to_record(end: int) -> bool:
        if end >= size:
            return end == size  # a file cut right after its header
        op = os.pread(fd, 1, end)
        return op[0] in rec.KNOWN_OPCODES and op[0] != rec.OP_HEADER

    stored = body + int.from_bytes(head[9:17], 'little')
    derived = None
    if len(head) == body + 4:
        profile = int.from_bytes(head[body:], 'little')
        library = os.pread(fd, 4, body + 4 + profile) if body + 4 + profile < size else b''
        if len(library) == 4:
            derived = body + 8 + profile + int.from_bytes(library, 'little')
            if derived >= size or not leads_to_record(derived):
                derived = None
    if derived is not None and stored < derived:
        return derived, True
    if leads_to_record(stored):
        return stored, False
    if derived is not None and derived != stored:
        return derived, True
    return stored, False  # (past the end: a file cut inside its header)


def _parse_layout(src: McapSource, allow_truncated: bool) -> None:
    head = os.pread(src.fd, 8, 0)
    if len(head) < 8 or head[:8] != rec.MAGIC:
        raise BagError(f'{src.path}: not an MCAP file')
    found = header_end(src.fd, src.size)
    if found is None:
        raise truncated_error(src.path)
    data_start, src.header_repaired = found
    if src.header_repaired:
        log.warning(
            f'{src.path}: damaged MCAP header (its length field): read from the header\'s '
            f'strings; windcomp recover rewrites the file'
        )
    tail_size = rec.FOOTER_SIZE + len(rec.MAGIC)
    footer = b''
    if src.size >= data_start + tail_size:
        footer = os.pread(src.fd, tail_size, src.size - tail_size)
    if (
        len(footer) != tail_size
        or footer[-8:] != rec.MAGIC
        or footer[0] != rec.OP_FOOTER
        or int.from_bytes(footer[1:9], 'little') != 20
    ):
        if not allow_truncated:
            raise truncated_error(src.path)
        src.complete = False
        scan_file(src, data_start, src.size)
        return
    summary_start = int.from_bytes(footer[9:17], 'little')
    data_end = src.size - tail_size
    if summary_start:
        if not data_start <= summary_start <= data_end:
            raise BagError(f'{src.path}: corrupt MCAP footer')
        summary = src.pread(data_end - summary_start, summary_start)
        crc = int.from_bytes(footer[-12:-8], 'little')
        if crc and rec.crc32(summary + footer[:-12]) != crc:
            # damaged summary: the data section's own records are the truth
            log.warning(
                f'{src.path}: damaged MCAP summary (CRC mismatch): reading the data '
                f'section record by record'
            )
            src.summary_damaged = True
            scan_file(src, data_start, summary_start)
            return
        _parse_summary(src, summary)
    if not src.chunks or not src.channels:
        src.chunks.clear()
        scan_file(src, data_start, summary_start or data_end)


def _parse_summary(src: McapSource, data: bytes) -> None:
    pos = 0
    indexes = []
    while pos + rec.RECORD_PREFIX <= len(data):
        op, length = rec.record_at(data, pos)
        body = memoryview(data)[pos + rec.RECORD_PREFIX : pos + rec.RECORD_PREFIX + length]
        if len(body) != length:
            raise BagError(f'{src.path}: corrupt MCAP summary')
        if op == rec.OP_SCHEMA:
            schema = rec.parse_schema(body)
            src.schemas[schema.id] = schema
        elif op == rec.OP_CHANNEL:
            channel = rec.parse_channel(body)
            src.channels[channel.id] = channel
        elif op == rec.OP_CHUNK_INDEX:
            indexes.append(rec.parse_chunk_index(body))
        elif op == rec.OP_STATISTICS:
            src.statistics = rec.parse_statistics(body)
        elif op == rec.OP_METADATA_INDEX:
            try:
                src.metadata_index.append(rec.parse_metadata_index(body))
            except struct.error:  # only recover reads them: it then goes without
                pass
        pos += rec.RECORD_PREFIX + length
    for ci in indexes:
        if ci.message_index_length == 0:
            index, index_end = None, ci.chunk_start_offset + ci.chunk_length
        else:
            index = ci.message_index_offsets
            index_end = ci.chunk_start_offset + ci.chunk_length + ci.message_index_length
        prefix = rec.RECORD_PREFIX + rec.CHUNK_FIXED.size + 4 + len(ci.compression) + 8
        src.chunks.append(
            ChunkRef(
                ci.chunk_start_offset,
                ci.chunk_length,
                ci.message_start_time,
                ci.message_end_time,
                ci.compression,
                ci.compressed_size,
                ci.uncompressed_size,
                ci.chunk_start_offset + prefix,
                index,
                index_end,
            )
        )


def scan_file(src: McapSource, start: int, end: int) -> None:
    """Walk the records of ``src`` in [start, end).

    Collects schemas, channels, chunks (with the MessageIndex records right after them) and loose
    messages. Stops at DataEnd, at an unknown opcode or at a record running past ``end``.
    """
    pos = start
    last_chunk: ChunkRef | None = None
    clean_end = False
    while pos + rec.RECORD_PREFIX <= end:
        prefix = os.pread(src.fd, rec.RECORD_PREFIX, pos)
        op = prefix[0]
        length = int.from_bytes(prefix[1:9], 'little')
        nxt = pos + rec.RECORD_PREFIX + length
        if op not in rec.KNOWN_OPCODES or nxt > end:
            break
        if op == rec.OP_DATA_END:
            clean_end = True
            break
        if op == rec.OP_MESSAGE_INDEX and last_chunk is not None:
            channel = int.from_bytes(os.pread(src.fd, 2, pos + rec.RECORD_PREFIX), 'little')
            if last_chunk.index_offsets is None:
                last_chunk.index_offsets = {}
            last_chunk.index_offsets[channel] = pos
            last_chunk.index_end = nxt
        else:
            last_chunk = None
            if op == rec.OP_CHUNK:
                header = rec.parse_chunk_header(src.pread(min(length, 4096), pos + rec.RECORD_PREFIX))
                data_offset = pos + rec.RECORD_PREFIX + header.data_offset
                if data_offset + header.compressed_size > nxt:
                    break
                last_chunk = ChunkRef(
                    pos,
                    nxt - pos,
                    header.message_start_time,
                    header.message_end_time,
                    header.compression,
                    header.compressed_size,
                    header.uncompressed_size,
                    data_offset,
                    None,
                    nxt,
                    header.crc,
                )
                src.chunks.append(last_chunk)
            elif op == rec.OP_MESSAGE:
                src.loose.append((pos, nxt - pos))
            elif op in (rec.OP_SCHEMA, rec.OP_CHANNEL):
                body = src.pread(length, pos + rec.RECORD_PREFIX)
                add_definition(src, op, body)
        pos = nxt
    if last_chunk is not None and not clean_end:
        # Nothing complete after its indexes (a killed writer): they may be partial.
        last_chunk.index_offsets = None
    # Chunks that hold their own schemas/channels (as rosbags writes them) or lack an index.
    for chunk in src.chunks:
        if chunk.index_offsets is None or not set(chunk.index_offsets) <= set(src.channels):
            data = verified_chunk_data(src, chunk)
            if data is None:
                continue
            _, _, schemas, channels, _ = rec.scan_messages(data)
            for body in schemas:
                add_definition(src, rec.OP_SCHEMA, body)
            for body in channels:
                add_definition(src, rec.OP_CHANNEL, body)


def add_definition(src: McapSource, op: int, body: bytes) -> None:
    """A schema or channel record's body into ``src.schemas`` / ``src.channels`` (the reader's and
    ``recover``'s scan alike)."""
    if op == rec.OP_SCHEMA:
        schema = rec.parse_schema(body)
        src.schemas[schema.id] = schema
    else:
        channel = rec.parse_channel(body)
        src.channels[channel.id] = channel


def chunk_data(src: McapSource, chunk: ChunkRef) -> bytes | memoryview:
    """The uncompressed records of ``chunk``."""
    try:
        return rec.decompress(
            src.pread(chunk.compressed_size, chunk.data_offset), chunk.compression, chunk.uncompressed_size
        )
    except BagError as exc:
        raise BagError(f'{src.path}: chunk at offset {chunk.offset}: {exc}') from None


def verified_chunk_data(src: McapSource, chunk: ChunkRef) -> bytes | memoryview | None:
    """The uncompressed records of ``chunk`` checked against its CRC; None (and a warning) when
    the chunk is damaged."""
    if chunk.offset in src.damaged:
        return None
    try:
        data = chunk_data(src, chunk)
        crc = chunk.crc if chunk.crc >= 0 else int.from_bytes(src.pread(4, chunk.offset + _CRC_AT), 'little')
    except BagError as exc:
        src.mark_damaged(chunk, str(exc).rsplit(': ', 1)[-1])
        return None
    if crc and rec.crc32(data) != crc:
        src.mark_damaged(chunk, 'CRC mismatch')
        return None
    return data


def _scanned_entries(data: bytes | memoryview, wanted: set[int]) -> dict[int, np.ndarray]:
    """Index entries of the ``wanted`` channels from the records of a chunk's data."""
    ids, entries, _, _, _ = rec.scan_messages(data)
    return {ch: entries[ids == ch] for ch in wanted.intersection(ids.tolist())}


def chunk_entries(
    src: McapSource,
    chunk: ChunkRef,
    wanted: set[int],
    start: int,
    stop: int,
    space: memoryview | None = None,
) -> tuple[dict[int, np.ndarray], bytes | memoryview | None, bool, int]:
    """Index entries ((N, 2) uint64 log time, offset) of the ``wanted`` channels' messages in
    [start, stop), with the chunk's data, whether those are still compressed (no entries:
    data None) and the chunk's CRC (0: none). A damaged chunk gives no entries.

    ``space``: where to read the chunk record and its indexes (at least ``index_end - offset``
    bytes); the results then point into it. A message index that cannot be parsed is rebuilt
    from the chunk's (CRC-checked) data.
    """
    if chunk.offset in src.damaged:
        return {}, None, False, 0
    found: dict[int, np.ndarray] | None = None
    if chunk.index_offsets is not None:
        channels = wanted.intersection(chunk.index_offsets)
        if not channels:
            return {}, None, False, 0
        size = chunk.index_end - chunk.offset
        if space is None:
            blob: bytes | memoryview = src.pread(size, chunk.offset)
        else:
            blob = space[:size]
            if os.preadv(src.fd, [blob], chunk.offset) != size:
                raise BagError(f'{src.path}: file ends inside the chunk at offset {chunk.offset}')
        found = {}
        for channel in channels:
            try:
                cid, entries = rec.parse_message_index(blob, chunk.index_offsets[channel] - chunk.offset)
            except (IndexError, ValueError):
                found = None
                break
            if cid != channel:
                found = None
                break
            found[channel] = entries
        crc = int.from_bytes(blob[_CRC_AT : _CRC_AT + 4], 'little')
        rel = chunk.data_offset - chunk.offset
        data, compressed = memoryview(blob)[rel : rel + chunk.compressed_size], True
    if found is None:  # no index, or a broken one: from the verified content
        data, compressed, crc = verified_chunk_data(src, chunk), False, 0
        if data is None:
            return {}, None, False, 0
        found = _scanned_entries(data, wanted)
    if chunk.start < start or chunk.end >= stop:
        found = {ch: _in_range(e, start, stop) for ch, e in found.items()}
        found = {ch: e for ch, e in found.items() if len(e)}
    return found, (data if found else None), compressed, crc


def _entries_match_rows(
    buf: np.ndarray, channel: int, log_time: np.ndarray, offsets: np.ndarray
) -> np.ndarray:
    """Per index entry: True when it points at a Message record of ``channel`` with its log time
    inside ``buf``."""
    ok = (offsets >= 0) & (offsets + rec.MESSAGE_HEADER_SIZE <= buf.size)
    if not ok.any():
        return ok
    head = (
        cdr.gather(buf, np.where(ok, offsets, 0), rec.MESSAGE_HEADER_SIZE)
        .view(rec.MESSAGE_HEADER)
        .reshape(-1)
    )
    return ok & (head['op'] == rec.OP_MESSAGE) & (head['channel'] == channel) & (head['log_time'] == log_time)


def _entries_match(buf: np.ndarray, channel: int, entries: np.ndarray) -> bool:
    """True when every index entry points at a Message record of ``channel`` with its log time
    inside ``buf`` (a chunk's verified data)."""
    if not len(entries):
        return True
    return bool(_entries_match_rows(buf, channel, entries[:, 0], entries[:, 1].astype(np.int64)).all())


class _Batches:
    """Chunks gathered into batches of about BATCH_BYTES, decompressed into one buffer and
    decoded channel by channel. Both buffers are reused: fresh large allocations would cost
    a page fault per 4 KiB."""

    def __init__(
        self, src: McapSource, chan_topic: dict[int, str], sinks: dict[str, _Sink] | None, consume=None
    ) -> None:
        """``consume(channel, buf, parts)``: what to do with a batch's messages of a channel
        (default: decode them into ``sinks``)."""
        self.src, self.chan_topic, self.sinks = src, chan_topic, sinks
        # (not ``consume or self._decode``: a bound method kept on the instance is a reference
        # cycle, and each read's two ~5 MB buffers then waited for the cyclic collector: a
        # 2-h recording's `process` grew to 0.8 GB)
        self._consume = consume
        self.raw = np.empty(0, np.uint8)  # records and indexes as read from the file
        self.raw_pos = 0
        self.data = np.empty(0, np.uint8)  # uncompressed chunk records
        # (chunk, data, compressed?, CRC, {channel: entries}, (start, stop)) per chunk
        self.chunks: list[tuple] = []
        self.size = 0

    def add(self, chunk: ChunkRef, start: int, stop: int) -> None:
        need = chunk.index_end - chunk.offset
        if chunk.index_offsets is not None and self.raw_pos + need > self.raw.size:
            self.decode()
            if need > self.raw.size:
                self.raw = np.empty(max(need, BATCH_BYTES), np.uint8)
        space = memoryview(self.raw)[self.raw_pos :] if chunk.index_offsets is not None else None
        found, data, compressed, crc = chunk_entries(
            self.src, chunk, set(self.chan_topic), start, stop, space
        )
        if not found:
            return
        if space is not None:
            self.raw_pos += need
        self.chunks.append((chunk, data, compressed, crc, found, (start, stop)))
        self.size += chunk.uncompressed_size
        if self.size >= BATCH_BYTES:
            self.decode()

    def decode(self) -> None:
        """Decompress the batch's chunks, check each one's CRC and index (a damaged chunk is
        skipped with a warning, a wrong index rebuilt from the data), decode per channel."""
        if not self.chunks:
            return
        if self.data.size < self.size:
            self.data = np.empty(max(self.size, BATCH_BYTES), np.uint8)
        view, pos = memoryview(self.data), 0
        kept = []  # (base offset, chunk, {channel: entries}, (start, stop)) of the good chunks
        for chunk, data, compressed, crc, found, span in self.chunks:
            out = view[pos : pos + chunk.uncompressed_size]
            try:
                if compressed:
                    rec.decompress_into(data, chunk.compression, out)
                else:
                    out[:] = data
            except BagError as exc:
                self.src.mark_damaged(chunk, str(exc))
                continue
            if crc and rec.crc32(out) != crc:
                self.src.mark_damaged(chunk, 'CRC mismatch')
                continue
            kept.append((pos, chunk, found, span))
            pos += chunk.uncompressed_size
        buf = self.data[:pos]
        # One check a channel over the batch that every index entry points at a Message record
        # of its channel and log time; a chunk that fails has its entries rebuilt from its data.
        wrong = set()
        for channel in {ch for _, _, found, _ in kept for ch in found}:
            parts = [
                (i, base, found[channel]) for i, (base, _, found, _) in enumerate(kept) if channel in found
            ]
            entries = np.concatenate([e for _, _, e in parts])
            offsets = entries[:, 1].astype(np.int64) + np.repeat(
                np.array([b for _, b, _ in parts], np.int64), [len(e) for _, _, e in parts]
            )
            ok = _entries_match_rows(buf, channel, entries[:, 0], offsets)
            if not ok.all():
                owner = np.repeat(np.array([i for i, _, _ in parts]), [len(e) for *_, e in parts])
                wrong.update(np.unique(owner[~ok]).tolist())
        entries_of: dict[int, list[tuple[int, np.ndarray]]] = {}
        for i, (base, chunk, found, (start, stop)) in enumerate(kept):
            if i in wrong:  # verified data, wrong index: the content is the truth
                found = _scanned_entries(buf[base : base + chunk.uncompressed_size], set(found))
                found = {ch: _in_range(e, start, stop) for ch, e in found.items()}
            for channel, e in found.items():
                if len(e):
                    entries_of.setdefault(channel, []).append((base, e))
        consume = self._consume or self._decode
        for channel, parts in entries_of.items():
            consume(channel, buf, parts)
        self.chunks, self.size, self.raw_pos = [], 0, 0

    def _decode(self, channel: int, buf: np.ndarray, parts: list) -> None:
        _decode_messages(self.src, channel, buf, parts, self.sinks[self.chan_topic[channel]])


def _raw_stamps(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Header stamps (ns) of the Message records at ``offsets`` of ``buf``: the first
    builtin_interfaces/Time after the 4-byte CDR encapsulation, either byte order."""
    at = offsets + rec.MESSAGE_HEADER_SIZE
    little = (cdr.gather(buf, at + 1, 1).view(np.uint8).reshape(-1) & 1).astype(bool)
    raw = cdr.gather(buf, at + 4, 8).view(np.uint8).reshape(-1, 8)
    le = raw.view(np.dtype([('sec', '<i4'), ('nsec', '<u4')])).reshape(-1)
    be = raw.view(np.dtype([('sec', '>i4'), ('nsec', '>u4')])).reshape(-1)
    sec = np.where(little, le['sec'], be['sec']).astype(np.int64)
    nsec = np.where(little, le['nsec'], be['nsec']).astype(np.int64)
    return sec * 1_000_000_000 + nsec


def _in_range(entries: np.ndarray, start: int, stop: int) -> np.ndarray:
    t = entries[:, 0]
    keep = (t >= start) & (t < stop)
    return entries if keep.all() else entries[keep]


# ---------------------------------------------------------------------------------- the bag


def resolve_files(path: str | os.PathLike) -> tuple[Path | None, list[Path]]:
    """(bag directory or None for a bare file, its MCAP files)."""
    bag_dir, files, _ = _resolve(path)
    return bag_dir, files


def _resolve(path: str | os.PathLike) -> tuple[Path | None, list[Path], dict | None]:
    """(bag directory or None, its MCAP files, its metadata or None without a metadata.yaml)."""
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or directory')
    if p.is_file():
        if p.name == 'metadata.yaml':
            p = p.parent
        else:
            return None, [p], None
    # any entry of that name (a directory, a dangling link) is the bag's metadata: it fails
    # with its reason rather than being passed over
    if os.path.lexists(p / 'metadata.yaml'):
        info = read_metadata(p)
        files = [p / Path(name).name for name in info['relative_file_paths']]
        missing = [str(f) for f in files if not f.exists()]
        if missing:
            raise BagError(f'{p}: storage file(s) missing: {", ".join(missing)}')
        listed = {f.name for f in files}
        unlisted = sorted(f.name for f in p.glob('*.mcap') if f.name not in listed)
        if unlisted:  # rosbag2 reads what metadata.yaml lists; a file beside it is not silently part
            log.warning(
                '%s: %s not listed in metadata.yaml: not read (rosbag2 reads only the listed files)',
                p,
                ', '.join(unlisted),
            )
        return p, files, info
    files = sorted(p.glob('*.mcap'))
    if not files:
        raise BagError(f'{p}: not a rosbag2 bag (no metadata.yaml and no .mcap file)')
    return p, files, None


class Window(NamedTuple):
    """Data of one time window: ``columns`` cover [start_ns - margin, stop_ns + margin)."""

    start_ns: int
    stop_ns: int
    columns: dict[str, cdr.Columns]


class BagReader:
    """An open bag (directory or bare ``.mcap``); use as a context manager.

    ``allow_truncated``: read what a killed writer left (complete records) instead of raising.
    """

    def __init__(self, path: str | os.PathLike, allow_truncated: bool = False) -> None:
        self.path = Path(path)
        _, files, metadata = _resolve(path)
        #: rosbag2's custom_data of metadata.yaml ({} without one)
        self.custom_data: dict[str, str] = dict((metadata or {}).get('custom_data') or {})
        self.sources: list[McapSource] = []
        self._channels: dict[str, list[tuple[McapSource, rec.Channel]]] = {}
        self._time_range: tuple[int, int] | None = None
        #: {topic: msgtype} of every topic in the bag
        self.topics: dict[str, str] = {}
        try:
            for file in files:
                self.sources.append(open_source(file, allow_truncated))
            for src in self.sources:
                for channel in src.channels.values():
                    self._channels.setdefault(channel.topic, []).append((src, channel))
            for topic, chans in self._channels.items():
                types = {_msgtype(src, ch) for src, ch in chans}
                if len(types) > 1:
                    raise BagError(f'{self.path}: topic {topic} has several types ' f'{sorted(types)}')
                self.topics[topic] = types.pop()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for src in self.sources:
            src.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -------------------------------------------------------------- information

    def message_counts(self) -> dict[str, int]:
        """Messages per topic (from the statistics or the indexes; a scan otherwise)."""
        counts = dict.fromkeys(self.topics, 0)
        for topic, chans in self._channels.items():
            for src, channel in chans:
                counts[topic] += _channel_count(src, channel.id)
        return counts

    def time_range(self) -> tuple[int, int]:
        """(first, last) log time in ns over all messages; (0, 0) for an empty bag."""
        if self._time_range is None:
            self._time_range = self._find_time_range()
        return self._time_range

    def _find_time_range(self) -> tuple[int, int]:
        starts, ends = [], []
        for src in self.sources:
            if src.statistics is not None and src.statistics.message_count:
                starts.append(src.statistics.message_start_time)
                ends.append(src.statistics.message_end_time)
            elif src.statistics is None:
                for chunk in src.chunks:
                    starts.append(chunk.start)
                    ends.append(chunk.end)
                if src.loose:
                    times = [int.from_bytes(src.pread(8, off + 15), 'little') for off, _ in src.loose]
                    starts.append(min(times))
                    ends.append(max(times))
        return (min(starts), max(ends)) if starts else (0, 0)

    def info(self) -> dict:
        """Summary of the bag: files, time range, per-topic type/count/QoS."""
        start, end = self.time_range()
        counts = self.message_counts()
        topics = {}
        for topic, chans in self._channels.items():
            src, channel = chans[0]
            try:
                qos = parse_qos_yaml(channel.metadata.get('offered_qos_profiles', ''))
            except BagError as exc:  # (its message names neither file nor topic)
                raise BagError(f'{src.path}: channel {topic}: {exc}') from None
            topics[topic] = {
                'type': self.topics[topic],
                'message_count': counts[topic],
                'offered_qos_profiles': qos,
            }
        compressions = sorted({c.compression or 'none' for s in self.sources for c in s.chunks})
        return {
            'path': str(self.path),
            'files': [str(s.path) for s in self.sources],
            'storage': 'mcap',
            'complete': all(s.complete for s in self.sources),
            'compression': compressions,
            'chunk_count': sum(len(s.chunks) for s in self.sources),
            'message_count': sum(counts.values()),
            'start_ns': start,
            'end_ns': end,
            'duration_s': (end - start) / 1e9,
            'size_bytes': sum(s.size for s in self.sources),
            'topics': topics,
            'custom_data': self.custom_data,
        }

    def stamp_lags(self, topics: Iterable[str] | None = None) -> dict[str, tuple[int, int, int, int]]:
        """{topic: (min, max of header stamp - log time, first, last stamp), ns} over the
        stamped ``topics`` (default all), from the stamps alone (no decoding); damaged chunks
        are skipped."""
        return self._scan_stamps(topics)[0]

    def _scan_stamps(
        self, topics: Iterable[str] | None, gap_ns: int | None = None
    ) -> tuple[dict[str, tuple[int, int, int, int]], dict[str, list[tuple[int, int]]]]:
        """(``stamp_lags``, {topic: spans of its stamps}): with ``gap_ns``, the (first, last)
        stamps of each run whose stamps lie at most ``gap_ns`` apart (else no spans)."""
        wanted = self._wanted(topics)
        out: dict[str, tuple[int, int, int, int]] = {}
        spans: dict[str, list[tuple[int, int]]] = {}
        for src in self.sources:
            chan = {
                ch.id: topic
                for topic in wanted
                for s, ch in self._channels[topic]
                if s is src and 'stamp_ns' in {c[0] for c in cdr.column_specs(self.topics[topic])}
            }
            if not chan:
                continue

            def note(channel, log_time, stamps, chan=chan):
                if not len(stamps):
                    return
                lag = stamps - log_time
                topic = chan[channel]
                got = (int(lag.min()), int(lag.max()), int(stamps.min()), int(stamps.max()))
                if topic in out:
                    old = out[topic]
                    got = (min(got[0], old[0]), max(got[1], old[1]), min(got[2], old[2]), max(got[3], old[3]))
                out[topic] = got
                if gap_ns is not None:
                    spans.setdefault(topic, []).extend(_spans(stamps, gap_ns))

            def consume(channel, buf, chunk_parts, note=note):
                entries = np.concatenate([e for _, e in chunk_parts])
                offsets = entries[:, 1].astype(np.int64) + np.repeat(
                    np.array([b for b, _ in chunk_parts], np.int64), [len(e) for _, e in chunk_parts]
                )
                note(channel, entries[:, 0].astype(np.int64), _raw_stamps(buf, offsets))

            batches = _Batches(src, chan, None, consume)
            for chunk in src.chunks:
                batches.add(chunk, 0, _MAX_TIME)
            batches.decode()
            if src.loose:
                data = b''.join(src.pread(length, off) for off, length in src.loose)
                ids, entries, _, _, _ = rec.scan_messages(data)
                buf = np.frombuffer(data, np.uint8)
                for channel in set(chan).intersection(ids.tolist()):
                    e = entries[ids == channel]
                    note(channel, e[:, 0].astype(np.int64), _raw_stamps(buf, e[:, 1].astype(np.int64)))
        return out, {topic: _merge_spans(s, gap_ns or 0) for topic, s in spans.items()}

    def _log_spans(self, topics: list[str], gap_ns: int) -> list[tuple[int, int]]:
        """Spans (first, last log time, ns) that hold every message of ``topics``, runs of log
        times at most ``gap_ns`` apart merged: from the chunk index, or from a chunk's message
        index when the chunk itself spans more than ``gap_ns`` (a lone far message in it)."""
        found: list[tuple[int, int]] = []
        for src in self.sources:
            wanted = {ch.id for topic in topics for s, ch in self._channels[topic] if s is src}
            if not wanted:
                continue
            for chunk in src.chunks:
                if chunk.index_offsets is not None and wanted.isdisjoint(chunk.index_offsets):
                    continue
                if chunk.end - chunk.start <= gap_ns:
                    found.append((chunk.start, chunk.end))
                    continue
                entries, _, _, _ = chunk_entries(src, chunk, wanted, 0, _MAX_TIME)
                for e in entries.values():
                    found.extend(_spans(e[:, 0].astype(np.int64), gap_ns))
            if src.loose:
                data = b''.join(src.pread(length, off) for off, length in src.loose)
                ids, entries, _, _, _ = rec.scan_messages(data)
                for channel in wanted.intersection(ids.tolist()):
                    found.extend(_spans(entries[ids == channel][:, 0].astype(np.int64), gap_ns))
        return _merge_spans(found, gap_ns)

    # -------------------------------------------------------------- reading

    def read(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> dict[str, cdr.Columns]:
        """Columns of every message of ``topics`` (default all) with log time in
        [start_ns, stop_ns) (ns; None: unbounded)."""
        wanted = self._wanted(topics)
        start = 0 if start_ns is None else max(0, int(start_ns))
        stop = _MAX_TIME if stop_ns is None else int(stop_ns)
        first, last = self.time_range()
        whole = start <= first and stop > last  # else the statistics overestimate the count
        sinks = {topic: _Sink(self.topics[topic], self._capacity(topic) if whole else 0) for topic in wanted}
        for src in self.sources:
            chan_topic = {ch.id: ch.topic for topic in wanted for s, ch in self._channels[topic] if s is src}
            if chan_topic:
                self._read_source(src, chan_topic, start, stop, sinks)
        return {topic: sinks.pop(topic).result() for topic in wanted}

    def _capacity(self, topic: str) -> int:
        """Messages of ``topic`` per the statistics (0 when some file has none)."""
        total = 0
        for src, channel in self._channels[topic]:
            if src.statistics is None:
                return 0
            total += src.statistics.channel_message_counts.get(channel.id, 0)
        return total

    def _wanted(self, topics: Iterable[str] | None) -> list[str]:
        if topics is None:
            wanted = list(self.topics)
        else:
            wanted = [topics] if isinstance(topics, str) else list(topics)
            missing = [t for t in wanted if t not in self.topics]
            if missing:
                raise BagError(
                    f'{self.path}: no topic {", ".join(missing)} in the bag '
                    f'(has {", ".join(sorted(self.topics)) or "none"})'
                )
        for topic in wanted:
            for src, channel in self._channels[topic]:
                _check_decodable(src, channel)
        return wanted

    def _read_source(
        self, src: McapSource, chan_topic: dict[int, str], start: int, stop: int, sinks: dict[str, _Sink]
    ) -> None:
        wanted = set(chan_topic)
        batches = _Batches(src, chan_topic, sinks)
        for chunk in src.chunks:
            # a chunk whose index names none of the channels holds none of them (a recording
            # read a few topics at a time: most chunks, skipped here at ~1 us each)
            if (
                chunk.end >= start
                and chunk.start < stop
                and (chunk.index_offsets is None or not wanted.isdisjoint(chunk.index_offsets))
            ):
                batches.add(chunk, start, stop)
        batches.decode()
        if src.loose:
            data = b''.join(src.pread(length, off) for off, length in src.loose)
            ids, entries, _, _, _ = rec.scan_messages(data)
            buf = np.frombuffer(data, np.uint8)
            for channel in wanted.intersection(ids.tolist()):
                sel = _in_range(entries[ids == channel], start, stop)
                if len(sel):
                    _decode_messages(src, channel, buf, [(0, sel)], sinks[chan_topic[channel]])


def _msgtype(src: McapSource, channel: rec.Channel) -> str:
    schema = src.schemas.get(channel.schema_id)
    if schema is None:
        raise BagError(f'{src.path}: channel {channel.topic} has no schema')
    return schema.name


def _check_decodable(src: McapSource, channel: rec.Channel) -> None:
    """Raise BagError unless the channel's messages are CDR of a type we can learn."""
    if channel.message_encoding != 'cdr':
        raise BagError(f'{channel.topic}: message encoding {channel.message_encoding!r} is not ' f'CDR')
    schema = src.schemas[channel.schema_id]
    if cdr.known_msgtype(schema.name):
        return
    if schema.encoding == 'ros2msg' and schema.data:
        try:
            cdr.register_msgdef(schema.name, schema.data.decode())
        except cdr.CdrError as exc:
            raise BagError(f'{channel.topic}: {exc}') from None
        if cdr.known_msgtype(schema.name):
            return
    raise BagError(
        f'{channel.topic}: unknown message type {schema.name!r} (no usable definition ' f'in the bag)'
    )


def _channel_count(src: McapSource, channel_id: int) -> int:
    if src.statistics is not None and channel_id in src.statistics.channel_message_counts:
        return src.statistics.channel_message_counts[channel_id]
    count = 0
    for chunk in src.chunks:
        if chunk.index_offsets is not None:
            if channel_id in chunk.index_offsets:
                off = chunk.index_offsets[channel_id]
                count += int.from_bytes(src.pread(4, off + rec.RECORD_PREFIX + 2), 'little') // 16
        else:
            data = verified_chunk_data(src, chunk)
            if data is not None:
                count += int(np.count_nonzero(rec.scan_messages(data)[0] == channel_id))
    for off, _ in src.loose:
        count += int.from_bytes(src.pread(2, off + rec.RECORD_PREFIX), 'little') == channel_id
    return count


def _decode_messages(
    src: McapSource, channel: int, buf: np.ndarray, parts: list[tuple[int, np.ndarray]], sink: _Sink
) -> None:
    """Decode the Message records at ``parts`` = [(batch base offset, entries), ...] into
    ``sink``."""
    entries = np.concatenate([e for _, e in parts]) if len(parts) > 1 else parts[0][1]
    offsets = entries[:, 1].astype(np.int64)
    if len(parts) > 1:
        offsets += np.repeat(np.array([base for base, _ in parts], np.int64), [len(e) for _, e in parts])
    else:
        offsets += parts[0][0]
    if offsets.size and (offsets.min() < 0 or offsets.max() + rec.MESSAGE_HEADER_SIZE > buf.size):
        raise BagError(f'{src.path}: message index points outside its chunk (corrupt file)')
    head = cdr.gather(buf, offsets, 9).view(_OP_LENGTH)
    if np.any(head['op'] != rec.OP_MESSAGE):
        raise BagError(f'{src.path}: message index does not match the chunk data (corrupt file)')
    payloads = cdr.Payloads(
        buf, offsets + rec.MESSAGE_HEADER_SIZE, head['length'].astype(np.int64) - rec.MESSAGE_FIXED
    )
    out = sink.slots(len(offsets))
    try:
        columns = cdr.decode(sink.msgtype, payloads, out=out)
    except cdr.CdrError as exc:
        raise BagError(f'{src.channels[channel].topic}: {exc}') from None
    sink.commit(columns, entries[:, 0])


class _Sink:
    """The columns of one topic being read. Numeric columns of fixed-layout types are
    preallocated for ``capacity`` messages (grown when short) and filled batch by batch;
    other types collect per-batch pieces."""

    def __init__(self, msgtype: str, capacity: int) -> None:
        self.msgtype = msgtype
        self.specs = cdr.column_specs(msgtype)
        self.string_col = cdr.string_column(msgtype)
        self.n = 0
        self.arrays: dict[str, np.ndarray] = {}
        self._allocate(capacity if self.specs else 0)
        self.strings: list[tuple[int, object]] = []  # (count, str or object array) per batch
        self.pieces: list[cdr.Columns] = []  # types without a fixed layout

    def _allocate(self, capacity: int) -> None:
        old = self.arrays
        self.arrays = {name: np.empty((capacity, *shape), dtype) for name, dtype, shape in self.specs}
        self.arrays['log_time_ns'] = np.empty(capacity, np.int64)
        for name, arr in old.items():
            self.arrays[name][: self.n] = arr[: self.n]

    def slots(self, k: int) -> dict[str, np.ndarray] | None:
        """Views of the next ``k`` rows of the numeric columns (None: no fixed layout)."""
        if not self.specs:
            return None
        capacity = len(self.arrays['log_time_ns'])
        if self.n + k > capacity:
            self._allocate(max(self.n + k, capacity * 3 // 2))
        return {name: arr[self.n : self.n + k] for name, arr in self.arrays.items()}

    def commit(self, columns: cdr.Columns, log_time: np.ndarray) -> None:
        k = len(log_time)
        if not self.specs:
            columns['log_time_ns'] = log_time.astype(np.int64)
            self.pieces.append(columns)
            return
        self.arrays['log_time_ns'][self.n : self.n + k] = log_time
        if self.string_col is not None:
            self.strings.append((k, columns[self.string_col]))
        self.n += k

    def result(self) -> cdr.Columns:
        """The columns, ordered by log time (stable)."""
        if not self.specs:
            return _merge(self.msgtype, self.pieces)
        n = self.n
        shrink = n < len(self.arrays['log_time_ns']) // 2
        columns: cdr.Columns = {}
        for name, arr in self.arrays.items():
            if name != 'log_time_ns':
                columns[name] = arr[:n].copy() if shrink else arr[:n]
        if self.string_col is not None:
            columns[self.string_col] = _merge_strings(self.strings)
        columns['log_time_ns'] = (
            self.arrays['log_time_ns'][:n].copy() if shrink else self.arrays['log_time_ns'][:n]
        )
        self.arrays = {}
        return _sort(columns)


def _merge_strings(parts: list[tuple[int, object]]) -> object:
    """One str when every batch gave the same one, else an object array."""
    if not parts:
        return ''
    if all(isinstance(v, str) for _, v in parts) and len({v for _, v in parts}) == 1:
        return parts[0][1]
    return np.concatenate([np.full(k, v, object) if isinstance(v, str) else v for k, v in parts])


def _sort(columns: cdr.Columns) -> cdr.Columns:
    """Reorder every column by log time (stable) unless already in order."""
    t = columns['log_time_ns']
    if len(t) > 1 and np.any(t[1:] < t[:-1]):
        order = np.argsort(t, kind='stable')
        for key, value in columns.items():
            if not isinstance(value, str):
                columns[key] = value[order]
    return columns


def _merge(msgtype: str, pieces: list[cdr.Columns]) -> cdr.Columns:
    """One topic's columns from per-batch pieces (types without a fixed layout)."""
    if not pieces:
        columns = cdr.empty_columns(msgtype)
        columns['log_time_ns'] = np.empty(0, np.int64)
        return columns
    sizes = [len(p['log_time_ns']) for p in pieces]
    columns = {}
    for key in pieces[0]:
        values = [p[key] for p in pieces]
        if any(isinstance(v, str) for v in values):
            columns[key] = _merge_strings(list(zip(sizes, values)))
        else:
            columns[key] = np.concatenate(values)
    return _sort(columns)


# ---------------------------------------------------------------------------- functions


def read_bag(
    path: str | os.PathLike,
    topics: Iterable[str] | None = None,
    start_ns: int | None = None,
    stop_ns: int | None = None,
    allow_truncated: bool = False,
) -> dict[str, cdr.Columns]:
    """``{topic: columns}`` of a bag directory or ``.mcap`` file (see the module docstring).

    ``topics``: names to read (default all); ``start_ns``/``stop_ns``: log-time range
    [start, stop) in ns. Raises ``BagError`` (one line) for a missing path, a file that is no
    bag, a truncated file (suggesting ``windcomp recover``) or an unknown message type.
    """
    with BagReader(path, allow_truncated) as reader:
        return reader.read(topics, start_ns, stop_ns)


def iter_windows(
    path: str | os.PathLike | BagReader,
    window_s: float = 60.0,
    topics: Iterable[str] | None = None,
    margin_s: float = 0.0,
    start_ns: int | None = None,
    stop_ns: int | None = None,
    allow_truncated: bool = False,
    by_stamp: bool = False,
) -> Iterator[Window]:
    """Yield ``Window(start_ns, stop_ns, columns)`` over consecutive windows of ``window_s``
    seconds (aligned on the first message), each with the messages in
    [start_ns - margin_s, stop_ns + margin_s): the margin lets a caller interpolate across
    window edges; a message lies in the core [start_ns, stop_ns) of exactly one window.
    A window with no message in it is skipped: after a gap the next one starts at the next
    message. Memory stays at about one window.

    ``by_stamp``: windows of header stamps (``stamp_ns``; the log time of a topic without one),
    whatever the log times: a recording whose log times are receive times, or differ from the
    stamps by any offset, still gives each window every message stamped in it. A first pass
    over the bag (stamps only) finds how far stamps and log times differ, per topic.

    ``path`` may be an open ``BagReader`` (its layout is not parsed again; it stays open).
    """
    _window_ns(window_s, margin_s)  # bad arguments raise here, before the bag is opened
    if isinstance(path, BagReader):
        yield from _windows(path, window_s, topics, margin_s, start_ns, stop_ns, by_stamp)
        return
    with BagReader(path, allow_truncated) as reader:
        yield from _windows(reader, window_s, topics, margin_s, start_ns, stop_ns, by_stamp)


def _window_ns(window_s: float, margin_s: float) -> tuple[int, int]:
    if not (window_s > 0 and margin_s >= 0) or not (math.isfinite(window_s) and math.isfinite(margin_s)):
        raise BagError(
            f'window_s must be a finite number > 0 and margin_s >= 0 (got ' f'{window_s}, {margin_s})'
        )
    return max(1, int(round(window_s * 1e9))), int(round(margin_s * 1e9))


class WindowPlan(NamedTuple):
    """What ``iter_windows`` reads: its windows' [start, stop) (ns), the topics, the margin and
    the stamp - log time range (ns) the reads widen by (see :func:`read_window`)."""

    windows: list[tuple[int, int]]
    wanted: list[str]
    margin_ns: int
    lags: dict
    lo: int
    hi: int


def plan_windows(
    reader: BagReader,
    window_s: float = 60.0,
    topics: Iterable[str] | None = None,
    margin_s: float = 0.0,
    start_ns: int | None = None,
    stop_ns: int | None = None,
    by_stamp: bool = False,
) -> WindowPlan:
    """The windows ``iter_windows`` yields (same arguments), without reading them: each can then
    be read by :func:`read_window`, in any order or thread (one ``BagReader`` may serve several
    threads: reads share nothing but the open files)."""
    window_ns, margin_ns = _window_ns(window_s, margin_s)
    wanted = reader._wanted(topics)
    first, last = reader.time_range()
    if not sum(reader.message_counts().values()):
        return WindowPlan([], wanted, margin_ns, {}, 0, 0)
    lo = hi = 0  # range of stamp - log time over the wanted topics, ns
    # a bag whose writer logged every message at its stamp says so: nothing to check
    trusted = reader.custom_data.get('log_time_is_stamp') == 'true'
    lags, stamp_spans = reader._scan_stamps(wanted, window_ns) if by_stamp and not trusted else ({}, {})
    if lags:
        lo = min(0, *(v[0] for v in lags.values()))
        hi = max(0, *(v[1] for v in lags.values()))
        if lo or hi:  # windows aligned on the first stamp, as on the first log time
            if len(lags) == len(wanted):
                first = min(v[2] for v in lags.values())
                last = max(v[3] for v in lags.values())
            else:
                first, last = first + lo, last + hi
    t0 = first if start_ns is None else int(start_ns)
    end = last + 1 if stop_ns is None else int(stop_ns)
    # Where data lie, in each topic's window time (read_window): stamps of the shifted topics,
    # log times of the others. Windows jump over the gaps between, so that one stamp of 0 or a
    # days-long pause costs no empty windows (a grid over 1970..now: 10^7 of them).
    by_stamp_topics = {t for t in lags if lags[t][:2] != (0, 0)} if (lo or hi) else set()
    spans = [s for t in by_stamp_topics for s in stamp_spans.get(t, [])]
    rest = [t for t in wanted if t not in by_stamp_topics]
    if rest:
        spans += reader._log_spans(rest, window_ns)
    spans = _merge_spans(spans, window_ns)
    windows = []
    i = 0
    while t0 < end:
        while i < len(spans) and spans[i][1] < t0:
            i += 1
        if i == len(spans):
            break
        if spans[i][0] >= t0 + window_ns:  # nothing in [t0, t0 + window): on to the next data
            t0 = spans[i][0]
            if t0 >= end:
                break
        t1 = min(t0 + window_ns, end)
        windows.append((t0, t1))
        t0 = t1
    return WindowPlan(windows, wanted, margin_ns, lags, lo, hi)


def _spans(times: np.ndarray, gap_ns: int) -> list[tuple[int, int]]:
    """(first, last) of each run of ``times`` whose neighbours lie at most ``gap_ns`` apart."""
    if not len(times):
        return []
    t = np.sort(times)
    cut = np.flatnonzero(np.diff(t) > gap_ns)
    starts = np.concatenate(([t[0]], t[cut + 1]))
    ends = np.concatenate((t[cut], [t[-1]]))
    return list(zip(starts.tolist(), ends.tolist()))


def _merge_spans(spans: list[tuple[int, int]], gap_ns: int) -> list[tuple[int, int]]:
    """``spans`` sorted, those at most ``gap_ns`` apart merged (keeps the list short)."""
    merged: list[tuple[int, int]] = []
    for a, b in sorted(spans):
        if merged and a - merged[-1][1] <= gap_ns:
            if b > merged[-1][1]:
                merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return merged


def read_window(reader: BagReader, plan: WindowPlan, t0: int, t1: int) -> Window:
    """The ``Window`` of ``plan`` that covers [t0, t1)."""
    margin_ns, lags, lo, hi = plan.margin_ns, plan.lags, plan.lo, plan.hi
    columns = reader.read(plan.wanted, t0 - margin_ns - hi, t1 + margin_ns - lo)
    if lo or hi:
        for topic, cols in columns.items():
            if topic in lags and lags[topic][:2] != (0, 0):
                s = cols['stamp_ns']
                cols = _select(cols, (s >= t0 - margin_ns) & (s < t1 + margin_ns))
                columns[topic] = _by_stamp(cols)
            else:  # log-time topics: the window's own log-time range
                t = cols['log_time_ns']
                columns[topic] = _select(cols, (t >= t0 - margin_ns) & (t < t1 + margin_ns))
    return Window(t0, t1, columns)


def _windows(
    reader: BagReader,
    window_s: float,
    topics: Iterable[str] | None,
    margin_s: float,
    start_ns: int | None,
    stop_ns: int | None,
    by_stamp: bool,
) -> Iterator[Window]:
    """The windows of iter_windows from an open reader."""
    plan = plan_windows(reader, window_s, topics, margin_s, start_ns, stop_ns, by_stamp)
    for t0, t1 in plan.windows:
        yield read_window(reader, plan, t0, t1)


def _by_stamp(columns: cdr.Columns) -> cdr.Columns:
    """Columns reordered by header stamp (stable) unless already in order."""
    s = columns['stamp_ns']
    if len(s) > 1 and np.any(s[1:] < s[:-1]):
        order = np.argsort(s, kind='stable')
        columns = {k: (v if isinstance(v, str) else v[order]) for k, v in columns.items()}
    return columns


def _select(columns: cdr.Columns, keep: np.ndarray) -> cdr.Columns:
    if keep.all():
        return columns
    return {k: (v if isinstance(v, str) else v[keep]) for k, v in columns.items()}


def bag_topics(path: str | os.PathLike) -> dict[str, str]:
    """``{topic: msgtype}`` of a bag."""
    with BagReader(path, allow_truncated=True) as reader:
        return dict(reader.topics)


def bag_info(path: str | os.PathLike) -> dict:
    """Files, time range (ns and s), message counts and QoS per topic of a bag."""
    with BagReader(path, allow_truncated=True) as reader:
        return reader.info()
