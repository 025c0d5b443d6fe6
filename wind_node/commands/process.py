"""``windcomp process IN_BAG --config CFG --out OUT_BAG``: the estimator over a recording.

The recording is read in time windows with a margin either side (so interpolation across a window
edge sees the neighbouring samples), each window's probe samples are estimated once, and the output
topics are written as they come: memory stays flat however long the flight.
"""
from __future__ import annotations

import sys
import time


from msgs_adapters.convert import INPUT_TOPICS, OUTPUT_TOPICS, PROBE_TOPICS, air_to_columns, columns_to_streams
from wind_node.config import load_config, load_sigmas
from wind_node.physics import estimator
from wind_node.pipeline import estimate_streams

REQUIRED_TOPICS = tuple(PROBE_TOPICS) + ("/ins/imu", "/ins/velocity", "/air/total_temperature")


class ProcessError(ValueError):
    """A recording that cannot be processed (one-line message)."""


def add_arguments(p):
    from wind_node.commands.campaign import add_campaign_options
    p.add_argument("input", nargs="*", help="input recording (rosbag2 directory or .mcap); several, or a "
                                            "folder of them, make a campaign (wind_node.commands.campaign)")
    p.add_argument("--config", help="installation file (ROS 2 parameters YAML); in a campaign the "
                                    "default is each flight's installation.yaml beside its recording")
    p.add_argument("--out", required=True, help="output bag directory (must not exist); in a campaign "
                                                "the directory of the output bags")
    from wind_node.cli import positive_seconds
    p.add_argument("--window", type=positive_seconds, default=120.0, help="seconds of recording per processing window")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    add_campaign_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def check_topics(path, topics=None):
    """The recording's {topic: msgtype} (``topics`` when given, read from ``path`` otherwise);
    ProcessError when a topic the estimator needs is missing."""
    if topics is None:
        from wind_node.bag.reader import bag_topics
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


def process_recording(path, inst, out, window_s=120.0, compression="zstd", progress=None, sigmas=None):
    """Estimate every probe sample of ``path`` with ``inst`` and write the output topics to ``out``.

    ``sigmas``: input uncertainties for the covariance of /wind and /air_data/velocity (None: Table 3).
    Returns {'samples': n, 'flags': {name: count}, 'seconds': wall time}.

    Three threads overlap on the machine's cores: reading and decoding the next window, the
    estimator and covariance of this one, encoding and writing the previous one (numpy, zstd and
    file I/O release the GIL). The estimator runs its numpy path: over a recording it costs ~0.4 us
    a sample, a tenth of what importing and loading the numba kernel costs for a 30-minute flight,
    and the same path every time keeps the output the same bit for bit, in a campaign too.
    """
    from wind_node.bag.reader import BagReader
    from wind_node.bag.writer import BagWriter
    from wind_node.calibration.uncertainty import InputSigmas
    sigmas = InputSigmas() if sigmas is None else sigmas
    t_start = time.perf_counter()
    with BagReader(path) as bag:  # one parse of the layout for the check and the windows
        return _process(bag, path, inst, out, window_s, compression, progress, sigmas, t_start,
                        BagWriter)


def _process(bag, path, inst, out, window_s, compression, progress, sigmas, t_start, BagWriter):
    topics = check_topics(path, bag.topics)
    wanted = [t for t in INPUT_TOPICS if t in topics]
    margin = max(inst.slow_max_gap_s, inst.ins_max_gap_s, inst.pressure_delay_s) + 1.0
    inputs = {}  # rejected values and incomplete scans (msgs_adapters.convert), counted once

    from wind_node.bag.reader import plan_windows, read_window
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
        # two windows read and decoded at once (decompression, CRC and numpy copies release the
        # GIL: the second core), handed on in order
        from concurrent.futures import ThreadPoolExecutor
        pool = ThreadPoolExecutor(2, thread_name_prefix="process-read")
        try:
            pending = [pool.submit(decode, b) for b in plan.windows[:2]]
            for bounds in plan.windows[2:] + [None]:
                item = pending.pop(0).result()
                if bounds is not None:
                    pending.append(pool.submit(decode, bounds))
                if item is not None:
                    yield item
            for f in pending:
                item = f.result()
                if item is not None:
                    yield item
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    n_total = 0
    flags = {}
    # ~1 MB chunks (10 s of the six outputs): a tenth of the per-chunk work of the live 1-s chunks
    with BagWriter(out, compression=compression, chunk_seconds=10.0) as writer:
        for topic in OUTPUT_TOPICS:
            writer.add_topic(topic)

        def write(air):  # one row of the six output messages a sample, serialised side by side
            writer.write_rows(air_to_columns(air))

        reader = _Stage("process-read", lambda item: item, source=decoded())
        out_stage = _Stage("process-write", write)
        try:
            while (item := reader.get()) is not _Stage.DONE:
                win, streams, counts = item
                for name, c in counts.items():
                    inputs[name] = inputs.get(name, 0) + c
                air = estimate_streams(streams, inst, sigmas, backend="numpy")
                out_stage.put(air)
                n = len(air["t"])
                n_total += n
                for name, c in estimator.flag_counts(air["flags"]).items():
                    flags[name] = flags.get(name, 0) + c
                if progress:
                    progress(n_total, win)
        finally:
            errors = []
            for stage in (reader, out_stage):
                try:
                    stage.close()
                except BaseException as exc:  # noqa: BLE001 - the first one is raised
                    errors.append(exc)
            if errors and sys.exc_info()[0] is None:
                raise errors[0]
    if n_total == 0:
        raise ProcessError(f"{path}: no probe samples to process")
    return {"samples": n_total, "flags": flags, "inputs": inputs,
            "seconds": time.perf_counter() - t_start}


def main(args):
    from wind_node.commands import campaign
    inputs = args.input
    if not inputs and not args.list:
        raise ProcessError("no input recording given")
    if len(inputs) > 1 or args.list or campaign.is_campaign_input(inputs[0]):
        if args.jobs is not None and args.jobs < 1:
            raise ProcessError(f"--jobs must be >= 1, got {args.jobs}")
        return campaign.campaign_main("process", inputs, args.out, args.config, args.list, args.jobs,
                                      args.scheduler, options={"window": args.window,
                                                               "compression": args.compression},
                                      quiet=args.quiet)
    if not args.config:
        raise ProcessError("--config is required (the installation file of the recording)")
    inst = load_config(args.config)
    sigmas = load_sigmas(args.config)
    progress = None
    if not args.quiet:
        def progress(n, win):
            print(f"  {n} samples processed (to t = {win.stop_ns / 1e9:.1f} s)", file=sys.stderr)
    from wind_node.bag.writer import remove_failed_output
    with remove_failed_output(args.out):  # a failed run leaves nothing that blocks a rerun
        res = process_recording(inputs[0], inst, args.out, args.window, args.compression, progress, sigmas)
    bad = ", ".join(f"{k} {v}" for k, v in sorted(res["flags"].items())) or "none"
    dropped = ", ".join(f"{k} {v}" for k, v in sorted(res.get("inputs", {}).items())) or "none"
    print(f"processed {res['samples']} samples in {res['seconds']:.2f} s -> {args.out}; flagged: {bad}; "
          f"inputs: {dropped}")
    return 0
