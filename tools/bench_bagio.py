#!/usr/bin/env python3
"""Benchmark of the vectorised bag I/O (wind_node.io.bag): prints wall time, messages/s, peak RSS.

Writes a recording of the 9 input topics at 100 Hz with random values (default one hour,
~3.2 M messages), written window by window as ``windcomp process`` does, then reads it back
whole with ``read_bag`` and window by window with ``iter_windows``. Each phase runs in its own
child process so that its peak RSS (``resource.getrusage``) is its own. Finally it reads a
1-minute subset of the recording with rosbags' per-message Reader + ``deserialize_cdr`` and with
``read_bag``, and prints the speed ratio.

    python3 tools/bench_bagio.py [--minutes 60] [--compression zstd] [--dir /tmp]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path
from queue import Empty

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from msgs_adapters import cdr  # noqa: E402
from msgs_adapters.topics import INPUT_TOPICS, TOPICS  # noqa: E402
from wind_node.io.bag import BagWriter, iter_windows, read_bag  # noqa: E402

RATE_HZ = 100
T0_NS = 1_700_000_000_000_000_000
WINDOW_S = 60


def _random_columns(msgtype: str, stamps: np.ndarray, rng: np.random.Generator) -> dict:
    """Random values for every numeric column of ``msgtype``."""
    columns = {'stamp_ns': stamps}
    for name, value in cdr.empty_columns(msgtype).items():
        if name in ('stamp_ns', 'frame_id'):
            continue
        shape = (len(stamps), *value.shape[1:])
        if value.dtype.kind == 'f':
            columns[name] = rng.normal(size=shape)
        else:
            columns[name] = rng.integers(0, 3, size=shape).astype(value.dtype)
    return columns


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _cpu_s() -> float:
    """CPU time of this process, all threads (user + system), s."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _write(path: str, minutes: float, compression: str, queue: mp.Queue) -> None:
    """Write window by window; one window of random values per topic is made beforehand and
    re-stamped, so that the time measured is the writer's alone."""
    rng = np.random.default_rng(1)
    k = np.arange(WINDOW_S * RATE_HZ)
    windows = {topic: _random_columns(TOPICS[topic].msgtype, k, rng) for topic in INPUT_TOPICS}
    n_total, seconds = 0, 0.0
    cpu = _cpu_s()
    writer = BagWriter(path, compression=compression)
    for w0 in range(0, int(np.ceil(minutes * 60 / WINDOW_S))):
        n = int(min(WINDOW_S, minutes * 60 - w0 * WINDOW_S) * RATE_HZ)
        batch = {}
        for i, topic in enumerate(INPUT_TOPICS):
            columns = {name: value[:n] for name, value in windows[topic].items()}
            columns['stamp_ns'] = (
                T0_NS + (w0 * WINDOW_S * RATE_HZ + k[:n]) * (1_000_000_000 // RATE_HZ) + i * 1000
            )
            batch[topic] = columns
        t = time.perf_counter()
        for topic, columns in batch.items():
            n_total += writer.write_columns(topic, columns)
        seconds += time.perf_counter() - t
    t = time.perf_counter()
    writer.close()
    seconds += time.perf_counter() - t
    queue.put(
        {
            'seconds': seconds,
            'cpu_seconds': _cpu_s() - cpu,
            'messages': n_total,
            'peak_rss_mb': _peak_rss_mb(),
        }
    )


def _read(path: str, queue: mp.Queue) -> None:
    cpu, t = _cpu_s(), time.perf_counter()
    data = read_bag(path)
    queue.put(
        {
            'seconds': time.perf_counter() - t,
            'cpu_seconds': _cpu_s() - cpu,
            'messages': sum(len(c['log_time_ns']) for c in data.values()),
            'peak_rss_mb': _peak_rss_mb(),
        }
    )


def _read_windows(path: str, queue: mp.Queue) -> None:
    cpu, t = _cpu_s(), time.perf_counter()
    n = 0
    for window in iter_windows(path, window_s=WINDOW_S, margin_s=1.0):
        n += sum(
            int(np.count_nonzero((c['log_time_ns'] >= window.start_ns) & (c['log_time_ns'] < window.stop_ns)))
            for c in window.columns.values()
        )
    queue.put(
        {
            'seconds': time.perf_counter() - t,
            'cpu_seconds': _cpu_s() - cpu,
            'messages': n,
            'peak_rss_mb': _peak_rss_mb(),
        }
    )


def _rosbags_subset(path: str, queue: mp.Queue) -> None:
    from rosbags.rosbag2 import Reader

    start, stop = T0_NS, T0_NS + 60 * 1_000_000_000
    t = time.perf_counter()
    n = 0
    with Reader(path) as reader:
        for conn, _, raw in reader.messages(start=start, stop=stop):
            cdr.TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            n += 1
    rosbags_s = time.perf_counter() - t
    t = time.perf_counter()
    data = read_bag(path, start_ns=start, stop_ns=stop)
    ours_s = time.perf_counter() - t
    queue.put(
        {
            'rosbags_seconds': rosbags_s,
            'ours_seconds': ours_s,
            'messages': n,
            'ours_messages': sum(len(c['log_time_ns']) for c in data.values()),
        }
    )


def _run(target, *args) -> dict:
    """``target(*args, queue)`` in a child process; its result dict."""
    queue: mp.Queue = mp.get_context('fork').Queue()
    proc = mp.get_context('fork').Process(target=target, args=(*args, queue))
    proc.start()
    while True:
        try:
            result = queue.get(timeout=1.0)
            break
        except Empty:
            if not proc.is_alive():
                raise SystemExit(f'{target.__name__} failed (exit code {proc.exitcode})') from None
    proc.join()
    return result


def _figures(r: dict) -> str:
    return (
        f'{r["messages"]} messages in {r["seconds"]:.2f} s wall '
        f'({r["cpu_seconds"]:.2f} s CPU) = {r["messages"] / r["seconds"] / 1e6:.2f} M msg/s, '
        f'peak RSS {r["peak_rss_mb"]:.0f} MB'
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=60.0, help='recording length')
    parser.add_argument('--compression', default='zstd', choices=('zstd', 'lz4', 'none'))
    parser.add_argument('--dir', default=None, help='where to put the temporary bag')
    args = parser.parse_args()

    tmp = Path(tempfile.mkdtemp(dir=args.dir))
    bag = str(tmp / 'bench')
    try:
        w = _run(_write, bag, args.minutes, args.compression)
        size = sum(f.stat().st_size for f in Path(bag).iterdir())
        print(f'write : {_figures(w)}, file {size / 1e6:.0f} MB ({args.compression})')
        r = _run(_read, bag)
        print(f'read  : {_figures(r)} (read_bag, all topics)')
        iw = _run(_read_windows, bag)
        print(f'window: {_figures(iw)} (iter_windows {WINDOW_S} s, margin 1 s)')
        c = _run(_rosbags_subset, bag)
        print(
            f'1-min subset: rosbags Reader+deserialize_cdr {c["messages"]} messages in '
            f'{c["rosbags_seconds"]:.2f} s, read_bag {c["ours_messages"]} in '
            f'{c["ours_seconds"]:.3f} s: ratio {c["rosbags_seconds"] / c["ours_seconds"]:.0f}x'
        )
        per_msg = c['rosbags_seconds'] / c['messages'] / (r['seconds'] / r['messages'])
        print(
            f'per message: rosbags {c["rosbags_seconds"] / c["messages"] * 1e6:.2f} us, '
            f'read_bag (whole recording) {r["seconds"] / r["messages"] * 1e6:.2f} us: '
            f'ratio {per_msg:.0f}x'
        )
        print(json.dumps({'write': w, 'read': r, 'windows': iw, 'rosbags_subset': c}))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
