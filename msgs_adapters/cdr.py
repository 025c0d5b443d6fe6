"""Vectorised CDR codecs: many ROS 2 messages of one type <-> numpy columns.

A ROS 2 message is serialised as little-endian XCDR1 (what Fast DDS, rclpy and rosbags write):
a 4-byte encapsulation header ``00 01 00 00`` followed by the body, where every primitive is
aligned to its own size (at most 8) counted from the start of the body. When a message type has
no sequences and at most one string (``header.frame_id`` in every contract type), the byte layout
of a message depends only on that string's length. Messages are therefore grouped by string
length, and each group is decoded with one numpy structured view (encoded with one structured
array), instead of one Python call per message.

Columns (``dict[str, numpy.ndarray | str]``) are keyed by the flattened field path:

- ``stamp_ns`` (int64, ns since the epoch) for ``header.stamp``; any other
  ``builtin_interfaces/Time`` or ``Duration`` field ``a.b`` becomes ``a.b_ns`` (e.g. ``clock_ns`` of
  ``rosgraph_msgs/msg/Clock``), = sec * 1e9 + nanosec;
- ``frame_id`` for ``header.frame_id``: a ``str`` when equal in every message, else an object
  array of ``str``;
- every other primitive under its dotted path (``orientation.x``, ``twist.twist.linear.z``,
  ``status.service``), with the message's own dtype (float64, int8, uint16, ...); a fixed array
  is one 2-D column of shape (N, k) (``orientation_covariance`` (N, 9), ``twist.covariance``
  (N, 36)).

Values keep the message's units and frames (e.g. ``sensor_msgs/Temperature`` in degC, ``Imu`` in
the ``base_link`` FLU frame); this module converts nothing.

Other message types (sequences or several strings, e.g. ``diagnostic_msgs/msg/DiagnosticArray``)
fall back to rosbags' ``deserialize_cdr``/``serialize_cdr`` per message; their columns are
``message`` (object array of rosbags message objects) plus ``stamp_ns``/``frame_id`` when the type
has a ``header``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import NamedTuple

import numpy as np

from msgs_adapters import jazzy_types

__all__ = [
    'CdrError',
    'Columns',
    'Payloads',
    'TYPESTORE',  # noqa: F822 - built on first use (module __getattr__)
    'as_u8',
    'column_specs',
    'decode',
    'empty_columns',
    'fielddefs',
    'encode',
    'encode_records',
    'from_messages',
    'gather',
    'gather_int',
    'header_stamps',
    'join_payloads',
    'is_fixed_layout',
    'known_msgtype',
    'record_dtype',
    'msgdef',
    'register_msgdef',
    'scatter',
    'string_column',
    'type_hash',
]

_STORE: list = []  # rosbags' Jazzy typestore, built on first use


def _typestore():
    """rosbags' Jazzy typestore (``TYPESTORE``), built on first use: the contract's types come
    from ``jazzy_types`` without it (building it costs ~0.4 s)."""
    if not _STORE:
        from rosbags.typesys import Stores, get_typestore

        _STORE.append(get_typestore(Stores.ROS2_JAZZY))
    return _STORE[0]


def __getattr__(name: str) -> object:
    # ``TYPESTORE``: the message definitions of ROS 2 Jazzy (rosbags), built when first asked for;
    # bags may register further types (``register_msgdef``)
    if name == 'TYPESTORE':
        return _typestore()
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def fielddefs(msgtype: str) -> tuple[list, list]:
    """(constants, fields) of ``msgtype`` as rosbags' ``fielddefs`` holds them (KeyError when
    unknown)."""
    entry = jazzy_types.TYPES.get(msgtype)
    if entry is not None:
        return entry[0], entry[1]
    return _typestore().fielddefs[msgtype]


def msgdef(msgtype: str) -> str:
    """The concatenated ROS 2 ``.msg`` text of ``msgtype`` (what an MCAP ``ros2msg`` schema
    holds)."""
    entry = jazzy_types.TYPES.get(msgtype)
    return entry[2] if entry is not None else _typestore().generate_msgdef(msgtype, ros_version=2)[0]


def type_hash(msgtype: str) -> str:
    """The RIHS01 type hash of ``msgtype`` (rosbag2's ``topic_type_hash``)."""
    entry = jazzy_types.TYPES.get(msgtype)
    return entry[3] if entry is not None else _typestore().hash_rihs01(msgtype)


_NS = 1_000_000_000
# Encapsulation identifiers, the first two payload bytes read as a big-endian u16 (XCDR1
# CDR_LE / CDR_BE); the two option bytes after them are 0 when we write.
_CDR_LE, _CDR_BE = 0x0001, 0x0000

Columns = dict[str, np.ndarray | str]


class CdrError(ValueError):
    """A payload or column set that does not fit its message type."""


class _BigEndian(Exception):
    """Raised by ``_decode_group`` for big-endian payloads, decoded by rosbags instead."""


class _Regroup(Exception):
    """Raised by a tentative ``_decode_group`` when the messages have several layouts."""


class Payloads(NamedTuple):
    """N serialised messages inside one buffer.

    ``buffer`` is any bytes-like object (bytes, memoryview, uint8 array); message i is
    ``buffer[offsets[i]:offsets[i] + lengths[i]]``. Offsets need not be sorted nor contiguous.
    """

    buffer: object
    offsets: np.ndarray
    lengths: np.ndarray


# --------------------------------------------------------------------------------------------
# Layout of a message type, derived from the typestore's field definitions.

_PRIMITIVES = {
    'bool': '?',
    'byte': 'u1',
    'char': 'u1',
    'octet': 'u1',
    'uint8': 'u1',
    'int8': 'i1',
    'uint16': '<u2',
    'int16': '<i2',
    'uint32': '<u4',
    'int32': '<i4',
    'uint64': '<u8',
    'int64': '<i8',
    'float32': '<f4',
    'float64': '<f8',
}
_TIME_TYPES = ('builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration')


@dataclass(frozen=True)
class _Item:
    """One primitive, fixed array, time or string of the flattened message."""

    column: str
    kind: str  # 'value', 'time' (sec + nanosec pair -> *_ns) or 'string'
    dtype: str  # numpy dtype of one element ('' for strings)
    count: int  # 0 for a scalar, k for a fixed array of k elements


def _column_name(path: str, kind: str) -> str:
    if path == 'header.stamp':
        return 'stamp_ns'
    if path == 'header.frame_id':
        return 'frame_id'
    return f'{path}_ns' if kind == 'time' else path


def _flatten(msgtype: str, prefix: str = '') -> list[_Item] | None:
    """Flattened items of ``msgtype``, or None when its size varies beyond one string."""
    try:
        fields = fielddefs(msgtype)[1]
    except KeyError:
        raise CdrError(f'unknown message type {msgtype!r}') from None
    items: list[_Item] = []
    for name, (nodetype, detail) in fields:
        path = prefix + name
        if nodetype == jazzy_types.NAME:  # a nested message
            if detail in _TIME_TYPES:
                items.append(_Item(_column_name(path, 'time'), 'time', '', 0))
                continue
            sub = _flatten(detail, path + '.')
            if sub is None:
                return None
            items.extend(sub)
        elif nodetype == jazzy_types.BASE:  # a primitive or a string
            base, _bound = detail
            if base == 'string':
                items.append(_Item(_column_name(path, 'string'), 'string', '', 0))
            elif base in _PRIMITIVES:
                items.append(_Item(path, 'value', _PRIMITIVES[base], 0))
            else:
                return None  # wstring and the like
        elif nodetype == jazzy_types.ARRAY:  # fixed length
            (elem_kind, elem), count = detail
            if elem_kind != jazzy_types.BASE or elem[0] not in _PRIMITIVES:
                return None
            items.append(_Item(path, 'value', _PRIMITIVES[elem[0]], int(count)))
        else:  # a sequence: variable length
            return None
    return items


@cache
def _items(msgtype: str) -> tuple[_Item, ...] | None:
    items = _flatten(msgtype)
    if items is None or sum(item.kind == 'string' for item in items) > 1:
        return None
    return tuple(items)


def is_fixed_layout(msgtype: str) -> bool:
    """True when ``msgtype`` is decoded vectorised (no sequences, at most one string)."""
    return _items(msgtype) is not None


def string_column(msgtype: str) -> str | None:
    """The string column of a fixed-layout type ('frame_id' for stamped types), else None."""
    items = _items(msgtype)
    return next((item.column for item in items or () if item.kind == 'string'), None)


def known_msgtype(msgtype: str) -> bool:
    """True when the typestore knows ``msgtype`` (``pkg/msg/Name``)."""
    return msgtype in jazzy_types.TYPES or msgtype in _typestore().fielddefs


def register_msgdef(msgtype: str, msgdef: str) -> None:
    """Teach the typestore ``msgtype`` from its concatenated ``.msg`` text (an MCAP schema).

    Types already known are left as they are.
    """
    if known_msgtype(msgtype):
        return
    from rosbags.typesys import get_types_from_msg

    try:
        types = get_types_from_msg(msgdef, msgtype)
    except Exception as exc:  # noqa: BLE001 - rosbags raises parser-specific errors
        raise CdrError(f'cannot parse the definition of {msgtype!r}: {exc}') from None
    _typestore().register({k: v for k, v in types.items() if not known_msgtype(k)})


class _Layout(NamedTuple):
    """Byte layout of one message type for one string length."""

    dtype: np.dtype  # structured, itemsize = payload size (encapsulation header included)
    size: int  # payload bytes


def _align(pos: int, alignment: int) -> int:
    return (pos + alignment - 1) // alignment * alignment


@cache
def _layout(msgtype: str, string_len: int) -> _Layout:
    """Layout of ``msgtype`` whose string occupies ``string_len`` bytes (NUL included)."""
    items = _items(msgtype)
    assert items is not None
    names: list[str] = ['__encap', '__options']
    formats: list[object] = ['>u2', '>u2']
    offsets: list[int] = [0, 2]

    def put(name: str, fmt: object, alignment: int, size: int) -> None:
        nonlocal pos
        pos = _align(pos, alignment)
        names.append(name)
        formats.append(fmt)
        offsets.append(4 + pos)  # alignment counts from the body, after the encapsulation
        pos += size

    pos = 0
    for item in items:
        if item.kind == 'time':
            put(item.column + '.sec', '<i4', 4, 4)
            put(item.column + '.nanosec', '<u4', 4, 4)
        elif item.kind == 'string':
            put('__strlen', '<u4', 4, 4)
            if string_len > 0:
                put(item.column, f'S{string_len}', 1, string_len)
        else:
            elem = np.dtype(item.dtype)
            fmt = (elem, (item.count,)) if item.count else elem
            put(item.column, fmt, elem.itemsize, elem.itemsize * max(item.count, 1))
    size = 4 + pos
    dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': size})
    return _Layout(dtype, size)


@cache
def _strlen_offset(msgtype: str) -> int:
    """Payload offset of the string's u32 length (fixed: nothing variable precedes it)."""
    return _layout(msgtype, 0).dtype.fields['__strlen'][1]


# --------------------------------------------------------------------------------------------
# Gathering fixed-size records out of a byte buffer.


def as_u8(buffer: object) -> np.ndarray:
    """A flat uint8 view of a bytes-like object or array (no copy)."""
    arr = buffer if isinstance(buffer, np.ndarray) else np.frombuffer(buffer, np.uint8)
    return arr.reshape(-1).view(np.uint8)


def gather(buf: np.ndarray, offsets: np.ndarray, size: int) -> np.ndarray:
    """Copy the ``size``-byte records starting at ``offsets`` of ``buf`` into an (N,) V-array.

    One fancy index over an overlapping stride-1 view: numpy copies each record with memcpy.
    """
    if len(offsets) == 0:
        return np.empty(0, np.dtype((np.void, max(size, 1))))
    view = np.ndarray((buf.size - size + 1,), np.dtype((np.void, size)), buf, 0, (1,))
    return view[offsets]


def gather_int(buf: np.ndarray, offsets: np.ndarray, dtype: str) -> np.ndarray:
    """The (unaligned) integers of ``dtype`` at byte ``offsets`` of ``buf``."""
    dt = np.dtype(dtype)
    if dt.itemsize == 1:
        return buf[offsets].view(dt)
    view = np.ndarray((buf.size - dt.itemsize + 1,), dt, buf, 0, (1,))
    return view[offsets]


def scatter(buf: np.ndarray, offsets: np.ndarray, records: np.ndarray) -> None:
    """Write the (N,) fixed-size ``records`` into ``buf`` at byte ``offsets``."""
    size = records.dtype.itemsize
    if len(offsets) == 0:
        return
    view = np.ndarray((buf.size - size + 1,), np.dtype((np.void, size)), buf, 0, (1,))
    view[offsets] = records.view(np.dtype((np.void, size)))


# --------------------------------------------------------------------------------------------
# Decoding.


def _as_payloads(payloads: Payloads | tuple | Sequence[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if isinstance(payloads, Payloads) or (
        isinstance(payloads, tuple)
        and len(payloads) == 3
        and not isinstance(payloads[1], (bytes, bytearray, memoryview))
    ):
        buffer, offsets, lengths = payloads
        return (
            as_u8(buffer),
            np.asarray(offsets, np.int64).reshape(-1),
            np.asarray(lengths, np.int64).reshape(-1),
        )
    joined = join_payloads(payloads)
    return joined.buffer, joined.offsets, joined.lengths


def empty_columns(msgtype: str) -> Columns:
    """Columns of zero messages of ``msgtype`` (every key and dtype as ``decode`` gives)."""
    return decode(msgtype, [])


def _column_specs(items: tuple[_Item, ...]) -> list[tuple[str, np.dtype, tuple[int, ...]]]:
    specs = []
    for item in items:
        if item.kind == 'time':
            specs.append((item.column, np.dtype(np.int64), ()))
        elif item.kind == 'value':
            specs.append(
                (item.column, np.dtype(item.dtype).newbyteorder('='), (item.count,) if item.count else ())
            )
    return specs


def column_specs(msgtype: str) -> list[tuple[str, np.dtype, tuple[int, ...]]]:
    """(name, dtype, per-message shape) of the numeric columns ``decode`` gives for a
    fixed-layout type (empty for other types)."""
    items = _items(msgtype)
    return _column_specs(items) if items is not None else []


def decode(
    msgtype: str, payloads: Payloads | tuple | Sequence[bytes], out: dict[str, np.ndarray] | None = None
) -> Columns:
    """Decode N CDR payloads of ``msgtype`` into columns (see the module docstring).

    ``payloads``: a list of bytes, or ``(buffer, offsets, lengths)``. ``out``: optional arrays of
    N rows for the numeric columns (``column_specs``), e.g. slices of preallocated columns, which
    are filled and returned instead of new arrays. Raises ``CdrError`` for an unknown type or a
    payload that does not fit the type.
    """
    buf, offsets, lengths = _as_payloads(payloads)
    if not known_msgtype(msgtype):
        raise CdrError(f'unknown message type {msgtype!r}')
    items = _items(msgtype)
    n = len(offsets)
    if n and (lengths.min() < 4 or (offsets + lengths).max() > buf.size or offsets.min() < 0):
        raise CdrError(f'{msgtype}: payload offsets/lengths outside the buffer')
    if items is None:
        return _decode_fallback(msgtype, buf, offsets, lengths)
    columns: Columns = {}
    for name, dtype, shape in _column_specs(items):
        columns[name] = np.empty((n, *shape), dtype) if out is None else out[name]
    string_col = next((item.column for item in items if item.kind == 'string'), None)
    try:
        return _decode_fixed(msgtype, buf, offsets, lengths, columns, string_col)
    except _BigEndian:  # rare (other DDS vendors): rosbags per message, then flatten
        flat = _decode_via_rosbags(msgtype, buf, offsets, lengths)
        for name, value in flat.items():
            if isinstance(columns.get(name), np.ndarray):
                columns[name][...] = value
            else:
                columns[name] = value
        return columns


def _decode_fixed(
    msgtype: str,
    buf: np.ndarray,
    offsets: np.ndarray,
    lengths: np.ndarray,
    columns: Columns,
    string_col: str | None,
) -> Columns:
    n = len(offsets)
    if string_col is None:
        _decode_group(msgtype, -1, buf, offsets, lengths, None, columns, None)
        return columns
    if n == 0:
        columns[string_col] = ''
        return columns
    soff = _strlen_offset(msgtype)
    if lengths.min() < soff + 4:
        raise CdrError(f'{msgtype}: payload shorter than its fixed prefix')
    if gather_int(buf, offsets[:1], '>u2')[0] != _CDR_LE:
        raise _BigEndian  # (or unknown, which the rosbags path reports)
    # Common case: one frame_id length for all; the layout of the first message is tried.
    first_len = int(gather_int(buf, offsets[:1] + soff, '<u4')[0])
    try:
        strings = _decode_group(
            msgtype, first_len, buf, offsets, lengths, None, columns, string_col, tentative=True
        )
        columns[string_col] = _merge_strings([(None, strings)], n)
        return columns
    except _Regroup:
        pass
    if (gather_int(buf, offsets, '>u2') != _CDR_LE).any():
        raise _BigEndian
    slen = gather_int(buf, offsets + soff, '<u4')
    uniq, inverse = np.unique(slen, return_inverse=True)
    groups: list[tuple[np.ndarray | None, np.ndarray]] = []
    for k, string_len in enumerate(uniq.tolist()):
        idx = np.flatnonzero(inverse == k)
        groups.append(
            (
                idx,
                _decode_group(msgtype, string_len, buf, offsets[idx], lengths[idx], idx, columns, string_col),
            )
        )
    columns[string_col] = _merge_strings(groups, n)
    return columns


def _decode_group(
    msgtype: str,
    string_len: int,
    buf: np.ndarray,
    offsets: np.ndarray,
    lengths: np.ndarray,
    idx: np.ndarray | None,
    columns: Columns,
    string_col: str | None,
    tentative: bool = False,
) -> np.ndarray:
    """Decode messages of one layout into ``columns`` (at rows ``idx``); return their strings.

    ``tentative``: raise ``_Regroup`` (before writing anything) when some message has another
    layout.
    """
    lay = _layout(msgtype, string_len)
    # XCDR1 writers may pad the payload to a multiple of 4 (Cyclone); Fast DDS does not.
    bad = (lengths < lay.size) | (lengths > lay.size + 3)
    if bad.any():
        if tentative:
            raise _Regroup
        raise CdrError(
            f'{msgtype}: payload of {int(lengths[bad][0])} bytes, expected '
            f'{lay.size} for a {max(string_len - 1, 0)}-character string'
        )
    recs = gather(buf, offsets, lay.size).view(lay.dtype)
    encap = recs['__encap']
    if (encap != _CDR_LE).any():
        if ((encap != _CDR_LE) & (encap != _CDR_BE)).any():
            raise CdrError(
                f'{msgtype}: unknown CDR encapsulation ' f'{int(encap[(encap != _CDR_LE)][0]):#06x}'
            )
        raise _BigEndian
    if tentative and string_col is not None and (recs['__strlen'] != string_len).any():
        raise _Regroup
    fields = lay.dtype.fields
    for name, out in columns.items():
        if name + '.sec' in fields:
            value = recs[name + '.sec'].astype(np.int64) * _NS + recs[name + '.nanosec']
        elif name in fields and name != string_col:
            value = recs[name]
        else:
            continue
        if idx is None:
            out[...] = value
        else:
            out[idx] = value
    if string_col is None:
        return np.empty(0, 'S1')
    if string_len <= 0:
        return np.full(len(offsets), b'', 'S1')
    return recs[string_col]


def _merge_strings(groups: list[tuple[np.ndarray | None, np.ndarray]], n: int) -> str | np.ndarray:
    """One ``str`` when all strings are equal, else an object array of ``str``."""
    firsts = {bytes(values[0]) for _, values in groups}
    if len(firsts) == 1 and all((values == values[0]).all() for _, values in groups):
        return firsts.pop().decode('utf-8', 'replace')
    out = np.empty(n, object)
    for idx, values in groups:
        decoded = [v.decode('utf-8', 'replace') for v in values.tolist()]
        if idx is None:
            out[:] = decoded
        else:
            out[idx] = decoded
    return out


def _deserialize_all(msgtype: str, buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray) -> list[object]:
    messages = []
    for i, (off, length) in enumerate(zip(offsets.tolist(), lengths.tolist())):
        try:
            messages.append(_typestore().deserialize_cdr(buf[off : off + length].tobytes(), msgtype))
        except Exception as exc:  # noqa: BLE001 - rosbags raises several error types
            raise CdrError(f'{msgtype}: message {i} does not deserialise: {exc}') from None
    return messages


def _get_path(msg: object, path: str) -> object:
    for part in path.split('.'):
        msg = getattr(msg, part)
    return msg


def from_messages(msgtype: str, messages: Sequence[object]) -> Columns:
    """Columns of message objects of a fixed-layout type (rosbags, rclpy or mcap_ros2 objects:
    anything with the ROS field names as attributes); one Python step per message."""
    items = _items(msgtype)
    if items is None:
        raise CdrError(f'{msgtype} has no fixed layout')
    n = len(messages)
    columns: Columns = {}
    for item in items:
        if item.kind == 'time':
            path = 'header.stamp' if item.column == 'stamp_ns' else item.column[:-3]
            times = [_get_path(m, path) for m in messages]
            columns[item.column] = np.array([t.sec * _NS + t.nanosec for t in times], np.int64)
        elif item.kind == 'string':
            path = 'header.frame_id' if item.column == 'frame_id' else item.column
            values = np.empty(n, object)
            values[:] = [_get_path(m, path) for m in messages]
            columns[item.column] = (
                values[0] if n and (values == values[0]).all() else ('' if not n else values)
            )
        else:
            dtype = np.dtype(item.dtype).newbyteorder('=')
            shape = (n, item.count) if item.count else (n,)
            columns[item.column] = np.array([_get_path(m, item.column) for m in messages], dtype).reshape(
                shape
            )
    return columns


def _decode_via_rosbags(msgtype: str, buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray) -> Columns:
    """Flat columns of a fixed-layout type, deserialised by rosbags (big-endian payloads)."""
    return from_messages(msgtype, _deserialize_all(msgtype, buf, offsets, lengths))


def _decode_fallback(msgtype: str, buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray) -> Columns:
    """Variable-size types: rosbags objects in ``message``, plus header stamp and frame."""
    messages = _deserialize_all(msgtype, buf, offsets, lengths)
    column = np.empty(len(messages), object)
    column[:] = messages
    columns: Columns = {'message': column}
    if _has_header(msgtype):
        columns['stamp_ns'] = header_stamps(msgtype, messages)
        frames = np.array([m.header.frame_id for m in messages], object)
        columns['frame_id'] = (
            frames[0] if len(frames) and (frames == frames[0]).all() else ('' if not len(frames) else frames)
        )
    return columns


def header_stamps(msgtype: str, messages: Sequence[object]) -> np.ndarray | None:
    """``header.stamp`` (int64 ns) of rosbags message objects, or None for a type without one."""
    if not _has_header(msgtype):
        return None
    return np.array([m.header.stamp.sec * _NS + m.header.stamp.nanosec for m in messages], np.int64)


def _has_header(msgtype: str) -> bool:
    fields = fielddefs(msgtype)[1]
    return any(name == 'header' and detail == 'std_msgs/msg/Header' for name, (_kind, detail) in fields)


# --------------------------------------------------------------------------------------------
# Encoding.


def encode(
    msgtype: str, columns: Mapping[str, object], frame_id: str | None = None, headroom: int = 0
) -> Payloads:
    """Serialise N messages of ``msgtype`` from ``columns`` (the keys ``decode`` returns).

    ``frame_id`` (str) overrides ``columns['frame_id']``, which may be a str or a per-message
    sequence of str. Missing value columns are zero (the ROS default); scalars broadcast; an
    unknown key raises ``CdrError``. ``headroom``: free (zero) bytes left before each payload,
    where a caller can put a record header without copying the payload. Returns ``Payloads``
    whose ``buffer`` is a uint8 array.
    """
    if not known_msgtype(msgtype):
        raise CdrError(f'unknown message type {msgtype!r}')
    items = _items(msgtype)
    if items is None:
        return _encode_fallback(msgtype, columns, headroom)
    string_col = next((item.column for item in items if item.kind == 'string'), None)
    known = {item.column for item in items}
    unknown = set(columns) - known
    if unknown:
        raise CdrError(
            f'{msgtype}: unknown column(s) {sorted(unknown)}; ' f'expected some of {sorted(known)}'
        )
    n = _row_count(msgtype, columns, items)
    if string_col is None:
        strings: object = ''
    else:
        strings = frame_id if frame_id is not None else columns.get(string_col, '')
    if string_col is None or isinstance(strings, str):
        raw = strings.encode() if isinstance(strings, str) else b''
        if b'\x00' in raw:
            raise CdrError(f'{msgtype}: {string_col} contains a NUL character')
        string_len = len(raw) + 1 if string_col else -1
        recs = _encode_group(msgtype, string_len, raw, columns, slice(None), n, headroom)
        size = recs.dtype.itemsize
        return Payloads(
            recs.view(np.uint8),
            np.arange(n, dtype=np.int64) * size + headroom,
            np.full(n, size - headroom, np.int64),
        )
    values = np.asarray(strings, object)
    if values.shape != (n,):
        raise CdrError(f'{msgtype}: {string_col} has {values.size} entries for {n} messages')
    uniq, inverse = np.unique(values.astype(str), return_inverse=True)
    parts, offsets, lengths, base = [], np.empty(n, np.int64), np.empty(n, np.int64), 0
    for k, value in enumerate(uniq.tolist()):
        idx = np.flatnonzero(inverse == k)
        raw = value.encode()
        if b'\x00' in raw:
            raise CdrError(f'{msgtype}: {string_col} contains a NUL character')
        recs = _encode_group(msgtype, len(raw) + 1, raw, columns, idx, n, headroom)
        size = recs.dtype.itemsize
        offsets[idx] = base + np.arange(len(idx), dtype=np.int64) * size + headroom
        lengths[idx] = size - headroom
        base += recs.nbytes
        parts.append(recs.view(np.uint8))
    buffer = np.concatenate(parts) if parts else np.empty(0, np.uint8)
    return Payloads(buffer, offsets, lengths)


def _row_count(msgtype: str, columns: Mapping[str, object], items: tuple[_Item, ...]) -> int:
    """Message count: the length of the per-message columns (scalars broadcast)."""
    counts = set()
    for item in items:
        value = columns.get(item.column)
        if value is not None and item.kind != 'string':
            arr = np.asarray(value)
            if arr.ndim == (2 if item.count else 1):
                counts.add(arr.shape[0])
    if len(counts) > 1:
        raise CdrError(f'{msgtype}: columns of different lengths {sorted(counts)}')
    if not counts:
        raise CdrError(f'{msgtype}: no per-message column gives the message count')
    return counts.pop()


@cache
def _headroom_dtype(msgtype: str, string_len: int, headroom: int) -> np.dtype:
    """The payload layout moved ``headroom`` bytes into a larger record."""
    dtype = _layout(msgtype, string_len).dtype
    if not headroom:
        return dtype
    names = list(dtype.names)
    return np.dtype(
        {
            'names': names,
            'formats': [dtype.fields[k][0] for k in names],
            'offsets': [dtype.fields[k][1] + headroom for k in names],
            'itemsize': dtype.itemsize + headroom,
        }
    )


def record_dtype(msgtype: str, frame_id: str, headroom: int = 0) -> np.dtype:
    """The structured dtype of one serialised message of the fixed-layout ``msgtype`` whose string
    is ``frame_id``, after ``headroom`` bytes (what :func:`encode_records` fills)."""
    if _items(msgtype) is None:
        raise CdrError(f'{msgtype} has no fixed layout')
    raw = frame_id.encode()
    return _headroom_dtype(msgtype, len(raw) + 1 if string_column(msgtype) else -1, headroom)


def encode_records(msgtype: str, columns: Mapping[str, object], frame_id: str, out: np.ndarray) -> None:
    """:func:`encode` into ``out``: zeroed records of ``record_dtype(msgtype, frame_id, h)``,
    e.g. a strided view into a larger buffer, one per message (the message count)."""
    items = _items(msgtype)
    if items is None:
        raise CdrError(f'{msgtype} has no fixed layout')
    unknown = set(columns) - {item.column for item in items}
    if unknown:
        raise CdrError(f'{msgtype}: unknown column(s) {sorted(unknown)}')
    n = _row_count(msgtype, columns, items)
    if n != len(out):
        raise CdrError(f'{msgtype}: {n} messages for {len(out)} records')
    raw = frame_id.encode()
    if b'\x00' in raw:
        raise CdrError(f'{msgtype}: frame_id contains a NUL character')
    string_len = len(raw) + 1 if string_column(msgtype) else -1
    _encode_group(msgtype, string_len, raw, columns, slice(None), n, 0, recs=out)


def _encode_group(
    msgtype: str,
    string_len: int,
    raw: bytes,
    columns: Mapping[str, object],
    rows: slice | np.ndarray,
    n: int,
    headroom: int,
    recs: np.ndarray | None = None,
) -> np.ndarray:
    """Structured records (``headroom`` bytes, payload) of the messages ``rows``, all with the
    string ``raw`` (into the zeroed ``recs`` when given)."""
    count = n if isinstance(rows, slice) else len(rows)
    if recs is None:
        recs = np.zeros(count, _headroom_dtype(msgtype, string_len, headroom))  # zero padding
    recs['__encap'] = _CDR_LE
    for item in _items(msgtype):
        if item.kind == 'string':
            recs['__strlen'] = string_len
            if string_len > 0:
                recs[item.column] = raw
            continue
        value = columns.get(item.column)
        if value is None:
            continue
        arr = np.asarray(value)
        if arr.ndim == (2 if item.count else 1):
            arr = arr[rows]
        if item.kind == 'time':
            ns = arr.astype(np.int64)
            sec = np.floor_divide(ns, _NS)
            if sec.size and (sec.min() < -(2**31) or sec.max() >= 2**31):
                raise CdrError(f'{msgtype}: {item.column} outside the int32 seconds range')
            recs[item.column + '.sec'] = sec
            recs[item.column + '.nanosec'] = ns - sec * _NS
        else:
            try:
                recs[item.column] = arr
            except ValueError as exc:
                raise CdrError(f'{msgtype}: column {item.column!r}: {exc}') from None
    return recs


def _encode_fallback(msgtype: str, columns: Mapping[str, object], headroom: int) -> Payloads:
    """Variable-size types: ``columns['message']`` holds rosbags message objects."""
    if set(columns) - {'message', 'stamp_ns', 'frame_id'} or 'message' not in columns:
        raise CdrError(
            f'{msgtype} has no fixed layout: give its rosbags message objects in ' f'the column "message"'
        )
    parts = []
    for i, msg in enumerate(columns['message']):
        try:
            parts.append(bytes(_typestore().serialize_cdr(msg, msgtype)))
        except Exception as exc:  # noqa: BLE001 - rosbags raises several error types
            raise CdrError(f'{msgtype}: message {i} does not serialise: {exc}') from None
    return join_payloads(parts, headroom)


def join_payloads(parts: Sequence[bytes], headroom: int = 0) -> Payloads:
    """``Payloads`` of byte strings in one writable buffer, each after ``headroom`` zero
    bytes."""
    lengths = np.fromiter(map(len, parts), np.int64, len(parts))
    offsets = np.cumsum(lengths + headroom) - lengths
    pad = bytes(headroom)
    joined = b''.join(pad + p for p in parts) if headroom else b''.join(parts)
    return Payloads(np.frombuffer(bytearray(joined), np.uint8), offsets, lengths)  # writable
