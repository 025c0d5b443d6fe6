"""The diagnosis's pieces against independent references: analytic cases, numpy/scipy, the
simulator's truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wind_node.analysis.diagnosis import effects as E
from wind_node.analysis.diagnosis.data import hydrostatic_exponent
from wind_node.analysis.diagnosis.locate import spectral_lines
from wind_node.analysis.diagnosis.reference import Projector
from wind_node.analysis.diagnosis.stats import FoldGram, NoiseModel
from wind_node.physics.installation import Installation


def test_effect_parameters_move_the_installation_fields_they_name() -> None:
    inst = Installation(static_error_beta_poly=(0.0, -10.0, -1.6), lever_arm=(3.0, -2.0, 0.5))
    sp = E.EFFECTS["static_pressure_sideslip"].params
    moved = E.shifted(inst, sp, [1.0, 0.25])
    assert moved.static_error_beta_poly == (0.0, -9.0, -1.35)
    la = E.EFFECTS["lever_arm"].params
    assert E.shifted(inst, la[1:2], [0.5]).lever_arm == (3.0, -1.5, 0.5)
    hum = E.EFFECTS["humidity"].params[0]
    dry = inst.replace(moist_air=False)
    assert E.with_values(dry, [(hum, 1.0)]).moist_air is True
    assert not E.applicable(E.EFFECTS["humidity"], inst)  # already moist: nothing to miss
    assert set(E.EFFECTS) == set(E.EFFECT_IDS) and len(E.EFFECT_IDS) == 13


def test_projector_removes_window_constant_and_altitude_slope_exactly() -> None:
    rng = np.random.default_rng(1)
    nb = 300
    alt = np.concatenate([np.full(100, 2000.0), np.linspace(2000, 1500, 100), np.full(100, 1500.0)])
    alt = alt + rng.normal(0, 0.05, nb)
    valid = np.ones(nb, bool)
    valid[[5, 150]] = False
    wins = [(0, 100), (100, 200), (200, 300)]
    P = Projector(wins, valid, alt, span_m=50.0)
    i = np.arange(nb)
    descent = (i >= 100) & (i < 200)
    signal = np.where(i < 100, 3.0, -1.0) + 0.004 * (alt - 1800.0) * descent
    r = P.resid(signal)
    assert np.max(np.abs(r[valid])) < 1e-9  # constants per window, and the slope in the descent
    # a zero-mean pattern orthogonal to the window basis survives unchanged
    z = np.sin(np.arange(nb) * 0.7)
    rz = P.resid(z)
    for a, b in wins:
        sel = valid[a:b]
        zz = z[a:b][sel]
        assert np.allclose(rz[a:b][sel].mean(), 0.0, atol=1e-12)
        assert np.corrcoef(rz[a:b][sel], zz)[0, 1] > 0.99


def test_noise_model_recovers_an_ar2_process() -> None:
    """The spectral model of an AR(2) series: its prediction-error filter is the AR(2) (the
    longer lags near zero), its innovation sigma the generator's; the whitened series is white,
    also right after a gap (the first rows use the lower-order filters, none is dropped)."""
    rng = np.random.default_rng(2)
    n = 20000
    phi = (1.1, -0.3)
    x = np.zeros(n)
    e = rng.normal(0, 0.5, n)
    for i in range(2, n):
        x[i] = phi[0] * x[i - 1] + phi[1] * x[i - 2] + e[i]
    valid = np.ones(n, bool)
    valid[:2] = False
    valid[5000:5010] = False
    nm = NoiseModel(1, n, valid).fit(x)
    assert np.allclose(nm.phi[0][:2], phi, atol=0.03)
    assert np.all(np.abs(nm.phi[0][2:]) < 0.03)
    assert abs(nm.sigma[0] - 0.5) < 0.02
    w = nm.whiten(x)
    assert np.all(w[~valid] == 0.0)
    # whitened series: unit variance and no lag-1 correlation
    assert abs(np.std(w[valid]) - 1.0) < 0.03
    assert abs(np.corrcoef(w[3:], w[2:-1])[0, 1]) < 0.03
    # the rows right after the gap are whitened too, with unit variance over many such starts
    v2 = np.ones(n, bool)  # runs of 9 rows
    v2[np.arange(n) % 10 == 9] = False
    nm2 = NoiseModel(1, n, v2)
    nm2.phi, nm2.tri, nm2.scale = nm.phi, nm.tri, nm.scale
    w2 = nm2.whiten(x)
    first = (np.arange(n) % 10 == 0) & (np.arange(n) > 10)
    assert abs(np.std(w2[first]) - 1.0) < 0.06
    assert abs(np.std(w2[(np.arange(n) % 10 == 1) & (np.arange(n) > 10)]) - 1.0) < 0.06


def test_fold_gram_fit_and_cross_validation_match_plain_least_squares() -> None:
    rng = np.random.default_rng(3)
    m, k = 600, 3
    J = rng.normal(size=(m, k))
    d_true = np.array([0.5, -1.0, 2.0])
    r = -(J @ d_true) + rng.normal(0, 0.1, m)  # residual = -J d (so that r + J d = noise)
    folds = np.arange(m) % 4
    fg = FoldGram(J, r, folds, 4, prior_precision=np.zeros(k))
    d, chi2, cov = fg.fit([0, 1, 2])
    d_np = np.linalg.lstsq(J, -r, rcond=None)[0]
    assert np.allclose(d, d_np, atol=1e-10)
    assert chi2 == pytest.approx(float(np.sum((r + J @ d_np) ** 2)), rel=1e-9)
    cv, per = fg.cv([0, 1, 2])
    manual = 0.0
    for f in range(4):
        tr, te = folds != f, folds == f
        df = np.linalg.lstsq(J[tr], -r[tr], rcond=None)[0]
        manual += float(np.sum((r[te] + J[te] @ df) ** 2))
    assert cv == pytest.approx(manual, rel=1e-9)


def test_hydrostatic_exponent_matches_the_barometric_formula() -> None:
    # isothermal layer: p(h) = p0 exp(-g (h - h0) / (R T))
    T = 270.0
    h = np.linspace(3000.0, 1000.0, 5001)
    phi = hydrostatic_exponent(h, np.full_like(h, T))
    p = 70000.0 * np.exp(-9.80665 * (h - h[0]) / (287.05 * T))
    assert np.allclose(p * np.exp(phi), 70000.0, rtol=1e-9)


def test_spectral_lines_find_a_line_and_nothing_in_white_noise() -> None:
    rng = np.random.default_rng(4)
    fs, n = 100.0, 40000
    t = np.arange(n) / fs
    noise = rng.normal(0, 10.0, n)
    assert spectral_lines({"dp_beta": noise}, np.ones(n, bool), 1.0 / fs) == []
    red = np.cumsum(rng.normal(0, 1.0, n)) * 0.2  # a red (turbulence-like) spectrum is no line
    assert spectral_lines({"dp_beta": noise + red}, np.ones(n, bool), 1.0 / fs) == []
    lines = spectral_lines(
        {"dp_beta": noise + 3.0 * np.sin(2 * np.pi * 17.3 * t)}, np.ones(n, bool), 1.0 / fs
    )
    assert len(lines) == 1 and abs(lines[0]["freq_hz"] - 17.3) < 0.25
    assert lines[0]["rms"] == pytest.approx(3.0 / math.sqrt(2.0), rel=0.35)


def test_manoeuvre_segments_agree_with_the_simulated_programme() -> None:
    from wind_node.analysis.diagnosis.core import Diagnosis
    from wind_node.analysis.sim.scenarios import get_scenario
    from wind_node.analysis.sim.simulate import simulate

    res = simulate(get_scenario("calibration", seed=5, duration_scale=0.25))
    d = Diagnosis(res.streams, res.installation)
    t = d.blocks.t
    want = {"sideslip": "sideslip_step", "pitch_osc": "pitch_oscillation", "yaw_osc": "yaw_oscillation"}
    for lab, t0, _t1 in res.segments:
        if lab not in want:
            continue
        info = next(i for i in res.segment_info if i["label"] == lab and abs(i["t_start"] - t0) < 1e-6)
        a, b = info["info"]["t_steady"]
        m = (t > a + 1.0) & (t < b - 1.0)
        frac = np.mean(d.labels[m] == want[lab])
        assert frac > 0.6, f"{lab} at {t0 - res.epoch:.0f} s labelled {set(d.labels[m])}"
    turn = [(a, b) for lab, a, b in res.segments if lab == "turn"]
    a, b = turn[0]
    m = (t > a + 8) & (t < b - 8)
    assert np.mean(np.char.startswith(d.labels[m].astype(str), "turn")) > 0.9
    # every valid block belongs to a segment, each fold holds several kinds of manoeuvre
    assert np.all(d.seg_of[d.blocks.valid] >= 0)
    kinds = [{s.label for s in d.segs if s.fold == f} for f in range(5)]
    assert all(len(k) >= 3 for k in kinds)


def test_self_simulation_reproduces_a_recording_that_follows_its_assumptions() -> None:
    """No turbulence, no noise, a steady wind at one height: simulating the recording from its
    own trajectory must give back its probe readings (the simulator's forward model inverts
    the estimator's)."""
    from wind_node.analysis.diagnosis.core import Diagnosis
    from wind_node.analysis.sim.scenarios import get_scenario
    from wind_node.analysis.sim.simulate import simulate

    cfg = get_scenario(
        "oscillations",
        seed=1,
        duration_scale=0.5,
        noise=False,
        atmosphere={"turbulence": {"sigma": (0.0, 0.0, 0.0)}, "wind_profile": ((0.0, 8.0, 250.0),)},
    )
    res = simulate(cfg)
    d = Diagnosis(res.streams, res.installation)
    bm = d.block_means(d.ev.base)
    from wind_node.analysis.diagnosis.selfsim import recorded, simulate_recording

    sim = simulate_recording(d.ev.aligned, d.ev.out, res.installation, d.ref, d.blocks, bm, d.p_scale_full)
    rec = recorded(d.ev.aligned, d.ev.out)
    ok = d.ev.valid
    assert np.nanmax(np.abs(sim["dp_alpha"] - rec["dp_alpha"])[ok]) < 0.5  # Pa
    assert np.nanmax(np.abs(sim["dp_beta"] - rec["dp_beta"])[ok]) < 0.5
    assert np.nanmax(np.abs(sim["q_ci"] - rec["q_ci"])[ok]) < 1.0
    assert np.nanmax(np.abs(sim["p_si"] - rec["p_si"])[ok]) < 3.0  # the hydrostatic model
    assert np.nanmax(np.abs(sim["tas"] - rec["tas"])[ok]) < 0.02


def test_block_running_mean_is_the_nan_aware_mean_of_its_odd_window() -> None:
    """segments._running_mean (calibration.common.running_mean with the window made odd and no
    longer than the series) against a direct nanmean of each centred window; an empty series
    raises, as np.convolve did before the fold."""
    from wind_node.analysis.calibration.common import running_mean
    from wind_node.analysis.diagnosis import segments

    rng = np.random.default_rng(11)
    for size in (1, 2, 3, 6, 7, 40):
        x = rng.normal(5.0, 3.0, size)
        x[rng.random(size) < 0.25] = np.nan
        for n in (0, 1, 2, 3, 4, 9, 100):
            m = max(1, int(n) | 1)
            m = max(1, min(m, size - (1 - size % 2)))  # odd, no longer than x
            h = m // 2
            want = np.array(
                [
                    np.mean(w[np.isfinite(w)]) if np.isfinite(w).any() else np.nan
                    for w in (x[max(0, i - h) : i + h + 1] for i in range(size))
                ]
            )
            got = segments._running_mean(x, n)
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
            np.testing.assert_allclose(got[~np.isnan(want)], want[~np.isnan(want)], rtol=1e-12)
            if n % 2 and n <= size:  # the odd windows: the calibration mean itself (was a twin)
                ref = running_mean(x, n)
                np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
                np.testing.assert_allclose(got[~np.isnan(ref)], ref[~np.isnan(ref)], rtol=1e-12, atol=0.0)
    with pytest.raises(ValueError):
        segments._running_mean(np.array([]), 3)
