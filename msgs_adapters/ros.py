"""rclpy-specific helpers of the node graph: message classes, QoS, raw CDR stamps, draining.

Everything here imports rclpy lazily (inside functions) except where a node needs it anyway, so
that ``msgs_adapters`` stays importable without ROS.

QoS used by the graph (see ``shared/reference/ros2-notes.md`` section 6 and the README):

- publishers of the graph (drivers, player, wind node) offer RELIABLE, KEEP_LAST ``depth``
  (default 100): a RELIABLE publisher feeds RELIABLE and BEST_EFFORT subscribers alike;
- the wind node and the recorder subscribe RELIABLE **KEEP_ALL** ("lossless"): a slow reader
  queues instead of overwriting, so a replay "as fast as it goes" loses nothing;
- subscribers to publishers that only offer BEST_EFFORT fall back to BEST_EFFORT (rosbag2's
  rule), since a RELIABLE reader would not match them.
"""

from __future__ import annotations

import importlib
import struct
from collections.abc import Iterable, Mapping, Sequence
from functools import cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.subscription import Subscription

    from msgs_adapters.topics import QosSpec

__all__ = [
    'NS',
    'msg_class',
    'publisher_qos',
    'subscriber_qos',
    'adapted_qos',
    'qos_spec_of_profile',
    'raw_stamp_ns',
    'drain',
    'diagnostic_array',
    'clock_payload',
    'serialize',
    'quiet_subscription_events',
    'SmallCodec',
    'small_codec',
    'header_doubles_encoder',
]

NS = 1_000_000_000
_STAMP_LE = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')


@cache
def msg_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Name`` (ValueError for an unknown type)."""
    try:
        pkg, kind, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f'unknown ROS message type {msgtype!r}') from None


def publisher_qos(depth: int = 100, keep_all: bool = False) -> QoSProfile:
    """QoS offered by the graph's publishers: RELIABLE, KEEP_LAST ``depth``, VOLATILE. With
    ``keep_all`` (the player): KEEP_ALL, so a reader that falls behind holds the publisher back
    (its ``publish`` blocks) instead of losing what it has not acknowledged."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if keep_all:
        return QoSProfile(
            history=HistoryPolicy.KEEP_ALL,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def subscriber_qos(lossless: bool = True, depth: int = 100, best_effort: bool = False) -> QoSProfile:
    """QoS of the graph's subscribers: RELIABLE KEEP_ALL when ``lossless`` (nothing overwritten
    while the reader is busy), else KEEP_LAST ``depth``; BEST_EFFORT when asked."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    rel = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
    if lossless and not best_effort:
        return QoSProfile(
            history=HistoryPolicy.KEEP_ALL, depth=1, reliability=rel, durability=DurabilityPolicy.VOLATILE
        )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=rel,
        durability=DurabilityPolicy.VOLATILE,
    )


def adapted_qos(node: Node, topic: str, lossless: bool = True, depth: int = 100) -> tuple[QoSProfile, list]:
    """Subscriber QoS matching the publishers now on ``topic``: BEST_EFFORT if every publisher
    offers only BEST_EFFORT, else :func:`subscriber_qos`. Returns (profile, offered profiles)."""
    from rclpy.qos import ReliabilityPolicy

    infos = node.get_publishers_info_by_topic(topic)
    offered = [i.qos_profile for i in infos]
    all_be = bool(offered) and all(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
    return subscriber_qos(lossless=lossless, depth=depth, best_effort=all_be), offered


def qos_spec_of_profile(profile: QoSProfile) -> QosSpec:
    """``msgs_adapters.topics.QosSpec`` of an rclpy QoSProfile (what a bag stores)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from msgs_adapters.topics import QosSpec

    return QosSpec(
        reliability='best_effort' if profile.reliability == ReliabilityPolicy.BEST_EFFORT else 'reliable',
        depth=int(profile.depth),
        history='keep_all' if profile.history == HistoryPolicy.KEEP_ALL else 'keep_last',
        durability='transient_local'
        if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else 'volatile',
    )


def raw_stamp_ns(raw: bytes) -> int | None:
    """The first ``builtin_interfaces/Time`` of a CDR payload, in ns: ``header.stamp`` of every
    stamped message, ``clock`` of rosgraph_msgs/Clock. None when the payload is too short or the
    value is not a time (negative, nanosec >= 1e9)."""
    if len(raw) < 12:
        return None
    sec, nsec = (_STAMP_LE if raw[1] & 1 else _STAMP_BE).unpack_from(raw, 4)
    if sec < 0 or nsec >= NS:
        return None
    return sec * NS + nsec


def drain(sub: Subscription, first: object | None = None, limit: int = 1_000_000) -> list:
    """Every message waiting on subscription ``sub`` (``first`` = the one the executor took).

    Called from ``sub``'s own callback under a SingleThreadedExecutor: the executor takes one
    message per wake-up, and its per-wake-up cost (~100 us) dominates at high rates; taking the
    rest here costs ~10 us per message.
    """
    out = [] if first is None else [first]
    handle = sub.handle
    msg_type, raw = sub.msg_type, sub.raw
    with handle:
        for _ in range(limit):
            info = handle.take_message(msg_type, raw)
            if info is None:
                break
            out.append(info[0])
    return out


def quiet_subscription_events() -> SubscriptionEventCallbacks:
    """Subscription event callbacks without rclpy's defaults (each is one more waitable that the
    SingleThreadedExecutor adds to its wait set on every wake-up). Incompatible QoS shows as a
    silent, unmatched topic on /diagnostics instead of a log line."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    return SubscriptionEventCallbacks(use_default_callbacks=False)


# ------------------------------------------------------------------------------------------
# Small-batch CDR decoding: the live path decodes one message per topic per probe scan, where
# the vectorised ``msgs_adapters.cdr.decode`` spends 30-40 us a call in numpy set-up; ``struct``
# does one message in 5-15 us. Same columns, same layout rules (XCDR1 little-endian, every
# primitive aligned to its size counted from the body start); larger batches go to ``cdr``.

_STRUCT_CODES = {
    'bool': '?',
    'byte': 'B',
    'char': 'B',
    'octet': 'B',
    'uint8': 'B',
    'int8': 'b',
    'uint16': 'H',
    'int16': 'h',
    'uint32': 'I',
    'int32': 'i',
    'uint64': 'Q',
    'int64': 'q',
    'float32': 'f',
    'float64': 'd',
}
_NP_TYPES = {
    '?': 'bool',
    'B': 'uint8',
    'b': 'int8',
    'H': 'uint16',
    'h': 'int16',
    'I': 'uint32',
    'i': 'int32',
    'Q': 'uint64',
    'q': 'int64',
    'f': 'float32',
    'd': 'float64',
}
_TIME = ('builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration')
SMALL_BATCH = 16


def _flat_items(msgtype: str, prefix: str = ''):
    """[(column, kind, code, count)] of a fixed-layout type, None if it has sequences or
    non-primitive arrays (kind: 'value', 'time', 'string')."""
    from msgs_adapters.cdr import fielddefs

    out = []
    for name, (nodetype, detail) in fielddefs(msgtype)[1]:
        path = prefix + name
        kind = int(nodetype)
        if kind == 2:
            if detail in _TIME:
                col = 'stamp_ns' if path == 'header.stamp' else f'{path}_ns'
                out.append((col, 'time', '', 0))
                continue
            sub = _flat_items(detail, path + '.')
            if sub is None:
                return None
            out.extend(sub)
        elif kind == 1:
            base = detail[0]
            if base == 'string':
                out.append(('frame_id' if path == 'header.frame_id' else path, 'string', '', 0))
            elif base in _STRUCT_CODES:
                out.append((path, 'value', _STRUCT_CODES[base], 0))
            else:
                return None
        elif kind == 3:
            (ek, elem), count = detail
            if int(ek) != 1 or elem[0] not in _STRUCT_CODES:
                return None
            out.append((path, 'value', _STRUCT_CODES[elem[0]], int(count)))
        else:
            return None
    return out


class _Layout:
    """``struct`` layout of one type for one string length (NUL included; -1: no string)."""

    def __init__(self, items, string_len: int):
        fmt = ['<4x']  # encapsulation header, checked by the caller
        pos = 0
        self.plan = []  # (column, kind, count, dtype) in value order
        for col, kind, code, count in items:
            if kind == 'time':
                pad = -pos % 4
                fmt.append(f'{pad}xiI' if pad else 'iI')
                pos += pad + 8
                self.plan.append((col, 'time', 2, 'int64'))
            elif kind == 'string':
                pad = -pos % 4
                fmt.append(f'{pad}xI' if pad else 'I')
                pos += pad + 4
                fmt.append(f'{string_len}s')
                pos += string_len
                self.plan.append(('__strlen', 'skip', 1, ''))
                self.plan.append((col, 'string', 1, ''))
            else:
                size = struct.calcsize('<' + code)
                pad = -pos % size
                n = max(count, 1)
                fmt.append((f'{pad}x' if pad else '') + (f'{n}{code}' if n > 1 else code))
                pos += pad + size * n
                self.plan.append((col, 'value', n if count else 0, _NP_TYPES[code]))
        self.fmt = ''.join(fmt)
        self.struct = struct.Struct(self.fmt)
        self.size = self.struct.size


class SmallCodec:
    """Decode a few messages of one fixed-layout type with ``struct`` (columns exactly as
    ``msgs_adapters.cdr.decode``); batches above ``SMALL_BATCH`` go to ``cdr``. (Encoding stays
    with ``cdr.encode``, which is as fast for one message.)"""

    def __init__(self, msgtype: str) -> None:
        self.msgtype = msgtype
        self.items = _flat_items(msgtype)
        if self.items is not None and sum(i[1] == 'string' for i in self.items) > 1:
            self.items = None
        self.has_string = self.items is not None and any(i[1] == 'string' for i in self.items)
        self._layouts: dict[int, _Layout] = {}
        self._strlen_off = None
        if self.items is not None:
            # offset of the string length: everything before it is fixed
            if self.has_string:
                off, pos = 4, 0
                for _col, kind, code, count in self.items:
                    if kind == 'string':
                        off = 4 + pos + (-pos % 4)
                        break
                    if kind == 'time':
                        pos += (-pos % 4) + 8
                    else:
                        size = struct.calcsize('<' + code)
                        pos += (-pos % size) + size * max(count, 1)
                self._strlen_off = off

    def _layout(self, string_len: int) -> _Layout:
        lay = self._layouts.get(string_len)
        if lay is None:
            lay = self._layouts[string_len] = _Layout(self.items, string_len)
        return lay

    def plausible(self, raw: bytes) -> bool:
        """Cheap check before queueing: a CDR encapsulation header and, for little-endian
        payloads of a fixed-layout type, the length its string length implies."""
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1) or raw[2] != 0:
            return False
        if self.items is None or raw[1] != 1:
            return True
        slen = -1
        if self.has_string:
            off = self._strlen_off
            if len(raw) < off + 4:
                return False
            slen = int.from_bytes(raw[off : off + 4], 'little')
            if slen > len(raw):
                return False
        size = self._layout(slen).size
        return size <= len(raw) <= size + 3

    def decode(self, raws: Sequence[bytes]) -> dict[str, np.ndarray | str]:
        """Columns of ``raws`` (list of bytes); raises ``cdr.CdrError`` for a bad payload."""
        from msgs_adapters import cdr

        if self.items is None or len(raws) > SMALL_BATCH:
            return cdr.decode(self.msgtype, raws)
        rows = []
        strings = []
        for raw in raws:
            if len(raw) < 4 or raw[1] != 1 or raw[0] != 0:
                return cdr.decode(self.msgtype, raws)  # big-endian or odd: the general codec
            slen = -1
            if self.has_string:
                if len(raw) < self._strlen_off + 4:
                    raise cdr.CdrError(f'{self.msgtype}: payload shorter than its fixed prefix')
                slen = int.from_bytes(raw[self._strlen_off : self._strlen_off + 4], 'little')
            lay = self._layout(slen)
            if not lay.size <= len(raw) <= lay.size + 3:
                raise cdr.CdrError(f'{self.msgtype}: payload of {len(raw)} bytes, expected ' f'{lay.size}')
            rows.append(lay.struct.unpack_from(raw))
            strings.append(lay)
        n = len(rows)
        cols = {}
        lay = strings[0] if n else self._layout(0 if self.has_string else -1)
        k = 0
        for col, kind, count, dtype in lay.plan:
            if kind == 'time':
                cols[col] = np.fromiter((r[k] * NS + r[k + 1] for r in rows), np.int64, n)
                k += 2
            elif kind == 'skip':
                k += 1
            elif kind == 'string':
                vals = [r[k].rstrip(b'\x00').decode('utf-8', 'replace') for r in rows]
                cols[col] = (
                    vals[0]
                    if n and all(v == vals[0] for v in vals)
                    else ('' if not n else np.array(vals, dtype=object))
                )
                k += 1
            elif count:
                cols[col] = np.array([r[k : k + count] for r in rows], dtype=dtype).reshape(n, count)
                k += count
            else:
                cols[col] = np.array([r[k] for r in rows], dtype=dtype)
                k += 1
        if n and any(lay is not strings[0] for lay in strings):
            return cdr.decode(self.msgtype, raws)  # several string lengths: rare
        return cols


@cache
def small_codec(msgtype: str) -> SmallCodec:
    return SmallCodec(msgtype)


class FixedEncoder:
    """Messages of a fixed-layout type (``SmallCodec``'s types: no sequences, one string at
    most, the header's frame_id), byte-identical to ``cdr.encode`` (tests/test_twins.py): one
    ``struct`` layout, checked against ``cdr.encode`` when built, serves both entries.

    ``encode(stamp_ns, values)``: one message from Python numbers, ``values`` in the order of
    ``fields`` (the flattened fields after the header; an array field is its elements in order):
    the live path's encoder (``one_sample``). ``encode_columns(columns)``, for the types whose
    fields after the header are all float64 (``doubles``: FluidPressure, Temperature,
    RelativeHumidity, Vector3Stamped, Imu, TwistWithCovarianceStamped): a few messages from
    columns as ``cdr.encode`` takes them (missing ones 0, scalars broadcast), the doubles copied
    from one (N, k) array behind the header bytes built once (the live publishers)."""

    def __init__(self, msgtype: str, frame_id: str) -> None:
        from msgs_adapters import cdr

        items = _flat_items(msgtype)
        if (
            not items
            or items[0][:2] != ('stamp_ns', 'time')
            or items[1][:2] != ('frame_id', 'string')
            or any(k != 'value' for _, k, _c, _n in items[2:])
        ):
            raise ValueError(f'{msgtype} is not a header followed by fixed-size fields')
        self.msgtype = msgtype
        self.fields = [(col, max(count, 1)) for col, _k, _c, count in items[2:]]
        self.width = sum(w for _, w in self.fields)
        raw = frame_id.encode() + b'\x00'
        lay = _Layout(items, len(raw))
        self._struct = struct.Struct('<' + lay.fmt[len('<4x') :])
        self._frame = (len(raw), raw)
        zero = cdr.encode(msgtype, {'stamp_ns': np.zeros(1, np.int64)}, frame_id)
        size = int(zero.lengths[0])
        self._pad = b'\x00' * (size - 4 - self._struct.size)  # cdr's trailing alignment
        if self.encode(0, [0] * self.width) != cdr.as_u8(zero.buffer).tobytes()[:size]:
            raise ValueError(f'{msgtype}: struct layout differs from cdr.encode')
        self.doubles = len(items) > 2 and all(c == 'd' for _, _k, c, _n in items[2:])
        self.columns = []  # (column, first index, width, is_array)
        k = 0
        for col, _kind, _code, count in items[2:]:
            w = max(count, 1)
            self.columns.append((col, k, w, count > 0))
            k += w
        self.known = {c[0] for c in self.columns} | {'stamp_ns', 'frame_id'}
        if self.doubles:
            # the header after the stamp (string length, frame_id, padding to the first
            # double) as the checked layout packs it, then the doubles
            body = self._struct.pack(0, 0, *self._frame, *[0.0] * self.width)
            self.tail = body[8 : len(body) - 8 * self.width]
            self._row_le = struct.Struct(f'<{self.width}d')

    def encode(self, stamp_ns: int, values: Sequence[float]) -> bytes:
        sec, nsec = divmod(int(stamp_ns), NS)
        return b'\x00\x01\x00\x00' + self._struct.pack(sec, nsec, *self._frame, *values) + self._pad

    def encode_columns(self, columns: Mapping[str, ArrayLike]) -> list[bytes]:
        """Payloads of the messages in ``columns`` (a ``doubles`` type only)."""
        if not self.doubles:
            raise ValueError(f'{self.msgtype} is not a header followed by float64 fields')
        unknown = set(columns) - self.known
        if unknown:
            from msgs_adapters.cdr import CdrError

            raise CdrError(f'{self.msgtype}: unknown column(s) {sorted(unknown)}')
        head = b'\x00\x01\x00\x00'
        if len(columns['stamp_ns']) == 1:  # the live case: Python floats, no numpy set-up
            row = self._one_row(columns)
            if row is not None:
                sec, nsec = divmod(int(columns['stamp_ns'][0]), NS)
                return [head + _STAMP_LE.pack(sec, nsec) + self.tail + self._row_le.pack(*row)]
        t = np.atleast_1d(np.asarray(columns['stamp_ns'], np.int64))
        n = len(t)
        mat = np.zeros((n, self.width))
        for col, k, w, is_array in self.columns:
            v = columns.get(col)
            if v is None:
                continue
            v = np.asarray(v, float)
            if is_array:
                mat[:, k : k + w] = v.reshape(-1, w) if v.ndim else v
            else:
                mat[:, k] = v
        sec, nsec = np.divmod(t, NS)
        pack = _STAMP_LE.pack
        tail = self.tail
        return [
            head + pack(s, ns) + tail + row.tobytes() for s, ns, row in zip(sec.tolist(), nsec.tolist(), mat)
        ]

    def _one_row(self, columns) -> list | None:
        """The float64 fields of one message as a list (None: shapes the array path handles)."""
        row = [0.0] * self.width
        for col, k, w, is_array in self.columns:
            v = columns.get(col)
            if v is None:
                continue
            if isinstance(v, np.ndarray):
                v = v.tolist()
            if not isinstance(v, list) or len(v) != 1:
                return None
            v = v[0]
            if is_array:
                if not isinstance(v, list) or len(v) != w:
                    return None
                row[k : k + w] = [float(x) for x in v]
            else:
                row[k] = float(v)
        return row


@cache
def fixed_encoder(msgtype: str, frame_id: str) -> FixedEncoder:
    """:class:`FixedEncoder` of ``msgtype`` with ``frame_id`` (cached)."""
    return FixedEncoder(msgtype, frame_id)


@cache
def header_doubles_encoder(msgtype: str, frame_id: str) -> FixedEncoder | None:
    """:func:`fixed_encoder` of ``msgtype`` when its fields after the header are all float64
    (``encode_columns`` serves it), else None."""
    try:
        enc = fixed_encoder(msgtype, frame_id)
    except ValueError:
        return None
    return enc if enc.doubles else None


def serialize(msg: object) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


def clock_payload(t_ns: int) -> bytes:
    """CDR bytes of rosgraph_msgs/Clock at ``t_ns``."""
    sec, nsec = divmod(int(t_ns), NS)
    return b'\x00\x01\x00\x00' + _STAMP_LE.pack(sec, nsec)


_LEVELS = {'ok': 0, 'warn': 1, 'error': 2, 'stale': 3}


def diagnostic_array(
    stamp_ns: int, statuses: Iterable[tuple[str, str, str, str, Mapping[str, object]]]
) -> object:
    """A diagnostic_msgs/DiagnosticArray message object.

    ``statuses``: iterable of (name, level 'ok'|'warn'|'error'|'stale', message, hardware_id,
    {key: value}) tuples; values are formatted with ``str`` (floats with 6 significant digits).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    arr = DiagnosticArray()
    sec, nsec = divmod(int(stamp_ns), NS)
    arr.header.stamp.sec, arr.header.stamp.nanosec = sec, nsec
    for name, level, message, hw, values in statuses:
        st = DiagnosticStatus()
        st.level = bytes([_LEVELS.get(level, 2)])
        st.name = str(name)
        st.message = str(message)[:200]
        st.hardware_id = str(hw)
        for k, v in values.items():
            st.values.append(KeyValue(key=str(k), value=f'{v:.6g}' if isinstance(v, float) else str(v)))
        arr.status.append(st)
    return arr
