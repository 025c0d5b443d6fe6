"""concealed.oracle_detection, the bound the air grid prints beside its detection rates: against a
Monte Carlo of the tests it describes (a linear fit of a known signature to Gaussian noise of a
known covariance, already whitened), not against its own formula."""

import numpy as np

from wind_node.analysis.diagnosis.concealed import oracle_detection


def _gain(y, X):
    """chi^2 gain of the least-squares fit of the columns X to the whitened data y (rows: draws)."""
    beta, *_ = np.linalg.lstsq(X, y.T, rcond=None)
    fit = X @ beta
    return np.sum(fit**2, axis=0)


def test_the_best_one_parameter_test_detects_as_stated():
    rng = np.random.default_rng(3)
    n, draws = 120, 20000
    s = rng.normal(0, 1, n)
    for lam, tau in ((10.0, 15.1), (25.0, 15.1), (40.0, 40.0), (60.0, 40.0)):
        e = s * np.sqrt(lam / (s @ s))  # the hidden difference: evidence = |e|^2 = lam
        y = e + rng.normal(0, 1, (draws, n))
        rate = np.mean(_gain(y, s[:, None]) > tau)
        p = oracle_detection(float(e @ e), tau)
        assert abs(rate - p) < 4 * np.sqrt(p * (1 - p) / draws) + 1e-3, (lam, tau, rate, p)


def test_nuisances_and_wrong_shapes_only_take_from_the_bound():
    rng = np.random.default_rng(4)
    n, draws, lam, tau = 120, 20000, 30.0, 15.1
    s = rng.normal(0, 1, n)
    e = s * np.sqrt(lam / (s @ s))
    bound = oracle_detection(lam, tau)
    noise = rng.normal(0, 1, (draws, n))
    y = e + noise
    # a nuisance correlated 0.8 with the signature fitted first: the effect's own gain after it
    g = 0.8 * s / np.linalg.norm(s) + 0.6 * np.linalg.qr(np.c_[s, rng.normal(0, 1, n)])[0][:, 1]
    gain_s = _gain(y, np.c_[g, s]) - _gain(y, g[:, None])
    with_nuisance = np.mean(gain_s > tau)
    # a signature not quite the hidden difference's shape
    s2 = s + 0.5 * rng.normal(0, 1, n)
    wrong_shape = np.mean(_gain(y, s2[:, None]) > tau)
    for rate in (with_nuisance, wrong_shape):
        assert rate < bound - 0.02, (rate, bound)
    # the test that knows the shape reaches it, and a two-parameter effect's as its dof say
    assert abs(np.mean(_gain(y, s[:, None]) > tau) - bound) < 0.015
    two = np.mean(_gain(y, np.c_[s, rng.normal(0, 1, n)]) > tau)
    assert abs(two - oracle_detection(lam, tau, dof=2)) < 0.015
