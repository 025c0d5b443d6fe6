"""rosbag2's ``metadata.yaml`` (format version 9, as ROS 2 Jazzy writes it)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from wind_node.io.bag.errors import BagError

_Loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)  # libyaml: 10x faster
_Dumper = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)  # libyaml: ~6x faster, the same text

VERSION = 9
ROS_DISTRO = 'jazzy'


@dataclass
class TopicInfo:
    """One topic of a bag: message count and the QoS profiles its publishers offered."""

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: list[dict]
    type_description_hash: str = ''
    serialization_format: str = 'cdr'


def qos_yaml(profiles: list[dict]) -> str:
    """``offered_qos_profiles`` as the YAML text rosbag2 stores in MCAP channel metadata."""
    if not profiles:
        return ''
    return yaml.dump(profiles, Dumper=_Dumper, sort_keys=False, default_flow_style=False).strip()


def parse_qos_yaml(text: str) -> list[dict]:
    """The inverse of ``qos_yaml`` (empty text: no profiles)."""
    if not text.strip():
        return []
    try:
        value = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise BagError(f'unreadable offered_qos_profiles: {exc}'.splitlines()[0]) from None
    return list(value) if isinstance(value, list) else []


def bag_information(
    files: list[tuple[str, int, int, int]],
    topics: list[TopicInfo],
    compression_format: str = '',
    compression_mode: str = '',
    custom_data: dict[str, str] | None = None,
) -> dict:
    """The ``rosbag2_bagfile_information`` mapping.

    ``files``: (relative path, starting time ns, duration ns, message count) per storage file.
    ``custom_data``: rosbag2's free string map (this project: ``log_time_clock``).
    (Chunk compression inside MCAP is no rosbag2 'compression_mode'; both stay empty.)
    """
    counts = sum(f[3] for f in files)
    starts = [f[1] for f in files if f[3]]
    ends = [f[1] + f[2] for f in files if f[3]]
    start = min(starts) if starts else 0
    duration = max(ends) - start if ends else 0
    return {
        'version': VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': int(duration)},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': int(counts),
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t.name,
                    'type': t.msgtype,
                    'serialization_format': t.serialization_format,
                    'offered_qos_profiles': t.offered_qos_profiles,
                    'type_description_hash': t.type_description_hash,
                },
                'message_count': int(t.message_count),
            }
            for t in topics
        ],
        'compression_format': compression_format,
        'compression_mode': compression_mode,
        'relative_file_paths': [f[0] for f in files],
        'files': [
            {
                'path': f[0],
                'starting_time': {'nanoseconds_since_epoch': int(f[1])},
                'duration': {'nanoseconds': int(f[2])},
                'message_count': int(f[3]),
            }
            for f in files
        ],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }


def dump(info: dict) -> str:
    """YAML text of the ``rosbag2_bagfile_information`` mapping alone (MCAP metadata record)."""
    return yaml.dump(info, Dumper=_Dumper, sort_keys=False, default_flow_style=False)


def write_metadata(bag_dir: Path, info: dict) -> None:
    """Write ``bag_dir/metadata.yaml`` atomically (a reader never sees half a file)."""
    path = Path(bag_dir) / 'metadata.yaml'
    tmp = path.with_suffix('.yaml.tmp')
    with open(tmp, 'w', encoding='utf-8') as f:
        f.write(
            yaml.dump(
                {'rosbag2_bagfile_information': info},
                Dumper=_Dumper,
                sort_keys=False,
                default_flow_style=False,
            )
        )
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_metadata(bag_dir: Path) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of ``bag_dir/metadata.yaml``."""
    path = Path(bag_dir) / 'metadata.yaml'
    try:
        data = yaml.load(path.read_text(encoding='utf-8'), Loader=_Loader)
        info = data['rosbag2_bagfile_information']
        info['relative_file_paths']  # noqa: B018 - presence check
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f'{path}: not a rosbag2 metadata file ({type(exc).__name__})') from None
    if info.get('storage_identifier') != 'mcap':
        raise BagError(
            f'{bag_dir}: storage {info.get("storage_identifier")!r} is not supported ' f'(only mcap)'
        )
    if info.get('compression_mode'):
        raise BagError(
            f'{bag_dir}: rosbag2 {info["compression_mode"]} compression is not '
            f'supported (only MCAP chunk compression)'
        )
    return info
