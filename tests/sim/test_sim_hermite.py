"""The simulator's numpy interpolation and attitude helpers against scipy's own (the independent
reference: scipy.interpolate, scipy.spatial.transform.Rotation, scipy.fft), on random data and on
the default built-in flight, whose streams and truth must stay equal to 1e-9 relative."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest
from scipy.fft import irfft, next_fast_len, rfft
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator
from scipy.spatial.transform import Rotation

from wind_node.analysis.sim import aircraft, atmosphere, get_scenario, simulate
from wind_node.analysis.sim.aircraft import quat_euler_zyx, quat_matrix, quat_rotvec, rotate
from wind_node.analysis.sim.atmosphere import fast_len_real
from wind_node.analysis.sim.hermite import HermiteSpline, pchip

RTOL = 1e-12
simulate_module = importlib.import_module("wind_node.analysis.sim.simulate")


def _close(got: np.ndarray, want: np.ndarray, rtol: float = RTOL) -> None:
    """Equal to ``rtol`` of the larger of the value and the array's scale (zeros stay zeros);
    NaN where the reference has NaN."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    assert np.array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(want)
    scale = np.max(np.abs(want[ok])) if ok.any() else 1.0
    assert np.all(np.abs(got[ok] - want[ok]) <= rtol * np.maximum(np.abs(want[ok]), scale))


def _knots(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.cumsum(rng.random(n) + 0.01) * rng.choice([1e-3, 1.0, 1e4])
    y = rng.standard_normal(n) * rng.choice([1.0, 1e5])
    if n > 3:  # flat pieces and sign changes: PCHIP's special cases
        y[rng.integers(0, n, 2)] = 0.0
        y[rng.integers(0, n - 1)] = y[rng.integers(0, n)]
    return x, y


def _where(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    span = x[-1] - x[0]
    return np.concatenate([rng.uniform(x[0] - 0.1 * span, x[-1] + 0.1 * span, 300), x, [np.nan]])


def test_hermite_spline_equals_scipys_cubic_hermite_spline() -> None:
    rng = np.random.default_rng(1)
    for n in list(range(2, 12)) + [40, 200]:
        x, y = _knots(rng, n)
        d = rng.standard_normal(n) * np.std(y)
        ref, got = CubicHermiteSpline(x, y, d), HermiteSpline(x, y, d)
        xe = _where(x, rng)
        for nu in (0, 1):
            _close(got(xe, nu), ref(xe, nu))
    # a known answer: the cubic through (0, 0), (1, 1) with slopes 0, 0 is 3s² − 2s³
    s = np.linspace(0, 1, 11)
    assert np.allclose(HermiteSpline([0, 1], [0, 1], [0, 0])(s), 3 * s**2 - 2 * s**3, atol=1e-15)
    with pytest.raises(ValueError):
        HermiteSpline([0, 1, 1], [0, 1, 2], [0, 0, 0])


def test_pchip_equals_scipys_pchip_interpolator() -> None:
    rng = np.random.default_rng(2)
    for n in list(range(2, 12)) + [40, 200]:
        x, y = _knots(rng, n)
        xe = _where(x, rng)
        for extrapolate in (True, False):
            ref, got = PchipInterpolator(x, y, extrapolate=extrapolate), pchip(x, y, extrapolate)
            for nu in (0, 1):
                _close(got(xe, nu), ref(xe, nu))
    # monotone data stays monotone (the point of PCHIP)
    v = pchip([0.0, 1.0, 2.0, 3.0], [0.0, 0.1, 5.0, 5.1])(np.linspace(0, 3, 301))
    assert np.all(np.diff(v) >= 0)


def test_fft_length_and_numpy_fft_equal_scipys() -> None:
    for n in list(range(1, 5001)) + [123457, 1000003, 987654321]:
        assert fast_len_real(n) == next_fast_len(n, real=True)
    rng = np.random.default_rng(3)
    for n in (fast_len_real(k) for k in (999, 54321, 300001)):
        w = rng.standard_normal(n)
        h = rng.random(n // 2 + 1)
        _close(np.fft.rfft(w), rfft(w))
        _close(np.fft.irfft(np.fft.rfft(w) * h, n=n), irfft(rfft(w) * h, n=n))


def _quats(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random rotations of every size (small ones too), either sign, not normalised."""
    rv = rng.standard_normal((n, 3)) * rng.choice([1e-7, 1e-4, 1e-3, 0.1, 1.0, 3.0], (n, 1))
    q = Rotation.from_rotvec(rv).as_quat() * rng.choice([-1.0, 1.0], (n, 1))
    return q * rng.uniform(0.5, 2.0, (n, 1))


def test_attitude_helpers_equal_scipys_rotation() -> None:
    rng = np.random.default_rng(4)
    q = _quats(rng, 5000)
    R = Rotation.from_quat(q)
    M = quat_matrix(q)
    _close(M.transpose(2, 0, 1), R.as_matrix())
    v = rng.standard_normal((3, q.shape[0]))
    L = np.array([3.5, -3.0, 1.0])
    _close(rotate(M, v), R.apply(v.T).T)
    _close(rotate(M, v, inverse=True), R.inv().apply(v.T).T)
    _close(rotate(M, L), R.apply(L).T)
    unit = R.as_quat(canonical=False)
    _close(quat_euler_zyx(unit), R.as_euler("ZYX"))
    _close(quat_rotvec(unit), R.as_rotvec())
    # known answers: a heading of 90° turns north (x) into east (y); a 0.3 rad roll's rotvec
    q90 = aircraft.quat_zyx(np.array([math.pi / 2]), np.zeros(1), np.zeros(1))
    assert np.allclose(rotate(quat_matrix(q90), [1.0, 0.0, 0.0])[:, 0], [0, 1, 0], atol=1e-15)
    qr = aircraft.quat_zyx(np.zeros(1), np.zeros(1), np.array([0.3]))
    assert np.allclose(quat_rotvec(qr), [[0.3, 0.0, 0.0]], atol=1e-15)
    assert np.allclose(quat_euler_zyx(qr), [[0.0, 0.0, 0.3]], atol=1e-15)


class _ScipyAttitude:
    """What the simulator's attitude was before: a Rotation per state (the reference run)."""

    @staticmethod
    def matrix(q: np.ndarray) -> Rotation:
        return Rotation.from_quat(q)

    @staticmethod
    def rotate(R: Rotation, v: np.ndarray, inverse: bool = False) -> np.ndarray:
        return np.atleast_2d(R.apply(np.asarray(v).T, inverse=inverse)).T

    @staticmethod
    def euler(q: np.ndarray) -> np.ndarray:
        return Rotation.from_quat(q).as_euler("ZYX")

    @staticmethod
    def rotvec(q: np.ndarray) -> np.ndarray:
        return Rotation.from_quat(q).as_rotvec()


def test_default_flight_equals_the_flight_flown_with_scipy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The built-in flight of ``windcomp run`` (demo, seed 0), flown with the numpy helpers and
    again with scipy's CubicHermiteSpline, PchipInterpolator, Rotation and next_fast_len in
    their place: every stream and truth column equal to 1e-9 of its scale (measured ~2e-14)."""
    mine = simulate(get_scenario("demo", seed=0))
    monkeypatch.setattr(aircraft, "HermiteSpline", CubicHermiteSpline)
    monkeypatch.setattr(aircraft, "quat_matrix", _ScipyAttitude.matrix)
    monkeypatch.setattr(aircraft, "rotate", _ScipyAttitude.rotate)
    monkeypatch.setattr(simulate_module, "rotate", _ScipyAttitude.rotate)
    monkeypatch.setattr(aircraft, "quat_euler_zyx", _ScipyAttitude.euler)
    monkeypatch.setattr(aircraft, "quat_rotvec", _ScipyAttitude.rotvec)
    monkeypatch.setattr(
        atmosphere, "pchip", lambda x, y, extrapolate: PchipInterpolator(x, y, extrapolate=extrapolate)
    )
    monkeypatch.setattr(atmosphere, "fast_len_real", lambda n: next_fast_len(n, real=True))
    ref = simulate(get_scenario("demo", seed=0))  # a new Atmosphere: its profile is made anew
    assert ref.streams.keys() == mine.streams.keys()
    for s, cols in ref.streams.items():
        assert cols.keys() == mine.streams[s].keys()
        for k, want in cols.items():
            _close(mine.streams[s][k], want, 1e-9)
    assert ref.truth.keys() == mine.truth.keys()
    for k, want in ref.truth.items():
        _close(mine.truth[k], want, 1e-9)
