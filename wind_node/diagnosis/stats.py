"""Noise model and least squares of the diagnosis.

Residual channels are block series whose random part (turbulence plus sensor noise) is coloured:
each channel gets an autoregressive model (Yule-Walker, order by BIC, on a residual from which
every candidate effect and nuisance has been fitted out) and a variance inflation for the long-lag
correlation the autoregression leaves (the effective number of independent samples), and is
whitened with them, so that a chi^2 on the whitened rows counts independent
evidence and channels in different units can be combined. All fits then run on small Gram
matrices, per cross-validation fold, so that trying every subset the selection needs is cheap.
"""
from __future__ import annotations

import numpy as np


MIN_DC_GAIN = 0.2  # smallest 1 - sum(phi): slow errors weigh at least 1/5 of fast ones
MAX_ORDER = 8  # longest autoregression tried (blocks)
AGG_SCALES = (8, 24)  # block counts over which the whitened residual must still add up as white
MAX_INFLATION = 16.0  # largest variance inflation for correlation the autoregression leaves


class NoiseModel:
    """Autoregressive whitening per channel of a stacked residual (channel-major, ``nb`` blocks
    each): AR(p), p <= MAX_ORDER chosen by BIC (Yule-Walker), then a variance inflation for the
    correlation at long lags that the autoregression leaves (turbulence of a long integral scale
    has a spectrum no low-order AR follows): the whitened residual's sums over AGG_SCALES blocks
    must have M times its variance; where they have more, every row of that channel counts as
    fewer independent samples (``inflation``, the ratio, is the effective-sample-size factor)."""

    def __init__(self, nc, nb, valid):
        self.nc, self.nb = nc, nb
        self.valid = np.asarray(valid, dtype=bool)
        self.phi = [np.zeros(0) for _ in range(nc)]
        self.sigma = np.ones(nc)  # innovation sigma (inflation included)
        self.sigma_marginal = np.ones(nc)
        self.inflation = np.ones(nc)
        self._rows(0)

    def _rows(self, p):
        v = self.valid
        rv = v.copy()
        for k in range(1, p + 1):
            rv[k:] &= v[:-k]
            rv[:k] = False
        self.order = p
        self.row_valid_1 = rv

    def fit(self, stacked):
        p_max = 0
        for c in range(self.nc):
            x = np.asarray(stacked[c * self.nb:(c + 1) * self.nb], dtype=float)
            self.phi[c], s, self.sigma_marginal[c], self.inflation[c] = _arp(x, self.valid)
            self.sigma[c] = s * np.sqrt(self.inflation[c])
            p_max = max(p_max, self.phi[c].size)
        self._rows(p_max)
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
            y = ar_filter(x, self.phi[c])
            y[~self.row_valid_1] = 0.0
            Y[c * nb:(c + 1) * nb] = y / self.sigma[c]
        return Y[:, 0] if one else Y

    @property
    def rows_valid(self):
        return np.tile(self.row_valid_1, self.nc)


def ar_filter(x, phi):
    """Innovations e[i] = x[i] - sum_k phi[k] x[i-1-k] (the first len(phi) rows as x)."""
    y = np.array(x, dtype=float, copy=True)
    p = len(phi)
    for k in range(p):
        y[p:] -= phi[k] * x[p - 1 - k:len(x) - 1 - k]
    return y


def _acov(xv, valid, n, lag):
    if lag == 0:
        return float(np.sum(xv[valid] ** 2) / n)
    m = valid[lag:] & valid[:-lag]
    k = np.count_nonzero(m)
    return float(np.sum(xv[lag:][m] * xv[:-lag][m]) / max(k, 1)) if k else 0.0


def _arp(x, valid, max_order=MAX_ORDER):
    """(phi, innovation sigma, marginal sigma, variance inflation) of one block series."""
    x = np.asarray(x, dtype=float)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(x)
    xv = np.where(valid, x, 0.0)
    n = np.count_nonzero(valid)
    if n < 10:
        s = float(np.sqrt(np.mean(xv[valid] ** 2))) if n else 1.0
        return np.zeros(0), max(s, 1e-12), max(s, 1e-12), 1.0
    pm = int(min(max_order, n // 20))
    g = np.array([_acov(xv, valid, n, k) for k in range(pm + 1)])
    if g[0] <= 0:
        return np.zeros(0), 1e-12, 1e-12, 1.0
    # Levinson-Durbin: every order's coefficients and innovation variance; order by BIC
    best_phi, best_bic = np.zeros(0), n * np.log(g[0])
    a = np.zeros(0)
    v = g[0]
    for p in range(1, pm + 1):
        k = (g[p] - (a @ g[p - 1:0:-1] if a.size else 0.0)) / v
        if not np.isfinite(k) or abs(k) >= 1.0:
            break
        a = np.concatenate([a - k * a[::-1], [k]]) if a.size else np.array([k])
        v = v * (1.0 - k * k)
        if v <= 0:
            break
        bic = n * np.log(v) + p * np.log(n)
        if bic < best_bic:
            best_bic, best_phi = bic, a.copy()
    phi = best_phi
    # cap the persistence: a residual that is nearly a random walk would otherwise be whitened
    # into its differences, and a slow systematic error (an offset, a drift) would weigh nothing;
    # the correlation this leaves is counted by the inflation below
    dc = 1.0 - phi.sum()
    if phi.size and dc < MIN_DC_GAIN:
        phi = phi * (1.0 - MIN_DC_GAIN) / max(phi.sum(), 1e-12)
    p = phi.size
    e = ar_filter(xv, phi)
    rv = valid.copy()
    for k in range(1, p + 1):
        rv[k:] &= valid[:-k]
        rv[:k] = False
    ee = e[rv]
    if ee.size < 5:
        return phi, max(float(np.sqrt(g[0])), 1e-12), max(float(np.sqrt(g[0])), 1e-12), 1.0
    # robust scale: a few outlying blocks (e.g. a gust) do not set the weight of a channel
    mad = 1.4826 * np.median(np.abs(ee - np.median(ee)))
    s = max(mad, 0.5 * float(np.std(ee)))
    return phi, max(float(s), 1e-12), max(float(np.sqrt(g[0])), 1e-12), _inflation(e, rv, s)


def _inflation(e, rv, s):
    """Variance ratio of sums of M consecutive whitened rows to M (the largest over AGG_SCALES),
    where it exceeds 1 by more than 3 standard errors of its estimate; 1 otherwise."""
    z = np.where(rv, e / max(s, 1e-300), 0.0)
    # gusts: the same robust clipping as the fit's Huber weights
    z = np.clip(z, -3.0, 3.0)
    base = float(np.mean(z[rv] ** 2)) if np.any(rv) else 1.0
    out = 1.0
    for m in AGG_SCALES:
        nagg = rv.size // m
        if nagg < 12:
            continue
        zz = z[:nagg * m].reshape(nagg, m)
        cnt = rv[:nagg * m].reshape(nagg, m).sum(1)
        ok = cnt >= 0.75 * m
        if np.count_nonzero(ok) < 12:
            continue
        sums = zz.sum(1)[ok]
        ratio = float(np.mean(sums ** 2) / np.mean(cnt[ok])) / max(base, 1e-12)
        if ratio > 1.0 + 3.0 * np.sqrt(2.0 / np.count_nonzero(ok)):
            out = max(out, ratio)
    return float(min(out, MAX_INFLATION))


def _ar2(x, valid):
    """Compatibility form for the locate step: (phi, sigma with inflation, marginal sigma)."""
    phi, s, sm, infl = _arp(x, valid)
    return phi, s * np.sqrt(infl), sm


class FoldGram:
    """Gram matrices of whitened columns and residual per fold: G_f = J_f'J_f, b_f = J_f'r_f,
    c_f = r_f'r_f. Any column subset is fitted on all folds but f and scored on f from these."""

    def __init__(self, Jw, rw, fold_of_row, nfolds, prior_precision, channel_of_row=None):
        self.nf = nfolds
        # per residual channel (for the consistency of a fit across channels)
        self.Gc = self.bc = self.cc = None
        if channel_of_row is not None:
            nch = int(channel_of_row.max()) + 1
            self.Gc = np.zeros((nch, Jw.shape[1], Jw.shape[1]))
            self.bc = np.zeros((nch, Jw.shape[1]))
            self.cc = np.zeros(nch)
            for c in range(nch):
                m = (channel_of_row == c) & (fold_of_row >= 0)
                self.Gc[c] = Jw[m].T @ Jw[m]
                self.bc[c] = Jw[m].T @ rw[m]
                self.cc[c] = rw[m] @ rw[m]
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

    def channel_chi2(self, idx, d):
        """chi^2 per residual channel after moving the columns idx by d (all folds)."""
        idx = list(idx)
        if not idx:
            return self.cc.copy()
        return np.array([self.cc[c] + 2.0 * self.bc[c][idx] @ d
                         + d @ self.Gc[c][np.ix_(idx, idx)] @ d for c in range(self.cc.size)])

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
