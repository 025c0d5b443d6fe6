"""concealed.oracle_detection, the bound the air grid prints beside its detection rates: against a
Monte Carlo of the tests it describes (a linear fit of a known signature to Gaussian noise of a
known covariance, already whitened), not against its own formula."""

import numpy as np

from wind_node.analysis.diagnosis.concealed import evidence_beside_nuisances, oracle_detection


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


class _Noise:
    """A noise model already white: whitening is the identity."""

    def __init__(self, n):
        self.rows_valid = np.ones(n, dtype=bool)

    def whiten(self, x):
        return np.array(x, dtype=float, copy=True)


class _Flight:
    """What evidence_beside_nuisances reads of a Diagnosis: the residuals with the file and with
    the true installation, the noise model, and nuisance columns with their prior precisions."""

    def __init__(self, e, N, prior):
        self._e, self.noise = e, _Noise(len(e))
        self.J = np.c_[np.zeros(len(e)), N]  # one effect column, then the nuisances
        self.nuis_idx = list(range(1, self.J.shape[1]))
        self.prior = np.r_[0.0, prior]

    def residual(self, inst):
        return self._e if inst == "file" else np.zeros_like(self._e)


def test_evidence_beside_nuisances_is_what_a_fit_with_the_nuisances_detects():
    # a nuisance correlated 0.8 with the hidden difference, with a weak prior: the effect's gain
    # after the nuisance is noncentral chi^2 with lam (1 - 0.8^2); with a prior as tight as the
    # nuisance's plausible size the nuisance takes less
    rng = np.random.default_rng(5)
    n, draws, lam, tau = 120, 20000, 40.0, 15.1
    s = rng.normal(0, 1, n)
    s /= np.linalg.norm(s)
    g = 0.8 * s + 0.6 * np.linalg.qr(np.c_[s, rng.normal(0, 1, n)])[0][:, 1]
    e = s * np.sqrt(lam)
    net = evidence_beside_nuisances(_Flight(e, g[:, None], np.array([1e-9])), "file", "true")
    assert abs(net - lam * (1 - 0.8**2)) < 1e-3 * lam
    y = e + rng.normal(0, 1, (draws, n))
    gain = _gain(y, np.c_[g, s]) - _gain(y, g[:, None])
    rate = np.mean(gain > tau)
    p = oracle_detection(net, tau)
    assert abs(rate - p) < 4 * np.sqrt(p * (1 - p) / draws) + 2e-3, (rate, p)
    tight = evidence_beside_nuisances(_Flight(e, g[:, None], np.array([1.0])), "file", "true")
    assert net < tight < lam
