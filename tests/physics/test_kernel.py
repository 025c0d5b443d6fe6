"""The numba kernel of estimate_aligned against the numpy reference path, and its fallbacks.

The numpy path (airdata, flow_angles, static_error, wind, frames) is the readable reference,
checked elsewhere against the papers, the simulator and the NCAR recording; the kernel is a second
implementation written separately (own exp/log/sin/cos, its own pass scheduling), so the two
agreeing on random and hostile inputs is a real check of both. Contract: 1e-9 relative on TAS and
wind (wind relative to |wind| + TAS), 1e-12 rad on the flow angles, identical flags and NaNs.
"""
import itertools
import warnings

import zlib

import numpy as np
import pytest

from wind_node.physics import estimator as est
from wind_node.physics import kernel
from wind_node.physics.installation import Installation

pytestmark = pytest.mark.skipif(not kernel.available(), reason=f"numba kernel: {kernel.unavailable_reason()}")

AVENTECH = (0.525, 7.569, -1.347, 1.447, 2.085, 11.571, 0.132, -0.0436, 0.0463)  # Delene & Kruse Table 1
EFFECTS = dict(lever_arm=(3.2, -2.5, 0.6), alpha_gain=0.78, alpha_offset_deg=2.5, beta_gain=1.04,
               beta_offset_deg=-0.3, static_error_poly=(30.0, 0.09, -4e-6, 1e-12),
               static_error_beta_poly=(0.5, -10.0, -1.63), static_error_alpha_poly=(1.0, 2.0, 0.3),
               stagnation_loss=0.4, temperature_recovery=0.97)
MODELS = {"k_factor": {}, "aventech": {"aventech_coefficients": AVENTECH},
          "radome": {"radome_alpha": (4.6049, 18.4376, 6.7646), "radome_beta": (-0.05288, 21.155, 0.5)}}
HOSTILE = (np.nan, 0.0, -0.0, -1.0, -5e4, np.inf, -np.inf, 1e300, 1e-310, 5e-324, 1e7, -1e7)


def inputs(n, rng, hostile=0.0):
    """Aligned columns over the whole flight envelope (and beyond: q_ci up to Mach ~1, flow
    angles up to ~+-40 deg, low airspeeds); a fraction ``hostile`` of the values replaced by NaN,
    zeros, negatives, infinities, subnormals and huge numbers."""
    a = {"t": np.arange(n) * 0.01}
    a["p_si"] = rng.uniform(20000, 101000, n)
    a["q_ci"] = rng.uniform(50, 30000, n)
    a["dp_alpha"] = a["q_ci"] * 0.0789 * rng.normal(2.0, 3.0, n)
    a["dp_beta"] = a["q_ci"] * 0.0789 * rng.normal(0.0, 3.0, n)
    a["T_total"] = rng.uniform(220, 320, n)
    a["rh"] = rng.uniform(-0.1, 1.6, n)
    a["roll"] = rng.normal(0, 0.5, n)
    a["pitch"] = rng.normal(0, 0.3, n)
    a["heading"] = rng.uniform(0, 2 * np.pi, n)
    for k in ("p", "q", "r"):
        a[k] = rng.normal(0, 0.2, n)
    for k in ("v_n", "v_e"):
        a[k] = rng.normal(0, 100, n)
    a["v_d"] = rng.normal(0, 5, n)
    a["flags"] = (rng.random(n) < 0.02).astype(np.uint32) * np.uint32(est.NO_INS)
    if hostile:
        for k in ("p_si", "q_ci", "dp_alpha", "dp_beta", "rh", "roll", "pitch", "heading", "p", "v_n"):
            idx = rng.random(n) < hostile
            a[k][idx] = rng.choice(HOSTILE, idx.sum())
        # a temperature of -1e7 K makes kappa ~ 1 and (1+q/p)^((kappa-1)/kappa) - 1 lose 10 digits in
        # either path: only the non-physical values that stay well-conditioned
        idx = rng.random(n) < hostile
        a["T_total"][idx] = rng.choice((np.nan, 0.0, -1.0, np.inf, 5e-324), idx.sum())
    return a


def installations():
    for (model, kw), effects, moist in itertools.product(MODELS.items(), (False, True), (True, False)):
        kw = dict(kw, flow_angle_model=model, moist_air=moist)
        if effects:
            kw.update(EFFECTS)
        yield pytest.param(Installation(**kw), id=f"{model}-{'effects' if effects else 'plain'}-"
                                                  f"{'moist' if moist else 'dry'}")


def assert_same(ref, got):
    """The contract between the two paths (module docstring)."""
    np.testing.assert_array_equal(got["flags"], ref["flags"])
    np.testing.assert_array_equal(got["t"], ref["t"])
    tas = np.abs(ref["tas"])
    for k in est.OUTPUT_KEYS:
        x, y = ref[k], got[k]
        np.testing.assert_array_equal(np.isnan(y), np.isnan(x), err_msg=f"NaNs of {k}")
        ok = ~np.isnan(x)
        x, y = x[ok], y[ok]
        if k in ("alpha", "beta"):
            err, tol = np.abs(y - x), 1e-12
        elif k in ("u", "v", "w", "ua_x", "ua_y", "ua_z"):
            err, tol = np.abs(y - x) / (np.abs(x) + tas[ok]), 1e-9
        elif k == "dps":  # dps crosses zero: relative to the dynamic pressure it corrects
            err, tol = np.abs(y - x) / (np.abs(x) + np.abs(ref["q_c"][ok])), 1e-9
        else:
            with np.errstate(invalid="ignore", divide="ignore"):
                err, tol = np.where(x == y, 0.0, np.abs(y - x) / np.abs(x)), 1e-9
        assert err.size == 0 or err.max() <= tol, f"{k}: worst difference {err.max():.3g} > {tol}"


@pytest.mark.parametrize("inst", installations())
@pytest.mark.parametrize("hostile", [0.0, 0.02, 0.3])
def test_kernel_equals_numpy_path(inst, hostile):
    # crc32, not hash(): str hashes are salted per process, the seed must not change between runs
    rng = np.random.default_rng(zlib.crc32(repr((inst.flow_angle_model, inst.moist_air, hostile)).encode()))
    a = inputs(20000, rng, hostile)
    for block in (est.BLOCK, 1000):
        ref = est.estimate_aligned(a, inst, block=block, backend="numpy")
        got = est.estimate_aligned(a, inst, block=block, backend="numba")
        assert_same(ref, got)
    # the sane samples are actually computed, not all flagged away
    assert hostile > 0 or np.count_nonzero(got["flags"] == 0) > 0.5 * len(got["flags"])


def test_hand_cases():
    inst = Installation(**EFFECTS)
    a = inputs(40, np.random.default_rng(1))
    a["q_ci"][0] = np.nan  # NaN input
    a["p_si"][1] = 0.0  # zero pressure
    a["p_si"][2] = -3.0  # negative pressure
    a["q_ci"][3] = 60.0  # ~10 m/s: low TAS
    a["dp_alpha"][4] = 50 * a["q_ci"][4]  # huge flow angle (past the stagnation-loss pole too)
    a["roll"][5] = 1e9  # attitude beyond the fast reduction: libm path
    a["heading"][6] = -np.inf
    ref = est.estimate_aligned(a, inst, backend="numpy")
    got = est.estimate_aligned(a, inst, backend="numba")
    assert_same(ref, got)
    assert got["flags"][0] & est.NAN_INPUT and got["flags"][1] & est.OUT_OF_RANGE
    assert got["flags"][2] & est.OUT_OF_RANGE and got["flags"][3] & est.LOW_TAS
    assert got["flags"][4] & est.NAN_BITS and got["flags"][6] & est.NAN_INPUT
    assert got["flags"][5] == 0 and np.isfinite(got["u"][5])
    assert np.isnan(got["u"][:5]).all() and np.isnan(got["dps"][:5]).all()
    # N = 1 (live) and N = 0
    for i in (7, 13):
        one = {k: v[i:i + 1] for k, v in a.items()}
        assert_same(est.estimate_aligned(one, inst, backend="numpy"),
                    est.estimate_aligned(one, inst, backend="numba"))
    empty = est.estimate_aligned({k: v[:0] for k, v in a.items()}, inst, backend="numba")
    assert all(len(v) == 0 for v in empty.values())


def test_pass_count_changes_from_block_to_block():
    """The kernel guesses each block's number of solver passes from the block before; blocks that
    need fewer or more are computed again. Here the blocks alternate between 2 and more passes."""
    inst = Installation(static_error_poly=(30.0, 0.3, -4e-5, 0.0), moist_air=False)
    a = inputs(6000, np.random.default_rng(2))
    slow = (np.arange(6000) // 1000) % 2 == 1
    a["q_ci"][~slow] = 3000.0  # same q everywhere: dps settles in 2 passes
    ref = est.estimate_aligned(a, inst, block=1000, backend="numpy")
    F, I = est._packed(inst)  # noqa: E741
    outs = [np.empty(6000) for _ in kernel.OUT_ORDER]
    flags = np.empty(6000, dtype=np.uint32)
    redone = kernel.run([a[k] for k in kernel.IN_ORDER], outs, a["flags"], flags, F, I, 1000)
    assert redone >= 3
    got = dict(zip(kernel.OUT_ORDER, outs), flags=flags, t=a["t"])
    assert_same(ref, got)


@pytest.mark.parametrize("lo, hi", [(-745.0, 709.0), (-1.0, 1.0), (-1e-8, 1e-8)])
def test_exp(lo, hi):
    x = np.linspace(lo, hi, 20001)
    got = np.array([kernel._exp(v) for v in x])
    ref = np.exp(x)
    assert np.all(np.abs(got - ref) <= 2 * np.spacing(ref))
    special = [np.nan, np.inf, -np.inf, 710.0, -746.0, 0.0]
    with np.errstate(over="ignore"):
        np.testing.assert_array_equal([kernel._exp(v) for v in special], np.exp(special))


def test_log_and_pow():
    x = np.concatenate([np.geomspace(5e-324, 1e308, 4001), np.linspace(0.5, 2.5, 4001)])
    got = np.array([kernel._log(v) for v in x])
    ref = np.log(x)
    assert np.all(np.abs(got - ref) <= 2 * np.spacing(np.abs(ref)) + 1e-300)
    special = [0.0, -0.0, -1.0, np.inf, -np.inf, np.nan]
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal([kernel._log(v) for v in special], np.log(special))
        b = np.array([1.0, 1.02, 1.5, 1.9, 0.0, -0.0, -1.0, np.inf, -np.inf, np.nan, 5e-324])
        e = 0.2857
        ref = b ** e
    got = np.array([kernel._pow(v, e) for v in b])
    ok = np.isfinite(ref) & (ref != 0)
    np.testing.assert_array_equal(got[~ok], ref[~ok])  # 0, inf, NaN exactly as numpy.power
    # exp(e log b) carries the rounding of e log b: 2 ulp + |e log b| ulp (1-2 ulp for Mach < 1)
    allowed = (2 + np.abs(e * np.log(b[ok]))) * np.spacing(ref[ok])
    assert np.all(np.abs(got[ok] - ref[ok]) <= allowed)


def test_sincos_and_tan():
    x = np.concatenate([np.linspace(-8, 8, 20001), np.linspace(-9.9e5, 9.9e5, 2001),
                        np.arange(-40, 41) * np.pi / 2])
    sc = np.array([kernel._sincos(v) for v in x])
    for got, ref in ((sc[:, 0], np.sin(x)), (sc[:, 1], np.cos(x))):
        assert np.all(np.abs(got - ref) <= 2 * np.spacing(1.0) * np.maximum(np.abs(ref), 1e-3))
    t = np.linspace(-1.5, 1.5, 20001)
    got = np.array([kernel._tan(v) for v in t])
    assert np.all(np.abs(got - np.tan(t)) <= 4 * np.spacing(np.abs(np.tan(t))))
    assert all(np.isnan(kernel._sincos(v)).all() for v in (np.nan, np.inf, 2e6))  # callers use libm


def test_fallback_without_numba_warns_once(monkeypatch):
    inst = Installation()
    a = inputs(50, np.random.default_rng(3))
    ref = est.estimate_aligned(a, inst, backend="numpy")
    monkeypatch.setattr(kernel, "_state", {"error": "ModuleNotFoundError: No module named 'numba'", "warm": True})
    monkeypatch.setattr(est, "_FALLBACK_WARNED", [])
    with pytest.warns(RuntimeWarning, match="numpy path"):
        got = est.estimate_aligned(a, inst)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once a process
        est.estimate_aligned(a, inst)
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k])
    with pytest.raises(RuntimeError, match="numba"):
        est.estimate_aligned(a, inst, backend="numba")


def test_kernel_failure_falls_back(monkeypatch):
    inst = Installation()
    a = inputs(50, np.random.default_rng(4))
    ref = est.estimate_aligned(a, inst, backend="numpy")

    def broken(*args):
        raise TypeError("Failed in nopython mode pipeline (step: nopython frontend)")

    monkeypatch.setattr(kernel, "kernel", broken)
    monkeypatch.setattr(kernel, "_state", {"error": None, "warm": True})
    monkeypatch.setattr(est, "_FALLBACK_WARNED", [])
    with pytest.warns(RuntimeWarning, match="TypeError"):
        got = est.estimate_aligned(a, inst)
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k])
    assert not kernel.available()  # not tried again in this process
    with pytest.raises(RuntimeError):
        est.estimate_aligned(a, inst, backend="numba")


def test_odd_dtypes_and_arguments():
    inst = Installation()
    a = inputs(100, np.random.default_rng(5))
    a32 = dict(a, p_si=a["p_si"].astype(np.float32))
    # auto: the numpy path with numpy's own float32 arithmetic, exactly
    ref = est.estimate_aligned(a32, inst, backend="numpy")
    got = est.estimate_aligned(a32, inst)
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k])
    # numba asked for: converted to float64
    conv = est.estimate_aligned(dict(a, p_si=a32["p_si"].astype(float)), inst, backend="numba")
    np.testing.assert_array_equal(est.estimate_aligned(a32, inst, backend="numba")["u"], conv["u"])
    strided = {k: np.repeat(v, 2)[::2] for k, v in a.items()}  # views, not contiguous
    assert_same(est.estimate_aligned(a, inst, backend="numpy"),
                est.estimate_aligned(strided, inst, backend="numba"))
    with pytest.raises(ValueError, match="backend"):
        est.estimate_aligned(a, inst, backend="fortran")
    with pytest.raises(ValueError, match="block"):
        est.estimate_aligned(a, inst, block=0)
    with pytest.raises(ValueError, match="p_si"):
        est.estimate_aligned(dict(a, p_si=a["p_si"].astype(object)), inst, backend="numba")


def test_input_flags_kept_and_inputs_untouched():
    inst = Installation()
    a = inputs(64, np.random.default_rng(6))
    a["flags"][:] = 0
    a["flags"][3] = est.NO_INS
    a["flags"][4] = est.DUPLICATE_STAMP
    before = {k: v.copy() for k, v in a.items()}
    got = est.estimate_aligned(a, inst, backend="numba")
    for k in a:
        np.testing.assert_array_equal(a[k], before[k])
    assert got["flags"][3] == est.NO_INS and np.isnan(got["u"][3]) and np.isnan(got["tas"][3])
    assert got["flags"][4] == est.DUPLICATE_STAMP and np.isfinite(got["u"][4])
    no_flags = {k: v for k, v in a.items() if k != "flags"}
    assert est.estimate_aligned(no_flags, inst, backend="numba")["flags"][3] == 0


def _recorded_streams(rng, n, hostile):
    """Streams as a recording gives them: INS with jitter and gaps around the probe times,
    heading and roll across their wrap, slow streams at a tenth of the rate; ``hostile``: NaN
    values, NaN/duplicated/unsorted source stamps."""
    t = 1.7e9 + np.arange(n) * 0.01
    probe = {"t": t, "p_si": rng.uniform(6e4, 9e4, n), "q_ci": rng.uniform(2e3, 4e3, n),
             "dp_alpha": rng.normal(0, 300, n), "dp_beta": rng.normal(0, 300, n)}
    ti = t + 0.003 + rng.normal(0, 0.001, n)
    keep = rng.random(n) > 0.01  # gaps
    ti = np.sort(ti[keep])
    m = ti.size
    att = {"t": ti, "roll": np.pi + np.cumsum(rng.normal(0, 0.05, m)),
           "pitch": rng.normal(0, 0.1, m), "heading": np.mod(np.cumsum(rng.normal(0.01, 0.2, m)), 2 * np.pi),
           "p": rng.normal(0, .1, m), "q": rng.normal(0, .1, m), "r": rng.normal(0, .1, m)}
    att["roll"] = np.mod(att["roll"] + np.pi, 2 * np.pi) - np.pi
    vel = {"t": ti.copy(), "v_n": rng.normal(0, 60, m), "v_e": rng.normal(0, 60, m),
           "v_d": rng.normal(0, 2, m)}
    slow = t[::10] + rng.normal(0, 0.02, t[::10].size)
    tem = {"t": np.sort(slow), "T_total": rng.uniform(260, 300, slow.size)}
    hum = {"t": np.sort(slow), "rh": rng.uniform(0, 1, slow.size)}
    fix = {"t": t[::5].copy(), "alt": rng.uniform(0, 3e3, t[::5].size), "lat": rng.uniform(40, 50, t[::5].size),
           "lon": rng.uniform(0, 10, t[::5].size)}
    streams = {"probe": probe, "attitude": att, "velocity": vel, "temperature": tem, "humidity": hum,
               "fix": fix}
    if hostile:
        for s in (att, vel, hum):
            for k in s:
                if k != "t":
                    s[k][rng.random(s[k].size) < hostile] = rng.choice((np.nan, np.inf, -np.inf))
        att["t"][5] = att["t"][4]  # duplicate
        vel["t"][7] = np.nan
        tem["t"][[3, 9]] = tem["t"][[9, 3]]  # unsorted
    return streams


@pytest.mark.parametrize("hostile", [0.0, 0.05])
def test_compiled_alignment_equals_numpy_alignment_bit_for_bit(hostile):
    """estimator.align's compiled twin (kernel.align_columns): every aligned column, flag and
    validity identical to the numpy reference (alignment.align_stream), NaN for NaN."""
    inst = Installation(**EFFECTS, heading_offset_deg=1.5)
    rng = np.random.default_rng(7 + int(hostile * 100))
    streams = _recorded_streams(rng, 5000, hostile)
    # targets outside the sources, and exact hits
    streams["probe"]["t"][:3] -= 50.0
    streams["probe"]["t"][-2:] += 50.0
    streams["probe"]["t"][100] = streams["attitude"]["t"][90] + inst.pressure_delay_s
    with np.errstate(invalid="ignore"):  # the reference meets the infinities too
        ref = est.align(streams, inst)
    got = est.align(streams, inst, backend="numba")
    assert set(got) == set(ref)
    for k, v in ref.items():
        np.testing.assert_array_equal(got[k], v, err_msg=k)  # NaN equals NaN here
        assert got[k].dtype == v.dtype, k
    assert (ref["flags"] & est.NO_INS).any()
    # an empty stream, and one whose stamps are all NaN
    for case in ({"t": np.zeros(0), "T_total": np.zeros(0)}, {"t": np.full(3, np.nan), "T_total": np.ones(3)}):
        s = dict(streams, temperature=case)
        with np.errstate(invalid="ignore"):
            a, b = est.align(s, inst), est.align(s, inst, backend="numba")
        for k in a:
            np.testing.assert_array_equal(b[k], a[k], err_msg=k)


@pytest.mark.parametrize("inst", installations())
def test_closed_form_covariance_equals_the_jacobian_sum(inst):
    """uncertainty.covariance_elements_fast (what `windcomp process` runs) against the reference
    covariance_elements (the per-source Jacobians summed), over the envelope and with hostile
    inputs: the same NaNs, every element within 1e-12 of sqrt(var_i var_j)."""
    from wind_node.calibration import uncertainty as unc
    rng = np.random.default_rng(hash((inst.flow_angle_model, inst.moist_air)) % 2**32)
    a = inputs(3000, rng, hostile=0.02)
    a["p"] = rng.normal(0, 0.2, a["t"].size)
    air = est.estimate_aligned(a, inst, backend="numpy")
    sig = unc.InputSigmas(alpha_rel=0.07, heading_deg=0.05, v_d=0.02)
    unc.COV_BLOCK, old = 1024, unc.COV_BLOCK  # several blocks
    try:
        with np.errstate(all="ignore"):
            ref = unc.covariance_elements(a, air, inst, sig)
            got = unc.covariance_elements_fast(a, air, inst, sig)
    finally:
        unc.COV_BLOCK = old
    good = (air["flags"] & est.NAN_BITS) == 0
    assert good.sum() > 2000
    for r, g in zip(ref, got):
        for (i, j), x in r.items():
            y = g[i, j]
            np.testing.assert_array_equal(np.isnan(y), np.isnan(x), err_msg=f"NaNs of {(i, j)}")
            ok = good & np.isfinite(x)
            err = np.abs(y - x)[ok] / np.sqrt(np.abs(r[i, i] * r[j, j]))[ok]
            assert err.max() <= 1e-12, f"{(i, j)}: {err.max():.3g}"
            assert i != j or (y[ok] > 0).all()
