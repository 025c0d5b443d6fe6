"""A lone message far away in time (a stamp of 0, a 10^7-s jump) costs windows in proportion to
the data, not to the time span (the audit's hang: one window per 120 s from 1970 on)."""

import os
import subprocess
import sys
import time
from itertools import islice

import numpy as np
import pytest

from msgs_adapters.convert import columns_to_air, streams_to_columns
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.analysis.sim.recording import save_installation
from wind_node.io.bag import BagReader, BagWriter, iter_windows, read_bag
from wind_node.io.bag.reader import plan_windows

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
GAP_NS = 10**7 * 10**9


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """(dir, sim result, {name: bag}): one flight as is and with one extra /ins/imu message far
    away: stamped 0 (logged in the flight), or stamped and logged 10^7 s after it."""
    d = tmp_path_factory.mktemp("gaps")
    res = simulate(get_scenario("level", seed=1, duration_scale=0.05))
    cols = streams_to_columns(res.streams)
    for c in cols.values():  # explicit log times: the reader then checks stamps against them
        c["log_time_ns"] = np.asarray(c["stamp_ns"], np.int64).copy()
    imu = cols["/ins/imu"]
    last = int(max(c["log_time_ns"].max() for c in cols.values()))

    def one_more(stamp, log_time):
        extra = {k: (v if isinstance(v, str) else v[:1].copy()) for k, v in imu.items()}
        extra["stamp_ns"][:], extra["log_time_ns"][:] = stamp, log_time
        return extra

    extras = {
        "clean": None,
        "stamp0": one_more(0, int(imu["log_time_ns"][len(imu["log_time_ns"]) // 2])),
        "jump": one_more(last + GAP_NS, last + GAP_NS),
    }
    bags = {}
    for name, extra in extras.items():
        bags[name] = d / name
        with BagWriter(bags[name], chunk_seconds=0.5) as w:
            for topic, c in cols.items():
                w.write_columns(topic, c)
            if extra is not None:
                w.write_columns("/ins/imu", extra)
    save_installation(res.installation, d, "gap test")
    return d, res, bags


@pytest.mark.parametrize("name", ["stamp0", "jump"])
def test_plan_skips_the_gap(flight, name):
    _, _, bags = flight
    with BagReader(bags[name]) as reader:
        t0 = time.perf_counter()
        plan = plan_windows(reader, 120.0, margin_s=2.0, by_stamp=True)
        took = time.perf_counter() - t0
        log_plan = plan_windows(reader, 120.0, margin_s=2.0)
    assert 2 <= len(plan.windows) < 20 and took < 2.0
    assert len(log_plan.windows) < 20
    for p in (plan, log_plan):  # in order, disjoint
        assert all(a[1] <= b[0] for a, b in zip(p.windows, p.windows[1:]))


def test_iter_windows_visits_every_message_once(flight):
    _, _, bags = flight
    with BagReader(bags["jump"]) as reader:
        counts = reader.message_counts()
        for by_stamp in (False, True):
            # (the 10^6 empty windows of a grid would not fit in the 20 taken)
            wins = list(islice(iter_windows(reader, window_s=5.0, margin_s=0.5, by_stamp=by_stamp), 21))
            assert len(wins) < 20
            for topic, n in counts.items():
                core = [
                    ((c["stamp_ns"] if by_stamp else c["log_time_ns"]) >= w.start_ns)
                    & ((c["stamp_ns"] if by_stamp else c["log_time_ns"]) < w.stop_ns)
                    for w in wins
                    for c in [w.columns[topic]]
                ]
                assert sum(int(k.sum()) for k in core) == n, topic


def test_replay_jumps_to_the_next_message(flight, monkeypatch):
    # `run --replay` / `play` re-encode window by window: reads in proportion to the data
    from wind_node.live.replay import _iter_reencoded

    _, _, bags = flight
    reads = []
    read = BagReader.read
    monkeypatch.setattr(BagReader, "read", lambda self, *a, **k: reads.append(a) or read(self, *a, **k))
    items = list(islice(_iter_reencoded(bags["jump"], None, 5.0), 10**6))
    with BagReader(bags["jump"]) as reader:
        assert len(items) == sum(reader.message_counts().values())
    assert len(reads) < 20
    assert items[-1][2] == max(t for _, _, t, _ in items)


@pytest.mark.parametrize("name", ["stamp0", "jump"])
def test_process_finishes_with_the_gap_free_samples(flight, name):
    d, _, bags = flight

    def process(bag):
        out = d / f"out_{bag.name}"
        t0 = time.monotonic()
        r = subprocess.run(
            [sys.executable, "-m", "wind_node", "process", str(bag), "--config", str(d / "installation.yaml"),
             "--out", str(out), "--quiet"],
            capture_output=True, text=True, cwd=ROOT, timeout=30,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        return columns_to_air(read_bag(out)), time.monotonic() - t0

    if not (d / "out_clean").exists():
        process(bags["clean"])
    want = columns_to_air(read_bag(d / "out_clean"))
    got, took = process(bags[name])
    assert took < 15
    assert np.array_equal(got["t_ns"], want["t_ns"])  # the far message is no probe scan
    for k in ("u", "v", "w", "tas", "alpha", "beta", "p_s", "q_c", "T_s"):
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
