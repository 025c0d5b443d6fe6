"""The topic table bags are written with (msgs_adapters.topics) against the contract text."""

from __future__ import annotations

import re
from pathlib import Path

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from msgs_adapters import cdr
from msgs_adapters.topics import INPUT_TOPICS, OUTPUT_TOPICS, TOPICS, rclpy_qos

INTERFACE = Path(__file__).resolve().parents[2].parent / 'shared' / 'INTERFACE.md'


def contract_topics() -> dict[str, str]:
    """{topic: pkg/msg/Type} from the tables of INTERFACE.md."""
    rows = re.findall(r'^\| `(/[^`]+)` \| (\w+)/(\w+) \|', INTERFACE.read_text(), re.M)
    return {topic: f'{pkg}/msg/{name}' for topic, pkg, name in rows}


def test_table_has_every_contract_topic_with_its_type():
    contract = contract_topics()
    assert len(contract) == 16  # 9 inputs + 7 outputs in the contract
    for topic, msgtype in contract.items():
        assert TOPICS[topic].msgtype == msgtype, topic
        assert cdr.known_msgtype(msgtype)
    assert set(INPUT_TOPICS) | set(OUTPUT_TOPICS) == set(contract)


def test_frames_follow_the_contract():
    assert TOPICS['/wind'].frame_id == 'enu'
    assert TOPICS['/ins/velocity'].frame_id == 'enu'
    assert TOPICS['/air_data/velocity'].frame_id == 'base_link'
    assert TOPICS['/ins/imu'].frame_id == 'base_link'


def test_qos_profiles():
    imu = rclpy_qos('/ins/imu')
    assert imu.reliability == ReliabilityPolicy.BEST_EFFORT
    wind = rclpy_qos('/wind')
    assert wind.reliability == ReliabilityPolicy.RELIABLE and wind.depth >= 50
    assert wind.durability == DurabilityPolicy.VOLATILE
    stored = TOPICS['/wind'].qos.rosbag2()
    assert stored['reliability'] == 'reliable' and stored['history'] == 'keep_last'
