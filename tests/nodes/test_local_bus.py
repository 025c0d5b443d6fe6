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
