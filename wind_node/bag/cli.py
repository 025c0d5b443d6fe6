"""``windcomp info BAG``: what a recording holds (the ``ros2 bag info`` equivalent)."""

from __future__ import annotations

import argparse
import json
import sys
import time

from .errors import BagError
from .reader import bag_info


def add_info_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp info``."""
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--json', action='store_true', help='print the summary as JSON')


def format_info(info: dict) -> str:
    """Human-readable summary of ``bag_info``'s dict: files, time range, one line per topic."""
    start = time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(info['start_ns'] / 1e9))
    lines = [
        f'Files:         {", ".join(info["files"])}',
        f'Bag size:      {info["size_bytes"] / 1e6:.1f} MB '
        f'({", ".join(info["compression"]) or "no"} chunk compression, '
        f'{info["chunk_count"]} chunks)',
        f'Storage:       mcap{"" if info["complete"] else " (TRUNCATED: run windcomp recover)"}',
        f'Duration:      {info["duration_s"]:.3f} s',
        f'Start:         {start} UTC ({info["start_ns"]} ns)',
        f'Messages:      {info["message_count"]}',
        *([f'Clock:         {info["custom_data"]["log_time_clock"]}']
          if (info.get('custom_data') or {}).get('log_time_clock') else []),
        'Topics:',
    ]
    width = max((len(t) for t in info['topics']), default=0)
    for topic, t in sorted(info['topics'].items()):
        qos = t['offered_qos_profiles'][0]['reliability'] if t['offered_qos_profiles'] else '-'
        lines.append(f'  {topic:<{width}}  {t["type"]:<45} {t["message_count"]:>9} msgs  {qos}')
    return '\n'.join(lines)


def main_info(args: argparse.Namespace) -> int:
    """Print the summary of ``args.bag``; exit status 0, or 2 with a one-line reason on
    stderr."""
    try:
        info = bag_info(args.bag)
    except (BagError, OSError) as exc:
        print(f'windcomp info: error: {str(exc).splitlines()[0]}', file=sys.stderr)
        return 2
    print(json.dumps(info, indent=1) if args.json else format_info(info))
    return 0
