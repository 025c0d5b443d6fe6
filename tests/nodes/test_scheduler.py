"""The wind node's scheduler without ROS: pairing, max-wait, stream timeouts, clock jumps,
duplicates, late samples and gaps, each on times chosen here and worked out by hand from the
rules in ``wind_node.live.scheduler``'s docstring (no earlier output of the code).

Set-up of every case unless it says otherwise: pressure delay 10 ms (a scan stamped t is computed
at t - 10 ms), max_wait 0.5 s, stream timeout 1 s, clock-jump threshold 2 s."""

from __future__ import annotations

import subprocess
import sys

import pytest

from wind_node.live.local_bus import PROBE_SCAN
from wind_node.live.scheduler import PROBE_LIST, Decoder, Scheduler
from wind_node.physics import estimator

NS = 1_000_000_000
MS = NS // 1000
STATIC, DYNAMIC, ALPHA, BETA = PROBE_LIST


def no_decode(topic: str, raws: list) -> tuple[dict | None, int]:
    raise AssertionError(f'nothing here should need decoding ({topic})')


def make(max_wait_s: float = 0.5, stream_timeout_s: float = 1.0, decode: Decoder = no_decode) -> Scheduler:
    return Scheduler(10 * MS, 2 * NS, max_wait_s, stream_timeout_s, 100, decode)


def ins(s: Scheduler, t_ns: int, now: float, topics: tuple[str, ...] = ('/ins/imu', '/ins/velocity')) -> None:
    """One INS sample (physics records) stamped t_ns."""
    if '/ins/imu' in topics:
        s.offer(
            '/ins/imu',
            {
                't_ns': [t_ns],
                'roll': [0.0],
                'pitch': [0.0],
                'heading': [0.0],
                'p': [0.0],
                'q': [0.0],
                'r': [0.0],
            },
            now,
        )
    if '/ins/velocity' in topics:
        s.offer('/ins/velocity', {'t_ns': [t_ns], 'v_n': [60.0], 'v_e': [0.0], 'v_d': [0.0]}, now)


def slow(
    s: Scheduler,
    t_ns: int,
    now: float,
    temperature: float = 288.0,
    topics: tuple[str, ...] = ('temperature', 'humidity'),
) -> None:
    """One temperature (K) and humidity sample (physics records) stamped t_ns."""
    if 'temperature' in topics:
        s.offer('/air/total_temperature', {'t_ns': [t_ns], 'T_total': [temperature]}, now)
    if 'humidity' in topics:
        s.offer('/air/relative_humidity', {'t_ns': [t_ns], 'rh': [0.5]}, now)


def streams(s: Scheduler, t_ns: int, now: float) -> None:
    ins(s, t_ns, now)
    slow(s, t_ns, now)


def port(s: Scheduler, topic: str, t_ns: int, value: float, now: float) -> None:
    """One probe port's sample as in-process FluidPressure columns."""
    s.offer(topic, {'stamp_ns': [t_ns], 'fluid_pressure': [value]}, now)


def whole_scan(s: Scheduler, t_ns: int, now: float, p_si: float = 80000.0) -> None:
    """An in-process probe driver's scan (PROBE_SCAN record; Pa)."""
    s.offer(
        PROBE_SCAN,
        {'t_ns': [t_ns], 'p_si': [p_si], 'q_ci': [2000.0], 'dp_alpha': [10.0], 'dp_beta': [-5.0]},
        now,
    )


def test_the_scheduler_runs_without_ros() -> None:
    """Imported alone (a fresh interpreter), it loads nothing of rclpy nor msgs_adapters.ros."""
    code = (
        'import sys, wind_node.live.scheduler; '
        'sys.exit(any(m.split(".")[0] == "rclpy" or m == "msgs_adapters.ros" '
        'for m in sys.modules))'
    )
    assert subprocess.run([sys.executable, '-c', code], timeout=60).returncode == 0


def test_the_four_ports_of_a_scan_pair_by_stamp() -> None:
    s = make()
    streams(s, 995 * MS, now=0.0)  # every stream past 0.990 s, the target of the scan at 1.000
    t_a, t_b = 1000 * MS, 1010 * MS
    # two scans' ports interleaved
    port(s, STATIC, t_a, 80000.0, 0.001)
    port(s, DYNAMIC, t_a, 2000.0, 0.002)
    port(s, STATIC, t_b, 80001.0, 0.003)
    port(s, ALPHA, t_a, 10.0, 0.004)
    port(s, DYNAMIC, t_b, 2001.0, 0.005)
    assert s.ready(0.005, stale_ok=False) == []  # scan A lacks its beta port
    assert s.under_way() and s.scans == []
    port(s, BETA, t_a, -5.0, 0.006)
    out = s.ready(0.006, stale_ok=False)
    # A is ready (target 0.990 s, streams at 0.995 s); B lacks two ports
    assert [b.stamp_ns for b in out] == [t_a]
    assert list(out[0].values) == [80000.0, 2000.0, 10.0, -5.0]  # static, dynamic, alpha, beta
    assert out[0].arrival == 0.006  # when its last port came
    assert not out[0].whole
    port(s, ALPHA, t_b, 11.0, 0.007)
    port(s, BETA, t_b, -4.0, 0.008)
    assert s.ready(0.008, stale_ok=False) == []  # B (target 1.000 s) waits for the streams
    assert len(s.scans) == 1
    streams(s, 1000 * MS, now=0.009)  # exactly at B's target: interpolation needs no more
    out = s.ready(0.009, stale_ok=False)
    assert [b.stamp_ns for b in out] == [t_b]
    assert list(out[0].values) == [80001.0, 2001.0, 11.0, -4.0]
    assert out[0].arrival == 0.008
    assert s.counts['incomplete_scans'] == 0 and s.probe_count == 8 and not s.under_way()


def test_a_port_that_skipped_a_scan_makes_it_incomplete_at_once() -> None:
    """Each port delivers in stamp order: once every port has a sample and the beta port's is
    the next scan's, this scan's beta will not come (no need to wait max_wait)."""
    s = make()
    streams(s, 2000 * MS, now=0.0)
    t_c, t_d = 1000 * MS, 1010 * MS
    for topic, v in ((STATIC, 1.0), (DYNAMIC, 2.0), (ALPHA, 3.0)):
        port(s, topic, t_c, v, 0.001)
    port(s, BETA, t_d, 4.0, 0.002)
    out = s.ready(0.002, stale_ok=False)
    assert [b.stamp_ns for b in out] == [t_c] and list(out[0].values) == [1.0, 2.0, 3.0, None]
    assert out[0].arrival == 0.001 and s.counts['incomplete_scans'] == 1
    assert len(s.fifos[BETA]) == 1  # scan D's beta, waiting for D's other ports


def test_an_incomplete_scan_leaves_after_max_wait() -> None:
    s = make()
    streams(s, 2000 * MS, now=10.0)
    t = 1000 * MS
    for topic, v in ((STATIC, 80000.0), (ALPHA, 10.0), (BETA, -5.0)):  # no dynamic pressure
        port(s, topic, t, v, 10.0)
    streams(s, 2010 * MS, now=10.3)
    assert s.ready(10.3, stale_ok=True) == []  # waited 0.3 s of 0.5
    streams(s, 2020 * MS, now=10.5)
    assert s.ready(10.5, stale_ok=True) == []  # 0.5 s: not yet more than max_wait
    streams(s, 2030 * MS, now=10.6)
    assert s.ready(10.6, stale_ok=False) == []  # the max_wait rule is the housekeeping's
    out = s.ready(10.6, stale_ok=True)
    assert len(out) == 1 and out[0].stamp_ns == t
    assert list(out[0].values) == [80000.0, None, 10.0, -5.0]
    assert out[0].arrival == 10.0
    assert s.counts == {'incomplete_scans': 1, 'computed_waiting': 0}


def test_a_silent_ins_is_waited_for_until_its_stream_timeout() -> None:
    s = make(max_wait_s=5.0)  # long: only the stream timeout can release the scan
    ins(s, 500 * MS, now=100.0)  # the INS's last sample, for 0.5 s
    slow(s, 1500 * MS, now=100.0)
    whole_scan(s, 1000 * MS, now=100.2)  # target 0.990 s: after the INS's last sample
    assert s.ready(100.2, stale_ok=True) == []
    assert s.waiting_for(990 * MS, 100.2) == ['attitude', 'velocity']
    slow(s, 1600 * MS, now=100.9)
    assert s.ready(100.9, stale_ok=True) == []  # INS silent 0.9 s: still waited for
    slow(s, 1700 * MS, now=101.0)
    out = s.ready(101.05, stale_ok=False)  # silent 1.05 s > 1 s: not waited for
    assert [b.stamp_ns for b in out] == [1000 * MS] and out[0].whole
    assert tuple(out[0].values) == (80000.0, 2000.0, 10.0, -5.0)
    # released by the timeout, not by max_wait: nothing counted as computed waiting
    assert s.counts['computed_waiting'] == 0 and s.wait_missing['attitude'] == 0


def test_a_scan_waiting_max_wait_leaves_and_counts_what_it_lacked() -> None:
    s = make(max_wait_s=0.5, stream_timeout_s=10.0)
    ins(s, 500 * MS, now=20.0)
    slow(s, 1500 * MS, now=20.0)
    whole_scan(s, 1000 * MS, now=20.0)
    ins(s, 600 * MS, now=20.4)  # the INS is alive but behind
    assert s.ready(20.4, stale_ok=True) == []
    out = s.ready(20.51, stale_ok=True)
    assert len(out) == 1
    assert s.counts['computed_waiting'] == 1
    assert s.wait_missing == {'attitude': 1, 'velocity': 1, 'temperature': 0, 'humidity': 0}


def test_a_stream_that_never_sent_times_out_from_the_first_probe_sample() -> None:
    s = make(max_wait_s=5.0)
    ins(s, 2000 * MS, now=50.0)
    slow(s, 2000 * MS, now=50.0, topics=('temperature',))  # no humidity, ever
    whole_scan(s, 1000 * MS, now=50.0)
    ins(s, 2010 * MS, now=50.9)
    slow(s, 2010 * MS, now=50.9, topics=('temperature',))
    assert s.ready(50.9, stale_ok=False) == []  # humidity waited for (0.9 s)
    assert s.waiting_for(990 * MS, 50.9) == ['humidity']
    assert len(s.ready(51.01, stale_ok=False)) == 1  # 1.01 s since the first probe sample


def test_a_clock_glitch_is_not_believed_but_a_confirmed_jump_is() -> None:
    s = make(stream_timeout_s=1000.0)
    slow(s, 9000 * NS, now=0.0)
    ins(s, 980 * MS, now=0.0)
    ins(s, 990 * MS, now=0.01)
    ins(s, 3601 * NS, now=0.02)  # one hour ahead: a glitch (or a jump, unconfirmed)
    whole_scan(s, 1010 * MS, now=0.02)  # target 1.000 s
    assert s.ready(0.02, stale_ok=False) == []  # the glitched stamp does not make it ready
    imu = s.inputs['/ins/imu']
    assert imu.jumps == 1 and imu.ready_stamp == 990 * MS
    ins(s, 1000 * MS, now=0.03)  # back on the old time line: 3600 s backwards
    assert imu.jumps == 2 and imu.backwards == 1 and imu.ready_stamp == 1000 * MS
    assert [b.stamp_ns for b in s.ready(0.03, stale_ok=False)] == [1010 * MS]
    # a real jump: the next sample confirms the new time line (10 ms after it)
    ins(s, 7200 * NS, now=0.04)
    assert imu.ready_stamp == 1000 * MS and imu.jumps == 3 and imu.jump_stamp == 7200 * NS
    ins(s, 7200 * NS + 10 * MS, now=0.05)
    assert imu.ready_stamp == 7200 * NS + 10 * MS and imu.jumps == 3 and imu.backwards == 1
    assert imu.jump_stamp is None  # confirmed: no jump pending any more
    whole_scan(s, 7200 * NS + 20 * MS, now=0.05)  # target 7200.010 s
    assert len(s.ready(0.05, stale_ok=False)) == 1


def test_a_duplicate_sample_and_a_duplicate_scan() -> None:
    s = make()
    slow(s, 1000 * MS, now=0.0, temperature=280.0)
    slow(s, 1000 * MS, now=0.001, temperature=999.0)  # the same stamp again
    temp = s.inputs['/air/total_temperature']
    assert temp.dups == 1 and temp.count == 2
    h = s.hist['temperature']
    assert h.n == 1 and h.data[1, 0] == 280.0  # kept once: the first received wins
    ins(s, 1000 * MS, now=0.002)
    whole_scan(s, 1000 * MS, now=0.003)
    whole_scan(s, 1000 * MS, now=0.004)  # the same scan again
    out = s.ready(0.004, stale_ok=False)
    assert [b.stamp_ns for b in out] == [1000 * MS, 1000 * MS]  # both computed
    # the node computes them in batches; the first scan of a batch is flagged against the last
    assert s.computed(1000 * MS, 1000 * MS) == 0
    assert s.computed(1000 * MS, 1000 * MS) == estimator.DUPLICATE_STAMP
    assert s.computed(990 * MS, 990 * MS) == estimator.OUT_OF_ORDER
    assert s.computed(1020 * MS, 1030 * MS) == 0 and s.last_stamp == 1030 * MS


def test_a_late_sample_is_counted() -> None:
    s = make()
    slow(s, 990 * MS, now=0.0)
    slow(s, 1000 * MS, now=0.01)
    s.computed(1000 * MS, 1000 * MS)  # the scan at 1.000 s (computed at 0.990 s) is out
    slow(s, 980 * MS, now=0.02)  # for 0.980 s < 0.990 s: a time already computed
    slow(s, 995 * MS, now=0.03)  # 0.995 s: not before 0.990 s
    temp = s.inputs['/air/total_temperature']
    assert temp.late == 1 and temp.backwards == 1
    assert s.inputs['/ins/imu'].late == 0


def test_a_gap_is_measured_and_a_scan_in_it_waits_for_the_far_side() -> None:
    s = make(stream_timeout_s=1000.0)
    slow(s, 2000 * MS, now=0.0)
    for k, (t_ms, now) in enumerate(((1000, 0.0), (1010, 0.01), (1310, 0.31), (1320, 0.32))):
        ins(s, t_ms * MS, now)
        if k == 1:
            whole_scan(s, 1110 * MS, now=0.02)  # target 1.100 s: inside the gap
            assert s.ready(0.02, stale_ok=False) == []
    assert len(s.ready(0.32, stale_ok=False)) == 1  # bracketed once 1.310 s came
    c = {d['topic']: d for d in s.input_counts(0.32)}
    assert c['/ins/imu']['max_gap_s'] == pytest.approx(0.300, abs=1e-12)
    assert c['/ins/imu']['new'] == 4 and c['/ins/imu']['messages'] == 4
    assert c['/ins/fix']['silent_s'] is None and c['/ins/imu']['silent_s'] == 0.0
    c = {d['topic']: d for d in s.input_counts(0.5)}  # the next interval starts afresh
    assert c['/ins/imu']['max_gap_s'] == 0 and c['/ins/imu']['new'] == 0
    assert c['/ins/imu']['silent_s'] == pytest.approx(0.18)


def test_bad_stamps_and_payloads_are_counted_and_dropped() -> None:
    decoded = []

    def decode(topic: str, raws: list) -> tuple[dict | None, int]:  # stands in for the node's CDR decoder
        decoded.append((topic, list(raws)))
        return {'stamp_ns': [1000 * MS], 'temperature': [15.0]}, 0

    s = make(decode=decode)
    # raw payloads: the node gives None for one that is not a plausible message
    s.offer('/air/total_temperature', [b'good', b'junk'], 0.0, [1000 * MS, None])
    s.offer(
        '/ins/velocity',
        {'t_ns': [-1, 1000 * MS], 'v_n': [1.0, 2.0], 'v_e': [0.0, 0.0], 'v_d': [0.0, 0.0]},
        0.0,
    )
    s.offer(
        PROBE_SCAN, {'t_ns': [-1], 'p_si': [8e4], 'q_ci': [2e3], 'dp_alpha': [0.0], 'dp_beta': [0.0]}, 0.0
    )
    port(s, STATIC, -5, 8e4, 0.0)
    s.offer(DYNAMIC, [b'x'], 0.0, [None])
    assert s.inputs['/air/total_temperature'].bad == 1
    assert s.inputs['/ins/velocity'].bad == 1 and s.hist['velocity'].n == 1
    assert s.hist['velocity'].data[1, 0] == 2.0  # the sample with a time kept
    assert s.probe_bad == 4 + 1 + 1 and s.probe_count == 0 and s.scans == []
    s.decode_pending()
    assert decoded == [('/air/total_temperature', [b'good'])]
    h = s.hist['temperature']
    assert h.n == 1 and h.data[0, 0] == 1.0 and h.data[1, 0] == pytest.approx(288.15)  # 15 °C
