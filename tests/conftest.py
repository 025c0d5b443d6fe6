"""Session set-up shared by every test directory."""
import pytest


@pytest.fixture(scope="session", autouse=True)
def compiled_kernel():
    """Compile the numba kernel (estimator, live scan, covariance) once, first: in a fresh clone
    that takes ~30 s and writes numba's cache, which the nodes started by the tests (in this
    process or in `windcomp` subprocesses) then load in ~0.5 s instead of each compiling it
    against their start-up timeouts."""
    from wind_node.physics import kernel
    kernel.warm_up()
