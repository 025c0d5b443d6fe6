"""What a recording holds, for the terminal (``windcomp info BAG``, the ``ros2 bag info``
equivalent: wind_node.commands.info)."""

from __future__ import annotations

import time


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
        *(
            [f'Clock:         {info["custom_data"]["log_time_clock"]}']
            if (info.get('custom_data') or {}).get('log_time_clock')
            else []
        ),
        'Topics:',
    ]
    width = max((len(t) for t in info['topics']), default=0)
    for topic, t in sorted(info['topics'].items()):
        qos = t['offered_qos_profiles'][0]['reliability'] if t['offered_qos_profiles'] else '-'
        lines.append(f'  {topic:<{width}}  {t["type"]:<45} {t["message_count"]:>9} msgs  {qos}')
    return '\n'.join(lines)
