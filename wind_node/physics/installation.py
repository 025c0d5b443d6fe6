"""Installation parameters of a probe/INS installation, as plain data.

Every field has the physical sense given in ../shared/INTERFACE.md ("Installation parameters"):
the simulator applies them forward, the estimator inverts them. Angles in degrees where the name
says ``_deg``; the flow-angle polynomials take indicated angles in degrees; the lever arm is in body
FRD axes (x forward, y right, z down), metres, probe relative to the INS reference point.

This module imports nothing of the project; ``wind_node.io.config`` reads and writes the YAML form.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from wind_node.physics.limits import LIMITS

FLOW_ANGLE_MODELS = ("k_factor", "aventech", "radome")
K_FACTOR_RANGE = (0.005, 1.0)  # K per degree: near 0 every angle is huge, above 1 all are ~0
STATIC_ERROR_MAX_PA = LIMITS['static_source_error'].hi  # |dps| anywhere in flight, Pa (the estimator's too)
# a static source error growing by this share of q_c or more: q_c = q_ci / (1 - c1) nears a pole
STATIC_ERROR_SLOPE_MAX = 0.5


@dataclass(frozen=True)
class Installation:
    """Aircraft installation of the gust probe and INS (see INTERFACE.md for each sign)."""

    lever_arm: tuple = (0.0, 0.0, 0.0)  # probe - INS, body FRD, m
    k_factor: tuple = (0.0789, 0.0001)  # K = k0 + k1*Ma, per degree (Mallaun Eq. 14)
    alpha_gain: float = 1.0  # alpha = gain*alpha_i + offset (upwash)
    alpha_offset_deg: float = 0.0  # epsilon_b
    beta_gain: float = 1.0  # beta = gain*beta_i + offset (sidewash)
    beta_offset_deg: float = 0.0  # eta_b
    static_error_poly: tuple = (0.0, 0.0, 0.0, 0.0)  # dps = sum c_i q_c^i, Pa
    static_error_beta_poly: tuple = (0.0, 0.0, 0.0)  # + sum b_i beta_i^i, beta_i in deg
    static_error_alpha_poly: tuple = (0.0, 0.0, 0.0)  # + sum a_i alpha_i^i, alpha_i in deg
    pressure_delay_s: float = 0.0  # probe pressures lag the INS by this, s
    heading_offset_deg: float = 0.0  # INS heading = true heading + offset
    stagnation_loss: float = 0.0  # q_ci = (q_c - dps)(1 - s(alpha_i^2 + beta_i^2)), rad
    temperature_recovery: float = 1.0  # T_total = T_s (1 + r (kappa-1)/2 Ma^2)
    flow_angle_model: str = "k_factor"  # k_factor | aventech | radome
    # Delene & Kruse Eqs. 1-3: [a0, a_alpha, a_beta, b0, b_alpha, b_beta, c0, c_alpha, c_beta]
    aventech_coefficients: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # NCAR radome form (extension): alpha_i = a0 + r_a (a1 + a2 Ma); beta_i = b0 + r_b (b1 + b2 Ma), deg
    radome_alpha: tuple = (0.0, 0.0, 0.0)
    radome_beta: tuple = (0.0, 0.0, 0.0)
    moist_air: bool = True  # gas constant and kappa of moist air in TAS (False: dry air)
    min_tas: float = 30.0  # below this TAS the sample is flagged invalid, m/s
    max_flow_angle_deg: float = 30.0  # |alpha| or |beta| above this is flagged invalid
    ins_max_gap_s: float = 0.1  # INS samples further apart than this are not interpolated across
    slow_max_gap_s: float = 2.0  # the same for temperature, humidity and position

    def replace(self, **changes: object) -> Installation:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> Installation:
        """Build from a parameter mapping; raises ValueError naming the first bad parameter."""
        known = {f.name: f for f in dataclasses.fields(cls)}
        kwargs = {}
        for key, value in d.items():
            if key not in known:
                continue  # other nodes' parameters may share the file
            default = known[key].default
            kwargs[key] = _coerce(key, value, default)
        inst = cls(**kwargs)
        inst.validate()
        return inst

    def validate(self) -> None:
        """Raise ValueError with a one-line reason for a missing or nonsensical parameter."""
        if self.flow_angle_model not in FLOW_ANGLE_MODELS:
            raise ValueError(
                f"flow_angle_model must be one of {', '.join(FLOW_ANGLE_MODELS)}, "
                f"not {self.flow_angle_model!r}"
            )
        for name, n in (
            ("lever_arm", 3),
            ("k_factor", 2),
            ("static_error_poly", 4),
            ("static_error_beta_poly", 3),
            ("static_error_alpha_poly", 3),
            ("aventech_coefficients", 9),
            ("radome_alpha", 3),
            ("radome_beta", 3),
        ):
            v = getattr(self, name)
            if len(v) != n:
                raise ValueError(f"{name} needs {n} numbers, got {len(v)}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            for x in vals:
                if isinstance(x, float) and not math.isfinite(x):
                    raise ValueError(f"{f.name} is not a finite number")
        if any(abs(x) > 50.0 for x in self.lever_arm):
            raise ValueError("lever_arm component over 50 m: check units (metres, body FRD)")
        if self.flow_angle_model == "k_factor":
            k0, k1 = self.k_factor
            lo, hi = K_FACTOR_RANGE
            if not all(lo <= k0 + k1 * ma <= hi for ma in (0.0, 1.0)):
                raise ValueError(
                    f"k_factor {list(self.k_factor)} gives K outside {lo}..{hi} per "
                    f"degree for Mach 0..1 (typical 0.06..0.09): flow angles would "
                    f"be nonsense"
                )
        # the angles' sensitivity to the pressure ratios, deg per unit dp/q_ci: at least what the
        # largest K allows (1/K_max), else an angle barely depends on its pressure (or alpha and
        # beta on the same one) and any flight's angles are the offsets
        least = 1.0 / K_FACTOR_RANGE[1]
        if self.flow_angle_model == "aventech":
            c = self.aventech_coefficients
            det = c[1] * c[5] - c[2] * c[4]
            if not abs(det) >= least * least:
                raise ValueError(
                    f"aventech_coefficients: alpha and beta do not follow the two pressures "
                    f"(a_alpha b_beta - a_beta b_alpha = {det:.3g} deg^2, under {least * least:g}: "
                    f"an angle independent of the pressures, or both of the same one)"
                )
        if self.flow_angle_model == "radome":
            for name, (_, s1, s2) in (("radome_alpha", self.radome_alpha), ("radome_beta", self.radome_beta)):
                ends = (s1, s1 + s2)  # the sensitivity at Mach 0 and 1 (linear between)
                if not (min(ends) >= least or max(ends) <= -least):
                    raise ValueError(
                        f"{name}: the angle's sensitivity to its pressure ratio ({s1:.3g} + "
                        f"{s2:.3g} Ma deg) comes below {least:g} deg or changes sign for Mach 0..1: "
                        f"the angle would not follow the pressures"
                    )
        if not (0.0 < self.max_flow_angle_deg <= 90.0):
            raise ValueError(
                f"max_flow_angle_deg {self.max_flow_angle_deg} outside (0, 90]: "
                f"every sample would be flagged"
            )
        if not (0.1 <= self.alpha_gain <= 10.0):
            raise ValueError(f"alpha_gain {self.alpha_gain} outside 0.1..10")
        if not (0.1 <= self.beta_gain <= 10.0):
            raise ValueError(f"beta_gain {self.beta_gain} outside 0.1..10")
        if abs(self.alpha_offset_deg) > 20 or abs(self.beta_offset_deg) > 20:
            raise ValueError("flow-angle offset over 20 degrees")
        if not (0.0 <= self.pressure_delay_s <= 2.0):
            raise ValueError(f"pressure_delay_s {self.pressure_delay_s} outside 0..2 s")
        if abs(self.heading_offset_deg) > 30:
            raise ValueError("heading_offset_deg over 30 degrees")
        # q_ci = (q_c - dps)(1 - s (alpha_i^2 + beta_i^2)) has a pole where the factor reaches 0:
        # it must lie beyond the largest flow angle (a hemispherical head: s ~ 2.25)
        worst = math.radians(self.max_flow_angle_deg) ** 2
        if not (0.0 <= self.stagnation_loss and self.stagnation_loss * worst < 1.0):
            raise ValueError(
                f"stagnation_loss {self.stagnation_loss} outside 0..{1.0 / worst:.3g}: the probe "
                f"would lose all of the dynamic pressure inside max_flow_angle_deg "
                f"({self.max_flow_angle_deg:g})"
            )
        if not (0.5 <= self.temperature_recovery <= 1.2):
            raise ValueError(
                f"temperature_recovery {self.temperature_recovery} outside 0.5..1.2 "
                f"(a recovery factor; typical 0.75..1)"
            )
        if not (0.0 < self.ins_max_gap_s <= 10.0) or not (0.0 < self.slow_max_gap_s <= 60.0):
            raise ValueError("ins_max_gap_s must be in (0, 10] s and slow_max_gap_s in (0, 60] s")
        if not (0.0 <= self.min_tas < 300.0):
            raise ValueError(f"min_tas {self.min_tas} outside 0..300 m/s")
        # q_c = q_ci + dps(q_c) has no solution as c1 nears 1 (q_c = q_ci / (1 - c1)); a
        # static source error that grows by half the dynamic pressure is no installation's
        if not abs(self.static_error_poly[1]) < STATIC_ERROR_SLOPE_MAX:
            raise ValueError(
                f"static_error_poly c1 {self.static_error_poly[1]:g}: a static source error "
                f"growing by half the dynamic pressure or more (|c1| < {STATIC_ERROR_SLOPE_MAX:g}; typical < 0.1)"
            )
        # a static error beyond 100 hPa anywhere in flight is no calibration (1e30: every sample
        # low_tas); only nonsense is refused: a fitted cubic may grow outside its flown range
        for name, poly, xs in (
            ("static_error_poly", self.static_error_poly, range(0, 10001, 250)),  # q_c, Pa
            ("static_error_beta_poly", self.static_error_beta_poly, range(-20, 21)),  # beta_i, deg
            ("static_error_alpha_poly", self.static_error_alpha_poly, range(-20, 21)),  # alpha_i, deg
        ):
            worst = max(abs(sum(c * float(x) ** i for i, c in enumerate(poly))) for x in xs)
            if not worst <= STATIC_ERROR_MAX_PA:
                raise ValueError(
                    f"{name} {list(poly)} reaches {worst:.3g} Pa in flight (over "
                    f"{STATIC_ERROR_MAX_PA:.0f} Pa): check units (Pa, q_c in Pa, angles in degrees)"
                )


# Not nodes.params.coerce_parameter: an installation file's numbers are all floats (an int is
# taken, a 400-digit one refused), lists are tuples, and physics imports nothing of the project.
def _coerce(key, value, default):
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{key} must be true or false, got {_short(value)}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{key} must be a string, got {_short(value)}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{key} must be a list of numbers, got {_short(value)}")
        out = []
        for x in value:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise ValueError(f"{key} must be a list of numbers, got {_short(value)}")
            out.append(_float(key, x))
        return tuple(out)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{key} must be a number, got {_short(value)}")
    return _float(key, value)


def _float(key, x):
    try:
        return float(x)
    except OverflowError:  # a 400-digit integer
        raise ValueError(f"{key}: number too large ({len(str(abs(x)))} digits)") from None


def _short(value, n=60):
    text = repr(value)
    return text if len(text) <= n else text[:n] + "..."
