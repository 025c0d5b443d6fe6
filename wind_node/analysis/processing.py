"""The estimator over a recording, into an output bag (``windcomp process IN_BAG --config CFG
--out OUT_BAG``: wind_node.commands.process).

The recording is read in time windows with a margin either side (so interpolation across a window
edge sees the neighbouring samples), each window's probe samples are estimated once, and the output
topics are written as they come: memory stays flat however long the flight.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from msgs_adapters.convert import (
    INPUT_TOPICS,
    OUTPUT_TOPICS,
    PROBE_TOPICS,
    air_to_columns,
    columns_to_streams,
)
from wind_node.analysis.children import can_fork
from wind_node.physics import estimator
from wind_node.physics.pipeline import estimate_inputs, with_covariance

if TYPE_CHECKING:
    from wind_node.io.bag.reader import Window
    from wind_node.io.bag.writer import BagWriter
    from wind_node.physics.covariance import InputSigmas
    from wind_node.physics.installation import Installation

REQUIRED_TOPICS = tuple(PROBE_TOPICS) + ("/ins/imu", "/ins/velocity", "/air/total_temperature")
# ~1 MB chunks (10 s of the six outputs): a tenth of the per-chunk work of the live 1-s chunks
CHUNK_SECONDS = 10.0
# fsync every 0.25 s of writing: the disk writes back beside the encoding, not all at the end
# (the last fsync of a 70-MB output took ~0.1 s, on the command's critical path)
SYNC_SECONDS = 0.25


class ProcessError(ValueError):
    """A recording that cannot be processed (one-line message)."""


def check_topics(path: str, topics: dict[str, str] | None = None) -> dict[str, str]:
    """The recording's {topic: msgtype} (``topics`` when given, read from ``path`` otherwise);
    ProcessError when a topic the estimator needs is missing."""
    if topics is None:
        from wind_node.io.bag.reader import bag_topics

        topics = bag_topics(path)
    missing = [t for t in REQUIRED_TOPICS if t not in topics]
    if missing:
        raise ProcessError(f"{path}: recording lacks required topic(s) {', '.join(missing)}")
    return topics


class _Stage:
    """One pipeline stage in its own thread: ``fn(item)`` for each item put, in order, results
    into ``out`` (a bounded queue: at most a window or two in flight per stage, so memory stays
    flat). An exception stops the stage and is raised again by :meth:`check` / :meth:`get`."""

    DONE = object()

    def __init__(self, name, fn, source=None, depth=1):
        import queue
        import threading

        self.fn, self.source = fn, source
        self.inq = queue.Queue(depth) if source is None else None
        self.out = queue.Queue(depth)
        self.error = None
        self._stop = False
        self.thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self.thread.start()

    def _items(self):
        if self.source is not None:
            yield from self.source
            return
        while (item := self.inq.get()) is not self.DONE:
            yield item

    def _loop(self):
        try:
            for item in self._items():
                if self._stop:
                    break
                res = self.fn(item)
                if res is not None:
                    self.out.put(res)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            self.error = exc
            if self.inq is not None:  # let a producer blocked on a full queue go on
                while not self.inq.empty():
                    self.inq.get_nowait()
        finally:
            self.out.put(self.DONE)

    def put(self, item):
        import queue

        while True:  # a stage that failed takes nothing more: its error comes back here
            self.check()
            try:
                self.inq.put(item, timeout=0.1)
                return
            except queue.Full:
                pass

    def get(self):
        item = self.out.get()
        if item is self.DONE:
            self.check()
        return item

    def check(self):
        if self.error is not None:
            raise self.error

    def close(self):
        """Finish (or abandon, after an error elsewhere) and join; re-raise this stage's error."""
        if self.inq is not None:
            while self.thread.is_alive():  # a failed stage may leave its queue full
                try:
                    self.inq.put(self.DONE, timeout=0.1)
                    break
                except Exception:  # noqa: BLE001 - queue.Full
                    pass
        else:
            self._stop = True
            while self.thread.is_alive():  # unblock a source stage waiting on its full queue
                try:
                    self.out.get(timeout=0.05)
                except Exception:  # noqa: BLE001 - queue.Empty
                    pass
        self.thread.join()
        self.check()


@contextmanager
def _output_bag(out: str, compression: str) -> Iterator[BagWriter]:
    """The output bag, its topics added; finished (summary, metadata) when the block ends."""
    from wind_node.io.bag.writer import BagWriter

    with BagWriter(
        out, compression=compression, chunk_seconds=CHUNK_SECONDS, sync_seconds=SYNC_SECONDS
    ) as writer:
        for topic in OUTPUT_TOPICS:
            writer.add_topic(topic)
        yield writer


def _write_window(writer: BagWriter, inst: Installation, sigmas: InputSigmas, item: tuple) -> None:
    """One window's estimates, ``item`` = (its aligned inputs, its air columns), their
    covariance added here (beside the next window's reading and estimation, which were the
    command's longer stage): one row of the six output messages a sample."""
    aligned, air = item
    writer.write_rows(air_to_columns(with_covariance(aligned, air, inst, sigmas)))


class _ThreadWriter:
    """The output bag written by a thread of this process (``put((aligned, air))``, ``close()``
    as ``_Stage``; a context manager that opens and finishes the bag)."""

    def __init__(self, out: str, compression: str, inst: Installation, sigmas: InputSigmas) -> None:
        self.out, self.compression, self.inst, self.sigmas = out, compression, inst, sigmas

    def __enter__(self) -> _ThreadWriter:
        self._bag = _output_bag(self.out, self.compression)
        writer = self._bag.__enter__()
        self._stage = _Stage(
            "process-write", lambda item: _write_window(writer, self.inst, self.sigmas, item)
        )
        return self

    def put(self, item: tuple) -> None:
        self._stage.put(item)

    def close(self) -> None:
        self._stage.close()

    def __exit__(self, *exc: object) -> None:
        self._bag.__exit__(*exc)


def _write_in_child(out: str, compression: str, inst, sigmas, rx, tx, parent_end) -> None:
    """The forked writer: the bag opened, then every (aligned, air) received written, until
    None. The end of the pipe without that None (the parent aborted or died) abandons the bag:
    removed, never finished (a finished part would look like the whole flight)."""
    import signal

    parent_end.close()  # the parent's end: a parent that dies gives EOF here
    # Ctrl-C reaches the whole process group: the parent decides, then closes the pipe
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with _output_bag(out, compression) as writer:
            _send_or_abandon(tx, ("ready", None), out)
            # received in a thread while the last window is written: the parent's send of the
            # next one does not wait for the writing (two windows in hand at most)
            import queue
            import threading

            got: queue.Queue = queue.Queue(2)

            def receive() -> None:
                try:
                    while (item := rx.recv()) is not None:
                        got.put(item)
                except (EOFError, OSError):  # the parent ended without its last None
                    _abandon(out)  # here, not after the windows still queued
                got.put(None)

            threading.Thread(target=receive, name="process-write-rx", daemon=True).start()
            while (item := got.get()) is not None:
                _write_window(writer, inst, sigmas, item)
        tx.send(("done", None))
    except BaseException as exc:  # noqa: BLE001 - handed to the parent, which raises it
        try:
            tx.send(("error", exc))
        except OSError:  # the parent is gone
            pass
        except Exception:  # noqa: BLE001 - an exception that does not pickle
            tx.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))


def _abandon(out: str) -> None:
    """In the writer child: remove the unfinished bag and end the child at once (any clean-up
    would finish the bag)."""
    import os
    import shutil

    shutil.rmtree(out, ignore_errors=True)
    os._exit(1)


def _send_or_abandon(tx, msg: tuple, out: str) -> None:
    try:
        tx.send(msg)
    except OSError:  # the parent is gone
        _abandon(out)


class _ChildWriter(_ThreadWriter):
    """The output bag written by a forked child: encoding, compression and file I/O on the
    second core beside this process's reading and estimation (in one process they share the
    GIL, and writing is about a third of the CPU of ``process``). Same bytes as ``_ThreadWriter``;
    the child's error (a full disk, the output already there) is raised here as it was raised
    there."""

    def __enter__(self) -> _ChildWriter:
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        rx, self._tx = ctx.Pipe(duplex=False)
        self._results, res_tx = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=_write_in_child,
            args=(self.out, self.compression, self.inst, self.sigmas, rx, res_tx, self._tx),
            name="process-write",
            daemon=True,
        )
        self._proc.start()
        rx.close()
        res_tx.close()
        self._closed = False
        try:
            self._answer("ready")  # the bag could not be made: its error, before any reading
        except BaseException:
            self.abort()
            self.__exit__(*sys.exc_info())
            raise
        return self

    # how long close() waits for the child to finish the bag (two windows in hand at most)
    ANSWER_TIMEOUT_S = 120.0

    def _answer(self, expect: str) -> None:
        deadline = time.monotonic() + self.ANSWER_TIMEOUT_S
        # polled: a child that died, or hangs, must not block this process for good
        while not self._results.poll(0.2):
            if not self._proc.is_alive() and not self._results.poll(0.2):
                break  # recv() below gives EOF
            if time.monotonic() > deadline:
                self._closed = True
                self._proc.kill()
                raise ProcessError(f"{self.out}: the writer process did not answer")
        try:
            what, exc = self._results.recv()
        except (EOFError, OSError):
            self._proc.join(5.0)  # its exit code
            what, exc = (
                "error",
                ProcessError(f"{self.out}: the writer process ended (exit code {self._proc.exitcode})"),
            )
        except Exception as e:  # noqa: BLE001 - an exception the child sent that does not unpickle
            what, exc = "error", RuntimeError(f"{self.out}: the writer process failed ({e})")
        if what != expect:
            self._closed = True
            raise exc

    def put(self, item: tuple) -> None:
        if self._results.poll():  # the child failed: its error now, not at the end
            self._answer("none")
        try:
            self._tx.send(item)
        except OSError:  # BrokenPipeError: the child has ended
            self._answer("none")

    def close(self) -> None:
        """The last window sent: the child finishes the bag; its error, if it had one."""
        if self._closed:
            return
        self._closed = True
        try:
            self._tx.send(None)
        except OSError:
            pass
        self._answer("done")

    def abort(self) -> None:
        """After an error or a signal here: the pipe closed without the last None, so the child
        removes the bag instead of finishing it (a send cut short by the signal would also have
        left the pipe mid-message: a None after it would never be read)."""
        self._closed = True
        self._tx.close()

    def __exit__(self, *exc: object) -> None:
        self._tx.close()
        # after an abort the child only removes the bag: it must not hold up the signal's exit
        self._proc.join(30.0 if exc[:1] in ((), (None,)) else 2.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()


def process_recording(
    path: str,
    inst: Installation,
    out: str,
    window_s: float = 120.0,
    compression: str = "zstd",
    progress: Callable[[int, Window], None] | None = None,
    sigmas: InputSigmas | None = None,
    child_writer: bool | None = None,
) -> dict:
    """Estimate every probe sample of ``path`` with ``inst`` and write the output topics to ``out``.

    ``sigmas``: input uncertainties for the covariance of /wind and /air_data/velocity (None: Table 3).
    Returns {'samples': n, 'flags': {name: count}, 'seconds': wall time}.

    Reading and decoding the next window, the estimator of this one, the covariance, encoding
    and writing of the previous one overlap on the machine's cores; the writing in a
    forked child (``child_writer``; None: where ``children.can_fork`` allows, e.g. not beside
    other threads), else in a thread (the same bytes either way). The estimator runs its numpy
    path: over a recording it costs ~0.4 us a sample, a tenth of what importing and loading the
    numba kernel costs for a 30-minute flight, and the same path every time keeps the output
    the same bit for bit, in a campaign too.
    """
    from wind_node.io.bag.reader import BagReader
    from wind_node.physics.covariance import InputSigmas

    sigmas = InputSigmas() if sigmas is None else sigmas
    t_start = time.perf_counter()
    with BagReader(path) as bag:  # one parse of the layout for the check and the windows
        return _process(bag, path, inst, out, window_s, compression, progress, sigmas, t_start, child_writer)


def _process(bag, path, inst, out, window_s, compression, progress, sigmas, t_start, child_writer):
    topics = check_topics(path, bag.topics)
    wanted = [t for t in INPUT_TOPICS if t in topics]
    margin = max(inst.slow_max_gap_s, inst.ins_max_gap_s, inst.pressure_delay_s) + 1.0
    inputs = {}  # rejected values and incomplete scans (msgs_adapters.convert), counted once

    from wind_node.io.bag.reader import plan_windows, read_window

    plan = plan_windows(bag, window_s, wanted, margin, by_stamp=True)

    def decode(bounds):
        win = read_window(bag, plan, *bounds)
        counts = {}
        streams = columns_to_streams(win.columns, counts, (win.start_ns, win.stop_ns))
        probe = streams.get("probe")
        if not probe:
            return None
        # this window owns the scans stamped in [start, stop); the margin only feeds interpolation
        own = (probe["t_ns"] >= win.start_ns) & (probe["t_ns"] < win.stop_ns)
        if not own.any():
            return None
        streams["probe"] = {k: v[own] for k, v in probe.items()}
        return win, streams, counts

    def decoded():
        # one window at a time, in the reader stage's thread, while this thread estimates the
        # one before and the writer writes the one before that: two windows read at once (the
        # second core for decompression and copies) made the command 14 % slower with the writer
        # on that core (the three threads sharing the GIL and two cores)
        for bounds in plan.windows:
            item = decode(bounds)
            if item is not None:
                yield item

    n_total = 0
    flags = {}
    if child_writer is None:
        child_writer = can_fork()
    # the child forked before this process starts its reader thread
    with (_ChildWriter if child_writer else _ThreadWriter)(out, compression, inst, sigmas) as out_stage:
        reader = _Stage("process-read", lambda item: item, source=decoded())
        try:
            while (item := reader.get()) is not _Stage.DONE:
                win, streams, counts = item
                for name, c in counts.items():
                    inputs[name] = inputs.get(name, 0) + c
                aligned, air = estimate_inputs(streams, inst, backend="numpy")
                n = len(air["t"])
                n_total += n
                for name, c in estimator.flag_counts(air["flags"]).items():
                    flags[name] = flags.get(name, 0) + c
                out_stage.put((aligned, air))  # the covariance is the writer's (_write_window)
                if progress:
                    progress(n_total, win)
        finally:
            failing = sys.exc_info()[0] is not None
            errors = []
            for stage in (reader, out_stage):
                try:
                    if failing and hasattr(stage, "abort"):
                        stage.abort()  # the child must not finish a bag this process did not
                    else:
                        stage.close()
                except BaseException as exc:  # noqa: BLE001 - the first one is raised
                    errors.append(exc)
            if errors and sys.exc_info()[0] is None:
                raise errors[0]
    if n_total == 0:
        raise ProcessError(f"{path}: no probe samples to process")
    return {"samples": n_total, "flags": flags, "inputs": inputs, "seconds": time.perf_counter() - t_start}
