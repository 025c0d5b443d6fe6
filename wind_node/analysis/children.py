"""Work in a forked child process: the second core of a command without a second interpreter
start (the child sees this process's data as it is at the fork)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

# True only where the other threads are known to be idle and to hold no lock a child needs (a
# pytest-xdist worker: tests/calibration/conftest.py); never in a command
FORK_BESIDE_IDLE_THREADS = False


def can_fork() -> bool:
    """Whether work can go to a forked child: more than one core, fork exists, this process is
    not a daemon (a worker of a multiprocessing pool may not have children) and runs one thread
    only (a fork beside other threads, e.g. in a Dask worker, can copy a lock some thread holds)."""
    import multiprocessing
    import os
    import threading

    if (os.cpu_count() or 1) < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return False
    if multiprocessing.current_process().daemon:
        return False
    return FORK_BESIDE_IDLE_THREADS or threading.active_count() == 1


def _die_with_parent(parent: int) -> None:
    """In a helper: end when the parent ends (a signal, os._exit), even in the middle of fn,
    which may take seconds and hold hundreds of MB. Linux: the kernel's PR_SET_PDEATHSIG;
    elsewhere a thread that watches the parent's pid."""
    import os
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, signal.SIGKILL, 0, 0, 0) != 0:  # 1: PR_SET_PDEATHSIG
            raise OSError
    except (OSError, AttributeError):
        import threading
        import time

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="watch-parent", daemon=True).start()
    if os.getppid() != parent:  # died before the prctl
        os._exit(1)


def start_in_child(fn: Callable[[], T]) -> Callable[[], T | None] | None:
    """Run fn() in a forked child (it sees this process's data as it is now); returns a function
    that waits for fn's result, which is None when the child failed (the caller then computes it
    itself), or returns None at once when no child could be started."""
    import multiprocessing
    import os

    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)

    parent = os.getpid()

    def target() -> None:
        recv.close()  # only the parent's copy: its death then gives EPIPE, not a send() for good
        _die_with_parent(parent)
        try:
            got = fn()
        except BaseException:  # noqa: BLE001 - the parent computes it again
            got = None
        try:
            send.send(got)
        except OSError:  # the parent is gone
            pass
        except BaseException:  # noqa: BLE001 - a result that does not pickle
            try:
                send.send(None)
            except OSError:
                pass
        finally:
            send.close()

    try:
        child = ctx.Process(target=target, daemon=True)
        child.start()
    except OSError:
        return None
    send.close()

    def result() -> T | None:
        try:
            got = recv.recv()
        except (EOFError, OSError):
            got = None
        child.join()
        return got

    return result
