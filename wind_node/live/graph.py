"""The graph: one context + one executor + a spin thread (``Graph``), the timers' thread
(``Ticker``) and the stop signals.

``Graph`` owns an ``rclpy.Context`` (its own domain id), a ``SingleThreadedExecutor`` and the
thread that spins it; nodes are added to it and destroyed with it, in the order the ROS 2 notes
(section 7) require: executor shutdown, join the spin thread, destroy the nodes, shut the context.
The EventsExecutor of rclpy 7.1.6 did not deliver in-process messages here (it spun at 100 % CPU
with nothing received), so the graph uses the SingleThreadedExecutor and drains each subscription
in its callback (``msgs_adapters.ros.drain``) to keep the per-message cost low.

The nodes' periodic work (rclpy timers) runs in one plain thread, ``Ticker`` ('graph-ticks'),
not in the executor: a wake-up of rclpy's Python executor rebuilds its wait set, ~0.13 ms warm
and ~1 ms of CPU on the cold caches of a 100 Hz graph, and the timers of the wind node, the
recorder and the display woke it ~35 times a second (measured: 2.5 % of a core for an idle
graph with its recorder). The executor then wakes only for DDS messages. A node lets its timers
go there by ``TIMERS_ANY_THREAD = True`` (they may then run beside its subscription callbacks).
"""

from __future__ import annotations

import gc
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.node import Node

_log = logging.getLogger(__name__)


#: windcomp's Fast DDS participant profile: announcements every 0.5 s (the file says why)
FASTDDS_PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'fastdds_profile.xml')
#: the variables by which a user gives Fast DDS profiles of their own
USER_PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE', 'SKIP_DEFAULT_XML')


def dds_environment() -> None:
    """Set what windcomp's DDS participants need before rclpy's first context in this process
    (Fast DDS reads its profiles once, at its first participant): discovery stays on this
    machine (the project's loopback-only rule), and, unless the user has a Fast DDS profile of
    their own (the variables or Fast DDS's DEFAULT_FASTRTPS_PROFILES.xml in the working
    directory), windcomp's profile (``FASTDDS_PROFILE``). Inherited by child processes."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not any(os.environ.get(v) for v in USER_PROFILE_VARS) and not os.path.exists(
        'DEFAULT_FASTRTPS_PROFILES.xml'
    ):
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = FASTDDS_PROFILE


def freeze_heap(full: bool) -> None:
    """Move every object alive now out of the cyclic garbage collector's reach (``gc.freeze``):
    for a live graph once its nodes exist (``Graph.start``; a display started later, and the
    ``windcomp display`` process, again). A full collection looks at every tracked object, and
    after start-up (numpy, rclpy, numba's registries, the display's servers) one held the GIL
    for 40-70 ms, a stall of every scan under way, every ~20 s at 100 Hz; the objects made at
    start live as long as the process, so later full collections need only look at the ones
    made since. ``full``: collect everything first (~60 ms, once, as the graph starts), else only
    the young generations (~0.3 ms: beside a running graph); garbage older than that stays
    frozen with the rest (what a full collection would have found: a few hundred objects).
    Frozen objects are still freed when their reference count drops to zero."""
    gc.collect() if full else gc.collect(1)
    gc.freeze()


def thaw_heap() -> None:
    """Undo :func:`freeze_heap` once the graph is closed (``Graph.close``): the objects go back
    to the collector (whatever of them has become cyclic garbage since is collectable again)."""
    gc.unfreeze()


class _Tick:
    __slots__ = ('period', 'callback', 'owner', 'due', 'logged')

    def __init__(self, period: float, callback: Callable[[], object], owner: object, due: float) -> None:
        self.period, self.callback, self.owner, self.due = period, callback, owner, due
        self.logged = -1e9  # when its last exception was logged (monotonic s)


class QuietWindow:
    """When the live data flow last finished a cycle (``mark``: the wind node after publishing a
    scan). Background jobs wait for the next mark (``wait``) and so run in the ~9 ms before the
    next scan instead of beside one, where the two share the interpreter and the scan is late
    (the recorder's batch, the display's take, the /diagnostics of every node: 1-8 ms each)."""

    LIVE_S = 0.05  # a mark within this: scans are flowing (at >= 20 Hz)

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._waiters = 0
        self.last = -1e9  # monotonic s of the latest mark

    def mark(self) -> None:
        self.last = time.monotonic()
        if self._waiters:  # unlocked read: a waiter it misses waits its limit, no more
            with self._cond:
                self._cond.notify_all()

    def wait(self, limit_s: float) -> None:
        """Until the next mark, at most ``limit_s`` s; at once when no scans are flowing."""
        if time.monotonic() - self.last > self.LIVE_S:
            return
        with self._cond:
            self._waiters += 1
            try:
                self._cond.wait(limit_s)
            finally:
                self._waiters -= 1


#: the process's live data flow (one a process: the graph's wind node marks it)
QUIET = QuietWindow()


def background(fn: Callable) -> Callable:
    """Mark a periodic job that may wait for a quiet window (``Ticker``): its lateness of up to
    ``Ticker.QUIET_WAIT_S`` matters to nobody (a recorder's batch, a display's take,
    /diagnostics), unlike a scan's."""
    fn.background = True
    return fn


class Ticker:
    """Periodic callbacks in one thread (``start``, ``stop``), each every ``period`` seconds of
    wall time (``time.monotonic``), as an rclpy timer on the system clock: late by more than a
    period, a callback runs once and keeps its phase (no burst of missed calls). A callback that
    raises is counted (``errors``, ``last_error``) and logged (at most every ``LOG_EVERY_S`` a
    callback) and keeps its schedule: the graph goes on. Callbacks of different owners run one
    after another, never at the same time. While scans flow, a due ``background`` callback first
    waits for the scan under way to be published (``quiet``, at most ``QUIET_WAIT_S``): one
    callback a quiet window."""

    LOG_EVERY_S = 10.0
    QUIET_WAIT_S = 0.02

    def __init__(self, name: str = 'graph-ticks', quiet: QuietWindow | None = QUIET) -> None:
        self.name = name
        self.quiet = quiet
        self._ticks: list[_Tick] = []
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stopped = False
        self._thread: threading.Thread | None = None
        self.errors = 0
        self.last_error = ''

    def add(self, period_s: float, callback: Callable[[], object], owner: object = None) -> None:
        """Call ``callback()`` every ``period_s`` s of wall time, the first one period from now."""
        period = float(period_s)
        if not period > 0.0:
            raise ValueError(f'tick period {period_s!r} s is not positive')
        with self._lock:
            self._ticks.append(_Tick(period, callback, owner, time.monotonic() + period))
        self._wake.set()

    def remove(self, owner: object) -> None:
        """Drop the callbacks of ``owner`` (one running now finishes)."""
        with self._lock:
            self._ticks = [t for t in self._ticks if t.owner is not owner]

    def adopt_timers(self, node: Node) -> int:
        """Move the rclpy timers of ``node`` here (same periods and callbacks); returns how many."""
        n = 0
        for timer in list(node.timers):
            period = timer.timer_period_ns / 1e9
            callback = timer.callback
            node.destroy_timer(timer)
            self.add(period, callback, owner=node)
            n += 1
        return n

    def start(self) -> Ticker:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the thread (a callback running now finishes; waits up to ``timeout`` s)."""
        self._stopped = True
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        while not self._stopped:
            self._wake.clear()  # before the look at the ticks: an add() from now on wakes the wait
            now = time.monotonic()
            with self._lock:
                due = [t for t in self._ticks if t.due <= now]
                for t in due:  # next call on the period's grid, skipping missed ones
                    t.due += t.period * (int((now - t.due) / t.period) + 1)
                nxt = min((t.due for t in self._ticks), default=now + 1.0)
            for t in due:
                if self._stopped:
                    return
                if self.quiet is not None and getattr(t.callback, 'background', False):
                    self.quiet.wait(self.QUIET_WAIT_S)
                    if self._stopped:  # stopped while it waited: not started after stop()
                        return
                try:
                    t.callback()
                except Exception as exc:  # noqa: BLE001 - a periodic job never stops the graph
                    self.errors += 1
                    self.last_error = f'{type(exc).__name__}: {exc}'.splitlines()[0][:160]
                    if now - t.logged >= self.LOG_EVERY_S:
                        t.logged = now
                        _log.exception('periodic callback %r (%d errors so far)', t.callback, self.errors)
            delay = nxt - time.monotonic()
            if delay > 0:
                self._wake.wait(delay)


class Graph:
    """One rclpy context, one SingleThreadedExecutor and its spin thread, and the ``Ticker``
    that runs the nodes' timers.

    ``with Graph(domain_id=12) as g: g.add(node_factory(g.context)); g.start(); ...``.
    """

    def __init__(self, domain_id: int | None = None) -> None:
        dds_environment()
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = Context()
        kwargs = {'context': self.context, 'signal_handler_options': SignalHandlerOptions.NO}
        if domain_id is not None:
            if not 0 <= int(domain_id) <= 232:
                raise ValueError(f'ROS domain id {domain_id} outside 0..232')
            kwargs['domain_id'] = int(domain_id)
        rclpy.init(**kwargs)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.ticker = Ticker()
        self.nodes: list = []
        self._thread: threading.Thread | None = None
        self._closed = False
        self.error: BaseException | None = None

    def add(self, node: Node) -> Node:
        """Own ``node``; it is spun by the executor unless it says ``NEEDS_EXECUTOR = False``
        (driver nodes only publish, from their own threads). The timers it made in its
        constructor run in ``ticker`` if it says ``TIMERS_ANY_THREAD = True`` (its timer
        callbacks may run at the same time as its subscription callbacks); a node with a
        ``use_ticker(ticker)`` method is handed the ticker (a driver's diagnostics)."""
        if getattr(node, 'TIMERS_ANY_THREAD', False):
            self.ticker.adopt_timers(node)
        if hasattr(node, 'use_ticker'):  # periodic work it would otherwise do in its own thread
            node.use_ticker(self.ticker)
        if getattr(node, 'NEEDS_EXECUTOR', True):
            self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def start(self) -> Graph:
        """Spin the executor and run the ticker; first the heap is frozen (``freeze_heap``: the
        nodes exist; at most a driver's first reads wait for it), thawed again by ``close``."""
        if self._thread is None:
            freeze_heap(full=True)
            self._thread = threading.Thread(target=self._spin, name='ros-spin', daemon=True)
            self._thread.start()
            self.ticker.start()
        return self

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass
        except BaseException as exc:  # noqa: BLE001 - reported by close()/alive()
            self.error = exc
            _log.exception('executor stopped')

    def alive(self) -> bool:
        """True while the spin thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def close(self) -> None:
        """Stop the executor, the ticker and the nodes, then shut the context (idempotent)."""
        if self._closed:
            return
        self._closed = True
        import rclpy

        try:
            self.executor.shutdown(timeout_sec=5.0)
        except Exception:  # noqa: BLE001
            _log.exception('executor shutdown')
        if self._thread is not None:
            self._thread.join(10.0)
        self.ticker.stop()
        # Nodes stop after the executor, sources first (order added, CLOSE_LAST ones at the
        # end): a recorder then drains its queues alone, after the last output was published.
        for node in sorted(self.nodes, key=lambda n: bool(getattr(n, 'CLOSE_LAST', False))):
            for meth in ('stop', 'close'):
                fn = getattr(node, meth, None)
                if fn is not None:
                    try:
                        fn()
                    except Exception:  # noqa: BLE001 - shutting down anyway
                        _log.exception('%s of %s', meth, node.get_name())
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        try:
            rclpy.shutdown(context=self.context)
        except Exception:  # noqa: BLE001 - already shut down
            pass
        if self._thread is not None:  # started: frozen then
            thaw_heap()

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def install_stop_handlers(stop: threading.Event) -> None:
    """SIGINT/SIGTERM set ``stop`` (the main loop ends within its 0.2-s wait and the graph is
    closed); a second signal, when closing hangs (a stuck disk), exits at once."""

    def handler(signum: int, frame: object) -> None:
        if stop.is_set():
            print(
                'windcomp: second signal: exiting now (the bag may need windcomp recover)',
                file=sys.stderr,
                flush=True,
            )
            os._exit(130 if signum == signal.SIGINT else 143)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
