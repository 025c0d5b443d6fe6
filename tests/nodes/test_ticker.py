"""common.Ticker (the graph's timers outside the executor) and which nodes' timers Graph moves."""

import threading
import time

from rclpy.node import Node

from wind_node.live.graph import Graph, QuietWindow, Ticker, background


def test_periods_are_kept_and_a_failing_callback_keeps_its_schedule(caplog):
    calls = {'a': [], 'b': []}
    tk = Ticker('test-ticks')

    def bad():
        calls['b'].append(time.monotonic())
        raise RuntimeError('boom')

    t_add = time.monotonic()
    tk.add(0.02, lambda: calls['a'].append(time.monotonic()))
    tk.add(0.05, bad)
    tk.start()
    time.sleep(0.52)
    tk.stop()
    n_a, n_b = len(calls['a']), len(calls['b'])
    # 0.52 s: 26 calls of 0.02 s and 10 of 0.05 s on an idle machine; a loaded CI host may
    # delay some (a late call is not repeated), never add any
    assert 15 <= n_a <= 26 and 6 <= n_b <= 10, (n_a, n_b)
    assert tk.errors == n_b and 'RuntimeError: boom' in tk.last_error
    # logged once (LOG_EVERY_S = 10 s), not at every call
    logged = [r for r in caplog.records if 'periodic callback' in r.getMessage()]
    assert len(logged) == 1 and logged[0].exc_info is not None
    # never two calls in one slot of the period's grid (a burst), never one before its slot;
    # a late call followed by an on-time one is a short gap, not a burst
    slots = [int((x - t_add) / 0.02) for x in calls['a']]
    assert slots[0] >= 1 and all(b > a for a, b in zip(slots, slots[1:])), slots
    time.sleep(0.1)
    assert len(calls['a']) == n_a  # stopped means stopped


def _flow(quiet, stop, period=0.01):
    """Scans every ``period`` s, each ending with a mark (as the wind node after publishing)."""
    nxt = time.monotonic()
    while not stop.is_set():
        nxt += period
        time.sleep(max(0.0, nxt - time.monotonic()))
        quiet.mark()


def test_background_jobs_run_just_after_a_scan_while_scans_flow():
    # a job of an incommensurate period (0.1037 s) falls at every phase of the 10-ms scans:
    # on its own schedule it would run a median ~5 ms after the latest scan
    quiet = QuietWindow()
    after_mark = []
    tk = Ticker('test-ticks', quiet=quiet)

    @background
    def job():
        after_mark.append(time.monotonic() - quiet.last)

    tk.add(0.1037, job)
    stop = threading.Event()
    flow = threading.Thread(target=_flow, args=(quiet, stop), daemon=True)
    flow.start()
    time.sleep(0.05)
    tk.start()
    time.sleep(1.6)
    tk.stop()
    stop.set()
    flow.join()
    assert len(after_mark) >= 10, after_mark
    gaps = sorted(after_mark)
    # right after a mark (a thread's wake-up: ~0.1 ms idle, more on a loaded host; on its own
    # schedule the median would be ~5 ms)
    assert gaps[len(gaps) // 2] < 0.003, gaps
    assert max(gaps) < 0.01 + Ticker.QUIET_WAIT_S, gaps


def test_without_scans_background_jobs_keep_their_schedule():
    quiet = QuietWindow()  # never marked: nothing is flowing
    late = []
    tk = Ticker('test-ticks', quiet=quiet)
    t0 = time.monotonic()

    @background
    def job():
        x = time.monotonic() - t0
        late.append(x - round(x / 0.05) * 0.05)  # from its slot on the period's grid

    tk.add(0.05, job)
    tk.start()
    time.sleep(0.53)
    tk.stop()
    assert len(late) >= 6, late
    # not held for a quiet window that never comes (QUIET_WAIT_S = 20 ms a call)
    assert sorted(late)[len(late) // 2] < 0.005, late


def test_a_late_callback_runs_once_and_keeps_its_phase():
    t = []
    block = threading.Event()
    tk = Ticker('test-ticks')

    def slow():
        t.append(time.monotonic())
        if len(t) == 1:
            block.wait(0.35)  # holds the ticker for ~7 periods

    t0 = time.monotonic()
    tk.add(0.05, slow)
    tk.start()
    time.sleep(0.62)
    tk.stop()
    assert len(t) >= 3
    assert t[1] - t[0] > 0.3  # the missed calls were skipped, not made up in a burst
    # on the period's grid (t0 + k * 0.05): one call a slot, never two (a burst), never early
    slots = [int((x - t0) / 0.05) for x in t]
    assert slots[0] >= 1 and all(b > a for a, b in zip(slots, slots[1:])), slots
    # and in phase: a loaded host delays some calls, not every one of them
    late = [x - (t0 + k * 0.05) for x, k in zip(t[1:], slots[1:])]
    assert min(late) < 0.02, late


def test_remove_drops_only_that_owners_callbacks():
    a, b = [], []
    owner_a, owner_b = object(), object()
    tk = Ticker('test-ticks')
    tk.add(0.02, lambda: a.append(1), owner=owner_a)
    tk.add(0.02, lambda: b.append(1), owner=owner_b)
    tk.start()
    time.sleep(0.1)
    tk.remove(owner_a)
    na = len(a)
    time.sleep(0.15)
    tk.stop()
    assert len(a) <= na + 1 and len(b) >= 8


def test_bad_period_is_refused():
    import pytest

    with pytest.raises(ValueError, match='not positive'):
        Ticker().add(0.0, lambda: None)


class _Opted(Node):
    TIMERS_ANY_THREAD = True


def test_graph_moves_the_timers_of_nodes_that_opt_in_only(domain_id):
    with Graph(domain_id) as g:
        seen = {'opted': set(), 'plain': set()}
        opted = _Opted('opted', context=g.context)
        plain = Node('plain', context=g.context)
        opted.create_timer(0.02, lambda: seen['opted'].add(threading.current_thread().name))
        plain.create_timer(0.02, lambda: seen['plain'].add(threading.current_thread().name))
        g.add(opted)
        g.add(plain)
        assert len(list(opted.timers)) == 0 and len(list(plain.timers)) == 1
        g.start()
        time.sleep(0.3)
        assert seen['opted'] == {'graph-ticks'}
        assert seen['plain'] == {'ros-spin'}


def test_a_callback_added_to_an_idle_ticker_runs_on_time():
    tk = Ticker('test-ticks').start()
    time.sleep(0.05)  # the ticker waits with nothing to do (up to 1 s)
    t = []
    t0 = time.monotonic()
    tk.add(0.05, lambda: t.append(time.monotonic()))
    time.sleep(0.3)
    tk.stop()
    assert t and t[0] - t0 < 0.15, t[:1]
