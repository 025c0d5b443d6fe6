"""LocalBus: in-process delivery and the grouping of one driver read."""

import threading

import pytest

from wind_node.live.local_bus import LocalBus


def test_deliveries_reach_subscribers_in_order_and_groups_end_once():
    bus = LocalBus()
    got, ends = [], []
    bus.subscribe('/a', lambda rec: got.append(('a', rec, bus.grouped())))
    bus.subscribe('/a', lambda rec: got.append(('a2', rec, bus.grouped())))
    bus.subscribe('/b', lambda rec: got.append(('b', rec, bus.grouped())))
    bus.on_group_end(lambda: ends.append(len(got)))
    bus.deliver('/a', 1)  # outside a group: no group end
    assert got == [('a', 1, False), ('a2', 1, False)] and ends == []
    with bus.group():
        bus.deliver('/b', 2)
        with bus.group():  # nested: only the outermost end counts
            bus.deliver('/a', 3)
        assert ends == []
    assert ends == [5]  # once, after every delivery of the group
    assert [g[2] for g in got[2:]] == [True, True, True]
    assert bus.subscribers('/a') == 2 and bus.subscribers('/c') == 0


def test_a_group_ended_by_an_exception_still_ends():
    bus = LocalBus()
    ends = []
    bus.on_group_end(lambda: ends.append(1))
    with pytest.raises(ValueError):
        with bus.group():
            raise ValueError('bad record')
    assert ends == [1] and not bus.grouped()


def test_groups_are_per_thread():
    bus = LocalBus()
    inside = threading.Event()
    release = threading.Event()
    seen = []

    def other():
        with bus.group():
            inside.set()
            release.wait(5)

    t = threading.Thread(target=other)
    t.start()
    assert inside.wait(5)
    seen.append(bus.grouped())  # this thread is in no group
    release.set()
    t.join(5)
    assert seen == [False]


def test_hand_over_runs_the_group_end_at_once_and_again_at_the_end():
    # a driver hands its read over before publishing its own topics: the subscribers' work
    # (the wind node's scan) runs then, and the group's end finds it done
    bus = LocalBus()
    order = []
    pending = []

    def scan_end():
        if pending:  # the wind node computes what is pending, else nothing
            order.append(('computed', pending.pop()))

    bus.subscribe('ins read', lambda rec: pending.append(rec))
    bus.on_group_end(scan_end)
    bus.hand_over()  # outside a group: nothing to hand over
    assert order == []
    with bus.group():
        bus.deliver('ins read', 7)
        bus.hand_over()
        order.append(('published own topics', 7))
    assert order == [('computed', 7), ('published own topics', 7)]
