"""What the recording is compared with, as a linear map from block channels to residual channels.

Three kinds of reference (``Reference.kind``):

- ``self`` (the default, "simulate the recording"): the flight is re-simulated with the
  recording's own INS trajectory, the installation file and the wind estimated from the recording
  under the usual constraints: the mean horizontal wind steady over a window (about 3 minutes,
  with a linear change in altitude where the window spans a height range), the mean vertical wind
  zero, the static pressure hydrostatic along the probe's altitude (p_red = p_s exp(int g dh /
  (R T)) constant over a window), the static temperature smooth in altitude. The residual channels are
  the recording's estimates minus that simulation: wind along and across the heading and up (m/s),
  static pressure (Pa), static temperature (K).
- ``simulation``: a given simulated recording of the same flight, processed with the same file;
  residual = the same projections applied to (recording - simulation).
- ``solution``: a stored solution of the same recording (NCAR's TASX, ATTACK, SSLIP, wind, ATX);
  residual = estimate - solution, no projection (same air, so no turbulence to remove).

Every residual is affine in the block channels, so the Jacobian of the residual with respect to an
installation parameter is the residual map applied to the Jacobian of the estimates: the window
means absorb exactly the same part of an effect as they absorb of the data (no bias from the
constraints, only a loss of the part of an effect that a steady wind could mimic).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from wind_node.physics.constants import DEG

UNITS = {
    "wind_along": "m/s",
    "wind_cross": "m/s",
    "wind_up": "m/s",
    "p_s": "Pa",
    "T_s": "K",
    "tas": "m/s",
    "alpha": "deg",
    "beta": "deg",
}
WORDS = {
    "wind_along": "along-heading wind",
    "wind_cross": "cross-heading wind",
    "wind_up": "vertical wind",
    "p_s": "static pressure",
    "T_s": "static temperature",
    "tas": "TAS",
    "alpha": "angle of attack",
    "beta": "sideslip",
}


class Projector:
    """Per-window least-squares removal of a constant (and a linear altitude term where the
    window's altitude span exceeds ``span_m``) from block vectors."""

    def __init__(self, wins: list, valid: np.ndarray, alt: np.ndarray, span_m: float) -> None:
        self.parts = []
        self.nb = valid.size
        for b0, b1 in wins:
            rows = np.flatnonzero(valid[b0:b1]) + b0
            if rows.size == 0:
                continue
            cols = [np.ones(rows.size)]
            h = alt[rows]
            hc = 0.0
            if rows.size > 4 and np.all(np.isfinite(h)) and np.ptp(h) > span_m:
                hc = float(np.mean(h))
                cols.append(h - hc)
            X = np.stack(cols, axis=1)
            Q, Rm = np.linalg.qr(X)
            self.parts.append((b0, b1, rows, Q, X, Rm, hc))

    def resid(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        y = np.zeros_like(x)
        for _b0, _b1, rows, Q, _X, _R, _hc in self.parts:
            xr = np.nan_to_num(x[rows])
            y[rows] = xr - Q @ (Q.T @ xr)
        return y

    def model_full(self, xb: np.ndarray, block_index: np.ndarray, h_sample: np.ndarray | None) -> np.ndarray:
        """The fitted window model of block vector ``xb`` evaluated at samples."""
        out = np.full(block_index.size, np.nan)
        for b0, b1, rows, Q, _X, Rm, hc in self.parts:
            coef = np.linalg.solve(Rm, Q.T @ np.nan_to_num(xb[rows]))
            sel = (block_index >= b0) & (block_index < b1)
            v = np.full(np.count_nonzero(sel), coef[0])
            if coef.size > 1:
                v = v + coef[1] * (h_sample[sel] - hc)
            out[sel] = v
        return out


class Reference:
    """Residual channels from block means of the estimator's columns."""

    def __init__(
        self,
        kind: str,
        channels: Sequence[str],
        heading: np.ndarray,
        valid: np.ndarray,
        *,
        wind_proj: Projector | None = None,
        p_proj: Projector | None = None,
        t_proj: Projector | None = None,
        p_scale: float | None = None,
        target: dict[str, np.ndarray] | None = None,
        note: str = "",
    ) -> None:
        self.kind = kind
        self.channels = tuple(channels)
        self.heading = np.nan_to_num(heading)
        self.valid = valid
        self.wind_proj = wind_proj
        self.p_proj = p_proj
        self.t_proj = t_proj
        self.p_scale = p_scale  # exp(Phi) per block: reduced pressure p_red back to Pa
        self.target = target or {}
        self.note = note
        self.units = {c: UNITS[c] for c in self.channels}

    def _d(self, bm, k, linear):
        x = np.nan_to_num(np.asarray(bm[k], dtype=float))
        if not linear and k in self.target:
            x = x - np.nan_to_num(self.target[k])
        return x

    def residual(self, bm: dict[str, np.ndarray], linear: bool = False) -> dict[str, np.ndarray]:
        """{channel: residual per block} (0 on invalid blocks). ``linear``: the map without the
        target (for differences of block means, i.e. Jacobians)."""
        out = {}
        sh, ch = np.sin(self.heading), np.cos(self.heading)
        if self.kind == "solution":
            du, dv = self._d(bm, "u", linear), self._d(bm, "v", linear)
            res = {
                "wind_along": du * sh + dv * ch,
                "wind_cross": du * ch - dv * sh,
                "tas": self._d(bm, "tas", linear),
                "alpha": self._d(bm, "alpha", linear) / DEG,
                "beta": self._d(bm, "beta", linear) / DEG,
                "T_s": self._d(bm, "T_s", linear),
            }
        else:
            ur = self.wind_proj.resid(self._d(bm, "u", linear))
            vr = self.wind_proj.resid(self._d(bm, "v", linear))
            res = {
                "wind_along": ur * sh + vr * ch,
                "wind_cross": ur * ch - vr * sh,
                "wind_up": self._d(bm, "w", linear),
            }
            if "p_red" in bm:
                ps = self._d(bm, "p_red", linear)
                res["p_s"] = self.p_proj.resid(ps) / self.p_scale
            res["T_s"] = self.t_proj.resid(self._d(bm, "T_s", linear))
        for c in self.channels:
            v = res[c]
            v[~self.valid] = 0.0
            out[c] = v
        return out

    def stack(self, res: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([res[c] for c in self.channels])
