"""Welch spectra for the calibration's checks and the diagnosis, in numpy: importing
scipy.signal costs 1.5-3 s of CPU (scipy 1.17), more than every spectrum a command computes, and
its welch detrends each segment in a Python loop. ``tests/test_twins.py`` holds it to scipy's."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def welch_linear(x: npt.ArrayLike, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """(f, P): ``scipy.signal.welch(x, fs, nperseg=nperseg, detrend="linear")`` along the last
    axis of x (Hann window, half overlap, one-sided density: x's unit² per Hz, f in Hz), with
    every segment detrended at once. ``nperseg`` must not exceed x's length."""
    x = np.ascontiguousarray(x, dtype=float)
    if nperseg > x.shape[-1]:
        raise ValueError(f"nperseg {nperseg} is longer than the series ({x.shape[-1]} samples)")
    step = nperseg - nperseg // 2
    seg = np.lib.stride_tricks.sliding_window_view(x, nperseg, axis=-1)[..., ::step, :]
    tc = np.arange(nperseg) - 0.5 * (nperseg - 1)  # the least-squares line through each segment
    seg = seg - seg.mean(axis=-1, keepdims=True) - (seg @ tc / (tc @ tc))[..., None] * tc
    win = 0.5 + 0.5 * np.cos(np.linspace(-np.pi, np.pi, nperseg + 1))[:-1]  # periodic Hann, as scipy
    F = np.fft.rfft(seg * win, axis=-1)
    P = (F.real**2 + F.imag**2).mean(axis=-2) / (fs * (win @ win))
    P[..., 1 : -1 if nperseg % 2 == 0 else None] *= 2.0  # one-sided: all but DC (and Nyquist)
    return np.fft.rfftfreq(nperseg, 1.0 / fs), P


__all__ = ["welch_linear"]
