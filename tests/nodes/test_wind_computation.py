"""The wind node's computation without ROS (``wind_node.live.computation``, ``wind_status``).

A simulated flight's messages go through the ``Scheduler`` and the ``Computation`` as the node
hands them over (an in-process driver's records, one scan a batch; CDR payloads in batches), and
come out as what ``windcomp process`` computes on the same messages (``columns_to_streams`` +
``pipeline.estimate_streams``, numpy backend, the whole flight in one call) and as the
simulator's true wind. "The same" is to 1e-9 (relative), for the reason
tests/nodes/test_wind_replay.py gives. The covariance refresh rule, the timing rule and the
diagnostics' levels are checked on clocks and counts worked out by hand from the rules in the
modules' docstrings."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from msgs_adapters import cdr
from msgs_adapters.convert import columns_to_streams, streams_to_columns
from msgs_adapters.topics import topic_spec
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.live.computation import TIMING_EVERY, Computation, PhaseTimes
from wind_node.live.local_bus import PROBE_SCAN
from wind_node.live.scheduler import PROBE_NAMES, STREAM_OF, Scheduler
from wind_node.live.wind_status import WindStatus
from wind_node.physics import estimator, kernel
from wind_node.physics.covariance import InputSigmas
from wind_node.physics.pipeline import COVARIANCE_KEYS, estimate_streams

NS = 1_000_000_000
OUTPUTS = ('u', 'v', 'w', 'tas', 'alpha', 'beta', 'p_s', 'T_s', 'ua_x', 'ua_y', 'ua_z')
TOPIC_OF = {s: t for t, s in STREAM_OF.items()}


@pytest.fixture(scope='module')
def flight():
    """(simulation, message columns, `windcomp process`'s outputs of them with covariance)."""
    res = simulate(get_scenario('level', seed=3, duration_scale=0.02))  # 10 s, 100 Hz probe
    cols = streams_to_columns(res.streams)
    ref = estimate_streams(columns_to_streams(cols), res.installation, InputSigmas(), backend='numpy')
    return res, cols, ref


class Clock:
    """A monotonic clock set by hand (s)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def make(res, period_s: float = 0.0, clock: Clock | None = None) -> tuple[Scheduler, Computation]:
    inst = res.installation
    comp = Computation(inst, InputSigmas(), period_s, 0.0, clock or Clock())
    comp.warm_up()
    sched = Scheduler(int(round(inst.pressure_delay_s * NS)), 2 * NS, 0.5, 1.0, 2000, comp.codecs.decode)
    return sched, comp


def run(sched: Scheduler, comp: Computation, deliveries, clock: Clock | None = None) -> list:
    """Each delivery (now, [(topic, payload, stamps)]) offered, then what is ready computed and
    published; the rest flushed by the max_wait rule at the end. Returns [(air, stamps)]."""
    out = []

    def compute(batch):
        if clock is not None:
            clock.now = len(out) / 32.0  # one batch every 1/32 s of the covariance clock
        air, stamps = comp.compute(batch, sched, True)
        comp.published(air, stamps)
        out.append((air, stamps))

    now = 0.0
    for now, offers in deliveries:
        for topic, payload, stamps in offers:
            sched.offer(topic, payload, now, stamps)
        batch = sched.ready(now, False)
        if batch:
            compute(batch)
    batch = sched.ready(now + 10.0, True)
    if batch:
        compute(batch)
    return out


def record_deliveries(cols: dict, scans: slice = slice(None)) -> list:
    """An in-process graph's hand-overs in stamp order: the INS's and the slow sensors' physics
    records (the slow ones 60 ms ahead: every scan is ready on arrival, one a batch, the live
    case), each probe scan as a driver's PROBE_SCAN read (``scans``: which of them)."""
    streams = columns_to_streams(cols)
    events = []
    for name in ('attitude', 'velocity', 'temperature', 'humidity'):
        topic = TOPIC_OF[name]
        ns = cols[topic]['stamp_ns']
        ahead = 60_000_000 if name in ('temperature', 'humidity') else 0
        keys = [k for k in streams[name] if k != 't']
        for i, t in enumerate(ns.tolist()):
            rec = {'t_ns': [t], **{k: [float(streams[name][k][i])] for k in keys}}
            events.append((t - ahead, 0, topic, rec))
    probe = streams['probe']
    for i in range(len(probe['t_ns']))[scans]:
        t = int(probe['t_ns'][i])
        rec = {'t_ns': [t], **{k: [float(probe[k][i])] for k in PROBE_NAMES}}
        events.append((t, 1, PROBE_SCAN, rec))
    events.sort(key=lambda e: (e[0], e[1]))
    t0 = events[0][0]  # the wall clock (monotonic s) starts at the first hand-over
    return [((t - t0) / NS, [(topic, rec, None)]) for t, _, topic, rec in events]


def payload_deliveries(cols: dict, window_s: float = 0.25) -> list:
    """Every input topic's CDR payloads (the position too), a window's worth a delivery per
    topic, as a DDS subscription's queue hands them over."""
    payloads = {}
    for topic, c in cols.items():
        p = cdr.encode(topic_spec(topic).msgtype, c, frame_id='test')
        buf = bytes(p.buffer)
        payloads[topic] = (
            c['stamp_ns'],
            [buf[o : o + n] for o, n in zip(p.offsets.tolist(), p.lengths.tolist())],
        )
    t0 = min(int(s[0]) for s, _ in payloads.values())
    t1 = max(int(s[-1]) for s, _ in payloads.values())
    step = int(window_s * NS)
    out = []
    for w in range(t0, t1 + step, step):
        offers = []
        for topic, (stamps, raws) in payloads.items():
            sel = np.flatnonzero((stamps >= w) & (stamps < w + step)).tolist()
            if sel:
                offers.append((topic, [raws[i] for i in sel], [int(stamps[i]) for i in sel]))
        out.append(((w + step - t0) / NS, offers))  # monotonic s from the first stamp
    return out


def joined(out: list) -> dict:
    """The batches' outputs end to end, as arrays."""
    keys = (*OUTPUTS, *COVARIANCE_KEYS, 't_ns', 'flags')
    return {
        k: np.concatenate([np.asarray(air[k], dtype=float if k != 't_ns' else None) for air, _ in out])
        for k in keys
    }


def assert_outputs_are_process(got: dict, ref: dict, idx: np.ndarray) -> None:
    np.testing.assert_array_equal(got['t_ns'], ref['t_ns'][idx])
    np.testing.assert_array_equal(got['flags'], ref['flags'][idx])
    for k in OUTPUTS:
        np.testing.assert_allclose(got[k], ref[k][idx], rtol=1e-9, atol=1e-8, equal_nan=True, err_msg=k)


def test_the_computation_runs_without_ros() -> None:
    code = (
        'import sys, wind_node.live.computation, wind_node.live.wind_status; '
        'sys.exit(any(m.split(".")[0] == "rclpy" for m in sys.modules))'
    )
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0


def test_payload_batches_give_what_process_gives(flight) -> None:
    """CDR payloads in batches (the Python path: decoding, align + estimate_aligned) with the
    covariance refreshed on every batch (period 0; a batch of more than DEFER_COVARIANCE_MAX
    scans gets its own at once): outputs, flags and covariance are `windcomp process`'s."""
    res, cols, ref = flight
    sched, comp = make(res, period_s=0.0)
    out = run(sched, comp, payload_deliveries(cols))
    n = len(ref['t'])
    assert sum(len(s) for _, s in out) == n
    assert all(len(s) > 4 for _, s in out[:-1])  # every batch but the flush got its own covariance
    assert not any(type(air['u']) is list for air, _ in out)  # no compiled one-scan path here
    got = joined(out)
    assert_outputs_are_process(got, ref, np.arange(n))
    assert np.isfinite(got['u'][1:-5]).all()  # not NaN against NaN
    for k in COVARIANCE_KEYS:
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-9, atol=1e-12, equal_nan=True, err_msg=k)
    assert np.isfinite(got['var_u'][1:-5]).all()
    # and the true wind of the simulation (independent of both code paths)
    assert abs(np.nanmean(got['u']) - np.mean(res.truth['u'])) < 0.3
    assert abs(np.nanmean(got['v']) - np.mean(res.truth['v'])) < 0.3
    st = comp.stats(sched.counts)
    assert st['computed'] == n and st['batches'] == len(out)
    assert st['valid'] + st['nan'] == n
    assert st['nan'] == int(np.count_nonzero(ref['flags'] & estimator.NAN_BITS))
    assert comp.flag_counts == estimator.flag_counts(ref['flags'])
    assert st['bad_payloads'] == 0
    assert sched.inputs['/ins/fix'].count == len(cols['/ins/fix']['stamp_ns'])  # counted, not decoded


def test_driver_records_one_scan_a_batch_give_what_process_gives(flight) -> None:
    """An in-process driver's records, every scan ready on arrival (one a batch): the compiled
    one-scan path when the kernel is there, and `windcomp process`'s outputs."""
    res, cols, ref = flight
    compiled = kernel.warm_up() is not None
    sched, comp = make(res, period_s=0.0)
    out = run(sched, comp, record_deliveries(cols))
    n = len(ref['t'])
    # one a batch, but the scans after the last temperature sample: the max_wait flush's batch
    last_t = int(cols['/air/total_temperature']['stamp_ns'][-1])
    after = int(np.count_nonzero(ref['t_ns'] > last_t))
    assert after > 0 and [len(s) for _, s in out] == [1] * (n - after) + [after]
    if compiled:  # alignment and estimator in one compiled call, on every scan with history
        assert all(type(air['u']) is list for air, _ in out[1:-1])
    got = joined(out)
    assert_outputs_are_process(got, ref, np.arange(n))
    assert np.isfinite(got['u'][1:-5]).all()
    assert abs(np.nanmean(got['u']) - np.mean(res.truth['u'])) < 0.3


def test_the_covariance_is_refreshed_every_period_after_publishing(flight) -> None:
    """One scan a batch, a batch every 1/32 s of the covariance clock, period 1/8 s: the first
    batch computes its own covariance; a refresh falls due every fourth batch and, the batch
    being small, is computed after it is published, for the batches that follow. So batch k
    (k >= 1) carries the covariance of batch 4 * ((k - 1) // 4), as `windcomp process` computes
    it for that scan. (Only scans inside the streams' span: every one valid.)"""
    res, cols, ref = flight
    clock = Clock()
    sched, comp = make(res, period_s=0.125, clock=clock)
    first, last = 5, len(ref['t']) - 10
    out = run(sched, comp, record_deliveries(cols, slice(first, last)), clock)
    assert len(out) == last - first and all(len(s) == 1 for _, s in out)
    got = joined(out)
    assert not (got['flags'].astype(int) & estimator.NAN_BITS).any()
    k = np.arange(len(out))
    carrier = np.where(k == 0, 0, 4 * ((k - 1) // 4))
    for key in COVARIANCE_KEYS:
        want = ref[key][first + carrier]
        np.testing.assert_allclose(got[key], want, rtol=1e-9, atol=1e-12, err_msg=key)
    # the rule is seen: the held values are not each scan's own (turbulence moves them)
    own = ref['var_u'][first + k]
    assert np.mean(np.abs(got['var_u'] / own - 1) > 1e-6) > 0.5


def test_a_scan_whose_inputs_are_nan_carries_nan_covariance(flight) -> None:
    """Between refreshes a sample carries the latest covariance, but NaN where its outputs are
    NaN: the scans after the last temperature sample (NO_TEMPERATURE) are computed by the
    max_wait flush as one small batch, their covariance NaN, not the held value."""
    res, cols, ref = flight
    sched, comp = make(res, period_s=1e9)
    out = run(sched, comp, record_deliveries(cols))
    got = joined(out)
    nan = (got['flags'].astype(int) & estimator.NAN_BITS) != 0
    assert nan.any() and (~nan).sum() > 0.9 * len(nan)
    for key in COVARIANCE_KEYS:
        assert np.isnan(got[key][nan]).all() and np.isfinite(got[key][~nan]).all(), key


def test_one_live_scan_in_timing_every_is_timed_every_batch_of_several() -> None:
    times = PhaseTimes()
    clocks = [times.start(1) for _ in range(2 * TIMING_EVERY)]
    timed = [i for i, c in enumerate(clocks) if c() != 0.0]
    assert timed == [TIMING_EVERY - 1, 2 * TIMING_EVERY - 1] and times.scans == 2
    assert times.start(3)() > 0.0 and times.scans == 5  # a batch of several: always
    times.total['estimate'] += 5e-4  # 500 µs over the 5 timed scans
    per = times.per_scan()
    assert list(per) == [f'cpu_{p}_us_per_scan' for p in ('decode', 'estimate', 'covariance', 'publish')]
    assert per['cpu_estimate_us_per_scan'] == pytest.approx(100.0) and per['cpu_decode_us_per_scan'] == 0.0
    assert times.per_scan()['cpu_estimate_us_per_scan'] == 0.0  # the next interval starts empty


def test_diagnostic_levels_follow_the_rules(flight) -> None:
    """Before any input: outputs warn (nothing computed), each waited input error and the
    position warn ('no message yet'). After the flight (10 s of messages, delivered every 0.25 s:
    the last at 10.0 s): outputs warn with the flags named (NaN outputs at the ends), inputs ok at their
    message rate over the period; at 12 s without input: outputs warn (no scans), every input
    silent for 2 s, longer than the stream timeout (1 s)."""
    res, cols, ref = flight
    sched, comp = make(res)
    status = WindStatus('wind', sched, comp, -1.0)
    rows, lat, local = status.statuses(0.0, True, ())
    assert rows[0][:3] == ['wind: outputs', 'warn', 'no probe scans computed'] and lat.size == 0
    levels = {r[3]: (r[1], r[2]) for r in rows[1:]}
    assert levels == {t: ('warn' if t == '/ins/fix' else 'error', 'no message yet') for t in STREAM_OF}
    out = run(sched, comp, payload_deliveries(cols))
    n = len(ref['t'])
    rows, lat, local = status.statuses(10.5, False, {'/ins/imu'})  # a period of 10.5 s
    name, level, msg, hw, values = rows[0]
    assert level == 'warn' and msg.startswith(f'{n / 10.5:.1f} Hz, some outputs NaN (')
    assert values['rate_hz'] == n / 10.5 and values['computed'] == n and lat.size == n
    assert values['probe_delivery'] == 'in-process' and values['probe_messages'] == 4 * n
    for k, c in estimator.flag_counts(ref['flags']).items():
        assert values[f'flag {k}'] == c
    assert local == {'/ins/imu'}
    for r in rows[1:]:
        topic = r[3]
        m = len(cols[topic]['stamp_ns'])
        assert (r[1], r[2]) == ('ok', f'{m / 10.5:.1f} Hz')
        assert r[4]['messages'] == m and r[4]['rate_hz'] == m / 10.5
        assert r[4]['delivery'] == ('in-process' if topic == '/ins/imu' else 'DDS')
    assert len(out) > 1
    rows, _, _ = status.statuses(12.0, True, ())  # nothing new; every input 2 s silent
    assert rows[0][1:3] == ['warn', 'no probe scans computed']
    for r in rows[1:]:
        assert (r[1], r[2]) == ('warn' if r[3] == '/ins/fix' else 'error', 'silent for 2.0 s'), r
