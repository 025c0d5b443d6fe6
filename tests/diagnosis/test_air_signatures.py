"""Turbulence and the slow air must not pass for an installation effect: checked against the
simulator's truth on short flights (scale 0.3, seconds each).

- The locate test regresses the wind residual on the manoeuvre's flow angles. The measured
  angles carry the gusts (a vertical gust w' moves alpha by w'/TAS), and the wind_up residual is
  w' itself: a regression of the turbulence on itself, "systematic" in strong turbulence (a false
  ``unexplained`` on a single-effect grid flight, strong/drifting/no-w upwash). The kinematic
  angles (INS velocity against a 61-s mean wind, ``data.block_drivers``) follow the manoeuvre and
  not the gusts: compared with the simulator's true gusts.
- The stagnation loss (q_ci reduced by s (alpha_i^2 + beta_i^2)) fitted on a sideslip flight is
  the same whether the mean wind drifts and a slow mean vertical wind blows or not (the slow air
  has its own random generator in the simulator, so turbulence and noise are the same): the
  nuisances absorb the slow air and nothing of it aliases into the stagnation-loss signature.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wind_node.analysis.diagnosis import locate as L
from wind_node.analysis.diagnosis.concealed import CASES, TRUTH, Air, file_installation, sim_config
from wind_node.analysis.diagnosis.core import SIGMA_FLOOR, STRONG, Diagnosis
from wind_node.analysis.diagnosis.stats import ChannelNoise
from wind_node.analysis.sim.simulate import simulate

SCALE = 0.3


def _pitch_flight(seed):
    case = dataclasses.replace(CASES["clean"], programme="oscillations")
    # half the programme: the oscillations long enough for all three drivers (m <= rows / 4)
    res = simulate(sim_config(case, seed, 0.5, air=Air("strong", True, False)))
    d = Diagnosis(res.streams, TRUTH)
    return res, d


def test_locate_drivers_follow_the_manoeuvre_not_the_gusts() -> None:
    res, d = _pitch_flight(8049)
    drv = d.drv
    # the true vertical gust at the probe, block means on the recording's blocks
    w_true = d.blocks.mean(np.interp(d.ev.out["t"], res.truth["t"], res.truth["w"]))
    rows = np.flatnonzero((d.labels == "pitch_oscillation") & d.blocks.valid & np.isfinite(w_true))
    assert rows.size > 30

    def corr(x):
        x, y = x[rows], w_true[rows]
        ok = np.isfinite(x)
        return abs(float(np.corrcoef(x[ok], y[ok])[0, 1]))

    # the measured angle of attack follows the gusts, the kinematic one does not
    assert corr(drv["alpha_i"]) > 0.3, corr(drv["alpha_i"])
    assert corr(drv["alpha_kin"]) < 0.5 * corr(drv["alpha_i"]), (corr(drv["alpha_kin"]), corr(drv["alpha_i"]))
    assert "alpha_kin" in L.DRIVERS["pitch_oscillation"]
    # the true installation's wind_up residual (turbulence only) is not systematic in the pitch
    # oscillations with the kinematic drivers; with the measured ones it scores more
    r = d.residual_dict(d.residual(TRUTH))
    valid = d.ref.valid
    noise = ChannelNoise.fitted(r["wind_up"], valid, d.blocks.block_s, SIGMA_FLOOR["wind_up"])

    def worst(drivers):
        """Largest chi2 / threshold of the locate test over the pitch-oscillation groups."""
        saved = L.DRIVERS["pitch_oscillation"]
        L.DRIVERS["pitch_oscillation"] = drivers
        out = []
        try:
            for label, members in L.groups(d.segs, d.blocks.block_s):
                if label != "pitch_oscillation":
                    continue
                pieces = []
                for sg in members:
                    rr = np.arange(sg.b0, sg.b1)
                    rr = rr[valid[rr]]
                    pieces.extend(q for q in np.split(rr, np.flatnonzero(np.diff(rr) > 1) + 1) if q.size)
                tst = L.segment_test(r["wind_up"], pieces, drv, label, noise, d.blocks.t)
                if tst is not None:
                    out.append(tst[0] / tst[1])
        finally:
            L.DRIVERS["pitch_oscillation"] = saved
        assert out
        return max(out)

    kin = worst(("pitch", "q", "alpha_kin"))
    measured = worst(("pitch", "q", "alpha_i"))
    assert kin < STRONG, kin
    assert measured > kin, (measured, kin)


def test_stagnation_loss_fit_does_not_take_the_drifting_wind_or_the_mean_vertical_wind() -> None:
    case = CASES["stagnation_loss"]
    true_s = 0.6
    fits = {}
    for air in (Air("moderate", False, False), Air("moderate", True, True)):
        res = simulate(sim_config(case, 7736, SCALE, air=air))
        assert res.installation.stagnation_loss == true_s
        d = Diagnosis(res.streams, file_installation(case)).prepare()
        est, sig = d.linear_fit("stagnation_loss")
        # the same fit on the residual with the true installation: what the air and the noise
        # alone make of the signature (the file's estimate less this is the effect itself)
        est_air, _ = d.linear_fit("stagnation_loss", d.residual(res.installation))
        fits[air.name] = (float(est[0]), float(sig[0]), float(est_air[0]))
    (e0, s0, a0), (e1, s1, a1) = fits.values()
    # the slow air moves the estimate by a fraction of its sigma (measured: 0.4 sigma on this
    # short flight, 0.1 sigma at scale 0.5, none from the mean vertical wind)
    assert abs(e1 - e0) < 0.5 * s0, fits
    # what is not the effect is the realisation (turbulence, noise), the same with or without
    # the slow air; the rest is the concealed stagnation loss, to a few per cent
    assert abs(a1 - a0) < 0.5 * s0, fits
    for e, _, a in fits.values():
        assert abs((e - a) - true_s) < 0.05, fits
