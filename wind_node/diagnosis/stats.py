"""Noise model and least squares of the diagnosis.

Residual channels are block series whose random part (turbulence plus sensor noise) is coloured:
each channel gets an AR(2) model (Yule-Walker on a residual from which every candidate effect has
been fitted out) and is whitened with it, so that a chi^2 on the whitened rows counts independent
evidence and channels in different units can be combined. All fits then run on small Gram
matrices, per cross-validation fold, so that trying every subset the selection needs is cheap.
"""
from __future__ import annotations

import numpy as np


MIN_DC_GAIN = 0.2  # smallest 1 - phi1 - phi2: slow errors weigh at least 1/5 of fast ones


class NoiseModel:
    """AR(2) whitening per channel of a stacked residual (channel-major, ``nb`` blocks each)."""

    def __init__(self, nc, nb, valid):
        self.nc, self.nb = nc, nb
        self.valid = np.asarray(valid, dtype=bool)
        self.phi = np.zeros((nc, 2))
        self.sigma = np.ones(nc)  # innovation sigma
        self.sigma_marginal = np.ones(nc)
        v = self.valid
        rv = np.zeros(nb, dtype=bool)
        rv[2:] = v[2:] & v[1:-1] & v[:-2]
        self.row_valid_1 = rv

    def fit(self, stacked):
        for c in range(self.nc):
            x = np.asarray(stacked[c * self.nb:(c + 1) * self.nb], dtype=float)
            self.phi[c], self.sigma[c], self.sigma_marginal[c] = _ar2(x, self.valid)
        return self

    def whiten(self, X):
        """Whitened copy of a stacked vector (m,) or matrix (m, k); unusable rows are zero."""
        X = np.asarray(X, dtype=float)
        one = X.ndim == 1
        if one:
            X = X[:, None]
        Y = np.zeros_like(X)
        nb = self.nb
        for c in range(self.nc):
            x = X[c * nb:(c + 1) * nb]
            p1, p2 = self.phi[c]
            y = np.zeros_like(x)
            y[2:] = x[2:] - p1 * x[1:-1] - p2 * x[:-2]
            y[~self.row_valid_1] = 0.0
            Y[c * nb:(c + 1) * nb] = y / self.sigma[c]
        return Y[:, 0] if one else Y

    @property
    def rows_valid(self):
        return np.tile(self.row_valid_1, self.nc)


def _ar2(x, valid):
    xv = np.where(valid, x, 0.0)
    n = np.count_nonzero(valid)
    if n < 10:
        s = float(np.sqrt(np.mean(xv[valid] ** 2))) if n else 1.0
        return np.zeros(2), max(s, 1e-12), max(s, 1e-12)

    def acov(lag):
        if lag == 0:
            return float(np.sum(xv[valid] ** 2) / n)
        m = valid[lag:] & valid[:-lag]
        k = np.count_nonzero(m)
        return float(np.sum(xv[lag:][m] * xv[:-lag][m]) / max(k, 1)) if k else 0.0

    g0, g1, g2 = acov(0), acov(1), acov(2)
    if g0 <= 0:
        return np.zeros(2), 1e-12, 1e-12
    A = np.array([[g0, g1], [g1, g0]])
    try:
        phi = np.linalg.solve(A, np.array([g1, g2]))
    except np.linalg.LinAlgError:
        phi = np.zeros(2)
    if not np.all(np.isfinite(phi)):
        phi = np.zeros(2)
    # cap the persistence: a residual that is nearly a random walk would otherwise be whitened
    # into its differences, and a slow systematic error (an offset, a drift) would weigh nothing
    dc = 1.0 - phi.sum()
    if dc < MIN_DC_GAIN:
        phi = phi * (1.0 - MIN_DC_GAIN) / max(phi.sum(), 1e-12)
    e = np.zeros_like(xv)
    e[2:] = xv[2:] - phi[0] * xv[1:-1] - phi[1] * xv[:-2]
    rv = np.zeros(x.size, dtype=bool)
    rv[2:] = valid[2:] & valid[1:-1] & valid[:-2]
    ee = e[rv]
    if ee.size < 5:
        s = np.sqrt(g0)
    else:
        # robust scale: a few outlying blocks (e.g. a gust) do not set the weight of a channel
        mad = 1.4826 * np.median(np.abs(ee - np.median(ee)))
        s = max(mad, 0.5 * float(np.std(ee)))
    return phi, max(float(s), 1e-12), max(float(np.sqrt(g0)), 1e-12)


class FoldGram:
    """Gram matrices of whitened columns and residual per fold: G_f = J_f'J_f, b_f = J_f'r_f,
    c_f = r_f'r_f. Any column subset is fitted on all folds but f and scored on f from these."""

    def __init__(self, Jw, rw, fold_of_row, nfolds, prior_precision):
        self.nf = nfolds
        self.G = np.zeros((nfolds, Jw.shape[1], Jw.shape[1]))
        self.b = np.zeros((nfolds, Jw.shape[1]))
        self.c = np.zeros(nfolds)
        self.n = np.zeros(nfolds)
        for f in range(nfolds):
            m = fold_of_row == f
            J = Jw[m]
            r = rw[m]
            self.G[f] = J.T @ J
            self.b[f] = J.T @ r
            self.c[f] = r @ r
            self.n[f] = np.count_nonzero(np.abs(r) > 0)
        self.Gt = self.G.sum(0)
        self.bt = self.b.sum(0)
        self.ct = float(self.c.sum())
        self.prior = np.asarray(prior_precision, dtype=float)

    def fit(self, idx, exclude=None):
        """(delta, chi2 after, covariance) of the columns idx, on all folds or all but one."""
        idx = list(idx)
        if not idx:
            c = self.ct if exclude is None else self.ct - self.c[exclude]
            return np.zeros(0), c, np.zeros((0, 0))
        G = self.Gt if exclude is None else self.Gt - self.G[exclude]
        b = self.bt if exclude is None else self.bt - self.b[exclude]
        c = self.ct if exclude is None else self.ct - self.c[exclude]
        Gs = G[np.ix_(idx, idx)] + np.diag(self.prior[idx])
        bs = b[idx]
        try:
            cov = np.linalg.inv(Gs)
        except np.linalg.LinAlgError:
            cov = np.linalg.pinv(Gs)
        d = -cov @ bs
        chi2 = c + 2.0 * bs @ d + d @ G[np.ix_(idx, idx)] @ d
        return d, float(chi2), cov

    def cv(self, idx):
        """Held-out chi^2 summed over folds and per fold (columns fitted without the fold)."""
        idx = list(idx)
        per = np.zeros(self.nf)
        for f in range(self.nf):
            if not idx:
                per[f] = self.c[f]
                continue
            d, _, _ = self.fit(idx, exclude=f)
            per[f] = self.c[f] + 2.0 * self.b[f][idx] @ d + d @ self.G[f][np.ix_(idx, idx)] @ d
        return float(per.sum()), per
