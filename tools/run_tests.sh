#!/usr/bin/env bash
# The test command: all set-up on a fresh machine (Python 3.11 + pip), then the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
phase() { echo "run_tests: $1 at $((SECONDS - start)) s" >&2; }
# Debian's chromium for the cabin-display browser tests (headless), installed while pip installs
# the project and numba first compiles its kernel; the tests say so if it is missing. Without
# its recommends (115 packages with them: printing, samba, avahi, perl; 68 against 32 s here,
# the CPU going to the compile beside it), the fonts it recommends named
chromium_job=
if ! command -v chromium >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium fonts-liberation >/dev/null) &
    chromium_job=$!
fi
python3 -m pip install -q --disable-pip-version-check -e '.[test,cluster]'
phase "installed"
# numba's first compile of the kernel (40-60 s, once a checkout), its four functions in two
# processes (numba caches each in its own files), beside the habits' checks. The live scan calls
# the estimator's loop, so it goes with "run" (after it, its compile reuses that one's)
python3 -c 'from wind_node.physics import kernel; kernel.warm_up(("run", "scan"))' &
warm1=$!
python3 -c 'from wind_node.physics import kernel; kernel.warm_up(("align", "covariance"))' &
warm2=$!
# the habits: lint, format, and the layers' one direction of imports (pyproject.toml)
ruff check .
ruff format --check .
lint-imports
phase "habits checked"
for w in "$warm1" "$warm2"; do
    wait "$w" || echo "run_tests: the kernel's compile failed; the tests will try again" >&2
done
if [ -n "$chromium_job" ]; then
    wait "$chromium_job" || echo "run_tests: chromium could not be installed; the browser tests will be skipped" >&2
fi
phase "kernel compiled, chromium in"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# two workers (the machine has two cores); tests/conftest.py keeps the graph tests on one
python3 -m pytest -q -n 2 --dist loadgroup -p no:benchmark "$@"
