"""Physical ranges of every measured quantity: the one table that parsers and adapters check.

A reading outside its range cannot be physical for a research aircraft (a sensor fault, a corrupt
frame with a valid checksum, a unit error); it is rejected where it enters (parser or bag adapter),
counted, and the sample it belongs to becomes NaN with a flag, never a value that is interpolated
into its neighbours. The bounds are generous on purpose: they catch impossible values, not unusual
flights. Units are SI, in the physics frames (NED, FRD), as the streams carry them.

Where it is applied: every serial parser (``wind_node.io.parsers``: each record class names the range
of each of its fields, ``framing.range_checks``; a value outside is NaN in the record, counted
``out_of_range`` and by field, a GPS week outside rejects the frame), the sample-clock stamping
(``sample_time``: the record is dropped, counted ``bad_sample_time``), and the bag adapters.

This module imports nothing of the project.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike


class Limit(NamedTuple):
    lo: float
    hi: float
    unit: str
    why: str


# name -> inclusive physical range.  Stream columns use these names (see README "Internal data model").
LIMITS: dict[str, Limit] = {
    # probe pressures
    "p_si": Limit(
        1.0e3, 1.2e5, "Pa", "static pressure: 1 kPa (31 km) to 120 kPa (below the Dead Sea, with margin)"
    ),
    "p_ref": Limit(
        3.0e4,
        1.1e5,
        "Pa",
        "a calibration flight's reference static pressure (tower barometer, trailing cone): 300-1100 hPa",
    ),
    "q_ci": Limit(
        -5.0e3, 1.0e5, "Pa", "dynamic pressure: small negative offsets on the ground, Mach ~1 at sea level"
    ),
    "dp_alpha": Limit(-5.0e4, 5.0e4, "Pa", "flow-angle differential pressure: below half the largest q_c"),
    "dp_beta": Limit(-5.0e4, 5.0e4, "Pa", "flow-angle differential pressure: below half the largest q_c"),
    # air temperature and humidity
    "T_total": Limit(173.15, 373.15, "K", "total air temperature: -100 C to +100 C"),
    "rh": Limit(0.0, 1.5, "1", "relative humidity 0..1, with room for supersaturation and sensor overshoot"),
    # attitude and body rates
    "roll": Limit(-np.pi, np.pi, "rad", "bank angle"),
    "pitch": Limit(-np.pi / 2, np.pi / 2, "rad", "pitch angle"),
    "heading": Limit(-2 * np.pi, 2 * np.pi, "rad", "heading, either 0..360 deg or -180..180 deg"),
    "p": Limit(-10.0, 10.0, "rad/s", "body roll rate: 570 deg/s, beyond any research aircraft"),
    "q": Limit(-10.0, 10.0, "rad/s", "body pitch rate"),
    "r": Limit(-10.0, 10.0, "rad/s", "body yaw rate"),
    "accel": Limit(-200.0, 200.0, "m/s^2", "body acceleration: 20 g"),
    # INS/GNSS velocity and position
    "v_n": Limit(-600.0, 600.0, "m/s", "ground velocity north: above any subsonic ground speed"),
    "v_e": Limit(-600.0, 600.0, "m/s", "ground velocity east"),
    "v_d": Limit(-200.0, 200.0, "m/s", "ground velocity down"),
    "speed": Limit(0.0, 600.0, "m/s", "ground speed"),
    "course": Limit(-2 * np.pi, 2 * np.pi, "rad", "course over ground"),
    "lat": Limit(-90.0, 90.0, "deg", "latitude"),
    "lon": Limit(-180.0, 360.0, "deg", "longitude, either -180..180 or 0..360"),
    "alt": Limit(-1.0e3, 3.0e4, "m", "altitude: below the Dead Sea with margin, to 30 km"),
    # other quantities that the devices send (their own solutions, magnetometer, error estimates)
    "T_air": Limit(173.15, 373.15, "K", "static (ambient) air temperature: -100 C to +100 C"),
    "tas": Limit(0.0, 400.0, "m/s", "true airspeed: beyond any subsonic research aircraft"),
    "wind": Limit(-200.0, 200.0, "m/s", "horizontal wind component: twice the strongest jet stream"),
    "wind_speed": Limit(0.0, 200.0, "m/s", "horizontal wind speed"),
    "w_wind": Limit(-50.0, 50.0, "m/s", "vertical wind: beyond the strongest convective updraft"),
    "flow_angle": Limit(-np.pi / 2, np.pi / 2, "rad", "angle of attack or sideslip"),
    "dp_ratio": Limit(-10.0, 10.0, "1", "flow-angle pressure ratio dp/q_c: angles below ~60 deg"),
    "mag": Limit(-1.0e-3, 1.0e-3, "T", "magnetic field component: 15x the Earth's field"),
    "heave": Limit(-100.0, 100.0, "m", "heave of a ship or aircraft INS"),
    "sigma_angle": Limit(0.0, np.pi, "rad", "1-sigma attitude or heading error"),
    "sigma_length": Limit(0.0, 1.0e5, "m", "1-sigma position error or pseudorange residual"),
    "sigma_velocity": Limit(0.0, 1.0e3, "m/s", "1-sigma velocity error"),
    "dop": Limit(0.0, 1.0e3, "1", "dilution of precision (receivers send 99.9 for none)"),
    "geoid_separation": Limit(-150.0, 150.0, "m", "geoid minus ellipsoid: -106 m to +85 m on Earth (EGM96)"),
    # what the estimator computes (a sample outside is out_of_range: the physics has no answer)
    "mach": Limit(0.0, 1.0, "1", "Mach number: the subsonic pitot relation (Mallaun Eq. 2) ends at 1"),
    "vapour_fraction": Limit(
        0.0, 0.1, "1", "water vapour mole fraction e/p_s: at most ~0.06 in the atmosphere (35 C dew point)"
    ),
    "static_source_error": Limit(-1.0e4, 1.0e4, "Pa", "static source error: 100 hPa, ~800 m of altitude"),
    # clocks
    "gps_week": Limit(0.0, 1.0e4, "week", "GPS week number (2170 in 2021; 10000 is in 2171)"),
    "time_of_week": Limit(0.0, 604800.0, "s", "seconds into the GPS week"),
    "sample_time": Limit(
        0.0,
        4.0e9,
        "s",
        "a device's sample clock: non-negative, 126 years of seconds (the stamp s + offset keeps 0.5 us)",
    ),
}


def in_range(name: str, values: ArrayLike) -> np.ndarray:
    """True where ``values`` are finite and inside the physical range of ``name`` (array-shaped)."""
    lim = LIMITS[name]
    v = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.isfinite(v) & (v >= lim.lo) & (v <= lim.hi)


def value_in_range(name: str, value: float) -> bool:
    """Scalar form of :func:`in_range` for the parsers' one-value-at-a-time path (no numpy call)."""
    lim = LIMITS[name]
    return lim.lo <= value <= lim.hi  # False for NaN; +-inf fails one side
