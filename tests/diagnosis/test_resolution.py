"""What a flight resolves (``resolution.py``; the report's ``resolution`` and ``cannot_tell``):
the stated detectable change checked against the simulator's truth.

The report says, per effect, the change of each parameter this flight would name (~90 % of such
flights). On one simulated flight (same seed, same turbulence and noise) an upwash hidden at twice
that change must be named, and at a third of it must not; a flight without pitch oscillations
cannot see an angle-of-attack gain at all (the angle of attack hardly changes)."""

from __future__ import annotations

import dataclasses

import pytest

from wind_node.analysis.diagnosis.concealed import CASES, run_case
from wind_node.analysis.diagnosis.core import Options
from wind_node.analysis.diagnosis.resolution import Z90, detectable_change, flight_resolution, report_entry

SEED = 3
SCALE = 0.4
TRUE_GAIN = 0.78  # the Caravan truth installation's alpha_gain


def _upwash_hidden(change: float) -> object:
    base = CASES["upwash"]
    return dataclasses.replace(
        base,
        config={"alpha_gain": TRUE_GAIN - change},
        check={"alpha_gain": (TRUE_GAIN, 0.4 * change + 0.004)},
    )


@pytest.fixture(scope="module")
def stated() -> float:
    """The detectable alpha_gain change the report states for the clean flight of this seed."""
    o = run_case(_upwash_hidden(0.0), SEED, SCALE, keep=True)
    assert o.named == []
    er = flight_resolution(o.diagnosis)["upwash"]
    det = er.params[0].detectable
    assert det is not None and er.resolved  # pitch oscillations in calm air resolve the gain
    table, cannot = report_entry(o.diagnosis)
    assert table["upwash"]["parameters"]["alpha_gain"]["detectable_change"] == pytest.approx(det, rel=1e-3)
    assert "upwash" not in {c["effect"] for c in cannot}
    return det


def test_a_hidden_change_twice_the_stated_detectable_change_is_named(stated: float) -> None:
    o = run_case(_upwash_hidden(2.0 * stated), SEED, SCALE)
    assert o.named[:1] == ["upwash"] and o.params_ok, (o.named, o.fitted, stated)
    assert o.resolved is True


def test_a_hidden_change_a_third_of_it_is_not_named(stated: float) -> None:
    o = run_case(_upwash_hidden(stated / 3.0), SEED, SCALE)
    assert "upwash" not in o.named, (o.named, o.fitted, stated)
    assert o.resolved is False


def test_the_detectable_change_is_the_in_sample_threshold_plus_the_90_percent_quantile() -> None:
    # one parameter: sqrt(gain) ~ N(delta / sigma, 1) must pass sqrt(40) in 90 % of flights
    assert detectable_change(0.01, Options().naming_threshold(1)) == pytest.approx(
        (40.0**0.5 + 1.2816) * 0.01
    )
    # two parameters: 40 + 15 for the second
    assert detectable_change(1.0, Options().naming_threshold(2)) == pytest.approx(55.0**0.5 + Z90)
