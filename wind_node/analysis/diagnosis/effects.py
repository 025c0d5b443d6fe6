"""The contract's list of installation effects, each as the installation parameter(s) it changes.

An effect is a small set of scalar parameters of :class:`Installation` (EFFECT_IDs of
INTERFACE.md, "The mismatch diagnosis report"). For each scalar the registry gives the finite-
difference step, the plausible size of a missing effect (used to judge identifiability: a parameter
whose standard error from the data exceeds a third of it cannot be named) and its physical bounds.
``humidity`` is a switch (``moist_air`` false -> true): its single "parameter" is the fraction of
the switch, fitted continuously and applied as the switch.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from wind_node.physics.installation import STATIC_ERROR_SLOPE_MAX as SLOPE_MAX

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation

EFFECT_IDS = (
    "static_source_error",
    "static_pressure_sideslip",
    "static_pressure_attack",
    "upwash",
    "sidewash",
    "alpha_offset",
    "beta_offset",
    "lever_arm",
    "pressure_delay",
    "heading_offset",
    "stagnation_loss",
    "temperature_recovery",
    "humidity",
)


@dataclass(frozen=True)
class Param:
    """One scalar of an effect: ``field`` of Installation (``index`` into a tuple field or None)."""

    name: str  # label in the report, e.g. "static_error_beta_poly[2]"
    field: str
    index: int | None
    step: float  # finite-difference half step (parameter units)
    scale: float  # plausible size of a missing effect (parameter units)
    unit: str
    lo: float = -math.inf  # bounds of the parameter's total value (Installation.validate)
    hi: float = math.inf


@dataclass(frozen=True)
class Effect:
    id: str
    params: tuple
    title: str  # words for the summary

    @property
    def switch(self) -> bool:
        return self.id == "humidity"


def _p(name, field, index, step, scale, unit, lo=-math.inf, hi=math.inf):
    return Param(name, field, index, step, scale, unit, lo, hi)


EFFECTS = {
    # c0 (constant) and c1 (slope in q_c): the two a flight without a tower fly-by can tell apart
    "static_source_error": Effect(
        "static_source_error",
        (
            _p("static_error_poly[0]", "static_error_poly", 0, 10.0, 60.0, "Pa"),
            _p("static_error_poly[1]", "static_error_poly", 1, 0.005, 0.04, "-", -SLOPE_MAX, SLOPE_MAX),
        ),
        "static source error (in dynamic pressure)",
    ),
    "static_pressure_sideslip": Effect(
        "static_pressure_sideslip",
        (
            _p("static_error_beta_poly[1]", "static_error_beta_poly", 1, 2.0, 10.0, "Pa/deg"),
            _p("static_error_beta_poly[2]", "static_error_beta_poly", 2, 0.5, 2.0, "Pa/deg^2"),
        ),
        "static pressure error in sideslip",
    ),
    "static_pressure_attack": Effect(
        "static_pressure_attack",
        (
            _p("static_error_alpha_poly[1]", "static_error_alpha_poly", 1, 2.0, 20.0, "Pa/deg"),
            _p("static_error_alpha_poly[2]", "static_error_alpha_poly", 2, 0.5, 5.0, "Pa/deg^2"),
        ),
        "static pressure error with angle of attack",
    ),
    "upwash": Effect(
        "upwash",
        (_p("alpha_gain", "alpha_gain", None, 0.01, 0.08, "-", 0.1, 10.0),),
        "upwash (angle-of-attack gain)",
    ),
    "sidewash": Effect(
        "sidewash",
        (_p("beta_gain", "beta_gain", None, 0.01, 0.08, "-", 0.1, 10.0),),
        "sidewash (sideslip gain)",
    ),
    "alpha_offset": Effect(
        "alpha_offset",
        (_p("alpha_offset_deg", "alpha_offset_deg", None, 0.05, 0.3, "deg", -20.0, 20.0),),
        "angle-of-attack offset",
    ),
    "beta_offset": Effect(
        "beta_offset",
        (_p("beta_offset_deg", "beta_offset_deg", None, 0.05, 0.3, "deg", -20.0, 20.0),),
        "sideslip offset",
    ),
    "lever_arm": Effect(
        "lever_arm",
        (
            _p("lever_arm[0]", "lever_arm", 0, 0.1, 1.0, "m", -50.0, 50.0),
            _p("lever_arm[1]", "lever_arm", 1, 0.1, 1.0, "m", -50.0, 50.0),
            _p("lever_arm[2]", "lever_arm", 2, 0.1, 1.0, "m", -50.0, 50.0),
        ),
        "probe lever arm",
    ),
    "pressure_delay": Effect(
        "pressure_delay",
        (_p("pressure_delay_s", "pressure_delay_s", None, 0.005, 0.05, "s", 0.0, 2.0),),
        "pressure delay behind the INS",
    ),
    "heading_offset": Effect(
        "heading_offset",
        (_p("heading_offset_deg", "heading_offset_deg", None, 0.05, 0.3, "deg", -30.0, 30.0),),
        "INS heading offset",
    ),
    "stagnation_loss": Effect(
        "stagnation_loss",
        (_p("stagnation_loss", "stagnation_loss", None, 0.1, 0.5, "-", 0.0, 3.5),),
        "stagnation (centre-port) loss off axis",
    ),
    "temperature_recovery": Effect(
        "temperature_recovery",
        (_p("temperature_recovery", "temperature_recovery", None, 0.01, 0.04, "-", 0.0, 1.2),),
        "temperature recovery factor",
    ),
    "humidity": Effect(
        "humidity",
        (_p("moist_air", "moist_air", None, 1.0, 1.0, "switch", 0.0, 1.0),),
        "moist air left out of TAS",
    ),
}


def value(inst: Installation, p: Param) -> float:
    v = getattr(inst, p.field)
    if p.field == "moist_air":
        return 1.0 if v else 0.0
    return float(v[p.index]) if p.index is not None else float(v)


def with_values(inst: Installation, changes: Iterable[tuple[Param, float]]) -> Installation:
    """Installation with parameters set: ``changes`` = [(Param, new value), ...].

    The switch ``moist_air`` is set true for a value >= 0.5. Not validated (finite differences
    may step just outside the physical range)."""
    tuples = {}
    plain = {}
    for p, v in changes:
        if p.field == "moist_air":
            plain["moist_air"] = bool(v >= 0.5)
        elif p.index is not None:
            cur = tuples.setdefault(p.field, list(getattr(inst, p.field)))
            cur[p.index] = float(v)
        else:
            plain[p.field] = float(v)
    plain.update({k: tuple(v) for k, v in tuples.items()})
    return inst.replace(**plain)


def shifted(inst: Installation, params: Sequence[Param], deltas: Sequence[float]) -> Installation:
    """Installation with each parameter moved by its delta from the current value."""
    return with_values(inst, [(p, value(inst, p) + d) for p, d in zip(params, deltas)])


def applicable(effect: Effect, inst: Installation) -> bool:
    """Whether the effect can be missing from this installation (moist air already on: no)."""
    if effect.id == "humidity":
        return not inst.moist_air
    return True
