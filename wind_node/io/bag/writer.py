"""Vectorised rosbag2/MCAP writer.

A bag is a directory holding ``metadata.yaml`` (rosbag2 version 9) and one ``<name>_0.mcap``
(profile ``ros2``, ``ros2msg`` schemas with the full concatenated message definition, ``cdr``
channels carrying rosbag2's ``offered_qos_profiles`` and ``topic_type_hash`` metadata), readable
by rosbags, the ``mcap`` reader, ``ros2 bag`` and Foxglove.

Messages wait in memory until a flush, which sorts all pending messages of all topics by log
time (stable: out-of-order and duplicate stamps are kept in their order) and writes them as
chunks of at most ``chunk_seconds`` of log time, each followed by its MessageIndex records. A
flush happens when ``chunk_seconds`` of wall time have passed since the previous one (checked on
every write and by ``poll``), when the pending data exceed ``max_pending_bytes``, and on
``close``; the file is fsync'ed at most once per ``chunk_seconds`` of wall time. A recorder that
is killed therefore loses at most the last ``chunk_seconds`` (plus the time between its
``poll`` calls); ``recover`` makes the rest readable.

For tidy chunks when writing a long recording offline, write it window by window (all topics of
a window, then the next window): each flush then interleaves the topics in time.
"""

from __future__ import annotations

import os
import shutil
import time
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from msgs_adapters import cdr
from msgs_adapters.topics import QosSpec, default_qos, qos_profiles_rosbag2, topic_spec
from wind_node.io.bag import records as rec
from wind_node.io.bag.errors import BagError, BagWriteError
from wind_node.io.bag.metadata import TopicInfo, bag_information, dump, qos_yaml, write_metadata

MAX_CHUNK_BYTES = 4 << 20  # uncompressed; a chunk also ends every chunk_seconds of log time
MAX_PENDING_BYTES = 64 << 20  # messages held before a flush, whatever the wall time
MAX_QUEUED_JOBS = 64  # chunks waiting for the I/O thread (bounds the memory they hold)
_MAX_TIME = 2**63 - 1


class McapFile:
    """Low-level MCAP file output: records, chunks, and the summary written by ``close``.

    Not thread-safe: ``BagWriter`` calls it from its one I/O thread only.
    """

    def __init__(self, path: Path, compression: str, library: str = 'windcomp') -> None:
        self.path = Path(path)
        self.compressor = rec.Compressor(compression)
        try:  # unbuffered: on a write error the file holds exactly what was written
            self._f = open(self.path, 'xb', buffering=0)
        except FileExistsError:
            raise BagError(f'{self.path} exists already; not overwriting') from None
        except OSError as exc:
            raise BagError(f'{self.path}: cannot create ({exc.strerror})') from None
        self._pos = 0
        self.good_end = 0  # end of the last complete record group (header, schema, chunk+index)
        self._write(rec.MAGIC + rec.header_record('ros2', library))
        self.good_end = self._pos
        self.schemas: dict[int, rec.Schema] = {}
        self.channels: dict[int, rec.Channel] = {}
        self.chunk_indexes: list[rec.ChunkIndex] = []
        self.stats = rec.Statistics(message_start_time=_MAX_TIME)
        self.metadata: list[tuple[int, int, str]] = []
        self._last_sync = time.monotonic()

    def _write(self, data: bytes | memoryview) -> None:
        """Write all of ``data`` (a raw file may take part of it at a time)."""
        view = memoryview(data).cast('B')
        while view.nbytes:
            n = self._f.write(view)
            self._pos += n
            view = view[n:]

    def truncate_to_good(self) -> None:
        """After a write error (full disk): close and cut the file back to its last complete
        record group, so that it holds only whole chunks (``recover`` completes it); the space
        of the partial record is freed. Errors are ignored (the disk may be gone)."""
        try:
            self._f.close()
        except OSError:
            pass
        try:
            os.truncate(self.path, self.good_end)
        except OSError:
            pass

    def add_schema(self, schema: rec.Schema) -> None:
        """Write a Schema record (before any channel that uses it)."""
        self._write(rec.schema_record(schema.id, schema.name, schema.encoding, schema.data))
        self.good_end = self._pos
        self.schemas[schema.id] = schema

    def add_channel(self, channel: rec.Channel) -> None:
        """Write a Channel record (before any of its messages)."""
        self._write(
            rec.channel_record(
                channel.id, channel.schema_id, channel.topic, channel.message_encoding, channel.metadata
            )
        )
        self.good_end = self._pos
        self.channels[channel.id] = channel

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """Write a Metadata record now (kept by ``recover`` if the file is cut later)."""
        offset = self._pos
        self._write(rec.metadata_record(name, values))
        self.good_end = self._pos
        self.metadata.append((offset, self._pos - offset, name))

    def write_chunk(
        self, data: np.ndarray, start: int, end: int, index: list[tuple[int, np.ndarray]]
    ) -> None:
        """Compress ``data`` (complete uint8 records) into a Chunk followed by its
        MessageIndexes; ``index``: (channel id, (N, 2) uint64 log time, offset) per channel,
        ``start``/``end``: first and last log time (ns)."""
        raw = data.data
        compressed = self.compressor(raw)
        prefix = rec.chunk_record_prefix(
            start, end, len(raw), rec.crc32(raw), self.compressor.name, len(compressed)
        )
        chunk_start = self._pos
        self._write(prefix)
        self._write(compressed)
        self._write_index(
            chunk_start,
            self._pos - chunk_start,
            start,
            end,
            index,
            len(compressed),
            len(raw),
            self.compressor.name,
        )

    def copy_chunk(
        self, record: bytes | memoryview, header: rec.ChunkHeader, index: list[tuple[int, np.ndarray]]
    ) -> None:
        """Append an existing complete Chunk record as it is, with fresh MessageIndexes."""
        chunk_start = self._pos
        self._write(record)
        self._write_index(
            chunk_start,
            len(record),
            header.message_start_time,
            header.message_end_time,
            index,
            header.compressed_size,
            header.uncompressed_size,
            header.compression,
        )

    def _write_index(
        self,
        chunk_start: int,
        chunk_length: int,
        start: int,
        end: int,
        index: list[tuple[int, np.ndarray]],
        compressed_size: int,
        uncompressed_size: int,
        compression: str,
    ) -> None:
        index_start = self._pos
        offsets: dict[int, int] = {}
        parts = []
        pos = index_start
        counts = self.stats.channel_message_counts
        n = 0
        for channel, entries in index:
            part = rec.message_index_record(channel, entries)
            offsets[channel] = pos
            pos += len(part)
            parts.append(part)
            counts[channel] = counts.get(channel, 0) + len(entries)
            n += len(entries)
        self._write(b''.join(parts))
        self.good_end = self._pos
        self.chunk_indexes.append(
            rec.ChunkIndex(
                start,
                end,
                chunk_start,
                chunk_length,
                offsets,
                pos - index_start,
                compression,
                compressed_size,
                uncompressed_size,
            )
        )
        self.stats.message_count += n
        self.stats.chunk_count += 1
        self.stats.message_start_time = min(self.stats.message_start_time, start)
        self.stats.message_end_time = max(self.stats.message_end_time, end)

    def sync(self, force: bool = False, interval: float = 1.0) -> None:
        """Hand written data to the OS; fsync when ``interval`` s passed since the last one."""
        now = time.monotonic()
        if force or now - self._last_sync >= interval:
            os.fsync(self._f.fileno())
            self._last_sync = now

    def close(self, metadata: dict[str, dict[str, str]]) -> None:
        """Write Metadata records, DataEnd, the summary section and the footer; close."""
        f = self._f
        for name, values in metadata.items():
            offset = self._pos
            self._write(rec.metadata_record(name, values))
            self.metadata.append((offset, self._pos - offset, name))
        self._write(rec.data_end_record())
        summary_start = self._pos
        stats = self.stats
        stats.schema_count = len(self.schemas)
        stats.channel_count = len(self.channels)
        stats.metadata_count = len(self.metadata)
        if not stats.message_count:
            stats.message_start_time = stats.message_end_time = 0
        groups = [
            (
                rec.OP_SCHEMA,
                [rec.schema_record(s.id, s.name, s.encoding, s.data) for s in self.schemas.values()],
            ),
            (
                rec.OP_CHANNEL,
                [
                    rec.channel_record(c.id, c.schema_id, c.topic, c.message_encoding, c.metadata)
                    for c in self.channels.values()
                ],
            ),
            (rec.OP_CHUNK_INDEX, [ci.record() for ci in self.chunk_indexes]),
            (rec.OP_METADATA_INDEX, [rec.metadata_index_record(*m) for m in self.metadata]),
            (rec.OP_STATISTICS, [stats.record()]),
        ]
        summary, offsets, pos = [], [], summary_start
        for op, parts in groups:
            if parts:
                blob = b''.join(parts)
                summary.append(blob)
                offsets.append(rec.summary_offset_record(op, pos, len(blob)))
                pos += len(blob)
        summary_offset_start = pos
        body = b''.join(summary) + b''.join(offsets)
        footer = rec.footer_prefix(summary_start, summary_offset_start)
        crc = rec.crc32(body + footer)
        self._write(body + footer + crc.to_bytes(4, 'little') + rec.MAGIC)
        self.sync(force=True)
        f.close()

    def abandon(self) -> None:
        """Close the file as it is (no summary): used when recovery fails half-way."""
        self._f.close()


@dataclass(frozen=True)
class BagTopic:
    """A topic of the bag being written (what ``add_topic`` returns)."""

    topic: str
    msgtype: str
    frame_id: str
    qos: tuple[dict, ...]
    channel_id: int


@dataclass
class _Block:
    """Pending messages of one channel: CDR payloads, log times (ns) and sequence numbers."""

    channel_id: int
    log_time: np.ndarray
    sequence: np.ndarray
    payloads: cdr.Payloads


@contextmanager
def remove_failed_output(path: str | os.PathLike) -> Iterator[None]:
    """Around a command that writes the bag ``path``: if the block fails, the bag it created
    is removed (a half-written output would only block the rerun). A path that existed before
    the block is never touched."""
    p = Path(path)
    existed = p.exists()
    try:
        yield
    except BaseException:
        if not existed and p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        raise


def copy_segments(
    src: np.ndarray, src_off: np.ndarray, lengths: np.ndarray, dst: np.ndarray, dst_off: np.ndarray
) -> None:
    """``dst[dst_off[i]:+lengths[i]] = src[src_off[i]:+lengths[i]]`` for every i, vectorised.

    Records of equal length move together as fixed-size items (one memcpy each).
    """
    if len(lengths) == 0:
        return
    if (lengths == lengths[0]).all():
        size = int(lengths[0])
        n = len(lengths)
        if src_off[0] == 0 and src.size >= n * size and (np.diff(src_off) == size).all():
            records = src[: n * size].view(np.dtype((np.void, size)))  # contiguous: no gather
        else:
            records = cdr.gather(src, src_off, size)
        cdr.scatter(dst, dst_off, records)
        return
    for length in np.unique(lengths).tolist():
        sel = np.flatnonzero(lengths == length)
        if length:
            cdr.scatter(dst, dst_off[sel], cdr.gather(src, src_off[sel], length))


def _put_headers(block: _Block) -> None:
    """Write the Message record headers into the headroom before each payload of ``block``."""
    p = block.payloads
    n = len(p.offsets)
    header = np.empty(n, rec.MESSAGE_HEADER)
    header['op'] = rec.OP_MESSAGE
    header['length'] = p.lengths + rec.MESSAGE_FIXED
    header['channel'] = block.channel_id
    header['sequence'] = block.sequence
    header['log_time'] = block.log_time
    header['publish_time'] = block.log_time
    buf = cdr.as_u8(p.buffer)
    starts = p.offsets - rec.MESSAGE_HEADER_SIZE
    stride = int(starts[1] - starts[0]) if n > 1 else 0
    if stride >= rec.MESSAGE_HEADER_SIZE and (np.diff(starts) == stride).all():
        np.ndarray((n,), rec.MESSAGE_HEADER, buf, int(starts[0]), (stride,))[...] = header
    else:
        cdr.scatter(buf, starts, header)


def index_groups(channel_ids: np.ndarray, entries: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """Split one chunk's (N, 2) index entries by channel: [(channel id, entries), ...]."""
    order = np.argsort(channel_ids, kind='stable')
    ids = channel_ids[order]
    bounds = [0, *(np.flatnonzero(ids[1:] != ids[:-1]) + 1).tolist(), len(ids)]
    grouped = entries[order]
    return [(int(ids[lo]), grouped[lo:hi]) for lo, hi in zip(bounds[:-1], bounds[1:]) if hi > lo]


class BagWriter:
    """Write a rosbag2 bag directory (MCAP storage); use as a context manager.

    ``path``: the bag directory, which must not exist. ``compression``: 'zstd', 'lz4' or 'none'
    (MCAP chunk compression). ``chunk_seconds``: longest log-time span of a chunk and the
    wall-time flush interval (s). ``sync_seconds``: the least wall time between two fsyncs
    (default ``chunk_seconds``; shorter spreads the disk's write-back over the writing instead
    of leaving it all to ``close``). ``custom_data``: strings for rosbag2's ``custom_data``.
    A write error (full disk) sets ``failed``: the file is cut back to its last whole chunk,
    nothing more is written or held, and every later call raises ``BagWriteError``. Compression and file writes run in one background thread,
    overlapping with the caller's work; errors there surface on the next call. Call the
    methods from one thread (e.g. a node's single-threaded executor).

    Offline: ``write_columns`` per topic and time window. Live: ``write_raw`` per received
    message, and ``poll`` from a timer (>= 1 Hz) so that data reach the disk when messages
    stop.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        compression: str = 'zstd',
        chunk_seconds: float = 1.0,
        max_pending_bytes: int = MAX_PENDING_BYTES,
        custom_data: dict[str, str] | None = None,
        sync_seconds: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        # every message so far logged at its header stamp (write_columns without other log
        # times): said in custom_data ``log_time_is_stamp`` so that readers can skip checking
        self._stamp_logged = True
        if chunk_seconds <= 0:
            raise BagError(f'chunk_seconds must be positive, not {chunk_seconds}')
        rec.mcap_compression(compression)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; not overwriting')
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f'{self.path}: cannot create the bag directory ({exc.strerror})') from None
        self.file_name = f'{self.path.name}_0.mcap'
        self._file = McapFile(self.path / self.file_name, compression)
        self._io = ThreadPoolExecutor(max_workers=1, thread_name_prefix='bag-writer')
        self._jobs: deque[Future] = deque()
        self.chunk_seconds = float(chunk_seconds)
        self.sync_seconds = self.chunk_seconds if sync_seconds is None else float(sync_seconds)
        self._chunk_ns = max(1, int(round(chunk_seconds * 1e9)))
        self._max_pending = int(max_pending_bytes)
        self.topics: dict[str, BagTopic] = {}
        self._schema_ids: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._pending: list[_Block] = []
        self._pending_bytes = 0
        self._raw: dict[int, tuple[list[int], list[bytes]]] = {}
        self._last_flush = time.monotonic()
        self._closed = False
        #: the write error (full disk, I/O error) that stopped the recording, else None
        self.failed: OSError | None = None
        if self.custom_data:  # at the start: a cut file still says it
            self._submit(self._file.add_metadata, 'windcomp', self.custom_data)

    def _submit(self, fn, *args) -> None:
        """Run ``fn(*args)`` on the I/O thread, in order; re-raise its earlier failures."""
        self._jobs.append(self._io.submit(self._guarded, fn, args))
        while self._jobs and (len(self._jobs) > MAX_QUEUED_JOBS or self._jobs[0].done()):
            self._jobs.popleft().result()
        if self.failed is not None:
            raise self.write_error()

    def _guarded(self, fn, args) -> None:
        """An I/O job; the first OSError stops the file where its last whole chunk ends and
        every later job is skipped (nothing more is buffered or written)."""
        if self.failed is not None:
            return
        try:
            fn(*args)
        except OSError as exc:
            self.failed = exc
            self._file.truncate_to_good()

    def write_error(self) -> BagWriteError:
        """The one-line error of a failed recording: what failed and what is kept."""
        exc = self.failed
        why = exc.strerror or str(exc) if exc is not None else 'closed'
        stats = self._file.stats
        kept = (
            f'{stats.message_count} messages up to log time {stats.message_end_time} ns ' f'kept'
            if stats.message_count
            else 'no message kept'
        )
        err = BagWriteError(
            f'{self.path}: recording stopped: {why} ({kept}; '
            f'`windcomp recover {self.path}` completes the bag once there is '
            f'room)'
        )
        err.reason = why  # for a command that removes its output instead (windcomp process)
        return err

    @property
    def kept_messages(self) -> int:
        """Messages in whole chunks in the file so far."""
        return self._file.stats.message_count

    def _drain(self) -> None:
        while self._jobs:
            self._jobs.popleft().result()

    # ------------------------------------------------------------------ topics

    def add_topic(
        self,
        topic: str,
        msgtype: str | None = None,
        qos: QosSpec | list[QosSpec] | list[dict] | None = None,
        frame_id: str | None = None,
    ) -> BagTopic:
        """Register ``topic``; ``msgtype``, ``qos`` and ``frame_id`` default to the contract's.

        ``qos``: offered QoS profile(s) to store (``QosSpec`` or rosbag2 dicts). Adding a topic
        again with the same type returns the existing one.
        """
        self._check_open()
        spec = topic_spec(topic)
        if msgtype is None:
            if spec is None:
                raise BagError(f'{topic}: not a contract topic; give its message type')
            msgtype = spec.msgtype
        if topic in self.topics:
            existing = self.topics[topic]
            if existing.msgtype != msgtype:
                raise BagError(f'{topic}: already added as {existing.msgtype}, not {msgtype}')
            return existing
        if not cdr.known_msgtype(msgtype):
            raise BagError(f'{topic}: unknown message type {msgtype!r}')
        if frame_id is None:
            frame_id = spec.frame_id if spec is not None and spec.msgtype == msgtype else ''
        profiles = qos_profiles_rosbag2(default_qos(topic) if qos is None else qos)
        if msgtype not in self._schema_ids:
            msgdef = cdr.msgdef(msgtype)
            self._schema_ids[msgtype] = len(self._schema_ids) + 1
            self._submit(
                self._file.add_schema,
                rec.Schema(self._schema_ids[msgtype], msgtype, 'ros2msg', msgdef.encode()),
            )
        channel_id = len(self.topics) + 1
        self._submit(
            self._file.add_channel,
            rec.Channel(
                channel_id,
                self._schema_ids[msgtype],
                topic,
                'cdr',
                {'offered_qos_profiles': qos_yaml(profiles), 'topic_type_hash': cdr.type_hash(msgtype)},
            ),
        )
        entry = BagTopic(topic, msgtype, frame_id, tuple(profiles), channel_id)
        self.topics[topic] = entry
        self._sequence[channel_id] = 0
        return entry

    def _topic(self, topic: str | BagTopic) -> BagTopic:
        name = topic.topic if isinstance(topic, BagTopic) else topic
        if name not in self.topics:
            if topic_spec(name) is None:
                raise BagError(f'{name}: add_topic() first (not a contract topic)')
            return self.add_topic(name)
        return self.topics[name]

    def _sequences(self, channel_id: int, n: int) -> np.ndarray:
        first = self._sequence[channel_id]
        self._sequence[channel_id] = first + n
        return (np.arange(first, first + n, dtype=np.int64) & 0xFFFFFFFF).astype(np.uint32)

    # ------------------------------------------------------------------ writing

    def write_columns(self, topic: str | BagTopic, columns: dict) -> int:
        """Append N messages given as columns (``msgs_adapters.cdr`` keys); returns N.

        The log time (ns) is ``columns['log_time_ns']`` when given, else the header stamp
        ``stamp_ns`` (for ``Clock``: ``clock_ns``). ``frame_id`` defaults to the topic's.
        """
        self._check_open()
        entry = self._topic(topic)
        fields = dict(columns)
        log_time = fields.pop('log_time_ns', None)
        if cdr.string_column(entry.msgtype) == 'frame_id':
            fields.setdefault('frame_id', entry.frame_id)
        try:  # room for the Message record header before each payload
            payloads = cdr.encode(entry.msgtype, fields, headroom=rec.MESSAGE_HEADER_SIZE)
        except cdr.CdrError as exc:
            raise BagError(f'{entry.topic}: {exc}') from None
        if log_time is not None and self._stamp_logged:
            stamp = fields.get('stamp_ns')
            if stamp is None or not np.array_equal(
                np.asarray(log_time, np.int64).reshape(-1), np.asarray(stamp, np.int64).reshape(-1)
            ):
                self._stamp_logged = False
        if log_time is None:
            log_time = fields.get('stamp_ns', fields.get('clock_ns'))
        if log_time is None and 'message' in fields:
            log_time = cdr.header_stamps(entry.msgtype, fields['message'])
        if log_time is None:
            raise BagError(f'{entry.topic}: columns need stamp_ns or log_time_ns')
        log_time = np.asarray(log_time, np.int64).reshape(-1)
        n = len(payloads.offsets)
        if len(log_time) != n:
            raise BagError(f'{entry.topic}: {len(log_time)} log times for {n} messages')
        if n == 0:
            return 0
        if log_time.min() < 0:
            raise BagError(f'{entry.topic}: negative log time {int(log_time.min())} ns')
        self._pending.append(
            _Block(entry.channel_id, log_time, self._sequences(entry.channel_id, n), payloads)
        )
        self._pending_bytes += int(payloads.lengths.sum()) + n * rec.MESSAGE_HEADER_SIZE
        self._after_write()
        return n

    def write_rows(self, columns_by_topic: dict[str, dict]) -> int:
        """``write_columns`` of several topics whose messages share one log time a row (the
        ``stamp_ns`` of every topic equal, non-decreasing; no ``log_time_ns``): the estimator's
        outputs. Row i's messages are serialised side by side in one buffer, already in log-time
        order, and go to the file as chunks without the sort and copy of a flush (the messages
        are those ``write_columns`` writes; chunks end at row boundaries). Other inputs take
        ``write_columns``. Returns the messages written."""
        self._check_open()
        items = list(columns_by_topic.items())
        fast = self._rows_layout(items)
        if fast is None:
            return sum(self.write_columns(topic, cols) for topic, cols in items)
        entries, stamps, row_size = fast
        n = len(stamps)
        if self._pending or any(t for t, _ in self._raw.values()):
            self.flush()  # what came before goes first
        buf = np.zeros(n * row_size, np.uint8)
        for entry, cols, dtype, base in entries:
            fields = {k: v for k, v in cols.items() if k != 'frame_id'}
            view = np.ndarray((n,), dtype, buf, base, (row_size,))
            try:
                cdr.encode_records(
                    entry.msgtype,
                    fields,
                    entry.frame_id if 'frame_id' not in cols else cols['frame_id'],
                    view,
                )
            except cdr.CdrError as exc:
                raise BagError(f'{entry.topic}: {exc}') from None
            header = np.ndarray((n,), rec.MESSAGE_HEADER, buf, base, (row_size,))
            header['op'] = rec.OP_MESSAGE
            header['length'] = dtype.itemsize - rec.MESSAGE_HEADER_SIZE + rec.MESSAGE_FIXED
            header['channel'] = entry.channel_id
            header['sequence'] = self._sequences(entry.channel_id, n)
            header['log_time'] = stamps
            header['publish_time'] = stamps
        # chunks: a new one where the log-time cell or the byte bucket of a row's start changes
        rows = np.arange(n, dtype=np.int64)
        cell = (stamps - stamps[0]) // self._chunk_ns
        bucket = rows * row_size // MAX_CHUNK_BYTES
        starts = np.r_[0, np.flatnonzero((np.diff(cell) != 0) | (np.diff(bucket) != 0)) + 1]
        ends = np.r_[starts[1:], n]
        t_u = stamps.astype(np.uint64)
        for lo, hi in zip(starts.tolist(), ends.tolist()):
            within = rows[: hi - lo].astype(np.uint64) * np.uint64(row_size)
            index = []
            for entry, _cols, _dtype, base in sorted(entries, key=lambda e: e[0].channel_id):
                ent = np.empty((hi - lo, 2), np.uint64)
                ent[:, 0] = t_u[lo:hi]
                ent[:, 1] = within + np.uint64(base)
                index.append((entry.channel_id, ent))
            self._submit(
                self._file.write_chunk,
                buf[lo * row_size : hi * row_size],
                int(stamps[lo]),
                int(stamps[hi - 1]),
                index,
            )
        self._last_flush = time.monotonic()
        self._submit(self._file.sync, False, self.sync_seconds)
        return n * len(entries)

    def _rows_layout(self, items):
        """([(topic entry, columns, record dtype, offset in the row)], stamps, row bytes) when
        ``write_rows`` can serialise ``items`` side by side, else None."""
        if not items:
            return None
        stamps = None
        entries, base = [], 0
        for topic, cols in items:
            entry = self._topic(topic)
            if (
                not cdr.is_fixed_layout(entry.msgtype)
                or 'log_time_ns' in cols
                or cdr.string_column(entry.msgtype) not in (None, 'frame_id')
            ):
                return None
            frame = cols.get('frame_id', entry.frame_id)
            s = cols.get('stamp_ns')
            if not isinstance(frame, str) or s is None:
                return None
            s = np.asarray(s, np.int64).reshape(-1)
            if stamps is None:
                stamps = s
                if not len(s) or s[0] < 0 or (len(s) > 1 and (np.diff(s) < 0).any()):
                    return None
            elif s is not stamps and not np.array_equal(s, stamps):
                return None
            try:
                dtype = cdr.record_dtype(entry.msgtype, frame, rec.MESSAGE_HEADER_SIZE)
            except cdr.CdrError:
                return None
            entries.append((entry, cols, dtype, base))
            base += dtype.itemsize
        return entries, stamps, base

    def write_raw(self, topic: str | BagTopic, t_ns: int, payload: bytes) -> None:
        """Append one serialised CDR message (live recording) with log time ``t_ns`` (ns since
        the epoch; by the contract the message's header stamp)."""
        self._check_open()
        entry = self._topic(topic)
        self._stamp_logged = False  # raw payloads: their stamps are not looked at here
        t_ns = int(t_ns)
        if not 0 <= t_ns <= _MAX_TIME:
            raise BagError(f'{entry.topic}: log time {t_ns} ns out of range')
        times, payloads = self._raw.setdefault(entry.channel_id, ([], []))
        times.append(t_ns)
        payloads.append(bytes(payload))
        self._pending_bytes += len(payload) + rec.MESSAGE_HEADER_SIZE
        self._after_write()

    def write_raw_many(self, topic: str | BagTopic, t_ns: list, payloads: list) -> None:
        """``write_raw`` of several messages of one topic (log times ``t_ns``, ns); all or none
        (a log time out of range raises BagError and writes nothing)."""
        self._check_open()
        entry = self._topic(topic)
        self._stamp_logged = False
        t_ns = list(map(int, t_ns))  # (map: no Python step a message)
        if len(t_ns) != len(payloads):
            raise BagError(f'{entry.topic}: {len(t_ns)} log times for {len(payloads)} messages')
        if t_ns and not (0 <= min(t_ns) and max(t_ns) <= _MAX_TIME):
            raise BagError(f'{entry.topic}: a log time out of range')
        payloads = list(map(bytes, payloads))
        times, pays = self._raw.setdefault(entry.channel_id, ([], []))
        times.extend(t_ns)
        pays.extend(payloads)
        self._pending_bytes += sum(map(len, payloads)) + len(payloads) * rec.MESSAGE_HEADER_SIZE
        self._after_write()

    def _after_write(self) -> None:
        if (
            self._pending_bytes >= self._max_pending
            or time.monotonic() - self._last_flush >= self.chunk_seconds
        ):
            self.flush()

    def poll(self) -> None:
        """Flush when ``chunk_seconds`` of wall time passed; call from a timer when live."""
        if not self._closed and time.monotonic() - self._last_flush >= self.chunk_seconds:
            self.flush()

    def flush(self) -> None:
        """Write every pending message to the file now (sorted by log time, in chunks)."""
        self._check_open()
        for channel_id, (times, payloads) in self._raw.items():
            if times:
                self._pending.append(
                    _Block(
                        channel_id,
                        np.array(times, np.int64),
                        self._sequences(channel_id, len(times)),
                        cdr.join_payloads(payloads, rec.MESSAGE_HEADER_SIZE),
                    )
                )
        self._raw.clear()
        if self._pending:
            self._write_blocks(self._pending)
        self._pending = []
        self._pending_bytes = 0
        self._last_flush = time.monotonic()
        self._submit(self._file.sync, False, self.sync_seconds)

    def _write_blocks(self, blocks: list[_Block]) -> None:
        """Sort the messages of ``blocks`` by log time and hand them out as chunks."""
        sizes = [len(b.log_time) for b in blocks]
        for block in blocks:
            _put_headers(block)
        log_time = np.concatenate([b.log_time for b in blocks])
        rlen = np.concatenate([b.payloads.lengths for b in blocks]) + rec.MESSAGE_HEADER_SIZE
        channel = np.concatenate([np.full(n, b.channel_id, np.uint16) for b, n in zip(blocks, sizes)])
        order = np.argsort(log_time, kind='stable')
        t_sorted = log_time[order]
        channel_sorted = channel[order]
        rlen = rlen[order]
        dst = np.zeros(len(order), np.int64)  # record offsets in sorted order
        np.cumsum(rlen[:-1], out=dst[1:])

        # All records of this flush, back to back in log-time order.
        out = np.empty(int(dst[-1] + rlen[-1]), np.uint8)
        dst_by_input = np.empty_like(dst)
        dst_by_input[order] = dst
        first = 0
        for block, n in zip(blocks, sizes):
            p = block.payloads
            copy_segments(
                cdr.as_u8(p.buffer),
                p.offsets - rec.MESSAGE_HEADER_SIZE,
                p.lengths + rec.MESSAGE_HEADER_SIZE,
                out,
                dst_by_input[first : first + n],
            )
            first += n

        # Chunks: a new one where the log-time cell or the byte bucket changes.
        cell = (t_sorted - t_sorted[0]) // self._chunk_ns
        bucket = dst // MAX_CHUNK_BYTES
        starts = np.r_[0, np.flatnonzero((np.diff(cell) != 0) | (np.diff(bucket) != 0)) + 1]
        ends = np.r_[starts[1:], len(order)]
        chunk_of = np.repeat(np.arange(len(starts)), ends - starts)
        entries = np.empty((len(order), 2), np.uint64)  # (log time, offset in its chunk)
        entries[:, 0] = t_sorted
        entries[:, 1] = dst - dst[starts][chunk_of]
        # Per channel: its entries (in time order) and where each chunk's share begins.
        per_channel = []
        for channel_id in sorted({b.channel_id for b in blocks}):
            pos = np.flatnonzero(channel_sorted == channel_id)
            bounds = np.searchsorted(chunk_of[pos], np.arange(len(starts) + 1)).tolist()
            per_channel.append((channel_id, entries[pos], bounds))
        for c, (lo, hi) in enumerate(zip(starts.tolist(), ends.tolist())):
            index = [(ch, ent[b[c] : b[c + 1]]) for ch, ent, b in per_channel if b[c + 1] > b[c]]
            self._submit(
                self._file.write_chunk,
                out[int(dst[lo]) : int(dst[hi - 1] + rlen[hi - 1])],
                int(t_sorted[lo]),
                int(t_sorted[hi - 1]),
                index,
            )

    # ------------------------------------------------------------------ closing

    def close(self) -> None:
        """Flush, write the MCAP summary and footer, then ``metadata.yaml``.

        After a write failure (``failed``) the file stays as it was cut, without summary, and
        ``BagWriteError`` says so: ``recover`` restores it.
        """
        if self._closed:
            if self.failed is not None:
                raise self.write_error()
            return
        try:
            if self.failed is None:
                self.flush()
                self._drain()
                info = self._information()
                self._io.submit(
                    self._guarded, self._file.close, ({'rosbag2': {'serialized_metadata': dump(info)}},)
                ).result()
        finally:
            self._closed = True
            self._pending, self._raw = [], {}
            self._io.shutdown(wait=True)
        if self.failed is not None:
            raise self.write_error()
        try:
            write_metadata(self.path, info)
        except OSError as exc:
            self.failed = exc
            raise self.write_error() from None

    def _information(self) -> dict:
        """rosbag2 metadata of what was written (call when the I/O thread is idle)."""
        stats = self._file.stats
        counts = stats.channel_message_counts
        start = stats.message_start_time if stats.message_count else 0
        duration = stats.message_end_time - start if stats.message_count else 0
        return bag_information(
            [(self.file_name, start, duration, stats.message_count)],
            [
                TopicInfo(
                    t.topic, t.msgtype, counts.get(t.channel_id, 0), list(t.qos), cdr.type_hash(t.msgtype)
                )
                for t in self.topics.values()
            ],
            custom_data={**self.custom_data, 'log_time_is_stamp': 'true'}
            if self._stamp_logged
            else self.custom_data,
        )

    def _check_open(self) -> None:
        if self.failed is not None:
            self._pending, self._raw, self._pending_bytes = [], {}, 0  # nothing held in vain
            raise self.write_error()
        if self._closed:
            raise BagError(f'{self.path}: bag writer already closed')

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        # Close even after an error: what was written must stay readable.
        if not self._closed:
            if exc_type is None:
                self.close()
            else:
                try:
                    self.close()
                except BagError:
                    pass  # the error in flight says more
