"""msgs_adapters.cdr against rosbags and rclpy (the independent CDR implementations).

Both directions: our encode -> rosbags / rclpy deserialisers, and rosbags / rclpy serialisers ->
our decode. Decoded field values are compared, never bytes (Fast-CDR leaves padding unset).
"""

from __future__ import annotations

import importlib
import zlib

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from msgs_adapters import cdr

CONTRACT_TYPES = [
    'sensor_msgs/msg/FluidPressure',
    'sensor_msgs/msg/Temperature',
    'sensor_msgs/msg/RelativeHumidity',
    'sensor_msgs/msg/Imu',
    'sensor_msgs/msg/NavSatFix',
    'geometry_msgs/msg/TwistWithCovarianceStamped',
    'geometry_msgs/msg/Vector3Stamped',
    'rosgraph_msgs/msg/Clock',
]
# Frame ids of several lengths, including pairs that pad to the same payload size.
FRAMES = ['probe', 'base_link', 'enu', 'gps', 'abcd', '', 'a_rather_long_frame_name_01']


def rclpy_class(msgtype: str):
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def field(msg: object, path: str) -> object:
    for part in path.split('.'):
        msg = getattr(msg, part)
    return msg


def set_field(msg: object, path: str, value: object) -> None:
    *parents, last = path.split('.')
    for part in parents:
        msg = getattr(msg, part)
    setattr(msg, last, value)


def reference(msg: object, column: str) -> object:
    """The value of ``column`` read from a message object by its ROS field names."""
    if column == 'stamp_ns':
        return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    if column == 'clock_ns':
        return msg.clock.sec * 10**9 + msg.clock.nanosec
    if column == 'frame_id':
        return msg.header.frame_id
    return field(msg, column)


def random_columns(msgtype: str, n: int, rng: np.random.Generator) -> dict:
    """Random values for every column, with NaN, infinities, signed zero and int extremes."""
    columns = {}
    for name, dtype, shape in cdr.column_specs(msgtype):
        size = (n, *shape)
        if name.endswith('_ns'):
            # Negative times too: sec is floor-divided, nanosec stays in [0, 1e9).
            values = rng.integers(-(2**31) * 10**9, (2**31 - 1) * 10**9, size=size)
            values[:2] = [0, 1_700_000_000_999_999_999][:n]
        elif dtype.kind == 'f':
            values = rng.normal(0, 1e5, size=size)
            flat = values.reshape(n, -1)
            flat[0, 0], flat[-1, -1] = np.nan, np.inf
            if n > 2:
                flat[1, 0], flat[2, 0] = -np.inf, -0.0
        else:
            info = np.iinfo(dtype)
            values = rng.integers(info.min, info.max, size=size, endpoint=True).astype(dtype)
            values.reshape(n, -1)[0, 0] = info.min
            values.reshape(n, -1)[-1, -1] = info.max
        columns[name] = values
    return columns


def assert_same(expected: object, actual: object, what: str) -> None:
    exp, act = np.asarray(expected), np.asarray(actual)
    if exp.dtype.kind == 'f':
        np.testing.assert_array_equal(np.signbit(exp), np.signbit(act), err_msg=what)
    np.testing.assert_array_equal(exp, act, err_msg=what)


def split(payloads: cdr.Payloads) -> list[bytes]:
    buf = cdr.as_u8(payloads.buffer)
    return [buf[o : o + n].tobytes() for o, n in zip(payloads.offsets, payloads.lengths)]


@pytest.mark.parametrize('msgtype', CONTRACT_TYPES)
def test_encode_is_read_by_rosbags_and_rclpy(msgtype):
    rng = np.random.default_rng(zlib.crc32(msgtype.encode()))  # not hash(): salted per process
    n = 40
    columns = random_columns(msgtype, n, rng)
    frames = None
    if cdr.string_column(msgtype):
        frames = np.array([FRAMES[i % len(FRAMES)] for i in range(n)], object)
        columns['frame_id'] = frames
    raw = split(cdr.encode(msgtype, columns))
    assert len(raw) == n
    cls = rclpy_class(msgtype)
    for i, payload in enumerate(raw):
        ours = {name: value[i] for name, value in columns.items()}
        for msg, who in (
            (cdr.TYPESTORE.deserialize_cdr(payload, msgtype), 'rosbags'),
            (deserialize_message(payload, cls), 'rclpy'),
        ):
            for name, value in ours.items():
                assert_same(value, reference(msg, name), f'{who} {msgtype} {name}[{i}]')


@pytest.mark.parametrize('msgtype', CONTRACT_TYPES)
def test_decode_of_rosbags_and_rclpy_bytes(msgtype):
    rng = np.random.default_rng(7 + zlib.crc32(msgtype.encode()))
    n = 30
    columns = random_columns(msgtype, n, rng)
    cls = rclpy_class(msgtype)
    rclpy_msgs, rosbags_msgs = [], []
    for i in range(n):
        msg = cls()
        for name, value in columns.items():
            if name in ('stamp_ns', 'clock_ns'):
                stamp = msg.header.stamp if name == 'stamp_ns' else msg.clock
                stamp.sec, stamp.nanosec = int(value[i] // 10**9), int(value[i] % 10**9)
            else:
                set_field(msg, name, value[i].tolist() if value.ndim > 1 else value[i].item())
        if hasattr(msg, 'header'):
            msg.header.frame_id = FRAMES[i % len(FRAMES)]
        rclpy_msgs.append(msg)
        rosbags_msgs.append(cdr.TYPESTORE.deserialize_cdr(serialize_message(msg), msgtype))
    for who, payloads in (
        ('rclpy', [serialize_message(m) for m in rclpy_msgs]),
        ('rosbags', [bytes(cdr.TYPESTORE.serialize_cdr(m, msgtype)) for m in rosbags_msgs]),
    ):
        decoded = cdr.decode(msgtype, payloads)
        assert set(decoded) == set(columns) | ({'frame_id'} if cdr.string_column(msgtype) else set())
        for name, value in decoded.items():
            if name == 'frame_id':
                assert list(value) == [m.header.frame_id for m in rclpy_msgs], who
                continue
            assert value.dtype == columns[name].dtype, name
            for i, msg in enumerate(rclpy_msgs):
                assert_same(reference(msg, name), value[i], f'{who} {msgtype} {name}[{i}]')


def test_constant_frame_is_a_string_and_buffer_form_is_accepted():
    n = 100
    columns = {'stamp_ns': np.arange(n) * 10_000_000, 'fluid_pressure': np.linspace(7e4, 8e4, n)}
    payloads = cdr.encode('sensor_msgs/msg/FluidPressure', columns, frame_id='probe')
    # Scatter the payloads in a larger buffer, out of order, as in an MCAP chunk.
    order = np.random.default_rng(3).permutation(n)
    buf = np.zeros(n * 100, np.uint8)
    parts = split(payloads)
    offsets = np.array([int(order[i]) * 100 + 3 for i in range(n)], np.int64)
    for off, part in zip(offsets, parts):
        buf[off : off + len(part)] = np.frombuffer(part, np.uint8)
    decoded = cdr.decode('sensor_msgs/msg/FluidPressure', (buf, offsets, np.array([len(p) for p in parts])))
    assert decoded['frame_id'] == 'probe'
    np.testing.assert_array_equal(decoded['fluid_pressure'], columns['fluid_pressure'])
    np.testing.assert_array_equal(decoded['stamp_ns'], columns['stamp_ns'])


def test_big_endian_payloads_are_decoded():
    msg = cdr.TYPESTORE.types['sensor_msgs/msg/Temperature']
    stamp = cdr.TYPESTORE.types['builtin_interfaces/msg/Time'](sec=5, nanosec=7)
    header = cdr.TYPESTORE.types['std_msgs/msg/Header'](stamp=stamp, frame_id='probe')
    values = [msg(header=header, temperature=t, variance=0.25) for t in (-40.0, 15.5)]
    raw = [
        bytes(cdr.TYPESTORE.serialize_cdr(m, 'sensor_msgs/msg/Temperature', little_endian=False))
        for m in values
    ]
    assert raw[0][:2] == b'\x00\x00'
    decoded = cdr.decode('sensor_msgs/msg/Temperature', raw)
    np.testing.assert_array_equal(decoded['temperature'], [-40.0, 15.5])
    np.testing.assert_array_equal(decoded['stamp_ns'], [5_000_000_007] * 2)
    assert decoded['frame_id'] == 'probe'


def test_diagnostic_array_falls_back_to_rosbags_objects():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    msgs = []
    for i in range(3):
        arr = DiagnosticArray()
        arr.header.stamp.sec, arr.header.frame_id = 100 + i, ''
        arr.status = [
            DiagnosticStatus(
                level=bytes([i % 3]),
                name=f'probe{i}',
                message='ok',
                values=[KeyValue(key='rate', value=str(99.5 + i))],
            )
        ]
        msgs.append(arr)
    mt = 'diagnostic_msgs/msg/DiagnosticArray'
    assert not cdr.is_fixed_layout(mt)
    decoded = cdr.decode(mt, [serialize_message(m) for m in msgs])
    np.testing.assert_array_equal(decoded['stamp_ns'], [100e9, 101e9, 102e9])
    assert [m.status[0].values[0].value for m in decoded['message']] == ['99.5', '100.5', '101.5']
    again = split(cdr.encode(mt, {'message': decoded['message']}))
    back = [deserialize_message(p, DiagnosticArray) for p in again]
    assert [b.status[0].name for b in back] == ['probe0', 'probe1', 'probe2']
    assert [b.status[0].level for b in back] == [b'\x00', b'\x01', b'\x02']


def test_errors_are_cdr_errors():
    with pytest.raises(cdr.CdrError, match='unknown message type'):
        cdr.decode('nope_msgs/msg/Nothing', [b'\x00\x01\x00\x00'])
    with pytest.raises(cdr.CdrError, match='unknown column'):
        cdr.encode('sensor_msgs/msg/FluidPressure', {'stamp_ns': [1], 'pressure': [1.0]})
    good = split(cdr.encode('sensor_msgs/msg/FluidPressure', {'stamp_ns': [1]}, 'probe'))[0]
    with pytest.raises(cdr.CdrError, match='payload of'):
        cdr.decode('sensor_msgs/msg/FluidPressure', [good[:-8]])
    with pytest.raises(cdr.CdrError, match='encapsulation'):
        cdr.decode('sensor_msgs/msg/FluidPressure', [b'\x00\x07' + good[2:]])
    with pytest.raises(cdr.CdrError, match='different lengths'):
        cdr.encode('sensor_msgs/msg/FluidPressure', {'stamp_ns': [1, 2], 'variance': [0.0]})


def test_empty_columns_have_the_decoded_dtypes():
    empty = cdr.empty_columns('sensor_msgs/msg/NavSatFix')
    assert empty['frame_id'] == ''
    assert empty['status.status'].dtype == np.int8
    assert empty['status.service'].dtype == np.uint16
    assert empty['position_covariance'].shape == (0, 9)
    assert empty['position_covariance_type'].dtype == np.uint8


def _header_doubles_types():
    from msgs_adapters.ros import header_doubles_encoder

    return [t for t in CONTRACT_TYPES if header_doubles_encoder(t, 'base_link') is not None]


@pytest.mark.parametrize('msgtype', _header_doubles_types())
@pytest.mark.parametrize('n', [1, 4])
def test_small_batch_encoder_is_read_by_rosbags_and_rclpy(msgtype, n):
    """``ros.FixedEncoder.encode_columns`` (the live publishers' encoder for a few messages of a
    header-plus-float64 type; its one-message path builds the payload from Python floats)
    against both deserialisers."""
    from msgs_adapters.ros import header_doubles_encoder

    enc = header_doubles_encoder(msgtype, 'base_link')
    rng = np.random.default_rng(11 + n)
    for trial in range(6):
        columns = random_columns(msgtype, max(n, 4), rng)
        if n == 1:  # one of the rows: NaN first, -inf and -0.0, plain numbers, inf last
            columns = {k: v[trial % 4 : trial % 4 + 1] for k, v in columns.items()}
        if trial == 1:  # Python lists, as the drivers hand them over
            columns = {k: v.tolist() for k, v in columns.items()}
        raw = enc.encode_columns(columns)
        assert len(raw) == n
        cls = rclpy_class(msgtype)
        for i, payload in enumerate(raw):
            for msg, who in (
                (cdr.TYPESTORE.deserialize_cdr(payload, msgtype), 'rosbags'),
                (deserialize_message(payload, cls), 'rclpy'),
            ):
                assert msg.header.frame_id == 'base_link'
                for name, value in columns.items():
                    assert_same(np.asarray(value)[i], reference(msg, name), f'{who} {msgtype} {name}[{i}]')


def test_contract_type_table_is_rosbags_jazzy_store():
    """msgs_adapters.jazzy_types (what the codecs and the bag writer use without building rosbags'
    typestore) holds rosbags' own Jazzy definitions, .msg texts and RIHS01 hashes."""
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.base import Nodetype

    from msgs_adapters import jazzy_types
    from msgs_adapters.topics import TOPICS

    store = get_typestore(Stores.ROS2_JAZZY)
    assert (jazzy_types.BASE, jazzy_types.NAME, jazzy_types.ARRAY, jazzy_types.SEQUENCE) == (
        Nodetype.BASE,
        Nodetype.NAME,
        Nodetype.ARRAY,
        Nodetype.SEQUENCE,
    )
    assert {s.msgtype for s in TOPICS.values()} <= set(jazzy_types.TYPES)
    for msgtype, (consts, fields, text, rihs) in jazzy_types.TYPES.items():
        want_consts, want_fields = store.fielddefs[msgtype]
        assert consts == tuple(tuple(c) for c in want_consts), msgtype
        assert fields == tuple(
            (n, (int(k), d if int(k) in (1, 2) else ((int(d[0][0]), d[0][1]), d[1])))
            for n, (k, d) in want_fields
        ), msgtype
        assert cdr.fielddefs(msgtype)[1] == fields
        assert text == store.generate_msgdef(msgtype, ros_version=2)[0] == cdr.msgdef(msgtype)
        assert rihs == store.hash_rihs01(msgtype) == cdr.type_hash(msgtype)
    # a Jazzy type outside the contract still comes from rosbags' store
    assert cdr.known_msgtype('std_msgs/msg/String')
    assert cdr.type_hash('std_msgs/msg/String') == store.hash_rihs01('std_msgs/msg/String')


def test_codecs_and_bag_io_do_not_build_rosbags_typestore(tmp_path):
    """Writing and reading a bag of the contract's types imports nothing of rosbags (its Jazzy
    typestore costs ~0.4 s of every command's start)."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from wind_node.io.bag.writer import BagWriter\n"
        "from wind_node.io.bag.reader import read_bag\n"
        f"p = {str(tmp_path / 'b')!r}\n"
        "with BagWriter(p) as w:\n"
        "    w.write_columns('/probe/static_pressure', {'stamp_ns': np.arange(3) * 10**7,"
        " 'fluid_pressure': np.ones(3)})\n"
        "c = read_bag(p)['/probe/static_pressure']\n"
        "assert list(c['fluid_pressure']) == [1.0] * 3 and c['frame_id'] == 'probe'\n"
        "print(sorted(m for m in sys.modules if m.startswith('rosbags')))\n"
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == '[]'
