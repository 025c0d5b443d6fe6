"""The ROS 2 Jazzy definitions of the contract's message types, without importing rosbags.

Building rosbags' Jazzy typestore imports every message package of every ROS 2 release (~0.4 s,
half the start of ``windcomp process``); the codecs need only the contract's types. ``TYPES`` holds,
for each of them and every type they nest: rosbags' ``fielddefs`` entry (constants, fields, with
``Nodetype`` as its int value), the concatenated ``.msg`` text an MCAP schema carries and the
RIHS01 type hash. It is what :func:`generate` prints from rosbags' typestore;
``tests/msgs_adapters/test_cdr.py`` holds the two equal, so a rosbags update that changed a
definition fails there (regenerate: ``python3 -m msgs_adapters.jazzy_types > FILE``).
"""

from __future__ import annotations

# Nodetype values (rosbags.typesys.base.Nodetype)
BASE, NAME, ARRAY, SEQUENCE = 1, 2, 3, 4


def generate() -> dict:
    """``TYPES`` rebuilt from rosbags' Jazzy typestore (imports rosbags)."""
    from rosbags.typesys import Stores, get_typestore

    from msgs_adapters.topics import TOPICS

    store = get_typestore(Stores.ROS2_JAZZY)

    def plain(x):
        if isinstance(x, (tuple, list)):
            return tuple(plain(v) for v in x)
        return int(x) if type(x).__name__ == 'Nodetype' else x

    need: list[str] = []

    def walk(msgtype):
        if msgtype in need:
            return
        need.append(msgtype)
        for _name, (kind, detail) in store.fielddefs[msgtype][1]:
            while kind in (ARRAY, SEQUENCE):
                kind, detail = detail[0]
            if kind == NAME:
                walk(detail)

    for spec in TOPICS.values():
        walk(spec.msgtype)
    return {
        t: (*plain(store.fielddefs[t]), store.generate_msgdef(t, ros_version=2)[0], store.hash_rihs01(t))
        for t in sorted(need)
    }


# msgtype: (constants, fields, concatenated .msg text, RIHS01 hash) -- generate()'s output
TYPES = {
    'builtin_interfaces/msg/Time': (
        (),
        (('sec', (1, ('int32', 0))), ('nanosec', (1, ('uint32', 0)))),
        'int32 sec\nuint32 nanosec\n',
        'RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197',
    ),
    'diagnostic_msgs/msg/DiagnosticArray': (
        (),
        (
            ('header', (2, 'std_msgs/msg/Header')),
            ('status', (4, ((2, 'diagnostic_msgs/msg/DiagnosticStatus'), 0))),
        ),
        'std_msgs/Header header\n'
        'diagnostic_msgs/DiagnosticStatus[] status\n'
        '================================================================================\n'
        'MSG: std_msgs/Header\n'
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n'
        '================================================================================\n'
        'MSG: diagnostic_msgs/DiagnosticStatus\n'
        'byte OK=0\n'
        'byte WARN=1\n'
        'byte ERROR=2\n'
        'byte STALE=3\n'
        'byte level\n'
        'string name\n'
        'string message\n'
        'string hardware_id\n'
        'diagnostic_msgs/KeyValue[] values\n'
        '================================================================================\n'
        'MSG: diagnostic_msgs/KeyValue\n'
        'string key\n'
        'string value\n',
        'RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e',
    ),
    'diagnostic_msgs/msg/DiagnosticStatus': (
        (('OK', 'byte', 0), ('WARN', 'byte', 1), ('ERROR', 'byte', 2), ('STALE', 'byte', 3)),
        (
            ('level', (1, ('byte', 0))),
            ('name', (1, ('string', 0))),
            ('message', (1, ('string', 0))),
            ('hardware_id', (1, ('string', 0))),
            ('values', (4, ((2, 'diagnostic_msgs/msg/KeyValue'), 0))),
        ),
        'byte OK=0\n'
        'byte WARN=1\n'
        'byte ERROR=2\n'
        'byte STALE=3\n'
        'byte level\n'
        'string name\n'
        'string message\n'
        'string hardware_id\n'
        'diagnostic_msgs/KeyValue[] values\n'
        '================================================================================\n'
        'MSG: diagnostic_msgs/KeyValue\n'
        'string key\n'
        'string value\n',
        'RIHS01_b0e3e692ea2d54a8af2f4ef1930e81556a2db55216b771f8a7d2724ed47bf0e4',
    ),
    'diagnostic_msgs/msg/KeyValue': (
        (),
        (('key', (1, ('string', 0))), ('value', (1, ('string', 0)))),
        'string key\nstring value\n',
        'RIHS01_d68081eaa540288c5440753baecef0c4e16e81a5f78ad68902ded5100413bb42',
    ),
    'geometry_msgs/msg/Quaternion': (
        (),
        (
            ('x', (1, ('float64', 0))),
            ('y', (1, ('float64', 0))),
            ('z', (1, ('float64', 0))),
            ('w', (1, ('float64', 0))),
        ),
        'float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n',
        'RIHS01_8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684',
    ),
    'geometry_msgs/msg/Twist': (
        (),
        (('linear', (2, 'geometry_msgs/msg/Vector3')), ('angular', (2, 'geometry_msgs/msg/Vector3'))),
        'geometry_msgs/Vector3 linear\n'
        'geometry_msgs/Vector3 angular\n'
        '================================================================================\n'
        'MSG: geometry_msgs/Vector3\n'
        'float64 x\n'
        'float64 y\n'
        'float64 z\n',
        'RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a',
    ),
    'geometry_msgs/msg/TwistWithCovariance': (
        (),
        (('twist', (2, 'geometry_msgs/msg/Twist')), ('covariance', (3, ((1, ('float64', 0)), 36)))),
        'geometry_msgs/Twist twist\n'
        'float64[36] covariance\n'
        '================================================================================\n'
        'MSG: geometry_msgs/Twist\n'
        'geometry_msgs/Vector3 linear\n'
        'geometry_msgs/Vector3 angular\n'
        '================================================================================\n'
        'MSG: geometry_msgs/Vector3\n'
        'float64 x\n'
        'float64 y\n'
        'float64 z\n',
        'RIHS01_49f574f033f095d8b6cd1beaca5ca7925e296e84af1716d16c89d38b059c8c18',
    ),
    'geometry_msgs/msg/TwistWithCovarianceStamped': (
        (),
        (('header', (2, 'std_msgs/msg/Header')), ('twist', (2, 'geometry_msgs/msg/TwistWithCovariance'))),
        'std_msgs/Header header\n'
        'geometry_msgs/TwistWithCovariance twist\n'
        '================================================================================\n'
        'MSG: std_msgs/Header\n'
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n'
        '================================================================================\n'
        'MSG: geometry_msgs/TwistWithCovariance\n'
        'geometry_msgs/Twist twist\n'
        'float64[36] covariance\n'
        '================================================================================\n'
        'MSG: geometry_msgs/Twist\n'
        'geometry_msgs/Vector3 linear\n'
        'geometry_msgs/Vector3 angular\n'
        '================================================================================\n'
        'MSG: geometry_msgs/Vector3\n'
        'float64 x\n'
        'float64 y\n'
        'float64 z\n',
        'RIHS01_77b67434531e6529b7a0091357b186b6ebdb17fd9ffd3e0c7ce9d3fb11a44563',
    ),
    'geometry_msgs/msg/Vector3': (
        (),
        (('x', (1, ('float64', 0))), ('y', (1, ('float64', 0))), ('z', (1, ('float64', 0)))),
        'float64 x\nfloat64 y\nfloat64 z\n',
        'RIHS01_cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d',
    ),
    'geometry_msgs/msg/Vector3Stamped': (
        (),
        (('header', (2, 'std_msgs/msg/Header')), ('vector', (2, 'geometry_msgs/msg/Vector3'))),
        'std_msgs/Header header\n'
        'geometry_msgs/Vector3 vector\n'
        '================================================================================\n'
        'MSG: std_msgs/Header\n'
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n'
        '================================================================================\n'
        'MSG: geometry_msgs/Vector3\n'
        'float64 x\n'
        'float64 y\n'
        'float64 z\n',
        'RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a',
    ),
    'rosgraph_msgs/msg/Clock': (
        (),
        (('clock', (2, 'builtin_interfaces/msg/Time')),),
        'builtin_interfaces/Time clock\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n',
        'RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564',
    ),
    'sensor_msgs/msg/FluidPressure': (
        (),
        (
            ('header', (2, 'std_msgs/msg/Header')),
            ('fluid_pressure', (1, ('float64', 0))),
            ('variance', (1, ('float64', 0))),
        ),
        'std_msgs/Header header\n'
        'float64 fluid_pressure\n'
        'float64 variance\n'
        '================================================================================\n'
        'MSG: std_msgs/Header\n'
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n',
        'RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32',
    ),
    'sensor_msgs/msg/Imu': (
        (),
        (
            ('header', (2, 'std_msgs/msg/Header')),
            ('orientation', (2, 'geometry_msgs/msg/Quaternion')),
            ('orientation_covariance', (3, ((1, ('float64', 0)), 9))),
            ('angular_velocity', (2, 'geometry_msgs/msg/Vector3')),
            ('angular_velocity_covariance', (3, ((1, ('float64', 0)), 9))),
            ('linear_acceleration', (2, 'geometry_msgs/msg/Vector3')),
            ('linear_acceleration_covariance', (3, ((1, ('float64', 0)), 9))),
        ),
        'std_msgs/Header header\n'
        'geometry_msgs/Quaternion orientation\n'
        'float64[9] orientation_covariance\n'
        'geometry_msgs/Vector3 angular_velocity\n'
        'float64[9] angular_velocity_covariance\n'
        'geometry_msgs/Vector3 linear_acceleration\n'
        'float64[9] linear_acceleration_covariance\n'
        '================================================================================\n'
        'MSG: std_msgs/Header\n'
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n'
        '================================================================================\n'
        'MSG: geometry_msgs/Quaternion\n'
        'float64 x\n'
        'float64 y\n'
        'float64 z\n'
        'float64 w\n'
        '================================================================================\n'
        'MSG: geometry_msgs/Vector3\n'
        'float64 x\n'
        'float64 y\n'
        'float64 z\n',
        'RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b',
    ),
    'sensor_msgs/msg/NavSatFix': (
        (
            ('COVARIANCE_TYPE_UNKNOWN', 'uint8', 0),
            ('COVARIANCE_TYPE_APPROXIMATED', 'uint8', 1),
            ('COVARIANCE_TYPE_DIAGONAL_KNOWN', 'uint8', 2),
            ('COVARIANCE_TYPE_KNOWN', 'uint8', 3),
        ),
        (
            ('header', (2, 'std_msgs/msg/Header')),
            ('status', (2, 'sensor_msgs/msg/NavSatStatus')),
            ('latitude', (1, ('float64', 0))),
            ('longitude', (1, ('float64', 0))),
            ('altitude', (1, ('float64', 0))),
            ('position_covariance', (3, ((1, ('float64', 0)), 9))),
            ('position_covariance_type', (1, ('uint8', 0))),
        ),
        'uint8 COVARIANCE_TYPE_UNKNOWN=0\n'
        'uint8 COVARIANCE_TYPE_APPROXIMATED=1\n'
        'uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\n'
        'uint8 COVARIANCE_TYPE_KNOWN=3\n'
        'std_msgs/Header header\n'
        'sensor_msgs/NavSatStatus status\n'
        'float64 latitude\n'
        'float64 longitude\n'
        'float64 altitude\n'
        'float64[9] position_covariance\n'
        'uint8 position_covariance_type\n'
        '================================================================================\n'
        'MSG: std_msgs/Header\n'
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n'
        '================================================================================\n'
        'MSG: sensor_msgs/NavSatStatus\n'
        'int8 STATUS_UNKNOWN=-2\n'
        'int8 STATUS_NO_FIX=-1\n'
        'int8 STATUS_FIX=0\n'
        'int8 STATUS_SBAS_FIX=1\n'
        'int8 STATUS_GBAS_FIX=2\n'
        'uint16 SERVICE_UNKNOWN=0\n'
        'uint16 SERVICE_GPS=1\n'
        'uint16 SERVICE_GLONASS=2\n'
        'uint16 SERVICE_COMPASS=4\n'
        'uint16 SERVICE_GALILEO=8\n'
        'int8 status\n'
        'uint16 service\n',
        'RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404',
    ),
    'sensor_msgs/msg/NavSatStatus': (
        (
            ('STATUS_UNKNOWN', 'int8', -2),
            ('STATUS_NO_FIX', 'int8', -1),
            ('STATUS_FIX', 'int8', 0),
            ('STATUS_SBAS_FIX', 'int8', 1),
            ('STATUS_GBAS_FIX', 'int8', 2),
            ('SERVICE_UNKNOWN', 'uint16', 0),
            ('SERVICE_GPS', 'uint16', 1),
            ('SERVICE_GLONASS', 'uint16', 2),
            ('SERVICE_COMPASS', 'uint16', 4),
            ('SERVICE_GALILEO', 'uint16', 8),
        ),
        (('status', (1, ('int8', 0))), ('service', (1, ('uint16', 0)))),
        'int8 STATUS_UNKNOWN=-2\n'
        'int8 STATUS_NO_FIX=-1\n'
        'int8 STATUS_FIX=0\n'
        'int8 STATUS_SBAS_FIX=1\n'
        'int8 STATUS_GBAS_FIX=2\n'
        'uint16 SERVICE_UNKNOWN=0\n'
        'uint16 SERVICE_GPS=1\n'
        'uint16 SERVICE_GLONASS=2\n'
        'uint16 SERVICE_COMPASS=4\n'
        'uint16 SERVICE_GALILEO=8\n'
        'int8 status\n'
        'uint16 service\n',
        'RIHS01_d1ed3befa628e09571bd273b888ba1c1fd187c9a5e0006b385d7e5e9095a3204',
    ),
    'sensor_msgs/msg/RelativeHumidity': (
        (),
        (
            ('header', (2, 'std_msgs/msg/Header')),
            ('relative_humidity', (1, ('float64', 0))),
            ('variance', (1, ('float64', 0))),
        ),
        'std_msgs/Header header\n'
        'float64 relative_humidity\n'
        'float64 variance\n'
        '================================================================================\n'
        'MSG: std_msgs/Header\n'
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n',
        'RIHS01_8687c99b4fb393cb2e545e407b5ea7fd0b5d8960bcd849a0f86c544740138839',
    ),
    'sensor_msgs/msg/Temperature': (
        (),
        (
            ('header', (2, 'std_msgs/msg/Header')),
            ('temperature', (1, ('float64', 0))),
            ('variance', (1, ('float64', 0))),
        ),
        'std_msgs/Header header\n'
        'float64 temperature\n'
        'float64 variance\n'
        '================================================================================\n'
        'MSG: std_msgs/Header\n'
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n',
        'RIHS01_72514a14126ab9f8a9abec974c78e5610a367b59db5da355ff1fb982d5bad4b8',
    ),
    'std_msgs/msg/Header': (
        (),
        (('stamp', (2, 'builtin_interfaces/msg/Time')), ('frame_id', (1, ('string', 0)))),
        'builtin_interfaces/Time stamp\n'
        'string frame_id\n'
        '================================================================================\n'
        'MSG: builtin_interfaces/Time\n'
        'int32 sec\n'
        'uint32 nanosec\n',
        'RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01',
    ),
}


if __name__ == '__main__':
    import pprint

    pprint.pprint(generate(), width=99, sort_dicts=True)
