"""What a flight can resolve: per effect of the contract's list, the smallest change this flight
would name.

A diagnosis that names nothing has said little until it says how large an installation error
could still hide in this air on these manoeuvres. For each effect the first-round fit (the
effect alone with every nuisance, on the file's residual, the noise model of the diagnosis)
gives each parameter's standard error sigma with the nuisances marginalised. The effect is named
only when its in-sample chi^2 gain passes ``tau_k = tau_in + tau_in_per (k - 1)`` (k kept
parameters) and each kept parameter's sigma is below a third of its plausible size (``_prune``).
A change of one parameter by delta makes a gain of at least (delta / sigma)^2 (the marginal sigma:
the effect's other parameters free), so with Gaussian noise a change of

    detectable = (sqrt(tau_k) + 1.28) sigma

passes the in-sample test in ~90 % of flights like this one (sqrt of the gain ~ N(delta/sigma, 1)).
The held-out tests make it somewhat larger; the grid (``tools/concealed_cases.py``) measures how
often a hidden change above it is named. A parameter the flight does not determine
(sigma > plausible / 3) has no detectable change at all. ``resolved``: a change of the effect's
plausible size would be named; ``sigma_too_large``: how many times smaller sigma would have to be
for that. It is a fact of this flight, not a recipe: flying the same programme twice as long changed
sigma by 0.71-1.32x in moderate air (8 flights, docs/diagnosis.md), since the nuisances grow with the
flight and the manoeuvres' count, not the legs' length, carries the signature; an effect that a
nuisance mimics needs the separating manoeuvre of ``identifiability``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.diagnosis import nuisance as NU
from wind_node.analysis.diagnosis.core import IDENTIFIABLE_RATIO

if TYPE_CHECKING:
    from wind_node.analysis.diagnosis.core import Diagnosis

Z90 = 1.2816  # one-sided 90 % quantile of the unit normal


@dataclass
class ParamResolution:
    """One parameter (units of ``effects.Param``)."""

    name: str
    unit: str
    plausible: float  # plausible size of a missing effect
    sigma: float  # standard error on this flight, nuisances marginalised (no model-error floor)
    detectable: float | None  # change named in ~90 % of such flights; None: not determined


@dataclass
class EffectResolution:
    effect: str
    params: list = field(default_factory=list)  # ParamResolution
    resolved: bool = False  # a change of the plausible size would be named
    sigma_too_large: float | None = None  # sigma / the sigma at which the plausible size is resolved


def detectable_change(sigma: float, threshold: float) -> float:
    """Change of a parameter whose in-sample chi^2 gain passes the naming ``threshold``
    (``Options.naming_threshold``) in ~90 % of flights with this ``sigma`` (same units as sigma)."""
    return (math.sqrt(threshold) + Z90) * sigma


def flight_resolution(d: Diagnosis) -> dict[str, EffectResolution]:
    """{EFFECT_ID: EffectResolution} for every effect the diagnosis could fit (after ``prepare``)."""
    cached = getattr(d, "_resolution", None)
    if cached is not None:
        return cached
    fg, _ = d._gram(d.r0)
    base = list(d.nuis_idx)
    out = {}
    for eid, cols in d.col_of.items():
        kept, _ = d._prune(fg, base, (eid,))
        sig = {}
        if kept:
            _, _, cov = fg.fit(base + kept)
            s = np.sqrt(np.maximum(np.diag(cov)[len(base) :], 0.0))
            sig = {j: float(v) for j, v in zip(kept, s)}
        # the ones the flight does not determine: their sigma alone with the nuisances
        for j in cols:
            if j not in sig:
                _, _, cov = fg.fit(base + [j])
                sig[j] = float(np.sqrt(max(cov[-1, -1], 0.0)))
        er = EffectResolution(eid)
        tau = d.opt.naming_threshold(max(len(kept), 1))
        for j in cols:
            p = d.meta[j][1]
            det = detectable_change(sig[j], tau) if j in kept else None
            er.params.append(ParamResolution(p.name, p.unit, float(p.scale), sig[j], det))
        er.resolved = any(pr.detectable is not None and pr.detectable <= pr.plausible for pr in er.params)
        if not er.resolved:
            # the sigma at which a plausible-size change is named: detected at 90 % and
            # determined (the identifiability rule), whichever asks more
            target = min(IDENTIFIABLE_RATIO, 1.0 / detectable_change(1.0, tau))
            er.sigma_too_large = min(pr.sigma / (target * pr.plausible) for pr in er.params)
        out[eid] = er
    d._resolution = out
    return out


def report_entry(d: Diagnosis) -> tuple[dict, list]:
    """(``resolution`` and ``cannot_tell`` of the JSON report): per effect its parameters'
    sigma, detectable change and plausible size, whether a plausible-size change would be named;
    and the effects this flight cannot tell at their plausible size, with the manoeuvre that shows
    each."""
    res = flight_resolution(d)
    table = {}
    cannot = []
    for eid, er in res.items():
        table[eid] = {
            "resolved": bool(er.resolved),
            "parameters": {
                pr.name: {
                    "sigma": _round(pr.sigma),
                    "detectable_change": None if pr.detectable is None else _round(pr.detectable),
                    "plausible_size": pr.plausible,
                    "unit": pr.unit,
                }
                for pr in er.params
            },
        }
        if not er.resolved:
            cannot.append(
                {
                    "effect": eid,
                    "sigma_too_large": round(er.sigma_too_large, 2),
                    "shows_in": NU.SHOWS_IN.get(eid, "its manoeuvre"),
                }
            )
    cannot.sort(key=lambda c: -c["sigma_too_large"])
    return table, cannot


def _round(x: float) -> float:
    return float(f"{x:.4g}")
