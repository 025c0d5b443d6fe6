"""The wind node's /diagnostics statuses, without ROS: levels, messages and values from the
``Scheduler``'s and the ``Computation``'s counts, one call per diagnostics period.

Outputs: ``warn`` when no scan was computed in the period, or when NaN outputs were added (the
estimator's flags named); ``ok`` otherwise. Each input topic: ``error`` (a waited stream) or
``warn`` (the others) before its first message or once silent for ``stream_timeout_s``. The
node adds what needs the graph (publishers outside the process that are not heard).
"""

from __future__ import annotations

from collections.abc import Collection
from typing import TYPE_CHECKING

import numpy as np

from wind_node.live.scheduler import WAITED
from wind_node.physics import kernel_cache

if TYPE_CHECKING:
    from wind_node.live.computation import Computation
    from wind_node.live.scheduler import Scheduler

# one status while it is built: [name, level, message, hardware id, values]
StatusRow = list


class WindStatus:
    """The statuses of one wind node ``name`` (its outputs, then each input topic) from ``sched``
    and ``comp``; ``now``: the start (monotonic s). Not thread-safe: the caller serialises."""

    def __init__(self, name: str, sched: Scheduler, comp: Computation, now: float) -> None:
        self.name = name
        self.sched = sched
        self.comp = comp
        self._prev = now
        self._computed_prev = 0
        self._nan_seen = 0

    def statuses(
        self, now: float, dds_probe: bool, local_topics: Collection[str]
    ) -> tuple[list[StatusRow], np.ndarray, set[str]]:
        """(the statuses of the outputs and of each input, the latencies (ms) since the last
        call, the in-process input topics among them); starts the next interval. ``dds_probe``:
        the probe ports come over DDS; ``local_topics``: the inputs taken in-process."""
        dt = max(1e-6, now - self._prev)
        self._prev = now
        sched, comp = self.sched, self.comp
        st = comp.stats(sched.counts)
        rate = (st['computed'] - self._computed_prev) / dt
        self._computed_prev = st['computed']
        lat = np.array(comp.latency_ns, dtype=float) / 1e6
        comp.latency_ns.clear()
        values = dict(st)
        values['rate_hz'] = rate
        values['pending_scans'] = len(sched.scans)
        values['probe_messages'] = sched.probe_count
        values['probe_bad_payloads'] = sched.probe_bad
        values['probe_delivery'] = 'DDS' if dds_probe else 'in-process'
        values['estimator_path'] = kernel_cache.serving()  # numpy while the kernel compiles or loads
        values.update(comp.times.per_scan())  # CPU of this node's computing, per (timed) scan
        for name, c in comp.flag_counts.items():
            values[f'flag {name}'] = c
        for s, c in sched.wait_missing.items():
            values[f'computed without {s}'] = c
        if rate <= 0:
            level, msg = 'warn', 'no probe scans computed'
        elif st['nan'] and self._nan_seen < st['nan']:
            level, msg = 'warn', f'{rate:.1f} Hz, some outputs NaN ({self.flag_text()})'
        else:
            level, msg = 'ok', f'{rate:.1f} Hz'
        self._nan_seen = st['nan']
        statuses = [[f'{self.name}: outputs', level, msg, 'wind_node', values]]
        local = set()
        for c in sched.input_counts(now):
            topic, n, silent_s = c.pop('topic'), c.pop('new'), c.pop('silent_s')
            waited = c.pop('stream') in WAITED
            lvl = 'ok'
            text = f'{n / dt:.1f} Hz'
            if silent_s is None:
                lvl, text = ('error' if waited else 'warn'), 'no message yet'
            elif silent_s > sched.stream_timeout:
                lvl, text = 'error' if waited else 'warn', f'silent for {silent_s:.1f} s'
            is_local = topic in local_topics
            if is_local:
                local.add(topic)
            statuses.append(
                [
                    f'{self.name}: input {topic}',
                    lvl,
                    text,
                    topic,
                    {
                        'rate_hz': n / dt,
                        **c,
                        'delivery': 'in-process' if is_local else 'DDS',
                        'unheard_publishers': 0,
                    },
                ]
            )
        return statuses, lat, local

    def flag_text(self) -> str:
        """The estimator's flags counted so far, ``name count`` by name ('none' before any)."""
        return ', '.join(f'{k} {v}' for k, v in sorted(self.comp.flag_counts.items())) or 'none'


def add_latency(values: dict, lat: np.ndarray) -> None:
    """``latency_median_ms`` and ``latency_p99_ms`` of the period's latencies (ms) into the
    outputs' ``values`` (none without a scan)."""
    if lat.size:
        values['latency_median_ms'] = float(np.median(lat))
        values['latency_p99_ms'] = float(np.percentile(lat, 99))
