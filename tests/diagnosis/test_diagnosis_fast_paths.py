"""The diagnosis's fast paths against the exact computations they replace.

- ``Blocks.mean`` (a reshape-sum) against the scatter-add (``np.bincount``) definition of a block
  mean over valid, finite samples, with NaNs, invalid samples and a short last block.
- the signatures (``Diagnosis._jacobian``: compiled estimator when loaded, threads over the
  parameters, block means of the run-to-run difference) against the reference computation done
  here step by step: the numpy estimator, each run's block means by ``np.bincount``, the
  reference's linear map of each run, central differences of those (one-sided for the switch).
"""
from __future__ import annotations

import numpy as np

from wind_node.diagnosis import effects as E
from wind_node.diagnosis.concealed import CASES, file_installation, sim_config
from wind_node.diagnosis.core import Diagnosis
from wind_node.diagnosis.data import Blocks
from wind_node.physics import estimator
from wind_node.sim.simulate import simulate


def _bincount_mean(blocks, x):
    good = blocks.sample_valid & np.isfinite(x)
    s = np.bincount(blocks.index, weights=np.where(good, x, 0.0), minlength=blocks.nb)
    c = np.bincount(blocks.index, weights=good.astype(float), minlength=blocks.nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = s / c
    m[~blocks.valid | (c == 0)] = np.nan
    return m


def test_block_means_equal_the_scatter_add_definition() -> None:
    rng = np.random.default_rng(4)
    for n, per_s in ((1001, 0.1), (1000, 0.1), (37, 1.0), (5, 1.0)):
        t = np.arange(n) * 0.01
        valid = rng.random(n) > 0.2
        valid[300:390] = False  # a block below half filled
        b = Blocks(t, valid, per_s)
        x = 1e5 + rng.normal(0.0, 50.0, n)
        m = b.mean(x)
        ref = _bincount_mean(b, x)
        assert np.array_equal(np.isnan(m), np.isnan(ref))
        ok = ~np.isnan(ref)
        assert np.allclose(m[ok], ref[ok], rtol=1e-14, atol=0.0)
        x[rng.random(n) < 0.1] = np.nan  # NaN samples count as missing
        m, ref = b.mean(x), _bincount_mean(b, x)
        assert np.array_equal(np.isnan(m), np.isnan(ref))
        ok = ~np.isnan(ref)
        assert np.allclose(m[ok], ref[ok], rtol=1e-14, atol=0.0)


def _reference_jacobian(d):
    """The signatures as computed before the fast path (numpy estimator, serial)."""
    jev, inst, blocks = d.jev, d.inst0, d.blocks

    def run(i):
        a = jev.align(i)
        out = estimator.estimate_aligned(a, i, backend="numpy")
        cols = jev._columns(a, out, i)
        for k, v in cols.items():
            bad = ~np.isfinite(v)
            cols[k] = np.where(bad, jev.base[k], v)
        return cols

    def lin(cols):
        bm = {k: _bincount_mean(blocks, v) for k, v in cols.items()}
        return d.ref.stack(d.ref.residual(bm, linear=True))

    cols = []
    for eid, p in d.meta:
        if E.EFFECTS[eid].switch:
            cols.append(lin(run(E.with_values(inst, [(p, 1.0)]))) - lin(run(inst)))
        else:
            h = p.step
            cols.append((lin(run(E.shifted(inst, [p], [h]))) - lin(run(E.shifted(inst, [p], [-h]))))
                        / (2.0 * h))
    return np.stack(cols, axis=1)


def test_signatures_equal_the_serial_numpy_finite_differences() -> None:
    case = CASES["two_effects"]
    res = simulate(sim_config(case, 11, 0.12))
    inst = file_installation(case).replace(moist_air=False)  # the humidity switch too
    d = Diagnosis(res.streams, inst)
    d.jev = d._jacobian_source()
    J, meta = d._jacobian()
    d.meta = meta
    assert {eid for eid, _ in meta} == set(E.EFFECT_IDS)
    ref = _reference_jacobian(d)
    size = np.max(np.abs(ref), axis=0)
    assert np.all(size > 0)
    err = np.max(np.abs(J - ref), axis=0) / size
    # equal to the estimator paths' rounding (kernel vs numpy ~1e-14 relative of p_s ~ 1e5 Pa,
    # over steps of 0.005 s or 0.01 in a gain)
    assert np.max(err) < 1e-6, {m[1].name: f"{e:.1e}" for m, e in zip(meta, err)}


def test_welch_with_segments_detrended_at_once_equals_scipy() -> None:
    from scipy import signal

    from wind_node.diagnosis.locate import welch_linear
    rng = np.random.default_rng(5)
    for n, nper in ((30001, 512), (4096 + 77, 256), (2048, 2048)):
        i = np.arange(n)
        x = rng.normal(0.0, 1.0, n) + 3.0 * np.sin(0.3 * i) + 1e-3 * i + 50.0
        f0, P0 = signal.welch(x, fs=100.0, nperseg=nper, detrend="linear")
        f1, P1 = welch_linear(x, 100.0, nper)
        assert np.array_equal(f0, f1)
        assert np.allclose(P1, P0, rtol=1e-10, atol=0.0)


def test_running_median_equals_scipy_median_filter() -> None:
    from scipy import ndimage

    from wind_node.diagnosis.locate import running_median
    rng = np.random.default_rng(6)
    for n, w in ((257, 26), (40, 5), (11, 5), (3, 5)):
        x = rng.normal(0.0, 1.0, n)
        x[n // 2] = 40.0  # a line
        assert np.array_equal(running_median(x, w), ndimage.median_filter(x, size=2 * w + 1, mode="nearest"))
