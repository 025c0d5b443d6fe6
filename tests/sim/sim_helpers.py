"""Shared builders for the simulator tests: short flights, exact readings unless asked."""

from wind_node.analysis.sim import (
    Atmosphere,
    Noise,
    Programme,
    Rates,
    SimConfig,
    climb,
    descent,
    level,
    pitch_osc,
    sideslip,
    simulate,
    speed,
    turn,
    yaw_osc,
)
from wind_node.physics.installation import Installation


def make_config(
    segments,
    *,
    tas=70.0,
    heading_deg=0.0,
    alt=1500.0,
    inst=None,
    atm=None,
    noise=False,
    follow=True,
    rates=None,
    seed=7,
    extras=None,
):
    kw = {}
    if extras is not None:
        kw["extras"] = extras
    return SimConfig(
        programme=Programme(segments=tuple(segments), tas=tas, heading_deg=heading_deg, alt=alt),
        atmosphere=atm or Atmosphere(),
        installation=inst or Installation(),
        noise=Noise() if noise is True else (noise or Noise(enabled=False)),
        rates=rates or Rates(),
        seed=seed,
        fly_relative_to_wind=follow,
        **kw,
    )


def mixed_segments():
    """Every kind of manoeuvre in about 6 minutes."""
    return [
        level(15),
        turn(90, 25),
        level(8),
        pitch_osc(4),
        level(5),
        yaw_osc(3),
        level(5),
        sideslip((5.0, -5.0), hold_s=8, between_s=5),
        climb(dh_m=60, rate_ms=3),
        speed(80, 20),
        turn(-120, 30),
        descent(dh_m=60, rate_ms=4),
        level(10),
    ]


def sheared_atm():
    return Atmosphere(wind_profile=((0.0, 4.0, 240.0), (1500.0, 9.0, 260.0), (3000.0, 14.0, 280.0)))


def in_window(res, label, steady=True, index=0):
    """Boolean mask over truth samples of the index-th window with this label
    (its t_steady part when steady)."""
    wins = [w for w in res.segment_info if w["label"] == label]
    w = wins[index]
    a, b = w["info"]["t_steady"] if steady else (w["t_start"], w["t_end"])
    t = res.truth["t"]
    return (t >= a) & (t <= b)


def run(cfg):
    return simulate(cfg)
