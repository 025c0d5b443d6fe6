"""Air data that no physics here describes are out_of_range, not a confident number (an audit of
the estimator found each of these finite and unflagged): Mach at or above 1 (Mallaun Eq. 2 is the
subsonic pitot relation; beyond it the Rayleigh relation holds, a different number), a static
source error over 100 hPa, moist air of more than 10 % water vapour (a saturated mixture at
100 C), a corrected static pressure above any on Earth. ``low_tas`` says "too slow", not "no TAS
for some reason". Installation files whose flow-angle model cannot follow the pressures, whose
stagnation loss has its pole inside the flown angles or whose static error slope makes the
relation singular are refused. Both estimator paths (numpy and the numba kernel) alike."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wind_node.physics import airdata
from wind_node.physics import estimator as est
from wind_node.physics.installation import Installation


def _aligned(n: int = 1, **over) -> dict:
    """Aligned inputs of a level flight at ~75 m/s, 1.5 km (SI, NED/FRD), overridden by ``over``."""
    a = {
        "t": np.arange(n) * 0.01,
        "p_si": np.full(n, 84000.0),
        "q_ci": np.full(n, 2800.0),
        "dp_alpha": np.full(n, 2800.0 * 0.0789 * 2.0),
        "dp_beta": np.zeros(n),
        "T_total": np.full(n, 285.0),
        "rh": np.full(n, 0.5),
        "roll": np.zeros(n),
        "pitch": np.full(n, 0.03),
        "heading": np.full(n, 1.0),
        "p": np.zeros(n),
        "q": np.zeros(n),
        "r": np.zeros(n),
        "v_n": np.full(n, 60.0),
        "v_e": np.full(n, 40.0),
        "v_d": np.zeros(n),
        "flags": np.zeros(n, np.uint32),
    }
    for k, v in over.items():
        a[k] = np.asarray(v, dtype=float) * np.ones(n)
    return a


BACKENDS = ["numpy", "numba"]


def _one(backend: str, inst: Installation | None = None, **over) -> tuple[int, dict]:
    air = est.estimate_aligned(_aligned(**over), inst or Installation(), backend=backend)
    return int(air["flags"][0]), {k: float(v[0]) for k, v in air.items() if k != "flags"}


@pytest.mark.parametrize("backend", BACKENDS)
def test_mach_one_and_beyond_is_out_of_range(backend: str) -> None:
    # q_c / p_s = 0.893 is Mach 1 (isentropic, kappa 1.4)
    for p_si, q_ci in ((30000.0, 30000.0), (5000.0, 20000.0)):
        f, air = _one(backend, p_si=p_si, q_ci=q_ci, dp_alpha=0.0, rh=0.0)
        assert f & est.OUT_OF_RANGE and math.isnan(air["tas"]) and math.isnan(air["u"]), (p_si, q_ci)
    # just below: computed (Mach 0.95 at 30 kPa)
    q95 = 30000.0 * ((1 + 0.2 * 0.95**2) ** 3.5 - 1)
    f, air = _one(backend, p_si=30000.0, q_ci=q95, dp_alpha=0.0, rh=0.0, T_total=260.0)
    assert f == 0 and air["mach"] == pytest.approx(0.95, abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_static_source_error_over_100_hpa_is_out_of_range(backend: str) -> None:
    # c1 0.45 (accepted: |c1| < 0.5) on q_ci 25 kPa: q_c = q_ci / (1 - c1) ~ 45 kPa, dps ~ 20 kPa
    inst = Installation(static_error_poly=(0.0, 0.45, 0.0, 0.0))
    f, air = _one(backend, inst, q_ci=25000.0, dp_alpha=0.0)
    assert f & est.OUT_OF_RANGE and math.isnan(air["u"])
    f, air = _one(backend, inst)  # 2.8 kPa: dps 2.3 kPa, computed
    assert f == 0 and air["dps"] == pytest.approx(0.45 * air["q_c"], rel=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_more_than_ten_percent_water_vapour_is_out_of_range(backend: str) -> None:
    # each input inside its own limits; together a mixture of 60-180 % vapour
    f, air = _one(backend, T_total=373.15, rh=1.5, p_si=60000.0)
    assert f & est.OUT_OF_RANGE and math.isnan(air["tas"])
    # saturated tropical air (35 C, 100 kPa): x = e_s / p ~ 0.056, computed and moist
    f, air = _one(backend, T_total=311.0, rh=1.0, p_si=100000.0)
    x = airdata.saturation_vapour_pressure(air["T_s"]) / air["p_s"]
    assert f == 0 and 0.04 < x < 0.1 and air["tas"] > 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_corrected_static_pressure_above_any_on_earth_is_out_of_range(backend: str) -> None:
    # p_s = p_si + 6 kPa, q_c = q_ci - 6 kPa (total pressure kept)
    inst = Installation(static_error_poly=(-6000.0, 0.0, 0.0, 0.0))
    f, _ = _one(backend, inst, p_si=118000.0, q_ci=8800.0, dp_alpha=0.0)
    assert f & est.OUT_OF_RANGE
    f, air = _one(backend, inst, p_si=100000.0, q_ci=8800.0, dp_alpha=0.0)
    assert f == 0 and air["p_s"] == pytest.approx(106000.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_low_tas_means_slow(backend: str) -> None:
    f, air = _one(backend, q_ci=60.0)  # ~11 m/s: the flow-angle ratios blow up, no TAS at all
    assert f & est.LOW_TAS and math.isnan(air["u"])
    f, air = _one(backend, q_ci=150.0, dp_alpha=0.0)  # ~17 m/s, computed, below min_tas
    assert f & est.LOW_TAS and not (f & est.NAN_INPUT)
    # a TAS missing for another reason is not "low": a NaN temperature, an absurd flow angle
    for over in ({"T_total": math.nan}, {"dp_beta": 1e4}):
        f, air = _one(backend, **over)
        assert math.isnan(air["u"]) and f & est.NAN_BITS and not f & est.LOW_TAS, over


def test_installations_that_cannot_be_flown_are_refused() -> None:
    # AIMMS-20-like coefficients pass; one angle independent of the pressures, or both of the
    # same pressure, do not
    ok = (0.525, 7.569, -1.347, 1.447, 2.085, 11.571, 0.132, -0.0436, 0.0463)
    Installation(flow_angle_model="aventech", aventech_coefficients=ok).validate()
    for bad in (
        (0.0, 1e-300, 1e-300, 0.0, 10.0, 10.0, 0.0, 0.0, 0.0),
        (0.0, 10.0, 10.0, 0.0, 10.0, 10.0, 0.0, 0.0, 0.0),
    ):
        with pytest.raises(ValueError, match="do not follow the two pressures"):
            Installation(flow_angle_model="aventech", aventech_coefficients=bad).validate()
    # radome: NCAR's GV passes; a sensitivity 10 - 50 Ma vanishes at Mach 0.2
    Installation(
        flow_angle_model="radome", radome_alpha=(4.6049, 18.4376, 6.7646), radome_beta=(-0.05288, 21.155, 0.0)
    ).validate()
    with pytest.raises(ValueError, match="radome_alpha: the angle's sensitivity"):
        Installation(
            flow_angle_model="radome", radome_alpha=(0.0, 10.0, -50.0), radome_beta=(0.0, 21.0, 0.0)
        ).validate()
    # stagnation loss: the pole (1 - s (a^2 + b^2) = 0) inside the 30-deg flow angles (s 4.9: at
    # alpha 25.9 deg); a hemispherical head's 2.25 passes
    Installation(stagnation_loss=2.25).validate()
    with pytest.raises(ValueError, match="stagnation_loss 4.9"):
        Installation(stagnation_loss=4.9).validate()
    # a static source error slope of 1 makes q_c = q_ci / (1 - c1) infinite
    for c1 in (0.95, 1.0, -0.6):
        with pytest.raises(ValueError, match="static_error_poly c1"):
            Installation(static_error_poly=(0.0, c1, 0.0, 0.0)).validate()
