"""The contract's topics (INTERFACE.md): message type, default frame and QoS of each.

QoS is described without importing rclpy (``QosSpec``) so that bag code can store it;
``rclpy_qos`` builds the matching ``rclpy.qos.QoSProfile`` for nodes.

Choices (ROS 2 conventions, ``shared/reference/ros2-notes.md`` section 6):

- sensor inputs are offered BEST_EFFORT, KEEP_LAST 10, VOLATILE (sensor-data QoS; drivers must not
  block on a slow subscriber, and a BEST_EFFORT publisher still feeds any subscriber);
- outputs are RELIABLE, KEEP_LAST 50, VOLATILE (the recorder must get every sample);
- ``/diagnostics`` RELIABLE KEEP_LAST 10 (the ROS default); ``/clock`` BEST_EFFORT KEEP_LAST 1
  (rclpy's clock QoS).

Frames: probe and air quantities in ``probe``; the INS attitude/rates and the air-relative
velocity in ``base_link`` (FLU); ground velocity and wind in ``enu``; ``/ins/fix`` in
``base_link``, since the INS solution is the position of the INS reference point, which is the
origin of ``base_link`` (the lever arm is measured from it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

__all__ = [
    'CLOCK_TOPIC',
    'DIAGNOSTICS_TOPIC',
    'INPUT_TOPICS',
    'OUTPUT_TOPICS',
    'QosSpec',
    'TOPICS',
    'TopicSpec',
    'default_qos',
    'qos_profiles_rosbag2',
    'rclpy_qos',
    'topic_spec',
]

#: rosbag2's encoding of an infinite (default) QoS duration, in seconds and nanoseconds.
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile: ``reliability`` 'reliable'|'best_effort', ``history`` 'keep_last'|'keep_all',
    ``depth`` (messages), ``durability`` 'volatile'|'transient_local'; deadline, lifespan and
    liveliness lease are left at their infinite defaults, liveliness 'automatic'."""

    reliability: str = 'reliable'
    depth: int = 10
    history: str = 'keep_last'
    durability: str = 'volatile'

    def rosbag2(self) -> dict:
        """This profile as one entry of rosbag2's ``offered_qos_profiles`` (metadata version 9)."""
        return {
            'history': self.history,
            'depth': self.depth,
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': dict(INFINITE_DURATION),
            'lifespan': dict(INFINITE_DURATION),
            'liveliness': 'automatic',
            'liveliness_lease_duration': dict(INFINITE_DURATION),
            'avoid_ros_namespace_conventions': False,
        }


SENSOR_QOS = QosSpec(reliability='best_effort', depth=10)
OUTPUT_QOS = QosSpec(reliability='reliable', depth=50)
DEFAULT_QOS = QosSpec(reliability='reliable', depth=10)
CLOCK_QOS = QosSpec(reliability='best_effort', depth=1)


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract: ``direction`` is 'input', 'output' or 'system'."""

    topic: str
    msgtype: str
    frame_id: str
    qos: QosSpec
    direction: str
    description: str


_FP = 'sensor_msgs/msg/FluidPressure'
_TWIST = 'geometry_msgs/msg/TwistWithCovarianceStamped'

TOPICS: dict[str, TopicSpec] = {
    spec.topic: spec
    for spec in (
        TopicSpec(
            '/probe/static_pressure', _FP, 'probe', SENSOR_QOS, 'input', 'indicated static pressure p_si, Pa'
        ),
        TopicSpec(
            '/probe/dynamic_pressure',
            _FP,
            'probe',
            SENSOR_QOS,
            'input',
            'indicated dynamic pressure q_ci, Pa (differential)',
        ),
        TopicSpec(
            '/probe/alpha_pressure',
            _FP,
            'probe',
            SENSOR_QOS,
            'input',
            'vertical differential pressure dp_alpha, Pa, positive for positive alpha',
        ),
        TopicSpec(
            '/probe/beta_pressure',
            _FP,
            'probe',
            SENSOR_QOS,
            'input',
            'horizontal differential pressure dp_beta, Pa, positive for positive beta',
        ),
        TopicSpec(
            '/air/total_temperature',
            'sensor_msgs/msg/Temperature',
            'probe',
            SENSOR_QOS,
            'input',
            'total air temperature in the probe housing, degC',
        ),
        TopicSpec(
            '/air/relative_humidity',
            'sensor_msgs/msg/RelativeHumidity',
            'probe',
            SENSOR_QOS,
            'input',
            'relative humidity, 0..1',
        ),
        TopicSpec(
            '/ins/imu',
            'sensor_msgs/msg/Imu',
            'base_link',
            SENSOR_QOS,
            'input',
            'orientation of base_link in enu, body rates and acceleration (FLU)',
        ),
        TopicSpec(
            '/ins/velocity',
            _TWIST,
            'enu',
            SENSOR_QOS,
            'input',
            'ground velocity of the INS reference point in enu, m/s',
        ),
        TopicSpec(
            '/ins/fix',
            'sensor_msgs/msg/NavSatFix',
            'base_link',
            SENSOR_QOS,
            'input',
            'WGS-84 latitude, longitude (deg), ellipsoidal altitude (m)',
        ),
        TopicSpec(
            '/wind',
            _TWIST,
            'enu',
            OUTPUT_QOS,
            'output',
            'wind (u east, v north, w up) m/s with its covariance',
        ),
        TopicSpec(
            '/air_data/flow',
            'geometry_msgs/msg/Vector3Stamped',
            'base_link',
            OUTPUT_QOS,
            'output',
            'x = TAS (m/s), y = alpha (rad), z = beta (rad)',
        ),
        TopicSpec(
            '/air_data/velocity',
            _TWIST,
            'base_link',
            OUTPUT_QOS,
            'output',
            'aircraft velocity relative to the air, FLU, m/s',
        ),
        TopicSpec(
            '/air_data/static_pressure',
            _FP,
            'probe',
            OUTPUT_QOS,
            'output',
            'corrected static pressure p_s, Pa',
        ),
        TopicSpec(
            '/air_data/dynamic_pressure',
            _FP,
            'probe',
            OUTPUT_QOS,
            'output',
            'corrected dynamic pressure q_c, Pa',
        ),
        TopicSpec(
            '/air_data/static_temperature',
            'sensor_msgs/msg/Temperature',
            'probe',
            OUTPUT_QOS,
            'output',
            'static air temperature, degC',
        ),
        TopicSpec(
            '/diagnostics',
            'diagnostic_msgs/msg/DiagnosticArray',
            '',
            DEFAULT_QOS,
            'output',
            'per-stream health',
        ),
        TopicSpec('/clock', 'rosgraph_msgs/msg/Clock', '', CLOCK_QOS, 'system', 'simulated time for replays'),
    )
}

INPUT_TOPICS: tuple[str, ...] = tuple(t for t, s in TOPICS.items() if s.direction == 'input')
OUTPUT_TOPICS: tuple[str, ...] = tuple(t for t, s in TOPICS.items() if s.direction == 'output')
DIAGNOSTICS_TOPIC = '/diagnostics'
CLOCK_TOPIC = '/clock'


def topic_spec(topic: str) -> TopicSpec | None:
    """The contract's description of ``topic``, or None for a topic outside the contract."""
    return TOPICS.get(topic)


def default_qos(topic: str) -> QosSpec:
    """The QoS the contract offers on ``topic`` (the ROS default for other topics)."""
    spec = TOPICS.get(topic)
    return spec.qos if spec else DEFAULT_QOS


def qos_profiles_rosbag2(qos: QosSpec | list[QosSpec] | list[dict]) -> list[dict]:
    """rosbag2's ``offered_qos_profiles`` list for one or several profiles."""
    if isinstance(qos, QosSpec):
        return [qos.rosbag2()]
    return [q.rosbag2() if isinstance(q, QosSpec) else dict(q) for q in qos]


def rclpy_qos(topic_or_qos: str | QosSpec) -> QoSProfile:
    """``rclpy.qos.QoSProfile`` for a contract topic or a ``QosSpec`` (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    qos = default_qos(topic_or_qos) if isinstance(topic_or_qos, str) else topic_or_qos
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if qos.history == 'keep_all' else HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=(
            ReliabilityPolicy.BEST_EFFORT if qos.reliability == 'best_effort' else ReliabilityPolicy.RELIABLE
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if qos.durability == 'transient_local'
            else DurabilityPolicy.VOLATILE
        ),
    )
