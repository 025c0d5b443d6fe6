"""Piecewise cubic Hermite interpolation in numpy, 1-D: scipy.interpolate's CubicHermiteSpline and
PchipInterpolator (the same coefficients, derivatives and evaluation order).

Written here only because importing scipy.interpolate costs ~1.3 s of CPU (it pulls in
scipy.special, .optimize, .linalg and numpy.f2py) in the child process that flies ``windcomp
run``'s built-in flight on a fresh install, the start's critical path.
``tests/sim/test_sim_hermite.py`` checks both against scipy's own.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


class HermiteSpline:
    """Cubic Hermite spline through (x[i], y[i]) with slopes dydx[i]; x strictly increasing.
    ``extrapolate``: outside [x[0], x[-1]] the end pieces' polynomials, else NaN."""

    def __init__(
        self, x: npt.ArrayLike, y: npt.ArrayLike, dydx: npt.ArrayLike, extrapolate: bool = True
    ) -> None:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        dydx = np.asarray(dydx, dtype=float)
        if x.ndim != 1 or x.size < 2 or y.shape != x.shape or dydx.shape != x.shape:
            raise ValueError("x, y and dydx must be 1-D arrays of one length >= 2")
        dx = np.diff(x)
        if not (np.all(np.isfinite(x)) and np.all(dx > 0)):
            raise ValueError("x must be finite and strictly increasing")
        slope = np.diff(y) / dx
        t = (dydx[:-1] + dydx[1:] - 2 * slope) / dx
        # power-basis coefficients of each piece in s = x - x[i], highest power first
        self.c = np.stack((t / dx, (slope - dydx[:-1]) / dx - t, dydx[:-1], y[:-1]))
        self.x = x
        self.extrapolate = bool(extrapolate)

    def __call__(self, x: npt.ArrayLike, nu: int = 0) -> np.ndarray:
        """Value (nu 0) or first derivative (nu 1) at x."""
        xs = np.asarray(x, dtype=float)
        i = np.clip(np.searchsorted(self.x, xs, side="right") - 1, 0, self.x.size - 2)
        s = xs - self.x[i]
        c0, c1, c2, c3 = self.c[:, i]
        # summed from the constant term up, as scipy's PPoly does (equal to the last bit)
        if nu == 0:
            s2 = s * s
            out = c3 + c2 * s + c1 * s2 + c0 * (s2 * s)
        elif nu == 1:
            out = c2 + c1 * s * 2.0 + c0 * (s * s) * 3.0
        else:
            raise ValueError("nu must be 0 or 1")
        if not self.extrapolate:
            out = np.where((xs >= self.x[0]) & (xs <= self.x[-1]), out, np.nan)
        return out


def _pchip_end(h0: float, h1: float, m0: float, m1: float) -> float:
    # one-sided three-point estimate, limited to keep the shape (Moler, pchiptx.m)
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    if np.sign(d) != np.sign(m0):
        return 0.0
    if np.sign(m0) != np.sign(m1) and abs(d) > 3.0 * abs(m0):
        return 3.0 * m0
    return d


def pchip(x: npt.ArrayLike, y: npt.ArrayLike, extrapolate: bool = True) -> HermiteSpline:
    """The shape-preserving PCHIP interpolant (Fritsch–Butland slopes) of y(x), as
    scipy.interpolate.PchipInterpolator."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 1 or x.size < 2 or y.shape != x.shape:
        raise ValueError("x and y must be 1-D arrays of one length >= 2")
    hk = np.diff(x)
    mk = np.diff(y) / hk
    if x.size == 2:  # two points: the straight line
        return HermiteSpline(x, y, np.array([mk[0], mk[0]]), extrapolate)
    smk = np.sign(mk)
    flat = (smk[1:] != smk[:-1]) | (mk[1:] == 0) | (mk[:-1] == 0)
    w1 = 2 * hk[1:] + hk[:-1]
    w2 = hk[1:] + 2 * hk[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        whmean = (w1 / mk[:-1] + w2 / mk[1:]) / (w1 + w2)
    dk = np.zeros_like(y)
    dk[1:-1] = np.where(flat, 0.0, 1.0 / np.where(flat, 1.0, whmean))
    dk[0] = _pchip_end(hk[0], hk[1], mk[0], mk[1])
    dk[-1] = _pchip_end(hk[-1], hk[-2], mk[-1], mk[-2])
    return HermiteSpline(x, y, dk, extrapolate)
