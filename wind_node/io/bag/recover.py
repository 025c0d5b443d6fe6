"""Recovery of a bag whose writer died (SIGKILL, power cut) before writing its summary, or
whose file was damaged (flipped bytes on a disk or in a copy).

The MCAP data section is walked record by record. Every complete chunk whose data decompress
to the announced size and CRC is kept as it is, with its message indexes (reused when they
agree with the chunk's content, else rebuilt from it); the complete Message records inside a
chunk cut off by the end of the file and loose Message records are salvaged into new chunks.
A chunk whose data fail their CRC or decompression is dropped whole (nothing in it can be
trusted) and its log-time span reported; bytes that are no record (a damaged record header) are
skipped to the next chunk. A complete file is checked the same way (every chunk's CRC and
indexes) and rebuilt only when damaged.
A new file is then written (the kept chunks, the salvaged messages, summary, footer), checked by
reading it back, and put in place of the old one, which is kept as ``*.mcap.orig`` (an earlier
recovery's backup is kept too: ``.orig.1``, ...); ``metadata.yaml`` is rewritten from the
recovered content (an unreadable one is kept as ``metadata.yaml.orig``).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from msgs_adapters import cdr
from wind_node.io.bag import records as rec
from wind_node.io.bag.errors import BagError, MetadataError
from wind_node.io.bag.metadata import (
    TopicInfo,
    bag_information,
    dump,
    parse_qos_yaml,
    read_metadata,
    serialized_custom_data,
    write_metadata,
)
from wind_node.io.bag.reader import McapSource, add_definition, header_end, open_source
from wind_node.io.bag.writer import MAX_CHUNK_BYTES, McapFile, copy_segments, index_groups


@dataclass
class RecoveryReport:
    """What ``recover`` did; times in ns."""

    path: str
    files: list[str] = field(default_factory=list)
    already_complete: bool = True
    messages: int = 0
    chunks_kept: int = 0
    indexes_rebuilt: int = 0
    salvaged_messages: int = 0
    corrupt_chunks: int = 0
    dropped_bytes: int = 0
    start_ns: int = 0
    end_ns: int = 0
    backups: list[str] = field(default_factory=list)
    damaged: list[tuple[int, int, str]] = field(default_factory=list)  # dropped: start, end, why
    skipped_bytes: int = 0
    custom_data: dict[str, str] = field(default_factory=dict)  # the writer's (log_time_clock)
    headers_repaired: int = 0  # files whose Header length field was damaged
    metadata_rewritten: str = ''  # why a metadata.yaml the reader refuses was rewritten ('': none)

    def line(self) -> str:
        """One line for the terminal."""
        if self.already_complete and self.metadata_rewritten:
            return (
                f'{self.path}: already complete, {self.messages} messages; metadata.yaml rewritten '
                f'({self.metadata_rewritten})'
                + (f'; original kept as {", ".join(self.backups)}' if self.backups else '')
            )
        if self.already_complete:
            return f'{self.path}: already complete, {self.messages} messages (metadata checked)'
        return (
            f'{self.path}: recovered {self.messages} messages '
            f'({(self.end_ns - self.start_ns) / 1e9:.1f} s) in {self.chunks_kept} chunks, '
            f'{self.salvaged_messages} salvaged from a cut or loose part, '
            f'{self.indexes_rebuilt} indexes rebuilt, {self.corrupt_chunks} corrupt chunks, '
            f'{self.dropped_bytes} bytes of incomplete records dropped'
            + ''.join(
                f'; DAMAGED chunk dropped ({why}): log time {a} to {b} ns ' f'({(b - a) / 1e9:.3f} s) lost'
                for a, b, why in self.damaged
            )
            + (f'; {self.skipped_bytes} unreadable bytes skipped' if self.skipped_bytes else '')
            + ('; damaged header length repaired' if self.headers_repaired else '')
            + (f'; metadata.yaml rewritten ({self.metadata_rewritten})' if self.metadata_rewritten else '')
            + (f'; original kept as {", ".join(self.backups)}' if self.backups else '')
        )


@dataclass
class _Scan:
    """What the data section of a damaged file holds."""

    library: str = 'windcomp'
    schemas: dict[int, rec.Schema] = field(default_factory=dict)
    channels: dict[int, rec.Channel] = field(default_factory=dict)
    # ('chunk', file offset, record length, header, channel ids, entries) of a complete chunk,
    # or ('loose', records (uint8), channel ids, entries) of salvaged messages
    items: list[tuple] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    good_end: int = 0
    indexes_rebuilt: int = 0
    salvaged: int = 0
    corrupt: int = 0
    damaged: list[tuple[int, int, str]] = field(default_factory=list)  # (start, end ns, why)
    skipped_bytes: int = 0  # unreadable bytes jumped over to the next chunk
    last_time: int = 0  # log time of the last message of the chunks walked so far
    header_repaired: bool = False  # the Header's length field was damaged


def _chunk_length(fd: int, pos: int, size: int) -> int | None:
    """The length a Chunk record at ``pos`` has by its header's sizes (None: unreadable or
    past the end of the file)."""
    try:
        header = rec.parse_chunk_header(os.pread(fd, 4096, pos + rec.RECORD_PREFIX))
    except Exception:  # noqa: BLE001 - a damaged or cut header
        return None
    length = header.data_offset + header.compressed_size
    return length if pos + rec.RECORD_PREFIX + length <= size else None


def _chunk_start_time(fd: int, pos: int) -> int:
    try:
        return rec.parse_chunk_header(os.pread(fd, 4096, pos + rec.RECORD_PREFIX)).message_start_time
    except Exception:  # noqa: BLE001
        return 0


def _same_index(index: list[tuple[int, np.ndarray]], ids: np.ndarray, entries: np.ndarray) -> bool:
    """True when the MessageIndex records ``index`` list exactly the messages found in the
    chunk (``ids``, ``entries`` from its content)."""
    if sum(len(e) for _, e in index) != len(entries):
        return False
    for channel, e in index:
        mine = entries[ids == channel]
        if len(e) != len(mine) or not np.array_equal(
            e[np.lexsort((e[:, 1], e[:, 0]))], mine[np.lexsort((mine[:, 1], mine[:, 0]))]
        ):
            return False
    return True


def _resync(fd: int, pos: int, size: int) -> int:
    """The offset of the next plausible Chunk record after ``pos`` (a record that parses, fits
    in the file and is followed by a known record or the end), or ``size`` when none.

    Used when the walk meets bytes that are no record (damaged record header): the chunks after
    the damage are found again; their CRC decides whether they are kept.
    """
    block = 1 << 20
    start = pos + 1
    while start < size:
        buf = os.pread(fd, min(block + 64, size - start), start)
        for hit in np.flatnonzero(np.frombuffer(buf, np.uint8)[:block] == rec.OP_CHUNK).tolist():
            cand = start + hit
            prefix = os.pread(fd, rec.RECORD_PREFIX, cand)
            length = int.from_bytes(prefix[1:9], 'little')
            nxt = cand + rec.RECORD_PREFIX + length
            if len(prefix) < rec.RECORD_PREFIX or nxt > size or length < rec.CHUNK_FIXED.size:
                continue
            try:
                header = rec.parse_chunk_header(os.pread(fd, min(length, 4096), cand + rec.RECORD_PREFIX))
            except Exception:  # noqa: BLE001 - not a chunk header
                continue
            if (
                header.compression not in ('', 'zstd', 'lz4')
                or header.message_start_time > header.message_end_time
                or header.data_offset + header.compressed_size != length
            ):
                continue
            after = os.pread(fd, 1, nxt)
            if nxt == size or (after and after[0] in rec.KNOWN_OPCODES):
                return cand
        start += block
    return size


def _loose_item(data: bytes | memoryview, ids: np.ndarray, entries: np.ndarray) -> tuple:
    """Copy the complete Message records at ``entries`` out of ``data`` into their own buffer."""
    buf = np.frombuffer(data, np.uint8)
    src = entries[:, 1].astype(np.int64)
    lengths = cdr.gather(buf, src + 1, 8).view('<u8').astype(np.int64) + rec.RECORD_PREFIX
    dst = np.zeros(len(src), np.int64)
    np.cumsum(lengths[:-1], out=dst[1:])
    out = np.empty(int(lengths.sum()), np.uint8)
    copy_segments(buf, src, lengths, out, dst)
    moved = entries.copy()
    moved[:, 1] = dst
    return ('loose', out, ids, moved)


def _scan_chunk_content(scan: _Scan, data: bytes | memoryview) -> tuple[np.ndarray, np.ndarray]:
    ids, entries, schemas, channels, _ = rec.scan_messages(data)
    for body in schemas:
        schema = rec.parse_schema(body)
        scan.schemas[schema.id] = schema
    for body in channels:
        channel = rec.parse_channel(body)
        scan.channels[channel.id] = channel
    return ids, entries


def _scan(fd: int, size: int) -> _Scan:
    scan = _Scan()
    found = header_end(fd, size)
    if found is None:
        raise BagError('not an MCAP file, or cut before its header: nothing to recover')
    pos, scan.header_repaired = found
    if pos > size:
        raise BagError('file cut inside its header: nothing to recover')
    try:
        body = os.pread(fd, pos - 8 - rec.RECORD_PREFIX, 8 + rec.RECORD_PREFIX)
        scan.library = rec.parse_header(body)[1] or 'windcomp'
    except Exception:  # noqa: BLE001 - a damaged header: the new file names this writer
        scan.library = 'windcomp'
    scan.good_end = pos
    pending_chunk: list | None = None  # [offset, length, header, data, index records]

    def finish_chunk(trusted_index: bool) -> None:
        nonlocal pending_chunk
        if pending_chunk is None:
            return
        offset, length, header, data, index = pending_chunk
        pending_chunk = None
        # the chunk's content (CRC-checked) is the truth; its index is kept only if it agrees
        ids, entries = _scan_chunk_content(scan, data)
        if not (index and trusted_index and _same_index(index, ids, entries)):
            scan.indexes_rebuilt += 1
        if not set(np.unique(ids).tolist()) <= set(scan.channels):
            _scan_chunk_content(scan, data)
        if len(entries):
            scan.items.append(('chunk', offset, length, header, ids, entries))

    while pos + rec.RECORD_PREFIX <= size:
        prefix = os.pread(fd, rec.RECORD_PREFIX, pos)
        op = prefix[0]
        length = int.from_bytes(prefix[1:9], 'little')
        nxt = pos + rec.RECORD_PREFIX + length
        if op == rec.OP_CHUNK:
            true_length = _chunk_length(fd, pos, size)
            if true_length is not None and true_length != length:
                length = true_length  # a damaged length field: the header's sizes agree
                nxt = pos + rec.RECORD_PREFIX + length
        if (
            op not in rec.KNOWN_OPCODES
            or op in (rec.OP_HEADER, rec.OP_FOOTER)
            or (nxt > size and op != rec.OP_CHUNK)
        ):
            # no record here: damage (go on at the next chunk) or the end of what was written
            finish_chunk(trusted_index=True)
            again = _resync(fd, pos, size)
            if again >= size:
                break
            scan.skipped_bytes += again - pos
            nxt_start = _chunk_start_time(fd, again)
            scan.damaged.append((scan.last_time, nxt_start, 'unreadable record header'))
            pos = again
            continue
        if nxt > size:  # a chunk cut off by the end of the file
            finish_chunk(trusted_index=True)  # a new chunk began: the previous index is whole
            _salvage_cut_chunk(scan, os.pread(fd, size - pos, pos))
            break
        if op == rec.OP_DATA_END:
            finish_chunk(trusted_index=True)
            scan.good_end = size  # the rest is the summary: rebuilt, nothing of the data lost
            break
        if op == rec.OP_MESSAGE_INDEX and pending_chunk is not None:
            try:
                pending_chunk[4].append(rec.parse_message_index(os.pread(fd, nxt - pos, pos), 0))
            except (ValueError, struct.error):
                pending_chunk[4].append((-1, np.empty((0, 2), np.uint64)))  # rebuilt
        else:
            finish_chunk(trusted_index=True)
            if op == rec.OP_CHUNK:
                record = os.pread(fd, nxt - pos, pos)
                try:
                    header = rec.parse_chunk_header(memoryview(record)[rec.RECORD_PREFIX :])
                except Exception:  # noqa: BLE001 - a damaged chunk header
                    header = None
                try:
                    if header is None:
                        raise BagError('unreadable chunk header')
                    compressed = memoryview(record)[rec.RECORD_PREFIX + header.data_offset :][
                        : header.compressed_size
                    ]
                    data = rec.decompress(compressed, header.compression, header.uncompressed_size)
                    if header.crc and rec.crc32(data) != header.crc:
                        raise BagError('CRC mismatch')
                    pending_chunk = [pos, nxt - pos, header, data, []]
                    scan.last_time = max(scan.last_time, header.message_end_time)
                except BagError as exc:
                    # its content cannot be trusted: dropped whole, its time span reported
                    scan.corrupt += 1
                    why = str(exc).split(':')[0]
                    scan.damaged.append(
                        (
                            header.message_start_time if header else 0,
                            header.message_end_time if header else 0,
                            why,
                        )
                    )
            elif op in (rec.OP_SCHEMA, rec.OP_CHANNEL):
                body = os.pread(fd, length, pos + rec.RECORD_PREFIX)
                try:
                    add_definition(scan, op, body)
                except Exception:  # noqa: BLE001 - damaged: a later copy may be whole
                    pass
            elif op == rec.OP_MESSAGE:
                data = os.pread(fd, nxt - pos, pos)
                ids, entries = _scan_chunk_content(scan, data)
                scan.items.append(('loose', np.frombuffer(data, np.uint8), ids, entries))
                scan.salvaged += len(entries)
            elif op == rec.OP_METADATA:
                try:
                    name, values = rec.parse_metadata(os.pread(fd, length, pos + rec.RECORD_PREFIX))
                except Exception:  # noqa: BLE001 - damaged metadata: rewritten below
                    name, values = 'rosbag2', {}
                if name != 'rosbag2':  # rewritten from the recovered content
                    scan.metadata[name] = values
        pos = nxt
        scan.good_end = pos
    # Cut inside or right after the last chunk's indexes: they may be incomplete.
    finish_chunk(trusted_index=False)
    return scan


def _salvage_cut_chunk(scan: _Scan, partial: bytes) -> None:
    """Complete Message records of a Chunk record cut off by the end of the file."""
    body = memoryview(partial)[rec.RECORD_PREFIX :]
    try:
        header = rec.parse_chunk_header(body)
    except Exception:  # noqa: BLE001 - the header itself is cut: nothing inside is readable
        return
    data = rec.decompress_prefix(body[header.data_offset :][: header.compressed_size], header.compression)
    ids, entries = _scan_chunk_content(scan, data)
    if len(entries):
        scan.items.append(_loose_item(data, ids, entries))
        scan.salvaged += len(entries)


def _merge_loose(items: list[tuple]) -> list[tuple]:
    """Consecutive loose parts joined, then cut into chunks of at most MAX_CHUNK_BYTES."""
    out: list[tuple] = []
    run: list[tuple] = []

    def close_run() -> None:
        if not run:
            return
        buf = np.concatenate([r[1] for r in run])
        ids = np.concatenate([r[2] for r in run])
        bases = np.cumsum([0] + [len(r[1]) for r in run[:-1]])
        entries = np.concatenate([r[3] for r in run])
        entries[:, 1] += np.repeat(bases, [len(r[3]) for r in run]).astype(np.uint64)
        offs = entries[:, 1].astype(np.int64)
        cut = offs // MAX_CHUNK_BYTES
        bounds = np.r_[0, np.flatnonzero(np.diff(cut)) + 1, len(offs)]
        for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
            start = int(offs[lo])
            stop = int(offs[hi]) if hi < len(offs) else len(buf)
            part = entries[lo:hi].copy()
            part[:, 1] -= np.uint64(start)
            out.append(('loose', buf[start:stop], ids[lo:hi], part))
        run.clear()

    for item in items:
        if item[0] == 'loose':
            run.append(item)
        else:
            close_run()
            out.append(item)
    close_run()
    return out


def _recover_file(path: Path, report: RecoveryReport, keep_original: bool) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        size = os.fstat(fd).st_size
        scan = _scan(fd, size)
        expected = _rewrite(fd, path, scan)
    finally:
        os.close(fd)
    tmp = path.with_name(path.name + '.recovering')
    check = open_source(tmp)
    try:
        if check.statistics is None or check.statistics.message_count != expected:
            raise BagError(f'{path}: recovered file does not read back ({expected} expected)')
    finally:
        check.close()
    if keep_original:
        backup = _backup_name(path)
        os.replace(path, backup)
        report.backups.append(str(backup))
    os.replace(tmp, path)
    report.already_complete = False
    report.chunks_kept += sum(item[0] == 'chunk' for item in scan.items)
    report.indexes_rebuilt += scan.indexes_rebuilt
    report.salvaged_messages += scan.salvaged
    report.corrupt_chunks += scan.corrupt
    report.dropped_bytes += size - scan.good_end
    report.damaged += scan.damaged
    report.custom_data.update(scan.metadata.get('windcomp', {}))
    report.skipped_bytes += scan.skipped_bytes
    report.headers_repaired += scan.header_repaired


def _backup_name(path: Path) -> Path:
    """``<name>.orig``, else the first free ``<name>.orig.1``, ``.orig.2``, ...: a backup of an
    earlier recovery is never replaced."""
    backup = path.with_name(path.name + '.orig')
    n = 0
    while os.path.lexists(backup):
        n += 1
        backup = path.with_name(f'{path.name}.orig.{n}')
    return backup


def _rewrite(fd: int, path: Path, scan: _Scan) -> int:
    """Write ``<path>.recovering`` from the scan; returns its message count."""
    tmp = path.with_name(path.name + '.recovering')
    if tmp.exists():
        tmp.unlink()
    out = McapFile(tmp, 'zstd', library=scan.library)
    try:
        for schema in scan.schemas.values():
            out.add_schema(schema)
        for channel in scan.channels.values():
            out.add_channel(channel)
        expected = 0
        for item in _merge_loose(scan.items):
            if item[0] == 'chunk':
                _, offset, length, header, ids, entries = item
                record = bytearray(os.pread(fd, length, offset))
                record[1:9] = (length - rec.RECORD_PREFIX).to_bytes(8, 'little')  # if damaged
                out.copy_chunk(record, header, index_groups(ids, entries))
            else:
                _, data, ids, entries = item
                out.write_chunk(
                    data, int(entries[:, 0].min()), int(entries[:, 0].max()), index_groups(ids, entries)
                )
            expected += len(entries)
        info = _information(path.name, scan.channels, scan.schemas, out.stats, scan.metadata.get('windcomp'))
        out.close({'rosbag2': {'serialized_metadata': dump(info)}, **scan.metadata})
    except BaseException:
        out.abandon()
        tmp.unlink(missing_ok=True)
        raise
    return expected


def _information(
    file_name: str,
    channels: dict[int, rec.Channel],
    schemas: dict[int, rec.Schema],
    stats: rec.Statistics,
    custom_data: dict[str, str] | None = None,
) -> dict:
    topics = []
    for channel in channels.values():
        msgtype = schemas[channel.schema_id].name if channel.schema_id in schemas else ''
        type_hash = channel.metadata.get('topic_type_hash', '')
        if not type_hash and cdr.known_msgtype(msgtype):
            type_hash = cdr.type_hash(msgtype)
        topics.append(
            TopicInfo(
                channel.topic,
                msgtype,
                stats.channel_message_counts.get(channel.id, 0),
                parse_qos_yaml(channel.metadata.get('offered_qos_profiles', '')),
                type_hash,
                channel.message_encoding,
            )
        )
    count = stats.message_count
    start = stats.message_start_time if count else 0
    duration = stats.message_end_time - stats.message_start_time if count else 0
    return bag_information([(file_name, start, duration, count)], topics, custom_data=custom_data)


def recover(path: str | os.PathLike, keep_original: bool = True) -> RecoveryReport:
    """Make the bag (directory or ``.mcap`` file) of a killed writer readable again.

    Complete files are left as they are (only a missing or unreadable ``metadata.yaml`` is
    written). Damaged files are rewritten (see the module docstring); ``keep_original`` keeps
    the damaged file as ``<name>.mcap.orig`` (``.orig.1``, ... when an earlier recovery's backup
    is there), and an unreadable ``metadata.yaml`` as ``metadata.yaml.orig``. Raises
    ``BagError`` when there is nothing to recover.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or directory')
    report = RecoveryReport(str(p))
    old_meta: dict | None = None
    if p.is_dir():
        meta = p / 'metadata.yaml'
        if meta.is_dir():  # checked before any file is touched
            raise BagError(f'{meta}: a directory, not a metadata file (move it away, then recover again)')
        if os.path.lexists(meta):
            try:
                old_meta = read_metadata(p)
            except MetadataError as exc:
                report.metadata_rewritten = str(exc).split(': ', 1)[-1]
            except BagError:
                old_meta = {}  # a storage or compression this reader lacks: left as it is
            else:
                gone = [n for n in old_meta['relative_file_paths'] if not (p / Path(n).name).is_file()]
                if gone:  # the reader would refuse the bag
                    report.metadata_rewritten = f'it listed {", ".join(gone)}, not in the bag'
        files = _bag_files(p)
        bag_dir: Path | None = p
    else:
        files, bag_dir = [p], None
    file_infos = []
    all_channels: dict[tuple[str, str], TopicInfo] = {}
    for file in files:
        report.files.append(str(file))
        try:
            src = open_source(file)
            if not _intact(src):  # complete, but damaged inside: rebuilt around the damage
                src.close()
                raise BagError('damaged')
        except BagError:
            try:
                _recover_file(file, report, keep_original)
            except BagError as exc:
                raise BagError(f'{file}: {exc}') from None
            src = open_source(file)
        try:
            stats = src.statistics or rec.Statistics()
            info = _information(file.name, src.channels, src.schemas, stats)
            report.custom_data = {**_file_custom_data(src), **report.custom_data}
        finally:
            src.close()
        report.messages += stats.message_count
        if stats.message_count:
            report.start_ns = (
                stats.message_start_time
                if not report.start_ns
                else min(report.start_ns, stats.message_start_time)
            )
            report.end_ns = max(report.end_ns, stats.message_end_time)
        file_infos.append(info['files'][0])
        for topic in info['topics_with_message_count']:
            meta = topic['topic_metadata']
            key = (meta['name'], meta['type'])
            if key in all_channels:
                all_channels[key].message_count += topic['message_count']
            else:
                all_channels[key] = TopicInfo(
                    meta['name'],
                    meta['type'],
                    topic['message_count'],
                    meta['offered_qos_profiles'],
                    meta['type_description_hash'],
                    meta['serialization_format'],
                )
    if bag_dir is not None and (not report.already_complete or old_meta is None or report.metadata_rewritten):
        meta = bag_dir / 'metadata.yaml'
        if report.metadata_rewritten and keep_original:
            backup = _backup_name(meta)
            os.replace(meta, backup)
            report.backups.append(str(backup))
        # what the old metadata said beyond the files' content (a ros2 bag record's custom_data)
        custom = {**((old_meta or {}).get('custom_data') or {}), **report.custom_data}
        write_metadata(
            bag_dir,
            bag_information(
                [
                    (
                        f['path'],
                        f['starting_time']['nanoseconds_since_epoch'],
                        f['duration']['nanoseconds'],
                        f['message_count'],
                    )
                    for f in file_infos
                ],
                list(all_channels.values()),
                custom_data=custom or None,
            ),
        )
    return report


def _file_custom_data(src: McapSource) -> dict[str, str]:
    """The custom_data a complete file's Metadata records hold: the writer's ``windcomp``
    record, then the ``rosbag2`` record's (metadata.yaml as written at close); {} if none can be
    read."""
    out: dict[str, str] = {}
    for offset, length, name in sorted(src.metadata_index, key=lambda m: m[2] != 'windcomp'):
        if name not in ('windcomp', 'rosbag2'):
            continue
        try:
            _, values = rec.parse_metadata(src.pread(length, offset)[rec.RECORD_PREFIX :])
            if name == 'windcomp':
                out.update(values)
                continue
            out.update(serialized_custom_data(values.get('serialized_metadata', ''), str(src.path)))
        except (BagError, ValueError, IndexError, struct.error):  # damaged: the others, or none
            continue
    return out


def _bag_files(p: Path) -> list[Path]:
    """The MCAP files of the bag directory ``p``: those its metadata.yaml lists, else the
    ``<name>_<i>.mcap`` files rosbag2 writes. Unrelated MCAP files are never merged."""
    files = sorted(f for f in p.glob('*.mcap') if f.is_file())
    if not files:
        raise BagError(f'{p}: no .mcap file to recover')
    if (p / 'metadata.yaml').exists():
        try:
            listed = [p / Path(n).name for n in read_metadata(p)['relative_file_paths']]
            listed = [f for f in listed if f.is_file()]
            if listed:
                return listed
        except BagError:
            pass  # damaged metadata: rewritten from the files below
    if len(files) == 1:
        return files
    own = [f for f in files if f.stem.rsplit('_', 1)[0] == p.name and f.stem.rsplit('_', 1)[-1].isdigit()]
    if len(own) != len(files):
        raise BagError(
            f'{p}: {len(files)} .mcap files that are not one bag\'s '
            f'({p.name}_0.mcap, {p.name}_1.mcap, ...): recover each file on its own '
            f'(windcomp recover FILE.mcap)'
        )
    return sorted(own, key=lambda f: int(f.stem.rsplit('_', 1)[-1]))


def _intact(src) -> bool:
    """True when every chunk of a complete file decompresses, matches its CRC and its message
    indexes point at its messages."""
    from wind_node.io.bag.reader import _CRC_AT, _entries_match, chunk_data

    if src.summary_damaged or src.header_repaired:
        return False
    for chunk in src.chunks:
        try:
            data = chunk_data(src, chunk)
            crc = (
                chunk.crc
                if chunk.crc >= 0
                else int.from_bytes(src.pread(4, chunk.offset + _CRC_AT), 'little')
            )
            if crc and rec.crc32(data) != crc:
                return False
            if chunk.index_offsets:
                blob = src.pread(chunk.index_end - chunk.offset, chunk.offset)
                buf = np.frombuffer(data, np.uint8)
                for channel, off in chunk.index_offsets.items():
                    cid, entries = rec.parse_message_index(blob, off - chunk.offset)
                    if cid != channel or not _entries_match(buf, channel, entries):
                        return False
        except (BagError, ValueError, IndexError, struct.error):
            return False
    return True
