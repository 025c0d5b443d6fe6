"""The wind node's scheduling, without ROS: which probe scans are ready to compute, and when.

``Scheduler`` is pure logic: it never reads a clock (every call takes ``now``, monotonic seconds)
and imports nothing of rclpy, so that its rules are unit-tested on hand-made times
(tests/nodes/test_scheduler.py). ``wind_node.live.wind.WindNode`` wires it to rclpy and the
in-process bus; ``wind_node.live.computation.Computation`` computes the batches it releases.

One input protocol: every delivery, whatever carried it (a DDS raw subscription, the in-process
bus's columns or records, a replay's raw payloads), is one call of ``Scheduler.offer(topic,
payload, now, stamps)``:

- ``payload`` a ``list`` of CDR payloads of ``topic``, with ``stamps`` their header stamps (ns;
  None for a payload that is not a plausible message: counted bad) - decoded later, in a batch,
  by the ``decode`` callable the node gives (``msgs_adapters.ros`` codecs);
- ``payload`` a mapping of columns: a physics record (``t_ns`` and the stream's columns, into the
  stream's history at once) or message columns (``stamp_ns`` and the message fields, converted at
  the next computation); for ``local_bus.PROBE_SCAN`` a probe driver's read (``t_ns`` and the
  four probe columns, a complete scan each, with its ``temperature`` and ``humidity`` records).

Rules (the module docstring of ``wind_node.live.wind`` says why):

- pairing: the four ``/probe/*`` ports pair into a scan by identical stamp; a scan missing ports
  leaves as incomplete once its first port has waited ``max_wait_s`` (counted);
- readiness: a scan stamped t waits until every waited stream (``WAITED``) has a sample stamped
  at or after t - delay (the estimator interpolates, never extrapolates); a stream silent for
  ``stream_timeout_s`` (since its last sample, or since the first probe sample when it never
  sent one) is not waited for; a scan that waited ``max_wait_s`` leaves with what is there (the
  streams it lacked are counted); scans leave in arrival order;
- clock jumps: a stamp more than ``jump_ns`` ahead of its stream's previous one counts for
  readiness only once the next sample confirms the new time line;
- counts per input stream: duplicate and backward stamps, clock jumps, the largest gap, bad
  payloads or stamps, late samples (for a time already computed).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from msgs_adapters.convert import PROBE_TOPICS, columns_to_streams
from wind_node.live.local_bus import PROBE_SCAN
from wind_node.physics import estimator

NS = 1_000_000_000
PROBE_LIST = tuple(PROBE_TOPICS)  # static, dynamic, alpha, beta
PROBE_NAMES = tuple(PROBE_TOPICS[t] for t in PROBE_LIST)  # their probe-stream columns
STREAM_OF = {
    '/ins/imu': 'attitude',
    '/ins/velocity': 'velocity',
    '/ins/fix': 'fix',
    '/air/total_temperature': 'temperature',
    '/air/relative_humidity': 'humidity',
}
WAITED = ('attitude', 'velocity', 'temperature', 'humidity')
# Streams the outputs depend on. The position (/ins/fix) only gives the estimator's aligned
# 'alt', 'lat', 'lon', which no output uses: not decoding it saves a fifth of the alignment
# work per scan. (tests/nodes compare every output with `windcomp process`, which does use it.)
USED = WAITED
# the row order of each stream's history that the compiled one-scan path takes (after t)
SCAN_LEAD = {name: names for name, names, _gap, _unwrap in estimator.ALIGNED_STREAMS}
# the sub-records of a PROBE_SCAN record and the input topics they belong to
SCAN_PARTS = (('temperature', '/air/total_temperature'), ('humidity', '/air/relative_humidity'))

# decode(topic, payloads) -> (message columns or None, payloads that would not decode)
Decoder = Callable[[str, list], 'tuple[dict | None, int]']


class Scan:
    """One probe scan waiting to be computed: ``stamp_ns`` (the ports' common stamp),
    ``values`` (one per port in PROBE_LIST order: a CDR payload, a float in Pa, or None for a port
    that never came), ``arrival`` (monotonic s) and ``whole``: True for an in-process driver's
    scan (``values`` a tuple of four floats, no decoding; the compiled one-scan path takes it)."""

    __slots__ = ('stamp_ns', 'values', 'arrival', 'whole')

    def __init__(self, stamp_ns: int, values: Sequence, arrival: float, whole: bool = False) -> None:
        self.stamp_ns = stamp_ns
        self.values = values
        self.arrival = arrival
        self.whole = whole


class StreamInput:
    """Bookkeeping of one non-probe input topic (counts are totals; ``count_prev`` and
    ``max_gap`` (ns) belong to the diagnostics' current interval)."""

    __slots__ = (
        'topic',
        'stream',
        'raw',
        'cols',
        'last_stamp',
        'ready_stamp',
        'jump_stamp',
        'last_arrival',
        'count',
        'count_prev',
        'dups',
        'backwards',
        'jumps',
        'max_gap',
        'bad',
        'late',
    )

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.stream = STREAM_OF[topic]
        self.raw: list[bytes] = []  # CDR payloads not decoded yet
        self.cols: list[dict] = []  # message columns not converted yet
        self.last_stamp = None  # stamp (ns) of the most recent sample
        self.ready_stamp = None  # newest stamp that counts for readiness (jumps confirmed)
        self.jump_stamp = None  # an unconfirmed forward jump
        self.last_arrival = None  # monotonic s
        self.count = self.count_prev = 0
        self.dups = self.backwards = self.jumps = self.bad = self.late = 0
        self.max_gap = 0


class History:
    """The recent samples of one input stream: columns sorted by ``t``, equal stamps dropped (the
    first received wins, as ``alignment.clean_source``), at most ``cap`` samples kept. The columns
    are the float64 rows of one 2-D array (``data``, ``names``; samples along axis 1): row 0 is
    ``t`` (s), then ``lead`` (the stream's ALIGNED_STREAMS columns, the row order the compiled
    one-scan path takes), then the others. Appending in order is O(new samples) (preallocated,
    compacted when full)."""

    def __init__(self, cap: int, lead: tuple = ()) -> None:
        self.cap = max(4, int(cap))
        self.lead = tuple(lead)
        self.names: list | None = None
        self.data: np.ndarray | None = None
        self.n = 0
        self.scan_rows = False  # rows start with t + lead: kernel.scan can take the history

    def _start(self, new: Mapping, m: int) -> None:
        keys = [k for k in new if k != 't']
        self.names = ['t'] + [k for k in self.lead if k in new] + [k for k in keys if k not in self.lead]
        self.scan_rows = all(k in new for k in self.lead)
        self.data = np.empty((len(self.names), 2 * self.cap + m))

    def append(self, new: Mapping[str, Sequence[float]]) -> None:
        """Stream columns (``t`` in s and the stream's columns, physics frames, SI)."""
        m = len(new['t'])
        if m == 0:
            return
        if self.data is None:
            self._start(new, m)
        data, n = self.data, self.n
        if m == 1 and 0 < n < data.shape[1]:
            # one live sample (the common case): one column store, no other numpy set-up
            col = [new[k][0] for k in self.names]
            if col[0] > data[0, n - 1]:
                data[:, n] = col
                self.n = n + 1
                return
        block = np.array([np.asarray(new[k], dtype=float) for k in self.names], dtype=float)
        t_new = block[0]
        in_order = (n == 0 or t_new[0] > data[0, n - 1]) and (m == 1 or bool(np.all(t_new[1:] > t_new[:-1])))
        if not in_order:
            self._merge_unordered(block)
            return
        if n + m > data.shape[1]:
            keep = min(n, self.cap)
            data[:, :keep] = data[:, n - keep : n]
            n = keep
            if n + m > data.shape[1]:  # a huge batch: grow
                self.data = data = np.concatenate((data[:, :n], np.empty((len(data), m))), axis=1)
        data[:, n : n + m] = block
        self.n = n + m

    def append_record(self, rec: Mapping[str, Sequence]) -> None:
        """A physics record (``t_ns`` int ns and the stream's columns, the README's data model):
        one sample in order (the live case) as one column store, else through ``append``."""
        ts = rec['t_ns']
        data, n = self.data, self.n
        if len(ts) == 1 and data is not None and 0 < n < data.shape[1]:
            t = int(ts[0]) / 1e9  # int / float rounds the int to a double first, as numpy does
            if t > data[0, n - 1] and len(rec) == len(self.names):
                data[:, n] = [t] + [rec[k][0] for k in self.names[1:]]
                self.n = n + 1
                return
        st = {k: v for k, v in rec.items() if k != 't_ns'}
        st['t'] = [int(t) / 1e9 for t in ts]
        self.append(st)

    def _merge_unordered(self, block: np.ndarray) -> None:
        cat = np.concatenate((self.data[:, : self.n], block), axis=1)
        order = np.argsort(cat[0], kind='stable')
        ts = cat[0][order]
        keep = np.ones(len(ts), bool)
        keep[1:] = ts[1:] != ts[:-1]
        idx = order[keep][-2 * self.cap :]
        self.data = np.concatenate((cat[:, idx], np.empty((len(cat), self.cap))), axis=1)
        self.n = len(idx)

    def window(self, lo_t: float, hi_t: float, lists: bool = False) -> dict:
        """The samples from the last one at or before ``lo_t`` to the first one at or after
        ``hi_t`` (s): all that linear interpolation on [lo_t, hi_t] can use (``lists``: as
        Python lists, for the one-scan alignment on floats)."""
        n = self.n
        ts = self.data[0, :n]
        lo = max(0, int(ts.searchsorted(lo_t, 'right')) - 1)
        hi = min(n, int(ts.searchsorted(hi_t, 'left')) + 1)
        if lists:
            return dict(zip(self.names, self.data[:, lo:hi].tolist()))
        return dict(zip(self.names, self.data[:, lo:hi]))


class Scheduler:
    """Pairing, readiness, max-wait, stream timeouts, clock jumps, input counts and the stream
    histories of the wind node (module docstring). ``delay_ns``: the probe's pressure delay (a
    scan stamped t is computed at t - delay); ``jump_ns``: the clock-jump threshold; ``max_wait_s``,
    ``stream_timeout_s``: wall-time rules (s); ``history_samples``: samples kept per stream;
    ``decode``: CDR payloads -> message columns (``Decoder``). Not thread-safe: the caller
    serialises (the node's lock)."""

    def __init__(
        self,
        delay_ns: int,
        jump_ns: int,
        max_wait_s: float,
        stream_timeout_s: float,
        history_samples: int,
        decode: Decoder,
    ) -> None:
        self.delay_ns = int(delay_ns)
        self.jump_ns = int(jump_ns)
        self.max_wait = float(max_wait_s)
        self.stream_timeout = float(stream_timeout_s)
        self.history_samples = int(history_samples)
        self._decode = decode
        self.inputs = {t: StreamInput(t) for t in STREAM_OF}
        self.fifos: dict[str, deque] = {t: deque() for t in PROBE_LIST}  # (stamp, value, arrival)
        self._fifo_list = [self.fifos[t] for t in PROBE_LIST]
        self.scans: list[Scan] = []  # paired (or whole) scans in arrival order
        self.hist: dict[str, History] = {}
        self.last_stamp: int | None = None  # stamp of the latest computed scan
        self.first_probe_arrival: float | None = None
        self.probe_count = 0  # probe port samples taken (a whole scan: four)
        self.probe_bad = 0  # probe port samples without a time or a plausible payload
        self.counts = {'computed_waiting': 0, 'incomplete_scans': 0}
        self.wait_missing = {s: 0 for s in WAITED}  # scans computed without that stream
        self._fifo_dirty = False

    # ------------------------------------------------------------------ the input protocol
    def offer(
        self, topic: str, payload: list | Mapping, now: float, stamps: Sequence[int | None] | None = None
    ) -> None:
        """Take one delivery of ``topic`` (module docstring): CDR payloads with their ``stamps``
        (ns, None: not a plausible message), or a mapping of columns (record, message columns,
        or a PROBE_SCAN read) whose own ``t_ns`` / ``stamp_ns`` column gives the stamps. A
        sample without a time (None or negative) is counted bad and dropped."""
        if topic == PROBE_SCAN:
            self._offer_scans(payload, now)
        elif topic in self.fifos:
            self._offer_probe(topic, payload, now, stamps)
        elif type(payload) is list:  # (not isinstance(Mapping): an ABC check costs ~1 us)
            self._offer_raw(self.inputs[topic], payload, now, stamps)
        else:
            self._offer_columns(self.inputs[topic], payload, now)

    def _offer_probe(self, topic: str, payload, now: float, stamps) -> None:
        if self.first_probe_arrival is None:
            self.first_probe_arrival = now
        if type(payload) is list:
            values = payload  # CDR payloads
        else:  # FluidPressure columns: the values themselves
            stamps, values = payload['stamp_ns'], [float(v) for v in payload['fluid_pressure']]
        fifo = self.fifos[topic]
        for t, v in zip(stamps, values):
            if t is None or t < 0:
                self.probe_bad += 1
                continue
            fifo.append((int(t), v, now))
            self.probe_count += 1
        self._fifo_dirty = True

    def _offer_scans(self, rec: Mapping, now: float) -> None:
        for key, topic in SCAN_PARTS:
            sub = rec.get(key)
            if sub is not None:
                self._offer_columns(self.inputs[topic], sub, now)
        if self.first_probe_arrival is None:
            self.first_probe_arrival = now
        cols = [rec[k] for k in PROBE_NAMES]
        for i, t in enumerate(rec['t_ns']):
            t = int(t)
            if t < 0:
                self.probe_bad += 4
                continue
            self.scans.append(Scan(t, tuple(float(c[i]) for c in cols), now, True))
            self.probe_count += 4

    def _offer_raw(self, inp: StreamInput, payloads: list, now: float, stamps) -> None:
        for t, m in zip(stamps, payloads):
            if t is None or t < 0:
                inp.bad += 1
                continue
            self._note_stamp(inp, t)
            inp.raw.append(m)
        if payloads:  # (a garbage payload still shows the stream alive)
            inp.last_arrival = now

    def _offer_columns(self, inp: StreamInput, cols: Mapping, now: float) -> None:
        key = 't_ns' if 't_ns' in cols else 'stamp_ns'
        stamps = [int(t) for t in cols[key]]
        bad = [t < 0 for t in stamps]
        if any(bad):
            keep = np.flatnonzero(~np.array(bad))
            inp.bad += len(stamps) - len(keep)
            cols = {k: np.asarray(v)[keep] for k, v in cols.items()}
            stamps = [stamps[i] for i in keep]
        if not stamps:
            return
        for t in stamps:
            self._note_stamp(inp, t)
        inp.last_arrival = now
        if inp.stream not in USED:
            return  # counted and checked, but no output depends on it
        if key == 't_ns':
            self.history(inp.stream).append_record(cols)
        else:
            inp.cols.append(cols)

    def _note_stamp(self, inp: StreamInput, t: int) -> None:
        """Stamp bookkeeping of one input sample: duplicates, backward steps, clock jumps,
        gaps, late samples, and the stamp that counts for readiness."""
        jump = self.jump_ns
        prev = inp.last_stamp
        if prev is None:
            inp.ready_stamp = t
        else:
            dt = t - prev
            if dt == 0:
                inp.dups += 1
            elif dt < 0:
                inp.backwards += 1
                if dt < -jump:
                    inp.jumps += 1
            elif dt > inp.max_gap:
                inp.max_gap = dt
            if dt > jump:
                # a stamp far ahead: a glitch, or a clock that jumped; it counts for
                # readiness once the next sample confirms the new time line
                inp.jumps += 1
                inp.jump_stamp = t
            elif inp.jump_stamp is not None and 0 < t - inp.jump_stamp <= jump:
                inp.ready_stamp = t
                inp.jump_stamp = None
            else:
                inp.ready_stamp = t
                if dt < 0:
                    inp.jump_stamp = None
        if self.last_stamp is not None and t < self.last_stamp - self.delay_ns:
            inp.late += 1  # a sample for a time already computed
        inp.last_stamp = t
        inp.count += 1

    # ------------------------------------------------------------------ pairing + readiness
    def under_way(self) -> bool:
        """A scan is partly here (some ports) or complete but waiting (for a stream whose next
        sample is due within milliseconds)."""
        if any(self.fifos.values()):
            return True
        return bool(self.scans)

    def _pair(self, now: float, stale_ok: bool) -> None:
        # only when a probe sample came since the last pass (or for the max_wait rule)
        self._fifo_dirty = False
        fifos = self._fifo_list
        while True:
            heads = [f[0] if f else None for f in fifos]
            present = [h for h in heads if h is not None]
            if not present:
                return
            s = min(h[0] for h in present)
            if len(present) == 4 and all(h[0] == s for h in heads):
                values = [f.popleft()[1] for f in fifos]
                self.scans.append(Scan(s, values, max(h[2] for h in heads)))
                continue
            if len(present) < 4:
                arrival = min(h[2] for h in present if h[0] == s)
                if not (stale_ok and now - arrival > self.max_wait):
                    return  # the other ports of this scan may still come
            values = [f.popleft()[1] if (f and f[0][0] == s) else None for f in fifos]
            self.counts['incomplete_scans'] += 1
            self.scans.append(Scan(s, values, min(h[2] for h in present if h[0] == s)))

    def waiting_for(self, t_ns: int, now: float) -> list[str]:
        """The waited streams a scan computed at ``t_ns`` (ns) still waits for at ``now``."""
        out = []
        for inp in self.inputs.values():
            if inp.stream not in WAITED:
                continue
            if inp.ready_stamp is not None and inp.ready_stamp >= t_ns:
                continue
            seen = (
                inp.last_arrival
                if inp.last_arrival is not None
                else (self.first_probe_arrival if self.first_probe_arrival is not None else now)
            )
            if now - seen > self.stream_timeout:
                continue  # silent stream: not waited for (the estimator flags it)
            out.append(inp.stream)
        return out

    def ready(self, now: float, stale_ok: bool) -> list[Scan]:
        """Pair what came, then take the scans ready at ``now`` (arrival order; [] if none).
        ``stale_ok``: apply the max_wait rule (the housekeeping pass), else only scans whose
        streams are all there leave."""
        if self._fifo_dirty or stale_ok:  # (else nothing new to pair: no call)
            self._pair(now, stale_ok)
        scans = self.scans
        if not scans:
            return []
        delay = self.delay_ns
        ready = 0
        waited = 0
        for scan in scans:
            missing = self.waiting_for(scan.stamp_ns - delay, now)
            if missing:
                if stale_ok and now - scan.arrival > self.max_wait:
                    waited += 1
                    for s in missing:
                        self.wait_missing[s] += 1
                else:
                    break
            ready += 1
        if not ready:
            return []
        batch = scans[:ready]
        del scans[:ready]
        self.counts['computed_waiting'] += waited
        return batch

    def computed(self, first_ns: int, last_ns: int) -> int:
        """Note a batch computed (its first and last scan stamps, ns); returns the estimator
        flag of its first scan against the previous batch (DUPLICATE_STAMP, OUT_OF_ORDER, 0)."""
        prev = self.last_stamp
        flag = 0
        if prev is not None:
            if first_ns == prev:
                flag = estimator.DUPLICATE_STAMP
            elif first_ns < prev:
                flag = estimator.OUT_OF_ORDER
        self.last_stamp = int(last_ns)
        return flag

    # ------------------------------------------------------------------ histories
    def history(self, name: str) -> History:
        """The history of stream ``name`` (made when first needed)."""
        h = self.hist.get(name)
        if h is None:
            h = self.hist[name] = History(self.history_samples, SCAN_LEAD.get(name, ()))
        return h

    def decode_pending(self) -> None:
        """Decode every queued input delivery into the stream histories (once per batch)."""
        for inp in self.inputs.values():
            if inp.cols:  # message columns (records went to the history at once)
                pending, inp.cols = inp.cols, []
                for cols in pending:
                    st = columns_to_streams({inp.topic: cols}).get(inp.stream)
                    if st:
                        self.history(inp.stream).append(st)
            if not inp.raw:
                continue
            if inp.stream not in USED:
                inp.raw.clear()  # counted and checked, but no output depends on it
                continue
            raws, inp.raw = inp.raw, []
            cols, bad = self._decode(inp.topic, raws)
            inp.bad += bad
            if cols is None:
                continue
            st = columns_to_streams({inp.topic: cols}).get(inp.stream)
            if st:
                self.history(inp.stream).append(st)

    # ------------------------------------------------------------------ diagnostics
    def input_counts(self, now: float) -> list[dict]:
        """Per input topic, for /diagnostics: ``topic``, ``stream``, ``new`` (messages since the
        last call), ``messages``, ``duplicate_stamps``, ``backward_stamps``, ``clock_jumps``,
        ``max_gap_s`` (since the last call), ``bad_payloads``, ``late_samples``, ``silent_s``
        (None before the first message). Starts the next interval."""
        out = []
        for inp in self.inputs.values():
            out.append(
                {
                    'topic': inp.topic,
                    'stream': inp.stream,
                    'new': inp.count - inp.count_prev,
                    'messages': inp.count,
                    'duplicate_stamps': inp.dups,
                    'backward_stamps': inp.backwards,
                    'clock_jumps': inp.jumps,
                    'max_gap_s': inp.max_gap / NS,
                    'bad_payloads': inp.bad,
                    'late_samples': inp.late,
                    'silent_s': None if inp.last_arrival is None else now - inp.last_arrival,
                }
            )
            inp.count_prev = inp.count
            inp.max_gap = 0
        return out
