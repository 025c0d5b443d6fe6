"""Derived display quantities against independent references: NCAR's own wind direction,
the compass by hand, a Monte-Carlo propagation, the ISA table."""

import math

import numpy as np
import pytest
from display_helpers import ncar_table

from wind_node.live.display import compute


def test_direction_matches_ncar_wdc():
    tab = ncar_table()
    # u, v are built from NCAR's speed and FROM-direction; the display must give WDC back.
    dirs = np.array([compute.wind_direction_from_deg(u, v) for u, v in zip(tab['u'], tab['v'])])
    diff = (dirs - tab['WDC'] + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(diff)) < 1e-4
    speeds = np.array([compute.wind_speed(u, v) for u, v in zip(tab['u'], tab['v'])])
    np.testing.assert_allclose(speeds, tab['WSC'], rtol=1e-9)


@pytest.mark.parametrize(
    'u, v, expect',
    [
        (0.0, -10.0, 0.0),  # blowing toward south: from north
        (-10.0, 0.0, 90.0),  # toward west: from east
        (0.0, 10.0, 180.0),  # toward north: from south
        (10.0, 0.0, 270.0),  # toward east: from west
        (-5.0, -5.0, 45.0),  # toward south-west: from north-east
    ],
)
def test_direction_compass_points(u, v, expect):
    assert compute.wind_direction_from_deg(u, v) == pytest.approx(expect, abs=1e-9)


def test_direction_calm_and_nan():
    assert math.isnan(compute.wind_direction_from_deg(0.0, 0.0))
    assert math.isnan(compute.wind_direction_from_deg(math.nan, 1.0))


def test_uncertainty_matches_monte_carlo():
    rng = np.random.default_rng(7)
    u, v = -30.0, 12.0
    cov = np.array([[0.25, 0.08], [0.08, 0.49]])
    s = rng.multivariate_normal([u, v], cov, size=400_000)
    speed = np.hypot(s[:, 0], s[:, 1])
    d = np.degrees(np.arctan2(-s[:, 0], -s[:, 1])) % 360.0
    out = compute.wind_uncertainty(u, v, cov[0, 0], cov[1, 1], 0.04, cov[0, 1])
    assert out['sigma_u'] == pytest.approx(0.5)
    assert out['sigma_v'] == pytest.approx(0.7)
    assert out['sigma_w'] == pytest.approx(0.2)
    assert out['sigma_speed'] == pytest.approx(speed.std(), rel=0.02)
    assert out['sigma_dir_deg'] == pytest.approx(d.std(), rel=0.02)


def test_uncertainty_unknown_covariance():
    out = compute.wind_uncertainty(3.0, 4.0, -1.0, -1.0, -1.0, 0.0)
    assert all(math.isnan(v) for v in out.values())


# ICAO/US-1976 standard atmosphere: pressure (Pa) at geopotential altitude (m).
ISA_TABLE = [
    (101325.0, 0.0),
    (89874.6, 1000.0),
    (79495.2, 2000.0),
    (54019.9, 5000.0),
    (26436.3, 10000.0),
    (22632.1, 11000.0),
    (12044.6, 15000.0),
    (5474.89, 20000.0),
]


@pytest.mark.parametrize('p, h', ISA_TABLE)
def test_pressure_altitude_isa_table(p, h):
    assert compute.pressure_altitude_m(p) == pytest.approx(h, abs=0.5)


def test_pressure_altitude_feet():
    # 500 hPa is the familiar 18 289 ft (5574 m) of the standard atmosphere.
    assert compute.pressure_altitude_ft(50000.0) == pytest.approx(18289, abs=2)
    assert math.isnan(compute.pressure_altitude_ft(0.0))
