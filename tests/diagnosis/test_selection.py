"""The selection-adjusted interval of a named effect (``stats.selection_interval``).

Checked against analytic cases (no selection: z +- 1.96; the mirror image for a negative
estimate) and against Monte Carlo truth: estimates drawn around a known mean and kept only when
past the threshold, as the diagnosis keeps an effect, must have the mean inside their interval
95 % of the time, where the plain +- 1.96 interval does not.
"""

from __future__ import annotations

import numpy as np
import pytest

from wind_node.analysis.diagnosis.core import Options
from wind_node.analysis.diagnosis.stats import selection_interval

C = float(np.sqrt(Options().tau_in))  # the in-sample naming threshold, in sigma


def test_without_selection_it_is_the_plain_interval() -> None:
    for z in (-3.0, 0.5, 4.0, 12.0):
        lo, hi = selection_interval(z, 0.0)
        assert lo == pytest.approx(z - 1.959964, abs=1e-4) and hi == pytest.approx(z + 1.959964, abs=1e-4)


def test_far_past_the_threshold_selection_changes_nothing() -> None:
    lo, hi = selection_interval(3.0 * C, C)
    assert lo == pytest.approx(3.0 * C - 1.959964, abs=1e-3) and hi == pytest.approx(
        3.0 * C + 1.959964, abs=1e-3
    )


def test_negative_estimates_mirror_and_just_past_the_threshold_it_reaches_zero() -> None:
    lo, hi = selection_interval(C + 0.1, C)
    assert lo < 0.5 < C + 0.1 < hi  # named just past the threshold: its size is barely known
    nlo, nhi = selection_interval(-(C + 0.1), C)
    assert nlo == pytest.approx(-hi, abs=1e-6) and nhi == pytest.approx(-lo, abs=1e-6)


@pytest.mark.parametrize("mu", [C - 1.5, C, C + 1.5])
def test_coverage_of_selected_estimates(mu: float) -> None:
    rng = np.random.default_rng(20261221)
    z = rng.normal(mu, 1.0, 400_000)
    z = z[np.abs(z) >= C][:600]
    assert len(z) == 600
    inside = np.array([lo <= mu <= hi for lo, hi in (selection_interval(x, C) for x in z)])
    plain = np.abs(z - mu) <= 1.959964
    # binomial sd at 600 draws: 0.9 %
    assert 0.93 <= inside.mean() <= 0.97, inside.mean()
    if mu < C:  # the estimates that pass are the ones pushed up: the plain interval fails
        assert plain.mean() < 0.85, plain.mean()
