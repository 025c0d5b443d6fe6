"""MCAP records (https://mcap.dev/spec): building, parsing and chunk (de)compression.

All integers are little-endian. A record is ``opcode u8, length u64, body``; strings are
``u32 length + UTF-8``; maps are ``u32 byte length + key/value pairs``. Times are u64 ns.
"""

from __future__ import annotations

import struct
import threading
from dataclasses import dataclass, field

import lz4.frame
import numpy as np
import zstandard
from isal.isal_zlib import crc32 as _crc32  # ISA-L's CRC-32: ~5x zlib's on this host (bench_bagio)

from wind_node.io.bag.errors import BagError

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F
KNOWN_OPCODES = frozenset(range(0x01, 0x10))

RECORD_PREFIX = 9  # opcode + u64 length
FOOTER_SIZE = RECORD_PREFIX + 20
#: Packed header of a Message record; the CDR payload follows it.
MESSAGE_HEADER = np.dtype(
    [
        ('op', 'u1'),
        ('length', '<u8'),
        ('channel', '<u2'),
        ('sequence', '<u4'),
        ('log_time', '<u8'),
        ('publish_time', '<u8'),
    ]
)
MESSAGE_HEADER_SIZE = MESSAGE_HEADER.itemsize  # 31
MESSAGE_FIXED = MESSAGE_HEADER_SIZE - RECORD_PREFIX  # 22 body bytes before the payload
# Message index entries are (N, 2) uint64 arrays of (log_time ns, offset of the Message record
# inside the uncompressed chunk), exactly the MessageIndex record layout.
#: Fixed part of a Chunk body: message start/end time, uncompressed size, uncompressed CRC.
CHUNK_FIXED = struct.Struct('<QQQI')

COMPRESSIONS = ('zstd', 'lz4', 'none')
ZSTD_LEVEL = -3  # a fast level: ~5 % larger than level 1 on sensor data, 2-3x faster

_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')


# ----------------------------------------------------------------------------- building


def string(text: str | bytes) -> bytes:
    raw = text.encode() if isinstance(text, str) else text
    return _U32.pack(len(raw)) + raw


def string_map(mapping: dict[str, str]) -> bytes:
    body = b''.join(string(k) + string(v) for k, v in mapping.items())
    return _U32.pack(len(body)) + body


def record(op: int, body: bytes) -> bytes:
    return bytes((op,)) + _U64.pack(len(body)) + body


def header_record(profile: str, library: str) -> bytes:
    return record(OP_HEADER, string(profile) + string(library))


def schema_record(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(OP_SCHEMA, _U16.pack(schema_id) + string(name) + string(encoding) + string(data))


def channel_record(
    channel_id: int, schema_id: int, topic: str, message_encoding: str, metadata: dict[str, str]
) -> bytes:
    return record(
        OP_CHANNEL,
        _U16.pack(channel_id)
        + _U16.pack(schema_id)
        + string(topic)
        + string(message_encoding)
        + string_map(metadata),
    )


def chunk_record_prefix(
    start: int, end: int, uncompressed_size: int, crc: int, compression: str, compressed_size: int
) -> bytes:
    """Everything of a Chunk record up to its compressed data, which follows."""
    body = (
        CHUNK_FIXED.pack(start, end, uncompressed_size, crc)
        + string(compression)
        + _U64.pack(compressed_size)
    )
    return bytes((OP_CHUNK,)) + _U64.pack(len(body) + compressed_size) + body


def message_index_record(channel_id: int, entries: np.ndarray) -> bytes:
    """``entries``: (N, 2) uint64 (log_time, offset) of the channel's messages in one chunk."""
    data = np.ascontiguousarray(entries, '<u8').tobytes()
    return record(OP_MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(data)) + data)


@dataclass
class ChunkIndex:
    """Where a chunk and its message indexes are, and what it holds (MCAP ChunkIndex)."""

    message_start_time: int
    message_end_time: int
    chunk_start_offset: int
    chunk_length: int
    message_index_offsets: dict[int, int]
    message_index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int

    def record(self) -> bytes:
        offsets = b''.join(_U16.pack(k) + _U64.pack(v) for k, v in sorted(self.message_index_offsets.items()))
        body = (
            struct.pack(
                '<QQQQ',
                self.message_start_time,
                self.message_end_time,
                self.chunk_start_offset,
                self.chunk_length,
            )
            + _U32.pack(len(offsets))
            + offsets
            + _U64.pack(self.message_index_length)
            + string(self.compression)
            + struct.pack('<QQ', self.compressed_size, self.uncompressed_size)
        )
        return record(OP_CHUNK_INDEX, body)


@dataclass
class Statistics:
    """MCAP Statistics: counts and the time range of all messages (ns)."""

    message_count: int = 0
    schema_count: int = 0
    channel_count: int = 0
    attachment_count: int = 0
    metadata_count: int = 0
    chunk_count: int = 0
    message_start_time: int = 0
    message_end_time: int = 0
    channel_message_counts: dict[int, int] = field(default_factory=dict)

    def record(self) -> bytes:
        counts = b''.join(_U16.pack(k) + _U64.pack(v) for k, v in sorted(self.channel_message_counts.items()))
        body = (
            struct.pack(
                '<QHIIIIQQ',
                self.message_count,
                self.schema_count,
                self.channel_count,
                self.attachment_count,
                self.metadata_count,
                self.chunk_count,
                self.message_start_time,
                self.message_end_time,
            )
            + _U32.pack(len(counts))
            + counts
        )
        return record(OP_STATISTICS, body)


def metadata_record(name: str, metadata: dict[str, str]) -> bytes:
    return record(OP_METADATA, string(name) + string_map(metadata))


def metadata_index_record(offset: int, length: int, name: str) -> bytes:
    return record(OP_METADATA_INDEX, _U64.pack(offset) + _U64.pack(length) + string(name))


def summary_offset_record(group_opcode: int, start: int, length: int) -> bytes:
    return record(OP_SUMMARY_OFFSET, bytes((group_opcode,)) + _U64.pack(start) + _U64.pack(length))


def data_end_record() -> bytes:
    return record(OP_DATA_END, _U32.pack(0))  # data section CRC not computed (0 = absent)


def footer_prefix(summary_start: int, summary_offset_start: int) -> bytes:
    """The Footer record without its trailing CRC (the CRC covers these bytes too)."""
    return bytes((OP_FOOTER,)) + _U64.pack(20) + _U64.pack(summary_start) + _U64.pack(summary_offset_start)


# ----------------------------------------------------------------------------- parsing


class _Cursor:
    """Sequential little-endian reads out of one record body."""

    def __init__(self, data: bytes | memoryview, pos: int = 0) -> None:
        self.data = data
        self.pos = pos

    def unpack(self, fmt: struct.Struct) -> tuple:
        values = fmt.unpack_from(self.data, self.pos)
        self.pos += fmt.size
        return values

    def u16(self) -> int:
        return self.unpack(_U16)[0]

    def u32(self) -> int:
        return self.unpack(_U32)[0]

    def u64(self) -> int:
        return self.unpack(_U64)[0]

    def raw(self) -> bytes:
        size = self.u32()
        if self.pos + size > len(self.data):
            raise struct.error('string runs past its record')
        value = bytes(self.data[self.pos : self.pos + size])
        self.pos += size
        return value

    def string(self) -> str:
        return self.raw().decode('utf-8', 'replace')

    def string_map(self) -> dict[str, str]:
        end = self.pos + 4 + self.u32()
        mapping = {}
        while self.pos < end:
            key = self.string()
            mapping[key] = self.string()
        return mapping


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class ChunkHeader:
    """The fields of a Chunk record before its data; ``data_offset`` is relative to the body."""

    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    crc: int
    compression: str
    compressed_size: int
    data_offset: int


def parse_header(body: bytes) -> tuple[str, str]:
    cur = _Cursor(body)
    return cur.string(), cur.string()


def parse_schema(body: bytes | memoryview) -> Schema:
    cur = _Cursor(body)
    return Schema(cur.u16(), cur.string(), cur.string(), cur.raw())


def parse_channel(body: bytes | memoryview) -> Channel:
    cur = _Cursor(body)
    return Channel(cur.u16(), cur.u16(), cur.string(), cur.string(), cur.string_map())


def parse_metadata(body: bytes | memoryview) -> tuple[str, dict[str, str]]:
    """Name and key/value map of a Metadata record."""
    cur = _Cursor(body)
    return cur.string(), cur.string_map()


def parse_metadata_index(body: bytes | memoryview) -> tuple[int, int, str]:
    """(offset, length, name) of a MetadataIndex record: where its Metadata record is."""
    cur = _Cursor(body)
    return cur.u64(), cur.u64(), cur.string()


def parse_chunk_header(body: bytes | memoryview) -> ChunkHeader:
    """Parse the start of a Chunk body (at least its fixed fields and compression name)."""
    cur = _Cursor(body)
    start, end, usize, crc = cur.unpack(CHUNK_FIXED)
    compression = cur.string()
    csize = cur.u64()
    return ChunkHeader(start, end, usize, crc, compression, csize, cur.pos)


_CHUNK_INDEX_HEAD = struct.Struct('<QQQQI')
_U64_U32 = struct.Struct('<QI')
_U64_U64 = struct.Struct('<QQ')


def parse_chunk_index(body: bytes | memoryview) -> ChunkIndex:
    # A few wide unpacks: an hour-long bag has thousands of these records.
    start, end, offset, length, map_len = _CHUNK_INDEX_HEAD.unpack_from(body, 0)
    pos = _CHUNK_INDEX_HEAD.size
    offsets = dict(struct.iter_unpack('<HQ', body[pos : pos + map_len]))
    pos += map_len
    index_length, name_len = _U64_U32.unpack_from(body, pos)
    pos += _U64_U32.size
    compression = bytes(body[pos : pos + name_len]).decode()
    csize, usize = _U64_U64.unpack_from(body, pos + name_len)
    return ChunkIndex(start, end, offset, length, offsets, index_length, compression, csize, usize)


def parse_statistics(body: bytes | memoryview) -> Statistics:
    cur = _Cursor(body)
    fixed = cur.unpack(struct.Struct('<QHIIIIQQ'))
    map_end = cur.pos + 4 + cur.u32()
    counts = {}
    while cur.pos < map_end:
        channel = cur.u16()
        counts[channel] = cur.u64()
    return Statistics(*fixed, channel_message_counts=counts)


def parse_message_index(data: bytes | memoryview, pos: int) -> tuple[int, np.ndarray]:
    """Channel id and (N, 2) uint64 entries of the MessageIndex record starting at ``pos``."""
    channel, size = struct.unpack_from('<HI', data, pos + RECORD_PREFIX)
    start = pos + RECORD_PREFIX + 6
    if start + size > len(data) or size % 16:
        raise struct.error('message index runs past its record')
    return channel, np.frombuffer(data, '<u8', size // 8, start).reshape(-1, 2)


def record_at(data: bytes | memoryview, pos: int) -> tuple[int, int]:
    """Opcode and body length of the record at ``pos``."""
    op = data[pos]
    (length,) = _U64.unpack_from(data, pos + 1)
    return op, length


def scan_messages(data: bytes | memoryview) -> tuple[np.ndarray, np.ndarray, list[bytes], list[bytes], int]:
    """Walk the records of an uncompressed chunk (or a run of data-section records).

    Returns (channel ids u16, (N, 2) uint64 entries) of every complete Message record,
    the Schema and Channel record bodies, and the number of bytes of complete records
    (less than ``len(data)`` when the data end inside a record).
    """
    channels: list[int] = []
    entries: list[tuple[int, int]] = []
    schemas: list[bytes] = []
    chans: list[bytes] = []
    pos, end = 0, len(data)
    unpack_msg = struct.Struct('<QHIQ').unpack_from
    while pos + RECORD_PREFIX <= end:
        op = data[pos]
        if op not in KNOWN_OPCODES:
            break
        (length,) = _U64.unpack_from(data, pos + 1)
        nxt = pos + RECORD_PREFIX + length
        if nxt > end:
            break
        if op == OP_MESSAGE:
            if length < MESSAGE_FIXED:
                break
            _, channel, _, log_time = unpack_msg(data, pos + 1)
            channels.append(channel)
            entries.append((log_time, pos))
        elif op == OP_SCHEMA:
            schemas.append(bytes(data[pos + RECORD_PREFIX : nxt]))
        elif op == OP_CHANNEL:
            chans.append(bytes(data[pos + RECORD_PREFIX : nxt]))
        pos = nxt
    return (np.array(channels, np.uint16), np.array(entries, np.uint64).reshape(-1, 2), schemas, chans, pos)


# ----------------------------------------------------------------------------- compression


def mcap_compression(name: str) -> str:
    """The MCAP chunk compression string for 'zstd', 'lz4' or 'none'."""
    if name not in COMPRESSIONS:
        raise BagError(f'unknown compression {name!r}; choose one of {", ".join(COMPRESSIONS)}')
    return '' if name == 'none' else name


class Compressor:
    """Chunk compression with reusable contexts."""

    def __init__(self, compression: str) -> None:
        self.name = mcap_compression(compression)
        self._zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL) if self.name == 'zstd' else None

    def __call__(self, data: bytes | memoryview) -> bytes | memoryview:
        if self.name == 'zstd':
            return self._zstd.compress(data)
        if self.name == 'lz4':
            return lz4.frame.compress(data)
        return data


_LOCAL = threading.local()


def _zstd_decompressor() -> zstandard.ZstdDecompressor:
    """This thread's zstd decompression context (a context must not be shared by threads)."""
    d = getattr(_LOCAL, 'zstd', None)
    if d is None:
        d = _LOCAL.zstd = zstandard.ZstdDecompressor()
    return d


def decompress(data: bytes | memoryview, compression: str, size: int) -> bytes | memoryview:
    """Uncompressed chunk records; raises BagError on an unknown or broken compression."""
    try:
        if compression == '':
            out = data
        elif compression == 'zstd':
            out = _zstd_decompressor().decompress(data, max_output_size=size)
        elif compression == 'lz4':
            out = lz4.frame.decompress(data)
        else:
            raise BagError(f'unsupported chunk compression {compression!r}')
    except (zstandard.ZstdError, RuntimeError) as exc:
        raise BagError(f'corrupt {compression} chunk: {exc}') from None
    if len(out) != size:
        raise BagError(f'corrupt chunk: {len(out)} bytes uncompressed, {size} expected')
    return out


def decompress_into(data: bytes | memoryview, compression: str, out: memoryview) -> None:
    """Decompress a chunk straight into ``out``, which must be exactly its uncompressed size."""
    if compression == 'zstd':
        try:
            reader = _zstd_decompressor().stream_reader(data)
            got = 0
            while got < len(out):
                n = reader.readinto(out[got:])
                if not n:
                    break
                got += n
        except zstandard.ZstdError as exc:
            raise BagError(f'corrupt zstd chunk: {exc}') from None
        if got != len(out) or reader.read(1):
            raise BagError(f'corrupt chunk: uncompressed size differs from {len(out)} bytes')
    else:
        out[:] = decompress(data, compression, len(out))


def decompress_prefix(data: bytes | memoryview, compression: str) -> bytes:
    """As much uncompressed data as a truncated compressed stream yields (for recovery)."""
    if compression == '':
        return bytes(data)
    try:
        if compression == 'zstd':
            return zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data))
        if compression == 'lz4':
            return lz4.frame.LZ4FrameDecompressor().decompress(bytes(data))
    except (zstandard.ZstdError, RuntimeError):
        return b''
    return b''


def crc32(data: bytes | memoryview) -> int:
    """The CRC-32 (ISO-HDLC, zlib's) that MCAP's records carry."""
    return _crc32(data) & 0xFFFFFFFF
