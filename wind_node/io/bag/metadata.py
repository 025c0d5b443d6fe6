"""rosbag2's ``metadata.yaml`` (format version 9, as ROS 2 Jazzy writes it)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import yaml

from wind_node.io.bag.errors import BagError, MetadataError
from wind_node.io.files import replace_atomically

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
        value = _load_yaml(text)
    except (yaml.YAMLError, ValueError, TypeError) as exc:
        why = _yaml_reason(exc) if isinstance(exc, yaml.YAMLError) else str(exc)
        raise BagError(f'unreadable offered_qos_profiles ({why})') from None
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
    text = yaml.dump(
        {'rosbag2_bagfile_information': info}, Dumper=_Dumper, sort_keys=False, default_flow_style=False
    )
    replace_atomically(Path(bag_dir) / 'metadata.yaml', text)


MAX_METADATA_BYTES = 64 << 20  # a bag of thousands of topics writes a few MB
MAX_DEPTH = 32  # rosbag2 nests 7 levels; libyaml's loader crashes at ~1e5 (C stack)


def _load_yaml(text: str) -> object:
    """``yaml.load`` after a walk of the parser's events that refuses nesting deeper than
    MAX_DEPTH (libyaml's composer recurses: a deep file would crash the interpreter)."""
    depth = 0
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_DEPTH:
                raise yaml.YAMLError(
                    f'nested deeper than {MAX_DEPTH} levels at line {event.start_mark.line + 1}'
                )
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
    return yaml.load(text, Loader=_Loader)


def _yaml_reason(exc: yaml.YAMLError) -> str:
    """One line: where in the file and what (``YAML error at line 3: ...``)."""
    mark = getattr(exc, 'problem_mark', None)
    where = f' at line {mark.line + 1}' if mark is not None else ''
    what = getattr(exc, 'problem', None) or (str(exc).splitlines() or [type(exc).__name__])[0]
    return f'YAML error{where}: {what}'


def _shown(value: object) -> str:
    """``int 5``, ``list [1, 2]``: a bad value's type and its first characters, on one line."""
    text = ' '.join(repr(value).split())
    return f'{type(value).__name__} {text if len(text) <= 40 else text[:37] + "..."}'


class _Checks:
    """Type checks of metadata values; each failure is a MetadataError naming the file and the
    key (``files[0].message_count``)."""

    def __init__(self, path: Path | str) -> None:
        self.path = path

    def fail(self, key: str, want: str, value: object) -> NoReturn:
        raise MetadataError(
            f'{self.path}: not a rosbag2 metadata file ({key} must be {want}, not {_shown(value)})'
        )

    def mapping(self, key: str, value: object, optional: bool = True) -> dict:
        if value is None and optional:
            return {}
        if not isinstance(value, dict):
            self.fail(key, 'a mapping', value)
        return value

    def items(self, key: str, value: object) -> list:
        """A list (None: empty)."""
        if value is None:
            return []
        if not isinstance(value, list):
            self.fail(key, 'a list', value)
        return value

    def integer(self, key: str, value: object, minimum: int | None = None) -> None:
        if value is None:
            return
        # (bool is an int to Python, not to rosbag2)
        if isinstance(value, bool) or not isinstance(value, int) or (minimum is not None and value < minimum):
            self.fail(key, 'an integer' + ('' if minimum is None else f' >= {minimum}'), value)

    def string(self, key: str, value: object) -> None:
        if value is not None and not isinstance(value, str):
            self.fail(key, 'a string', value)


def _custom_data(check: _Checks, value: object) -> dict[str, str]:
    """rosbag2's string map; scalars are taken as the text they were written as (as rosbag2's
    yaml-cpp reads them: ``true`` is 'true')."""
    out = {}
    for key, item in check.mapping('custom_data', value).items():
        if isinstance(item, (dict, list)):
            check.fail(f'custom_data.{key}', 'a string', item)
        if isinstance(item, bool):
            item = 'true' if item else 'false'
        out[str(key)] = '' if item is None else str(item)
    return out


def serialized_custom_data(text: str, where: str) -> dict[str, str]:
    """custom_data of the ``rosbag2_bagfile_information`` mapping serialized as ``text`` (an
    MCAP file's ``rosbag2`` Metadata record); MetadataError naming ``where`` if it is none."""
    try:
        info = _load_yaml(text)
    except (yaml.YAMLError, ValueError, TypeError) as exc:
        raise MetadataError(f'{where}: unreadable serialized metadata ({type(exc).__name__})') from None
    return _custom_data(_Checks(where), info.get('custom_data') if isinstance(info, dict) else None)


def _check_types(path: Path, info: dict) -> dict:
    """``info`` with its types checked (the keys rosbag2 versions 1-9 write; others are left
    alone) and custom_data as a string map."""
    check = _Checks(path)
    check.integer('version', info.get('version'), 1)
    for key in ('storage_identifier', 'compression_format', 'compression_mode', 'ros_distro'):
        check.string(key, info.get(key))
    check.integer('message_count', info.get('message_count'), 0)
    check.integer('duration.nanoseconds', check.mapping('duration', info.get('duration')).get('nanoseconds'))
    check.integer(
        'starting_time.nanoseconds_since_epoch',
        check.mapping('starting_time', info.get('starting_time')).get('nanoseconds_since_epoch'),
    )
    names = info['relative_file_paths']
    if not isinstance(names, list):
        check.fail('relative_file_paths', 'a list of file names', names)
    if not names:  # nothing would be read, whatever MCAP files the bag holds
        raise MetadataError(f'{path}: not a rosbag2 metadata file (relative_file_paths lists no file)')
    seen = set()
    for i, name in enumerate(names):
        if not isinstance(name, str) or not Path(name).name:
            check.fail(f'relative_file_paths[{i}]', 'a file name', name)
        if Path(name).name in seen:  # the same file read twice: every message doubled
            raise MetadataError(
                f'{path}: not a rosbag2 metadata file (relative_file_paths lists {name} twice)'
            )
        seen.add(Path(name).name)
    for i, item in enumerate(check.items('files', info.get('files'))):
        key = f'files[{i}]'
        item = check.mapping(key, item, optional=False)
        check.string(f'{key}.path', item.get('path'))
        check.integer(f'{key}.message_count', item.get('message_count'), 0)
        start = check.mapping(f'{key}.starting_time', item.get('starting_time'))
        check.integer(f'{key}.starting_time.nanoseconds_since_epoch', start.get('nanoseconds_since_epoch'))
        duration = check.mapping(f'{key}.duration', item.get('duration'))
        check.integer(f'{key}.duration.nanoseconds', duration.get('nanoseconds'))
    for i, item in enumerate(check.items('topics_with_message_count', info.get('topics_with_message_count'))):
        key = f'topics_with_message_count[{i}]'
        item = check.mapping(key, item, optional=False)
        check.integer(f'{key}.message_count', item.get('message_count'), 0)
        meta = check.mapping(f'{key}.topic_metadata', item.get('topic_metadata'))
        for name in ('name', 'type', 'serialization_format', 'type_description_hash'):
            check.string(f'{key}.topic_metadata.{name}', meta.get(name))
        qos = meta.get('offered_qos_profiles')
        if qos is not None and not isinstance(qos, (str, list)):  # YAML text before version 9
            check.fail(f'{key}.topic_metadata.offered_qos_profiles', 'a list or YAML text', qos)
    info['custom_data'] = _custom_data(check, info.get('custom_data')) or None
    return info


def read_metadata(bag_dir: Path) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of ``bag_dir/metadata.yaml``, its types
    checked (``custom_data``: a string map or None).

    Raises MetadataError (one line naming the file and the key) for a file that cannot be read
    or is not rosbag2 metadata, BagError for a storage or compression this reader lacks.
    """
    path = Path(bag_dir) / 'metadata.yaml'
    try:
        with open(path, 'rb') as fh:
            raw = fh.read(MAX_METADATA_BYTES + 1)
    except OSError as exc:
        raise MetadataError(
            f'{path}: cannot read the metadata file ({exc.strerror or type(exc).__name__})'
        ) from None
    if len(raw) > MAX_METADATA_BYTES:
        raise MetadataError(f'{path}: not a rosbag2 metadata file (over {MAX_METADATA_BYTES >> 20} MiB)')
    try:
        data = _load_yaml(raw.decode('utf-8'))
    except UnicodeDecodeError as exc:
        raise MetadataError(
            f'{path}: not a rosbag2 metadata file (not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start})'
        ) from None
    except yaml.YAMLError as exc:
        raise MetadataError(f'{path}: not a rosbag2 metadata file ({_yaml_reason(exc)})') from None
    except (ValueError, TypeError, RecursionError, MemoryError) as exc:  # e.g. a date 2001-13-45
        raise MetadataError(f'{path}: not a rosbag2 metadata file ({type(exc).__name__}: {exc})') from None
    info = data.get('rosbag2_bagfile_information') if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise MetadataError(f'{path}: not a rosbag2 metadata file (no rosbag2_bagfile_information mapping)')
    if 'relative_file_paths' not in info:
        raise MetadataError(f'{path}: not a rosbag2 metadata file (no relative_file_paths)')
    info = _check_types(path, info)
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
