"""`windcomp process` writes its output in a forked child where it can (processing._ChildWriter)
and in a thread otherwise (_ThreadWriter): the same bytes either way, and a failure of the
writer, wherever it runs, is the same one-line error in the command."""

import hashlib
import multiprocessing
import os

import pytest

from wind_node.analysis.processing import ProcessError, process_recording
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.analysis.sim.recording import write_simulation
from wind_node.io.bag import read_bag


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("writer")
    res = simulate(get_scenario("level", seed=8, duration_scale=0.1))  # 30 s at 100 Hz
    write_simulation(res, str(d / "flight"))
    return res, str(d / "flight" / "recording")


def _digest(bag_dir):
    return {
        f: hashlib.sha256(open(os.path.join(bag_dir, f), "rb").read()).hexdigest()
        for f in sorted(os.listdir(bag_dir))
    }


def test_child_and_thread_writers_write_the_same_bytes(flight, tmp_path):
    res, rec = flight
    digests = []
    for child in (True, False):
        out = tmp_path / ("child" if child else "thread") / "out"  # the same file name in both
        out.parent.mkdir()
        got = process_recording(rec, res.installation, str(out), window_s=7.0, child_writer=child)
        assert got["samples"] == len(res.streams["probe"]["t"])
        digests.append(_digest(out))
    assert digests[0] == digests[1]
    assert len(read_bag(str(out))["/wind"]["stamp_ns"]) == len(res.streams["probe"]["t"])


@pytest.mark.parametrize("child", [True, False])
def test_an_output_that_exists_is_the_same_error_from_either_writer(flight, tmp_path, child):
    res, rec = flight
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(Exception) as got:
        process_recording(rec, res.installation, str(out), child_writer=child)
    # what BagWriter itself raises for that path, in this process
    from wind_node.io.bag import BagWriter

    with pytest.raises(Exception) as direct:
        BagWriter(str(out))
    assert type(got.value) is type(direct.value) and str(got.value) == str(direct.value)


def test_a_writer_child_that_dies_is_an_error_not_a_short_bag(flight, tmp_path):
    res, rec = flight
    killed = []

    def progress(n, win):  # the writer child killed after the first window
        if not killed:
            for p in multiprocessing.active_children():
                if p.name == "process-write":
                    p.kill()
                    p.join()
                    killed.append(p.exitcode)

    with pytest.raises(ProcessError, match=r"the writer process ended \(exit code -9\)"):
        process_recording(
            rec, res.installation, str(tmp_path / "out"), window_s=3.0, progress=progress, child_writer=True
        )
    assert killed and killed[0] < 0
