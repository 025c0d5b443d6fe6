"""Named simulated flights: ``get_scenario(name, seed=..., duration_scale=..., **overrides)``.

The default truth installation is a Caravan-like boom probe under the left wing (Mallaun et al.
2015, the DLR Cessna 208B); values and their sources are listed in CARAVAN_INSTALLATION below.
``duration_scale`` shortens (or lengthens) every leg, hold and oscillation count for quick tests;
manoeuvre shapes (bank, amplitudes, periods) stay as flown.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from wind_node.analysis.sim import programme as P
from wind_node.analysis.sim.atmosphere import Atmosphere, Turbulence
from wind_node.analysis.sim.sensors import Noise
from wind_node.analysis.sim.simulate import SimConfig
from wind_node.physics.installation import Installation

# Caravan-like boom probe (values and sources):
CARAVAN_INSTALLATION = Installation(
    # probe 3.2 m ahead of the INS, 2.5 m to the left (under the LEFT wing: y < 0 in FRD),
    # 0.6 m below (z > 0): assumed geometry of the METPOD boom (Mallaun Sect. 3, Fig. 3)
    lever_arm=(3.2, -2.5, 0.6),
    k_factor=(0.0789, 0.0001),  # Mallaun Eq. 14 (Rosemount 858AJ)
    alpha_gain=0.78,  # Mallaun Sect. 4.2.1: alpha_NB = 0.78 alpha_i (clean configuration)
    alpha_offset_deg=2.5,  # Mallaun Sect. 4.2.1: epsilon_b about 2.5 deg
    beta_gain=1.04,  # Mallaun Sect. 4.2.3: beta_NB = 1.04 beta_i
    beta_offset_deg=0.3,  # assumed; eta_b of a few tenths (Mallaun Fig. 8)
    # Delta p_s = 30 + 0.09 q_c - 4e-6 q_c^2: about 100 Pa at 40 m/s and 270-330 Pa at 80 m/s
    # (Mallaun Sect. 4.1 / Delene & Kruse: static defects of 1-3 hPa); third-order form, c3 = 0
    static_error_poly=(30.0, 0.09, -4.0e-6, 0.0),
    # -150 Pa at beta_i = +7 deg, -10 Pa at -7 deg, 0 at 0: asymmetric (left-wing probe),
    # Mallaun Sect. 4.2.2, Fig. 6b, second-order polynomial
    static_error_beta_poly=(0.0, -10.0, -1.63),
    static_error_alpha_poly=(0.0, 0.0, 0.0),  # Mallaun: below the sensor uncertainty
    pressure_delay_s=0.0,  # Mallaun Sect. 5: no significant delays found
    heading_offset_deg=0.0,
    stagnation_loss=0.0,
    temperature_recovery=0.97,  # assumed Rosemount 102 housing recovery
    flow_angle_model="k_factor",
)


def _atm_calm(ground_alt: float = 580.0) -> Atmosphere:
    """Calm early-morning conditions for calibration (Mallaun Sect. 4.2.1), Oberpfaffenhofen-like
    ground at 580 m: light wind veering with height, weak turbulence."""
    return Atmosphere(
        p0=95200.0,
        T0=283.15,
        lapse_rate=-0.0065,
        ground_alt=ground_alt,
        rh=0.45,
        rh_gradient=-5e-5,
        wind_profile=(
            (ground_alt, 3.0, 240.0),
            (ground_alt + 500.0, 6.0, 250.0),
            (ground_alt + 3000.0, 9.0, 265.0),
        ),
        turbulence=Turbulence.isotropic(0.15, 200.0, "von_karman"),
    )


def scaled_count(x: float, scale: float, lo: int = 1) -> int:
    """x cycles (or steps) scaled by a programme's duration scale, at least lo."""
    return max(lo, int(round(x * scale)))


def scaled_s(x: float, scale: float, lo: float = 1.0) -> float:
    """x seconds scaled by a programme's duration scale, at least lo seconds."""
    return max(lo, x * scale)


def demo(duration_scale: float = 1.0) -> tuple[P.Programme, Atmosphere]:
    """About 3 minutes: level, a right turn, pitch and yaw oscillations, in light turbulence."""
    s = duration_scale
    segs = (
        P.level(scaled_s(40, s, 5)),
        P.turn(180.0, 25.0),
        P.level(scaled_s(15, s, 3)),
        P.pitch_osc(scaled_count(4, s, 3)),
        P.level(scaled_s(10, s, 3)),
        P.yaw_osc(scaled_count(3, s, 3)),
        P.level(scaled_s(10, s, 3)),
    )
    atm = Atmosphere(
        p0=101325.0,
        T0=290.15,
        ground_alt=0.0,
        rh=0.6,
        wind_profile=((0.0, 6.0, 250.0), (3000.0, 12.0, 260.0)),
        turbulence=Turbulence((0.6, 0.6, 0.4), (300.0, 300.0, 300.0)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=90.0, alt=1500.0), atm


def calibration(duration_scale: float = 1.0) -> tuple[P.Programme, Atmosphere]:
    """A 40-min calibration flight: reverses, sideslips, oscillations, turns, speeds, tower.

    After Mallaun Sect. 4–5 and Delene & Kruse Sect. 2: reverse headings at 60, 70 and 80 m/s,
    steady sideslip steps ±3, ±5, ±7° on both headings, pitch and yaw oscillations on both
    headings, 360° turns both ways, speed changes over 55–85 m/s and a
    tower fly-by at 30 m above the ground at three speeds; racetrack 2000 m above the ground.
    About 40 min at scale 1. Below scale 0.5 the racetrack height shrinks with the scale and the
    360° turns become 180° turns, so short test versions stay short."""
    s = duration_scale
    agl = 2000.0 if s >= 0.5 else max(250.0, 2000.0 * s / 0.5)
    full = 360.0 if s >= 0.5 else 180.0  # short versions: half circles
    g = 580.0
    leg = scaled_s(50, s, 8)
    segs = [P.level(scaled_s(30, s, 8))]
    for v in (60.0, 70.0, 80.0):
        segs += [P.speed(v, scaled_s(25, s, 8)), P.reverse(leg, 25.0)]
    segs += [
        P.speed(70.0, scaled_s(30, s, 8)),
        P.level(scaled_s(15, s, 5)),
        P.sideslip(hold_s=scaled_s(10, s, 8), between_s=scaled_s(8, s, 5)),
        P.turn(180.0, 25.0),
        P.level(scaled_s(15, s, 5)),
        P.sideslip(hold_s=scaled_s(10, s, 8), between_s=scaled_s(8, s, 5)),
        P.level(scaled_s(15, s, 5)),
        P.pitch_osc(scaled_count(10, s, 3)),
        P.level(scaled_s(15, s, 5)),
        P.turn(-180.0, 25.0),
        P.level(scaled_s(15, s, 5)),
        P.pitch_osc(scaled_count(10, s, 3)),
        P.level(scaled_s(15, s, 5)),
        P.yaw_osc(scaled_count(8, s, 3)),
        P.level(scaled_s(15, s, 5)),
        P.turn(180.0, 25.0),
        P.level(scaled_s(15, s, 5)),
        P.yaw_osc(scaled_count(8, s, 3)),
        P.level(scaled_s(15, s, 5)),
        P.turn(full, 25.0),
        P.level(scaled_s(15, s, 5)),
        P.turn(-full, 25.0),
        P.level(scaled_s(15, s, 5)),
        P.turn(full, 30.0),
        P.level(scaled_s(15, s, 5)),
        P.speed(85.0, scaled_s(40, s, 10)),
        P.level(scaled_s(15, s, 5)),
        P.speed(55.0, scaled_s(40, s, 10)),
        P.level(scaled_s(15, s, 5)),
        P.speed(70.0, scaled_s(30, s, 8)),
        P.level(scaled_s(10, s, 3)),
        P.descent(to_agl_m=30.0, rate_ms=10.0),
        P.speed(60.0, scaled_s(20, s, 8)),
        P.tower(scaled_s(40, s, 10)),
        P.turn(180.0, 30.0),
        P.speed(72.0, scaled_s(20, s, 8)),
        P.tower(scaled_s(40, s, 10)),
        P.turn(180.0, 30.0),
        P.speed(84.0, scaled_s(20, s, 8)),
        P.tower(scaled_s(40, s, 10)),
        P.speed(70.0, scaled_s(20, s, 8)),
        P.climb(dh_m=300.0, rate_ms=5.0),
        P.level(scaled_s(15, s, 5)),
    ]
    return P.Programme(segments=tuple(segs), tas=70.0, heading_deg=255.0, alt=g + agl), _atm_calm(g)


def level(duration_scale: float = 1.0) -> tuple[P.Programme, Atmosphere]:
    """A 5-minute straight and level leg at 70 m/s, 3000 m, light turbulence."""
    segs = (P.level(scaled_s(300, duration_scale, 10)),)
    atm = _atm_calm()
    atm = dataclasses.replace(atm, turbulence=Turbulence.isotropic(0.3, 300.0))
    return P.Programme(segments=segs, tas=70.0, heading_deg=0.0, alt=3000.0), atm


def turns(duration_scale: float = 1.0) -> tuple[P.Programme, Atmosphere]:
    """Coordinated 360° turns right and left at 20, 25 and 30° bank with level legs between."""
    s = duration_scale
    segs = (
        P.level(scaled_s(30, s, 5)),
        P.turn(360.0, 20.0),
        P.level(scaled_s(20, s, 5)),
        P.turn(-360.0, 25.0),
        P.level(scaled_s(20, s, 5)),
        P.turn(360.0, 30.0),
        P.level(scaled_s(20, s, 5)),
        P.turn(-360.0, 30.0),
        P.level(scaled_s(30, s, 5)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=0.0, alt=3000.0), _atm_calm()


def sideslip(duration_scale: float = 1.0) -> tuple[P.Programme, Atmosphere]:
    """Steady-sideslip steps ±3, ±5, ±7° on one heading, a 180° turn, and again."""
    s = duration_scale
    hold, betw = scaled_s(10, s, 8), scaled_s(8, s, 5)
    segs = (
        P.level(scaled_s(30, s, 5)),
        P.sideslip(hold_s=hold, between_s=betw),
        P.turn(180.0, 25.0),
        P.level(scaled_s(20, s, 5)),
        P.sideslip(hold_s=hold, between_s=betw),
        P.level(scaled_s(20, s, 5)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=250.0, alt=3000.0), _atm_calm()


def oscillations(duration_scale: float = 1.0) -> tuple[P.Programme, Atmosphere]:
    """Harmonic pitch (7 s, 3°) and yaw (10 s, ±4° sideslip) oscillations, Mallaun Sect. 5."""
    s = duration_scale
    segs = (
        P.level(scaled_s(30, s, 5)),
        P.pitch_osc(scaled_count(10, s, 3)),
        P.level(scaled_s(20, s, 5)),
        P.yaw_osc(scaled_count(10, s, 3)),
        P.level(scaled_s(20, s, 5)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=80.0, alt=3000.0), _atm_calm()


def tower(duration_scale: float = 1.0) -> tuple[P.Programme, Atmosphere]:
    """Tower fly-by: descent to 30 m above ground, low passes at 60, 72 and 84 m/s, climb out."""
    s = duration_scale
    g = 580.0
    segs = (
        P.level(scaled_s(20, s, 5)),
        P.descent(to_agl_m=30.0, rate_ms=5.0),
        P.speed(60.0, scaled_s(20, s, 8)),
        P.tower(scaled_s(40, s, 10)),
        P.turn(180.0, 20.0),
        P.speed(72.0, scaled_s(20, s, 8)),
        P.tower(scaled_s(40, s, 10)),
        P.turn(180.0, 20.0),
        P.speed(84.0, scaled_s(20, s, 8)),
        P.tower(scaled_s(40, s, 10)),
        P.speed(70.0, scaled_s(20, s, 8)),
        P.climb(dh_m=200.0, rate_ms=5.0),
        P.level(scaled_s(10, s, 5)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=255.0, alt=g + 300.0), _atm_calm(g)


def turbulence(duration_scale: float = 1.0) -> tuple[P.Programme, Atmosphere]:
    """A 6-minute leg in boundary-layer turbulence at 1800 m (von Kármán, σ ≈ 1 m/s, L 500 m).

    After Mallaun Sect. 5.3, Fig. 11: σ = 1.2/1.0/0.9 m/s along/across/vertical, for spectra."""
    segs = (P.level(scaled_s(360, duration_scale, 20)),)
    atm = Atmosphere(
        p0=101325.0,
        T0=295.15,
        ground_alt=0.0,
        rh=0.55,
        wind_profile=((0.0, 6.0, 270.0),),
        turbulence=Turbulence((1.2, 1.0, 0.9), (500.0, 500.0, 500.0), "von_karman"),
    )
    return P.Programme(segments=segs, tas=65.0, heading_deg=270.0, alt=1800.0), atm


_SCENARIOS = {
    "demo": demo,
    "calibration": calibration,
    "level": level,
    "turns": turns,
    "sideslip": sideslip,
    "oscillations": oscillations,
    "tower": tower,
    "turbulence": turbulence,
}


def list_scenarios() -> list[tuple[str, str]]:
    """Names of the scenarios with a one-line description each: [(name, description), ...]."""
    return [(k, (f.__doc__ or "").strip().splitlines()[0]) for k, f in _SCENARIOS.items()]


def _override(obj: Any, value: object, where: str) -> Any:
    """Replace a dataclass field value: a mapping merges into the current dataclass."""
    if isinstance(value, dict) and dataclasses.is_dataclass(obj):
        names = {f.name for f in dataclasses.fields(obj)}
        changes = {}
        for k, v in value.items():
            if k not in names:
                raise ValueError(f"{where}: unknown field {k!r}")
            cur = getattr(obj, k)
            if isinstance(v, dict) and dataclasses.is_dataclass(cur):
                changes[k] = _override(cur, v, f"{where}.{k}")
            else:
                changes[k] = tuple(v) if isinstance(v, list) else v
        return dataclasses.replace(obj, **changes)
    return value


def get_scenario(name: str, seed: int = 0, duration_scale: float = 1.0, **overrides: Any) -> SimConfig:
    """SimConfig of a named scenario. ``overrides`` replace SimConfig fields; a dict merges into
    a dataclass field (e.g. ``installation={'pressure_delay_s': 0.05}``,
    ``atmosphere={'turbulence': {'sigma': (0, 0, 0)}}``); ``noise=False`` switches noise off."""
    if name not in _SCENARIOS:
        raise ValueError(f"unknown scenario {name!r} (one of {', '.join(_SCENARIOS)})")
    if not (isinstance(duration_scale, (int, float)) and 0.01 <= duration_scale <= 10.0):
        raise ValueError(f"duration_scale {duration_scale!r} outside 0.01..10")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    prog, atm = _SCENARIOS[name](duration_scale)
    cfg = SimConfig(programme=prog, atmosphere=atm, installation=CARAVAN_INSTALLATION, seed=seed, name=name)
    names = {f.name for f in dataclasses.fields(SimConfig)}
    for k, v in overrides.items():
        if k not in names:
            raise ValueError(f"unknown SimConfig field {k!r}")
        if k == "noise" and isinstance(v, bool):
            v = dataclasses.replace(cfg.noise, enabled=v) if v else Noise(enabled=False)
        elif k == "extras" and isinstance(v, dict):
            v = cfg.extras.merged(v)
        elif k == "installation" and isinstance(v, dict):
            known = {f.name for f in dataclasses.fields(Installation)}
            bad = set(v) - known
            if bad:
                raise ValueError(f"installation: unknown parameter(s) {sorted(bad)}")
            v = cfg.installation.replace(
                **{kk: (tuple(vv) if isinstance(vv, list) else vv) for kk, vv in v.items()}
            )
        else:
            v = _override(getattr(cfg, k), v, k)
        cfg = dataclasses.replace(cfg, **{k: v})
    return cfg
