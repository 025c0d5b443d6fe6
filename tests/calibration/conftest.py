"""Shared simulated flights for the calibration tests (built once per session).

The calibration flight is the simulator's ``calibration`` scenario (turbulence sigma 0.15 m/s,
Mallaun Table-3 sensor noise, Caravan-like truth installation) with longer sideslip holds and two
more sideslip sequences: the sidewash gain is fitted from steady sideslip points (Mallaun had 159),
and 12 points of 8 s leave its turbulence scatter near 1 %. The truth is the simulator's own
installation; the fits start from a deliberately wrong one.
"""

from __future__ import annotations

import dataclasses

import pytest

from wind_node.analysis.calibration.flight import PressureReference
from wind_node.analysis.sim import programme as P
from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate


def wrong_installation(truth):
    """Every fitted parameter off: gains 10-15 %, offsets 1-1.5 deg, no static error model."""
    return truth.replace(
        alpha_gain=0.9,
        alpha_offset_deg=1.0,
        beta_gain=0.9,
        beta_offset_deg=-1.2,
        static_error_poly=(0.0, 0.0, 0.0, 0.0),
        static_error_beta_poly=(0.0, 0.0, 0.0),
        static_error_alpha_poly=(0.0, 0.0, 0.0),
    )


def tower_reference(sim):
    """The tower's barometer of a simulated flight: ground pressure and temperature at the
    ground height."""
    atm = sim.config.atmosphere
    return PressureReference(atm.p0, atm.ground_alt, atm.T0)


def calibrated_from_wrong_start(sim, **kw):
    """A simulated flight calibrated from ``wrong_installation`` with the tower reference, no
    checks and no error propagation (``kw``: more of calibrate_streams', e.g. run_methods)."""
    from wind_node.analysis.calibration.pipeline import calibrate_streams

    return calibrate_streams(
        sim.streams,
        wrong_installation(sim.installation),
        reference=tower_reference(sim),
        do_checks=False,
        do_uncertainty=False,
        **kw,
    )


def calibration_config(seed=2026):
    cfg = get_scenario("calibration", seed=seed, duration_scale=1.0)
    segs = []
    for s in cfg.programme.segments:
        if s.kind == "sideslip":
            s = dataclasses.replace(s, params=dict(s.params, hold_s=20.0))
        segs.append(s)
        if s.kind == "sideslip" and len([x for x in segs if x.kind == "sideslip"]) == 2:
            segs += [
                P.level(15.0),
                P.turn(90.0, 25.0),
                P.level(15.0),
                P.sideslip(hold_s=20.0, between_s=8.0),
                P.turn(180.0, 25.0),
                P.level(15.0),
                P.sideslip(hold_s=20.0, between_s=8.0),
                P.turn(-270.0, 25.0),
                P.level(15.0),
            ]
    prog = dataclasses.replace(cfg.programme, segments=tuple(segs))
    return cfg.replace(programme=prog)


@pytest.fixture(scope="session")
def cal_sim():
    return simulate(calibration_config())


@pytest.fixture(scope="session")
def cal_reference(cal_sim):
    return tower_reference(cal_sim)


@pytest.fixture(scope="session")
def cal_outcome(cal_sim, cal_reference):
    from wind_node.analysis.calibration.pipeline import calibrate_streams

    return calibrate_streams(
        cal_sim.streams, wrong_installation(cal_sim.installation), reference=cal_reference
    )


@pytest.fixture(scope="session", autouse=True)
def fork_in_a_test_worker():
    """Under pytest-xdist a worker carries the threads earlier tests left behind (idle pools,
    Dask's offload thread), so ``children.can_fork`` — which refuses to fork beside other threads —
    would send every test of the forked paths down the one-process path and they would skip. Here
    those threads are idle (they hold no lock the child needs), so the forked paths are tested as
    a user's single-threaded ``windcomp calibrate`` takes them."""
    import os

    from wind_node.analysis import children

    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    mp = pytest.MonkeyPatch()
    mp.setattr(children, "FORK_BESIDE_IDLE_THREADS", True)
    yield
    mp.undo()
