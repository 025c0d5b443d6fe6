"""The vectorised helpers against their definitions (per-block numpy means, leave-one-group-out
least squares, np.cov), and the plotting envelope keeps every extreme."""

import numpy as np

from wind_node.analysis.calibration import dlr
from wind_node.analysis.calibration.common import Blocks, cov2, fixed_blocks, running_mean
from wind_node.analysis.calibration.report import envelope


def test_block_means_follow_the_per_block_rule():
    rng = np.random.default_rng(1)
    x = rng.normal(size=5000)
    good = rng.random(5000) > 0.3
    x[17] = np.nan  # a NaN on a good sample spoils its block
    good[17] = True
    x[400] = np.nan  # a NaN on a flagged sample does not
    good[400] = False
    good[1000:1080] = False  # mostly flagged: too few good samples
    slices = [slice(a, a + n) for a, n in ((0, 100), (380, 50), (1000, 100), (2000, 1), (3000, 7))]
    got = Blocks(slices).mean(x, good)
    for k, sl in enumerate(slices):
        g = good[sl]
        if g.sum() < max(0.5 * (sl.stop - sl.start), 2) or not np.isfinite(x[sl][g]).all():
            assert np.isnan(got[k]), k
        else:
            assert abs(got[k] - x[sl][g].mean()) < 1e-12, k
    assert np.isnan(got[0]) and np.isfinite(got[1]) and np.isnan(got[2]) and np.isnan(got[3])
    b = Blocks(fixed_blocks(10, 1000, 100))
    assert b.n == 9 and np.allclose(b.plain_mean(np.arange(2000.0)), [59.5 + 100 * k for k in range(9)])
    assert b.all_good(good).tolist() == [good[s].all() for s in b.slices]


def test_cross_validation_is_leave_one_group_out():
    rng = np.random.default_rng(2)
    n = 300
    q = rng.uniform(1.5, 4.0, n)
    groups = rng.integers(0, 8, n)
    X = np.column_stack([q, q**2, q**3] + [(groups == g).astype(float) for g in range(3)])
    y = X @ rng.normal(size=X.shape[1]) + rng.normal(scale=0.1, size=n)
    got = dlr._cross_validate(X, y, groups)
    want = []
    for g in np.unique(groups):
        test = groups == g
        if np.linalg.matrix_rank(X[~test]) < X.shape[1]:
            continue  # its indicator column vanishes without it
        c = np.linalg.lstsq(X[~test], y[~test], rcond=None)[0]
        want.append(y[test] - X[test] @ c)
    want = np.concatenate(want)
    assert got.size == want.size < n  # the folds of groups 0-2 cannot be fitted
    assert np.allclose(got, want, atol=1e-8)


def test_cov2_and_envelope():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=1000), rng.normal(size=1000)
    assert abs(cov2(x, y) - np.cov(x, y)[0, 1]) < 1e-14
    t = np.arange(100000) * 0.01
    s = np.sin(t) + 0.01 * rng.normal(size=t.size)
    s[54321] = 9.0  # a spike survives the decimation
    s[7000:7100] = np.nan
    te, se = envelope(t, s, n_bins=1000)
    assert se.size <= 2 * 1000 + 200 and np.all(np.diff(te) >= 0)
    assert np.nanmax(se) == 9.0 and np.nanmin(se) == np.nanmin(s) and np.isnan(se).any()


def test_running_mean_is_the_nan_aware_mean_of_its_window():
    """Odd and even windows, longer than the series too: the window of sample i is
    [i - n // 2, i - n // 2 + n) clipped to the series, NaNs left out, NaN where it holds none."""
    rng = np.random.default_rng(5)
    for size in (1, 2, 5, 10, 33):
        x = rng.normal(2.0, 1.0, size)
        x[rng.random(size) < 0.3] = np.nan
        for n in (1, 2, 3, 4, 7, 10, 40):
            want = []
            for i in range(size):
                w = x[max(0, i - n // 2) : max(0, i - n // 2 + n)]
                w = w[np.isfinite(w)]
                want.append(np.mean(w) if w.size else np.nan)
            got = running_mean(x, n)
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
            np.testing.assert_allclose(got[~np.isnan(got)], np.array(want)[~np.isnan(got)], rtol=1e-12)
