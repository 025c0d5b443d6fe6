"""The effective degrees of freedom of the cluster sigmas against analytic cases, and the methods
run in a forked child against the same steps in this process. (The jackknife from per-cluster sums
against explicit refits is in tests/test_twins.py, with every other reference/fast pair.)"""

import numpy as np

from wind_node.analysis.calibration import dlr, und


def test_cluster_dof_analytic_cases():
    # G clusters that weigh alike: (sum a)^2 / sum a^2 = G, clipped to G - 1
    G, m = 10, 5
    x = np.tile(np.linspace(-1.0, 1.0, m), G)
    X = np.column_stack([x, np.ones_like(x)])
    groups = np.repeat(np.arange(G), m)
    Ai = np.linalg.inv(X.T @ X)
    np.testing.assert_allclose(dlr.cluster_dof(Ai, X, groups), [G - 1, G - 1])
    # the slope decided by two clusters at the ends (the others all at x = 0): a_g equal for
    # those two, 0 elsewhere -> nu = 2 for the slope; the mean still from all G
    x = np.concatenate([np.full(m, -1.0), np.full(m, 1.0), np.zeros((G - 2) * m)])
    X = np.column_stack([x, np.ones_like(x)])
    Ai = np.linalg.inv(X.T @ X)
    nu = dlr.cluster_dof(Ai, X, groups)
    assert abs(nu[0] - 2.0) < 1e-9
    assert nu[1] == G - 1
    # and Student's t of those: the widening a jackknife from two pieces needs
    assert abs(dlr.t_widen(2.0) - 4.303 / 1.960) < 1e-3


def test_t_widen_is_scipy_stats_ratio_of_quantiles():
    """t_widen (scipy.special's stdtrit and ndtri, not scipy.stats: its import costs seconds)
    against scipy.stats' t.ppf / norm.ppf, fractional degrees of freedom and the levels used."""
    from scipy import stats

    for level in (0.68, 0.9, 0.95):
        q = 0.5 + level / 2
        for dof in (0.5, 1.0, 1.37, 2.0, 3.5, 9.0, 40.0, 1e4):
            want = float(stats.t.ppf(q, max(dof, 1.0))) / float(stats.norm.ppf(q))
            assert dlr.t_widen(dof, level) == want, (level, dof)


def test_methods_in_a_child_equal_one_after_the_other(cal_outcome):
    # the pipeline ran UND and Aventech in a forked child beside DLR (the flight is long enough):
    # the same steps here, in this process, give the same installation
    from wind_node.analysis.calibration.common import PARALLEL_MIN_SAMPLES
    from wind_node.analysis.children import can_fork

    if not can_fork():
        import pytest

        pytest.skip("no fork here: the pipeline ran every method in this process")
    assert cal_outcome.flight.t.size >= PARALLEL_MIN_SAMPLES
    fit, _steps = und.calibrate(cal_outcome.flight, cal_outcome.initial)
    assert fit == cal_outcome.fitted_by["und"]


def test_start_in_child_sees_this_process_and_says_when_it_failed():
    # what the report's figures and the other methods rely on: the child works on this
    # process's data as it was at the fork, its result comes back whole, a failure is None
    from wind_node.analysis.children import can_fork, start_in_child

    if not can_fork():
        import pytest

        pytest.skip("no fork on this machine (one core, or a daemon process)")
    big = np.arange(2_000_000, dtype=float)
    got = start_in_child(lambda: {"sum": float(big.sum()), "tail": big[-5:].copy()})
    assert got is not None
    r = got()
    assert r["sum"] == float(big.sum()) and np.array_equal(r["tail"], big[-5:])
    bad = start_in_child(lambda: 1 / 0)
    assert bad is not None and bad() is None
