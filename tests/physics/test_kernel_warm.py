"""kernel.warm_up(parts): the set-up compiles the kernel's functions in two processes at once
(tools/run_tests.sh); each part warms its own functions only."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_an_unknown_part_is_refused():
    from wind_node.physics import kernel

    if not kernel.available():
        pytest.skip(f"numba kernel unavailable: {kernel.unavailable_reason()}")
    with pytest.raises(ValueError, match="unknown part"):
        kernel.warm_up(("run", "estimate"))


def test_one_part_warms_its_functions_only():
    # a fresh interpreter (this process has every part warm already), the checkout's cache
    code = (
        "from wind_node.physics import kernel, kernel_cache; "
        "assert kernel.warm_up(('covariance',)) is not None; "
        "print(kernel_cache.warm('covariance_warm'), kernel_cache.warm('scan_warm'), kernel.is_warm())"
    )
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["True", "False", "False"]
