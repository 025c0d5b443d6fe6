"""Noise model and least squares of the diagnosis.

Residual channels are block series whose random part (turbulence plus sensor noise) is coloured:
each channel gets a spectral model (the smoothed spectrum of a residual from which every
candidate effect and nuisance has been fitted out, as exact prediction-error filters) and is
whitened with it (generalised least squares), so that a chi^2 on the whitened rows counts independent
evidence and channels in different units can be combined. All fits then run on small Gram
matrices, per cross-validation fold, so that trying every subset the selection needs is cheap.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

AGG_S = (8.0, 24.0)  # seconds over which the whitened residual must still add up as white
LAG_S = 30.0  # longest lag of the spectral noise model (s): turbulence of L <= 1 km at 70 m/s
MAX_INFLATION = 16.0  # largest variance inflation for correlation the model leaves
MIN_ROWS_PER_LAG = 5  # at least this many rows per lag of the noise model
PREWHITEN = 8  # longest pre-whitening autoregression of the spectral estimate (rows)


class NoiseModel:
    """Spectral whitening per channel of a stacked residual (channel-major, ``nb`` blocks each):
    generalised least squares weighted by the residual's own spectrum, in the time domain.

    Per channel the spectrum is a Blackman-Tukey estimate (the residual's autocovariance up to
    ``LAG_S`` seconds, Parzen lag window: a smoothed periodogram that is never negative); the
    Levinson-Durbin recursion turns it into the exact prediction-error filters of every order
    0..P. A row with j valid rows before it (in its run of valid rows) is whitened with the
    order-min(j, P) filter and its own innovation variance: the prediction-error decomposition of
    a stationary process, so the first rows after a gap are used, not dropped. Turbulence of a
    long integral scale is red at 1-s blocks and very red at finer ones; each frequency is
    weighted by 1/S(f), so a fast manoeuvre signature (where turbulence has little power) keeps
    its evidence and a slow one is weighed against the slow turbulence it competes with. A
    variance inflation is kept as a safety net for correlation the model misses (the whitened
    residual's sums over AGG_S seconds must add up as white; ``inflation`` = 1 when they do)."""

    def __init__(self, nc: int, nb: int, valid: np.ndarray, block_s: float = 1.0) -> None:
        self.nc, self.nb = nc, nb
        self.block_s = float(block_s)
        self.valid = np.asarray(valid, dtype=bool)
        self.P = max(1, int(round(LAG_S / self.block_s)))
        self.phi = [np.zeros(0) for _ in range(nc)]
        self.sigma = np.ones(nc)  # innovation sigma (inflation included)
        self.sigma_marginal = np.ones(nc)
        self.inflation = np.ones(nc)
        self.tri = [np.ones((1, 1)) for _ in range(nc)]  # transient whitening rows
        self.scale = [np.ones(1) for _ in range(nc)]  # sqrt(innovation variance) per order
        self.run = _run_lengths(self.valid)
        self.row_valid_1 = self.valid.copy()

    def fit(self, stacked: np.ndarray, floors: Sequence[float] | None = None) -> NoiseModel:
        """Model every channel from the stacked residual; ``floors``: per channel the sigma of
        a white noise added to the model (the channel's resolution: agreement better than that
        cannot be asked for, and a residual far below it does not make its own slow part the
        only thing that counts)."""
        for c in range(self.nc):
            x = np.asarray(stacked[c * self.nb : (c + 1) * self.nb], dtype=float)
            g = spectral_acov(x, self.valid, self.P)
            self.sigma_marginal[c] = float(np.sqrt(g[0]))
            self.phi[c], self.tri[c], self.scale[c] = levinson_filters(g)
            # robust level of the innovations (a few gusts do not set a channel's weight)
            e = self._whiten1(x, c)
            ee = e[self.valid]
            k = 1.0
            if ee.size >= 5:
                mad = 1.4826 * np.median(np.abs(ee - np.median(ee)))
                k = max(mad, 0.5 * float(np.std(ee)), 1e-12)
            fl = 0.0 if floors is None else float(floors[c])
            if k != 1.0 or fl > 0.0:
                g = g * k * k
                g[0] += fl * fl
                self.phi[c], self.tri[c], self.scale[c] = levinson_filters(g)
            # then the correlation the model leaves
            infl = _inflation(self._whiten1(x, c), self.valid, 1.0, self.block_s)
            self.inflation[c] = infl
            self.scale[c] = self.scale[c] * np.sqrt(infl)
            self.sigma[c] = float(self.scale[c][-1])
        return self

    def set_floor(self, c: int, floor: float) -> None:
        """Innovation sigma of channel c at least ``floor`` (the channel's resolution)."""
        if self.sigma[c] < floor:
            self.scale[c] = self.scale[c] * (floor / max(self.sigma[c], 1e-300))
            self.sigma[c] = floor

    def _whiten1(self, x, c):
        """Prediction errors of one channel (1-D or (nb, k)), divided by their sigma."""
        return whiten_runs(x, self.valid, self.run, self.phi[c], self.tri[c], self.scale[c])

    def whiten(self, X: np.ndarray) -> np.ndarray:
        """Whitened copy of a stacked vector (m,) or matrix (m, k); unusable rows are zero."""
        X = np.asarray(X, dtype=float)
        one = X.ndim == 1
        if one:
            X = X[:, None]
        Y = np.zeros_like(X)
        nb = self.nb
        for c in range(self.nc):
            Y[c * nb : (c + 1) * nb] = self._whiten1(X[c * nb : (c + 1) * nb], c)
        return Y[:, 0] if one else Y

    def channel(self, c: int) -> ChannelNoise:
        """The model of channel c for whitening pieces of it (``ChannelNoise``)."""
        return ChannelNoise(self.phi[c], self.tri[c], self.scale[c])

    @property
    def rows_valid(self) -> np.ndarray:
        return np.tile(self.row_valid_1, self.nc)


class ChannelNoise:
    """One channel's whitening filters; ``whiten_piece`` whitens a gap-free run of rows from its
    start (the first rows with the lower-order filters)."""

    def __init__(self, phi: np.ndarray, tri: np.ndarray, scale: np.ndarray) -> None:
        self.phi, self.tri, self.scale = phi, tri, scale

    @property
    def sigma(self) -> float:
        return float(self.scale[-1])

    def whiten_piece(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        n = x.shape[0]
        ok = np.ones(n, dtype=bool)
        return whiten_runs(x, ok, np.arange(n), self.phi, self.tri, self.scale)

    @classmethod
    def fitted(
        cls, x: np.ndarray, valid: np.ndarray, block_s: float = 1.0, floor: float = 0.0
    ) -> ChannelNoise:
        """The spectral model of one block series (for channels outside the fit)."""
        nm = NoiseModel(1, len(x), valid, block_s).fit(
            np.nan_to_num(np.asarray(x, dtype=float)), floors=[floor]
        )
        nm.set_floor(0, floor)
        return nm.channel(0)


def _run_lengths(valid):
    """For each row, the number of valid rows right before it in its run (0 at a run start)."""
    v = np.asarray(valid, dtype=bool)
    out = np.zeros(v.size, dtype=int)
    k = 0
    for i in range(v.size):  # cheap: once per diagnosis
        out[i] = k
        k = k + 1 if v[i] else 0
    return out


def spectral_acov(x: np.ndarray, valid: np.ndarray, P: int) -> np.ndarray:
    """Autocovariance (lags 0..<=P) of one block series' smoothed, pre-whitened spectrum."""
    valid = np.asarray(valid, dtype=bool) & np.isfinite(x)
    n = int(np.count_nonzero(valid))
    if n < 10:
        s = float(np.sqrt(np.mean(np.where(valid, x, 0.0)[valid] ** 2))) if n else 1.0
        return np.array([max(s, 1e-12) ** 2])
    xv = np.where(valid, x, 0.0)
    xv = np.where(valid, xv - xv[valid].mean(), 0.0)
    # gusts: winsorised at 4 robust sigma for the spectrum (their weight is the fit's Huber's)
    mad = 1.4826 * np.median(np.abs(xv[valid]))
    lim = 4.0 * max(mad, 0.25 * float(np.std(xv[valid])), 1e-300)
    xv = np.clip(xv, -lim, lim)
    P = int(min(P, max(1, n // MIN_ROWS_PER_LAG)))
    nfft = 1 << int(np.ceil(np.log2(2 * xv.size)))
    # pre-whitening by a short autoregression (order by BIC) keeps the lag window's leakage
    # from the strong slow turbulence out of the weak fast part of the spectrum
    g_raw = np.fft.irfft(np.abs(np.fft.rfft(xv, nfft)) ** 2, nfft)[: PREWHITEN + 1] / n
    if g_raw[0] <= 0:
        return np.array([1e-24])
    a0 = _levinson_bic(g_raw, n)
    a0f = np.concatenate([[1.0], -a0])
    y = np.convolve(xv, a0f)[: xv.size]
    Y = np.fft.rfft(y, nfft)
    gy = np.fft.irfft(np.abs(Y) ** 2, nfft)[: P + 1] / n  # biased: a non-negative spectrum
    u = np.arange(P + 1) / (P + 1.0)
    w = np.where(u <= 0.5, 1.0 - 6.0 * u**2 + 6.0 * u**3, 2.0 * (1.0 - u) ** 3)  # Parzen
    gw = np.zeros(nfft)
    gw[: P + 1] = gy * w
    gw[nfft - P :] = (gy * w)[1:][::-1]
    Sy = np.maximum(np.fft.rfft(gw).real, 0.0)
    A0 = np.fft.rfft(a0f, nfft)
    Sx = Sy / np.maximum(np.abs(A0) ** 2, 1e-12)
    g = np.fft.irfft(Sx, nfft)[: P + 1]
    if g[0] <= 0:
        return np.array([1e-24])
    return g


def levinson_filters(g: np.ndarray) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """(phi of order P, transient rows (P+1, P+1), sqrt innovation variance per order 0..P) of
    the stationary process with autocovariance g[0..P] (Levinson-Durbin)."""
    g = np.array(g, dtype=float)
    P = g.size - 1
    g[0] *= 1.0 + 1e-6  # conditioning
    tri = np.zeros((P + 1, P + 1))
    tri[0, 0] = 1.0
    var = np.zeros(P + 1)
    var[0] = g[0]
    a = np.zeros(0)
    v = g[0]
    for p in range(1, P + 1):
        k = (g[p] - (a @ g[p - 1 : 0 : -1] if a.size else 0.0)) / v
        if not np.isfinite(k) or abs(k) >= 1.0:
            P = p - 1
            tri, var = tri[: P + 1, : P + 1], var[: P + 1]
            break
        a = np.concatenate([a - k * a[::-1], [k]]) if a.size else np.array([k])
        v = v * (1.0 - k * k)
        var[p] = v
        # row p: e_p = x_p - sum_l a_l x_{p-1-l}
        tri[p, p] = 1.0
        tri[p, :p] = -a[::-1]
    phi = -tri[P, :P][::-1].copy() if P > 0 else np.zeros(0)
    return phi, tri, np.sqrt(np.maximum(var, 1e-300))


def _levinson_bic(g, n):
    """Coefficients of the autoregression of order <= len(g)-1 with the smallest BIC."""
    best, best_bic = np.zeros(0), n * np.log(g[0])
    a = np.zeros(0)
    v = g[0]
    for p in range(1, g.size):
        k = (g[p] - (a @ g[p - 1 : 0 : -1] if a.size else 0.0)) / v
        if not np.isfinite(k) or abs(k) >= 1.0:
            break
        a = np.concatenate([a - k * a[::-1], [k]]) if a.size else np.array([k])
        v = v * (1.0 - k * k)
        if v <= 0:
            break
        bic = n * np.log(v) + p * np.log(n)
        if bic < best_bic:
            best_bic, best = bic, a.copy()
    return best


def whiten_runs(
    x: np.ndarray,
    valid: np.ndarray,
    run: np.ndarray,
    phi: list[np.ndarray],
    tri: np.ndarray,
    scale: np.ndarray,
) -> np.ndarray:
    """Prediction errors / sigma of a block series (1-D or (n, k)): rows with at least P valid
    predecessors by the order-P filter, the first rows of every run by the transient rows of
    ``tri`` (lower orders), invalid rows zero."""
    x = np.asarray(x, dtype=float)
    one = x.ndim == 1
    X = x[:, None] if one else x
    v = np.asarray(valid, dtype=bool)
    Xz = np.where(v[:, None], X, 0.0)
    P = phi.size
    n = Xz.shape[0]
    if P and n <= P and v.all() and run[0] == 0:
        # a short piece from its start (locate's segments): all rows are transient
        Y = (tri[:n, :n] / scale[:n, None]) @ Xz
        return Y[:, 0] if one else Y
    if P:
        # the order-P filter by FFT (all columns at once); the transient rows are redone below
        nfft = 1 << int(np.ceil(np.log2(n + P + 1)))
        B = np.fft.rfft(np.concatenate([[1.0], -phi]), nfft)
        Y = np.fft.irfft(np.fft.rfft(Xz, nfft, axis=0) * B[:, None], nfft, axis=0)[:n] / scale[P]
    else:
        Y = Xz / scale[0]
    if P:
        # transient rows: j < P valid rows before them in their run
        starts = np.flatnonzero(v & (run == 0))
        for s0 in starts:
            m = 1
            while m < P and s0 + m < v.size and v[s0 + m]:
                m += 1
            T = tri[:m, :m] / scale[:m, None]
            Y[s0 : s0 + m] = T @ Xz[s0 : s0 + m]
    Y[~v] = 0.0
    return Y[:, 0] if one else Y


def _inflation(e, rv, s, block_s=1.0):
    """Variance ratio of sums of M consecutive whitened rows to M (the largest over AGG_S
    seconds), where it exceeds 1 by more than 3 standard errors of its estimate; 1 otherwise."""
    z = np.where(rv, e / max(s, 1e-300), 0.0)
    # gusts: the same robust clipping as the fit's Huber weights
    z = np.clip(z, -3.0, 3.0)
    base = float(np.mean(z[rv] ** 2)) if np.any(rv) else 1.0
    out = 1.0
    for sec in AGG_S:
        m = max(2, int(round(sec / block_s)))
        nagg = rv.size // m
        if nagg < 12:
            continue
        zz = z[: nagg * m].reshape(nagg, m)
        cnt = rv[: nagg * m].reshape(nagg, m).sum(1)
        ok = cnt >= 0.75 * m
        if np.count_nonzero(ok) < 12:
            continue
        sums = zz.sum(1)[ok]
        ratio = float(np.mean(sums**2) / np.mean(cnt[ok])) / max(base, 1e-12)
        if ratio > 1.0 + 3.0 * np.sqrt(2.0 / np.count_nonzero(ok)):
            out = max(out, ratio)
    return float(min(out, MAX_INFLATION))


class FoldGram:
    """Gram matrices of whitened columns and residual per fold: G_f = J_f'J_f, b_f = J_f'r_f,
    c_f = r_f'r_f. Any column subset is fitted on all folds but f and scored on f from these."""

    def __init__(
        self,
        Jw: np.ndarray,
        rw: np.ndarray,
        fold_of_row: np.ndarray,
        nfolds: int,
        prior_precision: np.ndarray,
        channel_of_row: np.ndarray | None = None,
    ) -> None:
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

    def fit(self, idx: Sequence[int], exclude: int | None = None) -> tuple[np.ndarray, float, np.ndarray]:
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

    def channel_chi2(self, idx: Sequence[int], d: np.ndarray) -> np.ndarray:
        """chi^2 per residual channel after moving the columns idx by d (all folds)."""
        idx = list(idx)
        if not idx:
            return self.cc.copy()
        return np.array(
            [
                self.cc[c] + 2.0 * self.bc[c][idx] @ d + d @ self.Gc[c][np.ix_(idx, idx)] @ d
                for c in range(self.cc.size)
            ]
        )

    def refit(
        self, Jw: np.ndarray, rw: np.ndarray, idx: Sequence[int], channel_of_row: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """(chi2, chi2 per channel) of another whitened residual rw (rows outside the folds
        zero) with the columns idx fitted, from this Gram's matrices (same columns and rows)."""
        idx = list(idx)
        J = Jw[:, idx]
        b = J.T @ rw
        G = self.Gt[np.ix_(idx, idx)]
        d = -np.linalg.solve(G + np.diag(self.prior[idx]), b)
        chi2 = float(rw @ rw + 2.0 * b @ d + d @ G @ d)
        per = None
        if self.Gc is not None:
            per = np.zeros(self.cc.size)
            for c in range(per.size):
                m = channel_of_row == c
                bc = J[m].T @ rw[m]
                per[c] = rw[m] @ rw[m] + 2.0 * bc @ d + d @ self.Gc[c][np.ix_(idx, idx)] @ d
        return chi2, per

    def cv(self, idx: Sequence[int]) -> tuple[float, np.ndarray]:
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


def _selected_pivot(mu: float, z: float, c: float) -> float:
    """P(Z <= z | |Z| >= c) for Z ~ N(mu, 1) and z >= c >= 0 (tails summed, never differenced
    near 1, so it stays accurate many sigma out)."""
    from scipy.special import ndtr  # the standard normal CDF

    below = ndtr(-c - mu)  # the selected region under -c
    above_c = ndtr(mu - c)
    if mu > 0.5 * (z + c):
        between = ndtr(z - mu) - ndtr(c - mu)
    else:
        between = above_c - ndtr(mu - z)
    total = below + above_c
    if total <= 0.0:
        return 0.0 if mu > z else 1.0
    return float(min(1.0, max(0.0, (below + between) / total)))


def selection_interval(z: float, c: float, level: float = 0.95) -> tuple[float, float]:
    """Confidence interval (in sigma units) for the mean of a unit Gaussian estimate ``z`` that
    was only reported because |z| >= ``c``: the truncated-Gaussian pivot of selective inference
    (Lee, Sun, Sun & Taylor 2016, Ann. Stat. 44, Eq. 5.1 for one selected statistic). An effect
    named just past its threshold was named because the noise pushed it up; its plain
    estimate +- 1.96 then covers the truth far less often than stated. Far past the threshold the
    interval is z +- 1.96; at the threshold it reaches towards zero. ``c`` = 0: no selection."""
    from scipy.optimize import brentq

    z = float(z)
    c = max(0.0, float(c))
    if z < 0.0:
        lo, hi = selection_interval(-z, c, level)
        return -hi, -lo
    c = min(c, z)  # an estimate reported below the threshold was not selected by it
    a = 0.5 * (1.0 - level)
    lo_mu, hi_mu = z - 40.0, z + 10.0

    def solve(q: float) -> float:
        f = lambda mu: _selected_pivot(mu, z, c) - q  # noqa: E731 - decreasing in mu
        if f(lo_mu) < 0.0:
            return lo_mu
        if f(hi_mu) > 0.0:
            return hi_mu
        return float(brentq(f, lo_mu, hi_mu, xtol=1e-6))

    return solve(1.0 - a), solve(a)
