"""Effects outside the contract: tube resonance and boom vibration show where they should."""

import numpy as np
import pytest
from scipy import signal
from sim_helpers import make_config, run

from wind_node.analysis.sim import Atmosphere, BoomVibration, Extras, TubeResonance, Turbulence, level

ATM = Atmosphere(turbulence=Turbulence.isotropic(1.5, 100.0))


def test_tube_resonance_transfer_function():
    base = run(make_config([level(120)], atm=ATM, seed=3))
    res = run(
        make_config([level(120)], atm=ATM, seed=3, extras=Extras(tube_resonance=TubeResonance(17.0, 0.1)))
    )
    x = base.streams["probe"]["dp_alpha"]
    y = res.streams["probe"]["dp_alpha"]
    f, pxy = signal.csd(x, y, fs=100.0, nperseg=1024)
    _, pxx = signal.welch(x, fs=100.0, nperseg=1024)
    H = np.abs(pxy / pxx)
    k = np.argmax(H)
    assert f[k] == pytest.approx(17.0, abs=0.5)
    assert H[k] > 3.0  # resonant peak (ideal 1/(2ζ) = 5)
    assert np.allclose(H[(f > 0.05) & (f < 2.0)], 1.0, atol=0.03)  # unity at low frequency
    assert y.mean() == pytest.approx(x.mean(), rel=1e-3)
    # the truth and the INS do not see it
    assert np.array_equal(base.truth["alpha"], res.truth["alpha"])
    assert np.array_equal(base.streams["attitude"]["pitch"], res.streams["attitude"]["pitch"])


def test_boom_vibration_line():
    vib = BoomVibration(17.3, alpha_amp_deg=0.2, beta_amp_deg=0.1)
    base = run(make_config([level(60)], seed=3))
    res = run(make_config([level(60)], seed=3, extras=Extras(boom_vibration=vib)))
    pr, tr = res.streams["probe"], res.truth
    K = 0.0789 + 0.0001 * tr["mach"]
    a_i = pr["dp_alpha"] / (K * pr["q_ci"])
    d = a_i - np.degrees(tr["alpha"])
    assert np.abs(d).max() == pytest.approx(0.2, rel=0.02)
    spec = np.abs(np.fft.rfft(d))
    f = np.fft.rfftfreq(d.size, 0.01)
    assert f[np.argmax(spec)] == pytest.approx(17.3, abs=0.05)
    b_i = pr["dp_beta"] / (K * pr["q_ci"])
    assert np.abs(b_i - np.degrees(tr["beta"])).max() == pytest.approx(0.1, rel=0.02)
    for s in ("attitude", "velocity", "temperature"):
        for c in base.streams[s]:
            assert np.array_equal(base.streams[s][c], res.streams[s][c])


def test_extras_validated():
    with pytest.raises(ValueError, match="freq_hz"):
        run(make_config([level(5)], extras=Extras(tube_resonance=TubeResonance(60.0))))
    with pytest.raises(ValueError, match="channels"):
        run(make_config([level(5)], extras=Extras(tube_resonance=TubeResonance(channels=("x",)))))
