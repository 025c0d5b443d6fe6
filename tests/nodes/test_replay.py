"""The one replay (wind_node.live.replay, its pacing rule wind_node.io.parsers.pacing) without ROS:
a hand-made recording with known stamps, a fake clock, and the order and wall-time schedule
worked out by hand."""

from __future__ import annotations

import pytest
from mcap.writer import Writer

from wind_node.io.parsers.capture import CaptureWriter
from wind_node.io.parsers.pacing import NS, Pacer
from wind_node.live.replay import Replay, bag_replay, capture_replay, is_capture


class FakeClock:
    """Monotonic seconds that move only when the replay sleeps (or the consumer works)."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> bool:
        self.sleeps.append(dt)
        self.t += dt
        return False


# stamps in ns: 0, 0.5 s, 0.5 s (a tie), 2 s (a 1.5-s gap), 2.25 s
REC = [('a', 0), ('b', NS // 2), ('c', NS // 2), ('d', 2 * NS), ('e', 2 * NS + NS // 4)]


def _play(rate: float, loop: bool = False, passes: int = 1, **kw):
    """(name, wall time released) of every item, the clock starting at 100 s; a loop is
    stopped once ``passes`` passes are taken."""
    clk = FakeClock()
    got: list[tuple[str, float]] = []
    rp = Replay(
        lambda: list(REC),
        lambda it: it[1],
        rate,
        loop=loop,
        clock=clk,
        sleep=clk.sleep,
        stopped=lambda: len(got) >= passes * len(REC),
        **kw,
    )
    for name, _t in rp:
        got.append((name, clk.t))
    return got, clk, rp


def test_rate_1_keeps_the_recorded_intervals_and_the_gap():
    got, clk, _ = _play(1.0)
    assert [g[0] for g in got] == ['a', 'b', 'c', 'd', 'e']  # stamp order, the tie as recorded
    assert [g[1] for g in got] == pytest.approx([100.0, 100.5, 100.5, 102.0, 102.25])
    assert clk.sleeps == pytest.approx([0.5, 1.5, 0.25])  # no sleep for the tie


def test_rate_2_halves_every_interval():
    got, clk, _ = _play(2.0)
    assert [g[1] for g in got] == pytest.approx([100.0, 100.25, 100.25, 101.0, 101.125])
    assert clk.sleeps == pytest.approx([0.25, 0.75, 0.125])


def test_rate_0_never_waits():
    got, clk, _ = _play(0.0)
    assert [g[0] for g in got] == ['a', 'b', 'c', 'd', 'e']
    assert clk.sleeps == [] and all(g[1] == 100.0 for g in got)


def test_loop_restarts_the_schedule_at_each_pass():
    got, clk, rp = _play(1.0, loop=True, passes=2)
    assert [g[0] for g in got] == ['a', 'b', 'c', 'd', 'e'] * 2
    # pass 2 starts where pass 1 ended (102.25 s), its first item at once
    assert [g[1] for g in got] == pytest.approx(
        [100.0, 100.5, 100.5, 102.0, 102.25, 102.25, 102.75, 102.75, 104.25, 104.5]
    )
    assert rp.passes_started == 2


def test_start_delay_then_the_schedule():
    got, clk, _ = _play(1.0, start_delay_s=3.0)
    assert clk.sleeps[0] == 3.0
    assert [g[1] for g in got] == pytest.approx([103.0, 103.5, 103.5, 105.0, 105.25])


def test_a_slow_consumer_catches_up_instead_of_drifting():
    clk = FakeClock()
    rp = Replay(lambda: list(REC), lambda it: it[1], 1.0, clock=clk, sleep=clk.sleep)
    got = []
    for name, _t in rp:
        got.append((name, clk.t))
        if name == 'a':
            clk.t += 1.0  # the consumer took 1 s over 'a': 'b' and 'c' are late and go at once
    assert [g[1] for g in got] == pytest.approx([100.0, 101.0, 101.0, 102.0, 102.25])
    assert clk.sleeps == pytest.approx([1.0, 0.25])


def test_stop_from_sleep_or_stopped_ends_the_replay():
    clk = FakeClock()
    calls = []

    def sleep(dt):
        calls.append(dt)
        clk.t += dt
        return len(calls) == 2  # told to stop during the second wait (before 'd')

    rp = Replay(lambda: list(REC), lambda it: it[1], 1.0, loop=True, clock=clk, sleep=sleep)
    assert [n for n, _ in rp] == ['a', 'b', 'c'] and rp.halted  # and no second pass
    flag = []
    rp = Replay(lambda: list(REC), lambda it: it[1], 0.0, loop=True, stopped=lambda: len(flag) >= 2)
    for name, _ in rp:
        flag.append(name)
    assert flag == ['a', 'b']


def test_pacer_rejects_negative_and_nan_rates_and_a_backward_stamp_goes_at_once():
    for bad in (-1.0, float('nan')):
        with pytest.raises(ValueError, match='rate'):
            Pacer(bad)
    clk = FakeClock()
    p = Pacer(1.0, unit=1.0, clock=clk, sleep=clk.sleep)
    assert p.delay(10.0) == 0.0  # anchors
    assert p.delay(9.0) == pytest.approx(-1.0)  # a clock step back: due at once
    assert p.delay(12.0) == pytest.approx(2.0)


def test_capture_replay_in_receive_order_at_rate_2(tmp_path):
    path = tmp_path / 'x.wcap'
    with CaptureWriter(path) as w:
        for t, d in [(10.0, b'a'), (10.5, b'b'), (10.5, b'c'), (12.0, b'd')]:
            w.write(d, t)
    assert is_capture(path) and not is_capture(tmp_path)
    clk = FakeClock()
    got = [(t, d, clk.t) for t, d in capture_replay(path, 2.0, clock=clk, sleep=clk.sleep)]
    assert [(t, d) for t, d, _ in got] == [(10.0, b'a'), (10.5, b'b'), (10.5, b'c'), (12.0, b'd')]
    assert [w for *_, w in got] == pytest.approx([100.0, 100.25, 100.25, 101.0])


def _bag(path, files):
    """A bag directory of .mcap files, each [(topic, log_time_ns, payload)]: written by hand."""
    path.mkdir()
    for k, msgs in enumerate(files):
        with open(path / f'b_{k}.mcap', 'wb') as fh:
            w = Writer(fh)
            w.start(profile='ros2')
            sid = w.register_schema('std_msgs/msg/String', 'ros2msg', b'string data')
            chans = {}
            for topic, t, data in msgs:
                if topic not in chans:
                    chans[topic] = w.register_channel(topic, 'cdr', sid)
                w.add_message(chans[topic], log_time=t, data=data, publish_time=t)
            w.finish()
    return path


def test_bag_replay_merges_files_in_log_time_order_and_paces_on_it(tmp_path):
    # two files whose times interleave (a split bag), written out of order within the first
    bag = _bag(
        tmp_path / 'bag',
        [[('/x', 2 * NS, b'x2'), ('/x', 0, b'x0')], [('/y', NS, b'y1'), ('/x', 3 * NS, b'x3')]],
    )
    clk = FakeClock()
    got = [
        (topic, t, data, clk.t)
        for topic, _type, t, data in bag_replay(bag, None, 1.0, clock=clk, sleep=clk.sleep)
    ]
    assert [(tp, t, d) for tp, t, d, _ in got] == [
        ('/x', 0, b'x0'),
        ('/y', NS, b'y1'),
        ('/x', 2 * NS, b'x2'),
        ('/x', 3 * NS, b'x3'),
    ]
    assert [w for *_, w in got] == pytest.approx([100.0, 101.0, 102.0, 103.0])
    only_y = [d for _tp, _ty, _t, d in bag_replay(bag, ['/y'], 0.0)]
    assert only_y == [b'y1']
