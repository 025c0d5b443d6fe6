"""Session set-up shared by every test directory."""

import pytest

# With pytest-xdist (`-n 2 --dist loadgroup`, as tools/run_tests.sh runs the suite): the tests
# that start ROS graphs, serial ports or servers, or measure periods, run one after another on
# one worker (their domain ids and ports are fixed per test, their timing wants a quiet process);
# every other file runs whole on whichever worker is free (its module fixtures built once).
SERIAL_DIRS = ("nodes", "display", "faults")
SERIAL_FILES = ("bag/test_bag_topics.py", "bag/test_bag_order.py", "drivers/test_driver_rejections.py")


def pytest_collection_modifyitems(config, items):
    for item in items:
        rel = item.path.relative_to(config.rootpath / "tests").as_posix()
        serial = rel.split("/")[0] in SERIAL_DIRS or rel in SERIAL_FILES
        item.add_marker(pytest.mark.xdist_group("graph" if serial else rel))


@pytest.fixture(scope="session", autouse=True)
def compiled_kernel():
    """Compile the numba kernel (estimator, live scan, covariance) once, first: in a fresh clone
    that takes ~30 s and writes numba's cache, which the nodes started by the tests (in this
    process or in `windcomp` subprocesses) then load in ~0.5 s instead of each compiling it
    against their start-up timeouts."""
    from wind_node.physics import kernel

    kernel.warm_up()
