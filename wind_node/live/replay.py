"""One replay for the player (``windcomp play``, ``run --replay``) and the drivers' fallback:
a recording read in stamp order and paced against a clock, pass after pass. No ROS: the nodes
keep only their rclpy wiring (publishers, /clock, pacing on the graph's output, diagnostics).

Sources: a bag (rosbag2 directory or ``.mcap``: ``bag_replay``, items ``(topic,
msgtype, log_time_ns, payload)`` in log-time order across the bag's files) or a raw capture
(``.wcap``: ``capture_replay``, items ``(t_rx s, bytes)`` in the order received, which is the
order a parser must see them even across a clock step). Pacing: ``wind_node.io.parsers.pacing.
Pacer`` (the rule is there, below this layer, because ``capture.replay`` uses it too).

``Replay(open_pass, stamp, rate, ...)``: ``passes()`` yields one iterator per pass (``loop``:
again and again until stopped or a pass releases nothing), each item released when due;
``start_delay_s`` is waited once before the first pass. ``sleep(dt)`` returns true (or raises) to stop; ``stopped()`` is asked
before each item and each pass.
"""

from __future__ import annotations

import heapq
import os
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, Generic, TypeVar

from msgs_adapters import cdr
from wind_node.io.parsers.capture import MAGIC as CAPTURE_MAGIC
from wind_node.io.parsers.capture import CaptureReader
from wind_node.io.parsers.pacing import NS, Pacer

T = TypeVar('T')

BagItem = tuple[str, str, int, bytes]  # (topic, msgtype, log_time_ns, CDR payload)
CaptureItem = tuple[float, bytes]  # (host receive time s, bytes as read from the port)


def _never() -> bool:
    return False


class Replay(Generic[T]):
    """Items of a recording paced against a clock (see the module docstring).

    ``open_pass()`` gives the items of one pass (called again for each pass); ``stamp(item)``
    their time in ``unit`` a second (ns: ``NS``; s: 1.0); ``rate`` as ``Pacer``'s.
    """

    def __init__(
        self,
        open_pass: Callable[[], Iterable[T]],
        stamp: Callable[[T], float],
        rate: float,
        *,
        unit: float = NS,
        loop: bool = False,
        start_delay_s: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], object] = time.sleep,
        stopped: Callable[[], bool] = _never,
    ) -> None:
        self.open_pass = open_pass
        self.stamp = stamp
        self.pacer = Pacer(rate, unit=unit, clock=clock, sleep=sleep)
        self.loop = bool(loop)
        self.start_delay_s = float(start_delay_s)
        self.stopped = stopped
        self.passes_started = 0
        self.halted = False  # sleep said stop: no further pass
        self.released = 0  # items released by the current pass

    def passes(self) -> Iterator[Iterator[T]]:
        """One iterator of paced items per pass; the next pass starts when the caller asks
        (after it has taken the previous one), not when stopped, and only with ``loop`` and
        when the pass released an item (looping a recording of nothing would spin)."""
        if self.start_delay_s > 0 and self.pacer.sleep(self.start_delay_s):
            self.halted = True
        while not (self.halted or self.stopped()):
            self.passes_started += 1
            self.released = 0
            yield self._paced(self.open_pass())
            if not (self.loop and self.released):
                return

    def __iter__(self) -> Iterator[T]:
        for one in self.passes():
            yield from one

    def _paced(self, items: Iterable[T]) -> Iterator[T]:
        pacer, stamp, stopped = self.pacer, self.stamp, self.stopped
        pacer.restart()
        for item in items:
            if stopped():
                return
            if pacer.wait(stamp(item)):
                self.halted = True
                return
            self.released += 1
            yield item


def bag_replay(
    path: str | os.PathLike, topics: list[str] | None, rate: float, *, exact: bool = True, **kwargs: Any
) -> Replay[BagItem]:
    """A ``Replay`` of a bag's messages (``iter_bag_messages``), paced on their log times."""
    return Replay(lambda: iter_bag_messages(path, topics, exact=exact), _log_time, rate, unit=NS, **kwargs)


def capture_replay(path: str | os.PathLike, rate: float, **kwargs: Any) -> Replay[CaptureItem]:
    """A ``Replay`` of a raw capture's chunks, paced on their receive times (s)."""
    return Replay(lambda: CaptureReader(path), _receive_time, rate, unit=1.0, **kwargs)


def _log_time(item: BagItem) -> int:
    return item[2]


def _receive_time(item: CaptureItem) -> float:
    return item[0]


def is_capture(path: str | os.PathLike) -> bool:
    """True when ``path`` is a raw capture file (by its magic)."""
    try:
        with open(path, 'rb') as fh:
            return fh.read(len(CAPTURE_MAGIC)) == CAPTURE_MAGIC
    except (OSError, IsADirectoryError):
        return False


def bag_files(path: str | os.PathLike) -> list[Path]:
    """The MCAP files of a bag directory (metadata order, else sorted) or a bare ``.mcap``."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise ValueError(f'{p}: no such bag')
    meta = p / 'metadata.yaml'
    files: list[Path] = []
    if meta.exists():
        import yaml

        try:
            info = (yaml.safe_load(meta.read_text()) or {}).get('rosbag2_bagfile_information', {})
            files = [p / f for f in info.get('relative_file_paths', []) if (p / f).exists()]
        except yaml.YAMLError:
            files = []
    if not files:
        files = sorted(p.glob('*.mcap'))
    if not files:
        raise ValueError(f'{p}: no .mcap file in the bag')
    return files


def bag_topic_types(path: str | os.PathLike) -> dict[str, str]:
    """{topic: msgtype} of a bag (from the MCAP channels and schemas). BagError (one line) for
    a path that is no bag, an empty, random or truncated file (suggesting ``windcomp recover``)."""
    from wind_node.io.bag import BagReader

    with BagReader(path) as reader:
        return dict(reader.topics)


def bag_message_counts(path: str | os.PathLike) -> dict[str, int]:
    """{topic: messages} of a bag (from its statistics or indexes); BagError as
    ``bag_topic_types``."""
    from wind_node.io.bag import BagReader

    with BagReader(path) as reader:
        return reader.message_counts()


def iter_bag_messages(
    path: str | os.PathLike, topics: Iterable[str] | None = None, exact: bool = True, window_s: float = 5.0
) -> Iterator[BagItem]:
    """Yield ``(topic, msgtype, log_time_ns, payload bytes)`` of a bag in log-time order.

    ``exact``: the stored bytes (mcap's reader, ~13 us a message). Otherwise the bag is read in
    ``window_s`` windows by the vectorised reader and re-encoded by ``msgs_adapters.cdr`` (~2 us a
    message): the same decoded values, alignment padding zeroed.
    """
    if not exact:
        yield from _iter_reencoded(path, topics, window_s)
        return
    from mcap.reader import make_reader

    files = bag_files(path)
    wanted = None if topics is None else list(topics)

    def one(f):
        with open(f, 'rb') as fh:
            reader = make_reader(fh)
            for schema, channel, msg in reader.iter_messages(topics=wanted, log_time_order=True):
                yield msg.log_time, channel.topic, schema.name if schema else '', bytes(msg.data)

    streams = [one(f) for f in files]
    it = streams[0] if len(streams) == 1 else heapq.merge(*streams, key=lambda m: m[0])
    for log_time, topic, msgtype, data in it:
        yield topic, msgtype, log_time, data


def _iter_reencoded(
    path: str | os.PathLike, topics: Iterable[str] | None, window_s: float
) -> Iterator[BagItem]:
    import numpy as np

    from wind_node.io.bag import BagReader, iter_windows

    with BagReader(path, allow_truncated=True) as reader:
        types = dict(reader.topics)
    wanted = [t for t in (topics if topics is not None else types) if t in types]
    for win in iter_windows(path, window_s=window_s, topics=wanted):
        names, times, index, bufs = [], [], [], []
        for _k, topic in enumerate(wanted):
            cols = win.columns.get(topic)
            if cols is None or not len(cols['log_time_ns']):
                continue
            enc = {c: v for c, v in cols.items() if c != 'log_time_ns'}
            p = cdr.encode(types[topic], enc)
            buf = cdr.as_u8(p.buffer).tobytes()
            offs, lens = p.offsets.tolist(), p.lengths.tolist()
            bufs.append([buf[o : o + n] for o, n in zip(offs, lens)])
            names.append(topic)
            times.append(np.asarray(cols['log_time_ns'], np.int64))
            index.append(np.full(len(offs), len(names) - 1, np.int32))
        if not times:
            continue
        t = np.concatenate(times)
        src = np.concatenate(index)
        pos = np.concatenate([np.arange(len(x)) for x in times])
        order = np.argsort(t, kind='stable')
        for tt, s_, p_ in zip(t[order].tolist(), src[order].tolist(), pos[order].tolist()):
            yield names[s_], types[names[s_]], tt, bufs[s_][p_]
