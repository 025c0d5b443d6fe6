"""Sample-clock stamping: map a device's sample time to host time.

A record's sample was taken at device time ``s`` and its last byte arrived at
host time ``t_rx``. ``t_rx - s`` = (clock offset) + (latency), where latency is
serial transmission + buffering + scheduling jitter, always >= its minimum.
:class:`SampleClock` estimates the offset as the **running minimum of
``t_rx - s`` over a window** (default 10 s of host time): the minimum is the
least-delayed arrival, so arrival jitter does not reach the stamps, and the
window lets the estimate follow a slow clock-rate difference (error <= drift x
window, 1 ms for 100 ppm over 10 s). The stamp is ``s + offset``, never later
than the arrival of a sample within the window. The constant part of the
minimum latency is part of the offset: it cannot be separated from a device
clock offset without a timing reference (calibrate ``pressure_delay_s``).

Clock events handled (each counted in :attr:`SampleClock.counters`):

- **wrap** (``clock_wraps``): a time-of-day or time-of-week clock restarting at
  0 (``wrap_s`` = 86400 for NMEA UTC hhmmss, 604800 for GPS time of week). The
  sample time is unwrapped, the offset kept.
- **forward jump** (``clock_jumps``): ``t_rx - s`` falls more than
  ``jump_threshold_s`` below the offset. Arrival cannot precede sampling, so the
  device clock jumped forward (or the host clock stepped back): re-anchor now.
- **backward step** (``clock_jumps``): ``s`` decreased by more than
  ``back_tolerance_s`` (default = ``jump_threshold_s``; not a wrap): re-anchor
  now. Smaller steps back (reordered sentences) are ordinary samples; a real
  jump below the threshold is absorbed within one window.
- **persistent lag** (``clock_jumps``): ``t_rx - s`` stays more than
  ``jump_threshold_s`` above the offset for ``confirm_s`` of host time (a
  backward jump hidden in a gap). A host stall is *not* a jump: the delayed
  samples then arrive in a burst and catch up within the burst (the lag does
  not persist in host time), and their stamps stay correct.

Re-anchoring restarts the window at the current sample (or the least-lagged
pending one). ``resolution_s`` > 0 is for coarse clocks (AIMMS integer UTC
seconds at up to 20 Hz): the sample instant within the tick is unknown, so the
stamp is the host receipt ``t_rx`` clamped into the tick's host interval
``[s + offset, s + offset + resolution_s]`` (removes stalls > 1 tick but keeps
the jitter within the tick), as the AIMMS manual notes (stamp on host receipt).

Records without a sample time (NaN) are stamped with ``t_rx``.

**Bad sample times** (``bad_sample_time``): a sample time outside the physical range of a device
clock (``sample_time`` of ``wind_node.physics.limits``: 0 .. 4e9 s, and below ``wrap_s`` + 1 s for a
wrapping clock), infinite, or so large that ``s + offset`` loses the stamp's precision (1e20, 1e300
in a frame whose checksum holds), is that sample's problem only: :meth:`SampleClock.stamp` returns
NaN (the caller drops that record), and the clock's state is untouched.

**One-sample outliers** (``clock_outliers``): a sample whose in-range time jumps and the next sample
back on the clock before the jump (a corrupt time field in one frame) re-anchor nothing: the
outlier is stamped at its arrival, and the next sample finds the clock as it was (the jump is not
counted in ``clock_jumps``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

from wind_node.physics.limits import LIMITS

__all__ = ["SampleClock", "stamp_records", "stamp_to_ns", "UTC_DAY_S", "GPS_WEEK_S", "MAX_STAMP_S"]

UTC_DAY_S = 86400.0
GPS_WEEK_S = 604800.0
_T_LO, _T_HI = LIMITS["sample_time"].lo, LIMITS["sample_time"].hi


class SampleClock:
    """Robust device-clock -> host-clock mapping for one device (see module doc).

    Parameters (seconds): ``window_s`` host-time length of the running minimum;
    ``jump_threshold_s`` residual beyond which a jump is suspected (default 0.2,
    below the ~0.5 s AIMMS purge jumps); ``confirm_s`` host time a positive
    residual must persist; ``wrap_s`` clock modulus or None; ``resolution_s``
    tick of a coarse clock (0 = fine clock); ``back_tolerance_s`` accepted
    backward step (reordered samples; default = ``jump_threshold_s``).
    """

    def __init__(
        self,
        window_s: float = 10.0,
        jump_threshold_s: float = 0.2,
        confirm_s: float = 1.0,
        wrap_s: float | None = None,
        resolution_s: float = 0.0,
        back_tolerance_s: float | None = None,
    ) -> None:
        if not window_s > 0 or not jump_threshold_s > 0 or confirm_s < 0:
            raise ValueError("window_s and jump_threshold_s must be > 0, confirm_s >= 0")
        if wrap_s is not None and not wrap_s > 0:
            raise ValueError(f"wrap_s must be > 0 or None, got {wrap_s}")
        if resolution_s < 0:
            raise ValueError(f"resolution_s must be >= 0, got {resolution_s}")
        self.window_s = float(window_s)
        self.jump_threshold_s = float(jump_threshold_s)
        self.confirm_s = float(confirm_s)
        self.wrap_s = None if wrap_s is None else float(wrap_s)
        self.resolution_s = float(resolution_s)
        # Sentences of one device may come slightly out of order (GGA after a
        # later PASHR): only a step back beyond the jump threshold is a jump.
        self.back_tolerance_s = self.jump_threshold_s if back_tolerance_s is None else float(back_tolerance_s)
        self.counters = {
            "clock_wraps": 0,
            "clock_jumps": 0,
            "stamped": 0,
            "unstamped": 0,
            "bad_sample_time": 0,
            "clock_outliers": 0,
        }
        self._t_hi = _T_HI if wrap_s is None else min(_T_HI, self.wrap_s + 1.0)
        self.reset()

    def reset(self) -> None:
        """Forget the anchor (e.g. after a reconnect)."""
        self._win: deque[tuple[float, float]] = deque()  # (t_rx, diff), diffs increasing
        self._last_raw: float | None = None
        self._last_s: float | None = None
        self._epoch = 0
        self._lag_since: float | None = None
        self._lag_min = math.inf
        self._saved = None  # the state before a jump, until the next sample says it was one outlier

    @property
    def offset(self) -> float:
        """Current host - device offset estimate (s); NaN before the first sample."""
        return self._win[0][1] if self._win else math.nan

    def _anchor(self, t_rx: float, diff: float) -> None:
        self._win.clear()
        self._win.append((t_rx, diff))
        self._lag_since = None
        self._lag_min = math.inf

    def _push(self, t_rx: float, diff: float) -> None:
        win = self._win
        while win and win[-1][1] >= diff:
            win.pop()
        win.append((t_rx, diff))
        cut = t_rx - self.window_s
        while len(win) > 1 and win[0][0] < cut:
            win.popleft()

    def stamp(self, sample_time: float, t_rx: float) -> float:
        """Host-time stamp (s) of a sample taken at device time ``sample_time``
        (s, NaN if none) whose frame arrived at host time ``t_rx`` (s)."""
        if sample_time != sample_time:
            self.counters["unstamped"] += 1
            return t_rx
        s = float(sample_time)
        if not _T_LO <= s <= self._t_hi:  # +-inf fails too
            self.counters["bad_sample_time"] += 1
            return math.nan
        self.counters["stamped"] += 1
        if self._saved is not None:
            self._outlier_check(s, t_rx)
        pre = (self._last_raw, self._epoch, self._last_s, self.counters["clock_wraps"])
        wrap = self.wrap_s
        if wrap is not None:
            if self._last_raw is not None:
                step = s - self._last_raw
                if step < -0.5 * wrap:
                    self._epoch += 1
                    self.counters["clock_wraps"] += 1
                elif step > 0.5 * wrap:  # a pre-wrap sample after the wrap
                    self._epoch -= 1
            self._last_raw = s
            s += self._epoch * wrap
        diff = t_rx - s
        last_s = self._last_s
        self._last_s = s
        if not self._win:
            self._anchor(t_rx, diff)
            return self._out(s, t_rx)
        r = diff - self._win[0][1]
        thr = self.jump_threshold_s
        if r < -thr or (last_s is not None and s - last_s < -self.back_tolerance_s):
            self.counters["clock_jumps"] += 1
            self._saved = (list(self._win),) + pre
            self._anchor(t_rx, diff)
        elif r > thr + self.resolution_s:
            if self._lag_since is None:
                self._lag_since = t_rx
            self._lag_min = min(self._lag_min, diff)
            if t_rx - self._lag_since >= self.confirm_s:
                self.counters["clock_jumps"] += 1
                lag_min = self._lag_min
                self._anchor(t_rx, lag_min)
        else:
            self._lag_since = None
            self._lag_min = math.inf
            self._push(t_rx, diff)
        return self._out(s, t_rx)

    def _outlier_check(self, s: float, t_rx: float) -> None:
        """After a jump: if this sample fits the clock as it was before it, the jump was one
        sample's corrupt time; restore that clock (the outlier was stamped at its arrival)."""
        win, last_raw, epoch, last_s, wraps = self._saved
        self._saved = None
        wrap = self.wrap_s
        e = epoch
        if wrap is not None:
            if last_raw is not None:
                step = s - last_raw
                if step < -0.5 * wrap:
                    e += 1
                elif step > 0.5 * wrap:
                    e -= 1
            s += e * wrap
        r = (t_rx - s) - win[0][1]
        if -self.jump_threshold_s <= r <= self.jump_threshold_s + self.resolution_s and (
            last_s is None or s - last_s >= -self.back_tolerance_s
        ):
            self._win = deque(win)
            self._last_raw, self._epoch, self._last_s = last_raw, epoch, last_s
            self.counters["clock_wraps"] = wraps
            self.counters["clock_jumps"] -= 1
            self.counters["clock_outliers"] += 1
            self._lag_since = None
            self._lag_min = math.inf

    def _out(self, s: float, t_rx: float) -> float:
        t0 = s + self._win[0][1]
        if self.resolution_s > 0.0:
            t1 = t0 + self.resolution_s
            return t0 if t_rx < t0 else (t1 if t_rx > t1 else t_rx)
        return t0


MAX_STAMP_S = 2147483648.0  #: a ROS time's seconds are int32


def stamp_to_ns(s: float) -> int | None:
    """A host-time stamp (s) as the integer nanoseconds of a header stamp; None for NaN (a
    rejected sample time) or a time outside 0 .. 2**31 s (no ROS time can carry it)."""
    if not 0.0 <= s < MAX_STAMP_S:
        return None
    return int(round(s * 1e9))


def stamp_records(records: Iterable[tuple], clock: SampleClock) -> list[float]:
    """Stamps (host time, s) for records with ``t_sample``/``t_rx`` fields."""
    return [clock.stamp(getattr(r, "t_sample", math.nan), r.t_rx) for r in records]
