"""Session set-up shared by every test directory."""

import os

import pytest

# With pytest-xdist (`-n 2 --dist loadgroup`, as tools/run_tests.sh runs the suite): the tests
# that start ROS graphs, serial ports or servers, or measure periods, run one after another on
# one worker (their domain ids and ports are fixed per test, their timing wants a quiet process);
# every other file runs whole on whichever worker is free (its module fixtures built once).
SERIAL_DIRS = ("nodes", "display", "faults")
SERIAL_FILES = ("bag/test_bag_topics.py", "bag/test_bag_order.py", "drivers/test_driver_rejections.py")


# Files whose tests use the calibration flight (tests/calibration/conftest.py, ~16 s to fly and
# calibrate) run on one worker, so that it is flown once, not once a worker.
SHARED_FLIGHT = {"cal_sim", "cal_outcome", "cal_reference"}


def pytest_collection_modifyitems(config, items):
    rels = {item: item.path.relative_to(config.rootpath / "tests").as_posix() for item in items}
    shared = {rels[item] for item in items if SHARED_FLIGHT & set(getattr(item, "fixturenames", ()))}
    for item in items:
        rel = rels[item]
        serial = rel.split("/")[0] in SERIAL_DIRS or rel in SERIAL_FILES
        group = "graph" if serial else "calibration-flight" if rel in shared else rel
        item.add_marker(pytest.mark.xdist_group(group))
        item.stash[_GRAPH] = serial


_GRAPH = pytest.StashKey[bool]()
# Beside the graph tests (real time, timing asserted) the other worker's tests run at nice +10,
# so that a graph test's bursts get a core at once on a slow or busy host. Only where the
# priority can be raised back (root). (A third worker instead: 329 against 319 s here, the
# suite being CPU-bound.)
NICE_BESIDE_GRAPH = 10


def pytest_runtest_setup(item):
    if not os.environ.get("PYTEST_XDIST_WORKER") or os.geteuid() != 0:
        return
    want = 0 if item.stash.get(_GRAPH, False) else NICE_BESIDE_GRAPH
    if os.getpriority(os.PRIO_PROCESS, 0) != want:
        os.setpriority(os.PRIO_PROCESS, 0, want)


@pytest.fixture(scope="session", autouse=True)
def compiled_kernel():
    """Compile the numba kernel (estimator, live scan, covariance) once, first: in a fresh clone
    that takes ~30 s and writes numba's cache, which the nodes started by the tests (in this
    process or in `windcomp` subprocesses) then load in ~0.5 s instead of each compiling it
    against their start-up timeouts."""
    from wind_node.physics import kernel

    kernel.warm_up()
