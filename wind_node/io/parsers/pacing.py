"""When a recorded item is due: the one pacing rule of every replay (player, driver fallback,
``capture.replay``). Plain Python, no ROS, no other module of the project.

A pass starts its clock at its first item: that item is due at once, and an item stamped ``t``
is due at ``wall0 + (t - t0) / unit / rate`` seconds of ``clock`` (``t0``: the first item's
stamp, ``unit``: stamp units a second, 1e9 for ns, 1 for s). ``rate`` 2 plays twice as fast;
``rate`` 0 plays as fast as the consumer takes it (nothing is ever due later). A late item (the
consumer fell behind) goes at once: the schedule stays anchored at the pass's start, so the
replay catches up instead of drifting. An item stamped before its predecessor (a clock step in
a capture) is due at once too.
"""

from __future__ import annotations

import time
from collections.abc import Callable

NS = 1_000_000_000


class Pacer:
    """Holds a replay back until each item is due (see the module docstring).

    ``sleep(dt)`` waits ``dt`` s (> 0) and returns true when the replay is to stop (e.g.
    ``threading.Event.wait``); it may also raise. ``clock()`` is monotonic seconds.
    """

    def __init__(
        self,
        rate: float,
        unit: float = NS,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], object] = time.sleep,
    ) -> None:
        if not rate >= 0:  # also NaN
            raise ValueError(f'replay rate must be >= 0 (0 = as fast as possible), got {rate}')
        self.rate = float(rate)
        self.unit = unit
        self.clock = clock
        self.sleep = sleep
        self.t0: float | None = None  # stamp of the pass's first item
        self.wall0 = 0.0  # clock() when it went

    def restart(self) -> None:
        """A new pass: its next item is due at once and anchors the schedule."""
        self.t0 = None

    def delay(self, t: float) -> float:
        """Seconds from now until the item stamped ``t`` is due (<= 0: due); the first item of
        a pass anchors the schedule (and is due now)."""
        if self.t0 is None:
            self.t0, self.wall0 = t, self.clock()
            return 0.0
        if self.rate == 0:
            return 0.0
        return self.wall0 + (t - self.t0) / self.unit / self.rate - self.clock()

    def wait(self, t: float) -> bool:
        """Hold until the item stamped ``t`` is due; True when ``sleep`` said stop."""
        dt = self.delay(t)
        return dt > 0 and bool(self.sleep(dt))
