"""Atmospheric and sensor nuisances of the self reference: terms with priors, not residual.

The self reference assumes a steady mean wind per window and no mean vertical wind. Real air is
not that kind, so the fit carries, beside the installation effects, columns for what the
atmosphere and the sensors do (INTERFACE.md NUISANCE_ID), each with a Gaussian prior of its
plausible size, always fitted together with the effects (their uncertainty is marginalised into
the effects' sigma):

- ``mean_vertical_wind``: a slowly varying mean vertical wind, linear B-spline (hat functions)
  in time, knots every ``W_KNOT_S``, prior sigma ``W_PRIOR`` m/s per knot;
- ``wind_drift``: the mean horizontal wind changing in time, hat functions every
  ``DRIFT_KNOT_S`` in u and v (what the per-window constant leaves), prior ``DRIFT_PRIOR`` m/s;
- ``wind_shear``: a linear change of the horizontal wind with height over the whole flight,
  prior ``SHEAR_PRIOR`` m/s per km (the windows carry their own height term where they span one);
- ``gps_altitude_noise``: a slowly varying GPS altitude error, seen in the hydrostatic static
  pressure reference, hat functions every ``ALT_KNOT_S``, prior ``ALT_PRIOR`` m;
- ``turbulence`` and ``ins_velocity_noise``: in the noise model (``stats.NoiseModel``: the
  correlation of turbulence over many blocks as an effective number of samples); a slow INS
  velocity error makes the same signature as ``wind_drift`` / ``mean_vertical_wind`` and is
  named with them.

The priors are for the slow part only (periods of minutes): a manoeuvre of 10-60 s is faster
than any nuisance knot, which is what lets the flight separate an installation effect from the
air. Where it cannot (an angle-of-attack offset in level flight at one speed is a mean vertical
wind), ``identifiability`` says so and names the manoeuvre that would decide.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wind_node.physics.constants import G0, R_DRY

if TYPE_CHECKING:
    from wind_node.analysis.diagnosis.core import Diagnosis

NUISANCE_IDS = (
    "mean_vertical_wind",
    "wind_drift",
    "wind_shear",
    "turbulence",
    "gps_altitude_noise",
    "ins_velocity_noise",
)

W_KNOT_S, W_PRIOR = 120.0, 0.3
DRIFT_KNOT_S, DRIFT_PRIOR = 240.0, 0.5
SHEAR_PRIOR = 3.0  # m/s per km
ALT_KNOT_S, ALT_PRIOR = 240.0, 0.5
# a nuisance fitted beyond this many prior sigmas (RMS over its columns) is not the atmosphere:
# what it absorbs is left in the residual and reported
MAX_PRIOR_RATIO = 2.5

# a slow INS velocity error looks like these (named beside them)
ALIASES = {"mean_vertical_wind": ("ins_velocity_noise",), "wind_drift": ("ins_velocity_noise",)}


@dataclass(frozen=True)
class NParam:
    """One nuisance column: ``group`` a NUISANCE_ID, ``scale`` its prior sigma."""

    name: str
    group: str
    scale: float
    unit: str
    field: str = "nuisance"


def _hats(t, knot_s):
    t0, t1 = float(np.min(t)), float(np.max(t))
    k = max(2, int(math.ceil((t1 - t0) / knot_s)) + 1)
    knots = np.linspace(t0, t1, k)
    dk = knots[1] - knots[0] if k > 1 else 1.0
    return knots, [np.maximum(0.0, 1.0 - np.abs(t - c) / dk) for c in knots]


def columns(diag: Diagnosis) -> tuple[np.ndarray | None, list[NParam]]:
    """(matrix of nuisance columns in the residual space, [NParam]) for a self/simulation
    reference; (None, []) against a stored solution (same air on both sides)."""
    ref = diag.ref
    if ref.kind == "solution":
        return None, []
    nb = diag.blocks.nb
    bs = diag.blocks.block_s
    t = np.arange(nb) * bs
    zero = np.zeros(nb)
    keys = ("u", "v", "w", "p_red", "T_s")

    def col(**kw):
        bm = {k: kw.get(k, zero) for k in keys}
        return ref.stack(ref.residual(bm, linear=True))

    cols, meta = [], []
    _, hw = _hats(t, W_KNOT_S)
    for i, h in enumerate(hw):
        cols.append(col(w=h))
        meta.append(NParam(f"w_mean[{i}]", "mean_vertical_wind", W_PRIOR, "m/s"))
    _, hd = _hats(t, DRIFT_KNOT_S)
    for comp in ("u", "v"):
        for i, h in enumerate(hd):
            cols.append(col(**{comp: h}))
            meta.append(NParam(f"{comp}_drift[{i}]", "wind_drift", DRIFT_PRIOR, "m/s"))
    alt = np.asarray(diag.drv["alt"], dtype=float)
    okh = np.isfinite(alt) & ref.valid
    if np.count_nonzero(okh) > 10 and np.ptp(alt[okh]) > 20.0:
        hkm = np.where(okh, (alt - np.mean(alt[okh])) / 1000.0, 0.0)
        for comp in ("u", "v"):
            cols.append(col(**{comp: hkm}))
            meta.append(NParam(f"{comp}_shear", "wind_shear", SHEAR_PRIOR, "m/s per km"))
    if "p_s" in ref.channels:
        bm0 = diag.block_means(diag.ev.base)
        pred = np.nan_to_num(bm0["p_red"])
        T = np.nan_to_num(bm0["T_s"], nan=288.0)
        dpdh = pred * G0 / (R_DRY * np.maximum(T, 150.0))  # reduced pressure per metre
        _, ha = _hats(t, ALT_KNOT_S)
        for i, h in enumerate(ha):
            cols.append(col(p_red=dpdh * h))
            meta.append(NParam(f"gps_alt[{i}]", "gps_altitude_noise", ALT_PRIOR, "m"))
    if not cols:
        return None, []
    return np.stack(cols, axis=1), meta


# ------------------------------------------------------------------ what separates what
# the manoeuvre in which an effect shows and a slow nuisance cannot follow
SHOWS_IN = {
    "static_source_error": "speed changes at constant altitude (dynamic pressure changes in tens "
    "of seconds; a tower fly-by or a reference static pressure fixes the level)",
    "static_pressure_sideslip": "sideslip steps both ways",
    "static_pressure_attack": "pitch oscillations and speed changes",
    "upwash": "pitch oscillations (the angle of attack changes within seconds)",
    "sidewash": "yaw oscillations or sideslip steps",
    "alpha_offset": "speed changes at constant altitude (an angle-of-attack offset scales with "
    "TAS, a mean vertical wind does not) and turns both ways (the offset tilts "
    "into the horizontal wind with the bank)",
    "beta_offset": "reverse-heading legs close in time, at two speeds",
    "lever_arm": "rolls, turn entries and pitch/yaw oscillations (rotation rates)",
    "pressure_delay": "pitch and yaw oscillations (fast angle changes)",
    "heading_offset": "reverse-heading legs close in time and 360-degree turns",
    "stagnation_loss": "sideslip steps and yaw oscillations",
    "temperature_recovery": "speed changes at constant altitude",
    "humidity": "speed changes in moist air",
}
NUISANCE_SLOW = {
    "mean_vertical_wind": f"a mean vertical wind changes over minutes (knots every {W_KNOT_S:.0f} s)",
    "wind_drift": f"the mean wind drifts over minutes (knots every {DRIFT_KNOT_S:.0f} s)",
    "wind_shear": "wind shear changes with height only",
    "gps_altitude_noise": f"a GPS altitude error changes over minutes (knots every {ALT_KNOT_S:.0f} s)",
    "ins_velocity_noise": "a slow INS velocity error changes over minutes",
    "turbulence": "turbulence is uncorrelated with the manoeuvres; more repetitions average it out",
}


def separating(effect: str, alt: str) -> str:
    """Words: the manoeuvre that would tell ``effect`` from ``alt`` (an EFFECT_ID or NUISANCE_ID)."""
    if alt in NUISANCE_SLOW:
        return f"{SHOWS_IN.get(effect, 'its manoeuvre')}, repeated: {NUISANCE_SLOW[alt]}"
    a, b = SHOWS_IN.get(effect, effect), SHOWS_IN.get(alt, alt)
    return f"{a}; against {alt}: {b}"


def group_correlation(
    G: np.ndarray, e_idx: Sequence[int], g_idx: Sequence[int], other_idx: Sequence[int]
) -> float:
    """Largest canonical correlation of the columns e_idx with the columns g_idx (both after
    removing other_idx), from a whitened Gram matrix G (no priors: the shapes alone)."""
    e_idx, g_idx, other_idx = list(e_idx), list(g_idx), list(other_idx)
    if not e_idx or not g_idx:
        return 0.0

    def cond(a, b):
        if not other_idx:
            return G[np.ix_(a, b)]
        Goo = G[np.ix_(other_idx, other_idx)]
        reg = 1e-9 * max(np.trace(Goo), 1e-30) / max(len(other_idx), 1)
        Goi = np.linalg.solve(Goo + reg * np.eye(len(other_idx)), G[np.ix_(other_idx, b)])
        return G[np.ix_(a, b)] - G[np.ix_(a, other_idx)] @ Goi

    Gee, Ggg, Geg = cond(e_idx, e_idx), cond(g_idx, g_idx), cond(e_idx, g_idx)
    try:
        Le = np.linalg.cholesky(Gee + 1e-12 * np.trace(Gee) * np.eye(len(e_idx)))
        Lg = np.linalg.cholesky(Ggg + 1e-9 * max(np.trace(Ggg), 1e-30) / len(g_idx) * np.eye(len(g_idx)))
    except np.linalg.LinAlgError:
        return 0.0
    M = np.linalg.solve(Le, np.linalg.solve(Lg, Geg.T).T)
    s = np.linalg.svd(M, compute_uv=False)
    return float(min(1.0, s[0])) if s.size else 0.0
