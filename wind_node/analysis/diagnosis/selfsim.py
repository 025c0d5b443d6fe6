"""Simulate the recording: its own INS trajectory, the installation file, a constrained wind.

The simulated flow at the probe is the probe's ground velocity (INS velocity plus the lever-arm
rotation term, exactly as in the recording) minus the model wind of the self reference (steady per
window, zero mean vertical wind); static pressure and temperature are the window models
(hydrostatic pressure along the flown altitude, temperature linear in altitude; without an
altitude stream the static pressure is taken as estimated). The simulator's
own forward model (``wind_node.analysis.sim.probe``: moist-air impact pressure, Mach, total temperature and
``probe_forward`` applying every installation parameter) turns this into probe readings, which are
compared with the recorded ones channel by channel.

Adapter note: ``wind_node.analysis.sim`` has no callable taking an external trajectory, so this module
feeds the sim's forward functions directly (they take flow arrays and an Installation).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.sim import probe as sim_probe
from wind_node.analysis.sim.atmosphere import CP_D, CV_D
from wind_node.analysis.sim.atmosphere import moist_air as sim_moist_air
from wind_node.physics import frames
from wind_node.physics.constants import DEG, R_DRY

if TYPE_CHECKING:
    from wind_node.analysis.diagnosis.data import Blocks
    from wind_node.analysis.diagnosis.reference import Reference
    from wind_node.physics.installation import Installation

READINGS = ("p_si", "q_ci", "dp_alpha", "dp_beta", "T_total")
UNITS = {
    "p_si": "Pa",
    "q_ci": "Pa",
    "dp_alpha": "Pa",
    "dp_beta": "Pa",
    "T_total": "K",
    "tas": "m/s",
    "alpha": "deg",
    "beta": "deg",
}


def simulate_recording(
    a: dict[str, np.ndarray],
    out: dict[str, np.ndarray],
    inst: Installation,
    ref: Reference,
    blocks: Blocks,
    bm: dict[str, np.ndarray],
    p_scale: np.ndarray,
) -> dict[str, np.ndarray]:
    """Full-rate simulated readings and flow for the self reference.

    a, out: aligned inputs and estimator output of the recording for ``inst``; ref: the self
    Reference; blocks: Blocks; bm: block means of the estimator columns (u, v, w, p_s, T_s);
    p_scale: exp(Phi) per sample, the block version of which is ``ref.p_scale``.
    Returns {name: array}: p_si, q_ci, dp_alpha, dp_beta, T_total, tas, alpha, beta (rad).
    """
    idx = blocks.index
    alt = a["alt"]
    u_mod = ref.wind_proj.model_full(np.asarray(bm["u"]), idx, alt)
    v_mod = ref.wind_proj.model_full(np.asarray(bm["v"]), idx, alt)
    # the hydrostatic window model of p_s exp(Phi), back to Pa at each sample
    if "p_red" in bm:
        p_red_b = np.nan_to_num(np.asarray(bm["p_red"]))
        p_mod = ref.p_proj.model_full(p_red_b, idx, alt) / p_scale
    else:  # no altitude: no pressure reference, the static pressure is taken as estimated
        p_mod = np.asarray(out["p_s"], dtype=float)
    T_mod = ref.t_proj.model_full(np.asarray(bm["T_s"]), idx, alt)
    # flow: recorded air velocity corrected by the wind the model leaves out
    dn = out["v"] - v_mod
    de = out["u"] - u_mod
    dd = -out["w"]
    bx, by, bz = frames.ned_to_body(dn, de, dd, a["roll"], a["pitch"], a["heading"])
    ux, uy, uz = out["ua_x"] + bx, out["ua_y"] + by, out["ua_z"] + bz
    tas = np.sqrt(ux * ux + uy * uy + uz * uz)
    alpha = np.arctan2(uz, ux)
    beta = np.arctan2(uy, ux)
    if inst.moist_air:
        R, kappa, _, _ = sim_moist_air(p_mod, T_mod, a["rh"])
    else:
        R = np.full_like(tas, R_DRY)
        kappa = np.full_like(tas, CP_D / CV_D)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        q_c = sim_probe.dynamic_pressure(tas, p_mod, T_mod, R, kappa)
        mach = sim_probe.mach_number(q_c, p_mod, kappa)
        fwd = sim_probe.probe_forward(alpha, beta, q_c, mach, inst)
        T_tot = sim_probe.total_temperature(T_mod, mach, kappa, inst.temperature_recovery)
    return {
        "p_si": p_mod + fwd["dps"],
        "q_ci": fwd["q_ci"],
        "dp_alpha": fwd["dp_alpha"],
        "dp_beta": fwd["dp_beta"],
        "T_total": T_tot,
        "tas": tas,
        "alpha": alpha,
        "beta": beta,
    }


def recorded(a: dict[str, np.ndarray], out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The recorded readings and the estimated flow, same keys as :func:`simulate_recording`."""
    return {
        "p_si": a["p_si"],
        "q_ci": a["q_ci"],
        "dp_alpha": a["dp_alpha"],
        "dp_beta": a["dp_beta"],
        "T_total": a["T_total"],
        "tas": out["tas"],
        "alpha": out["alpha"],
        "beta": out["beta"],
    }


def reading_residuals(rec: dict[str, np.ndarray], sim: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """recorded - simulated per channel; angles in degrees."""
    res = {}
    for k in rec:
        d = np.asarray(rec[k], dtype=float) - np.asarray(sim[k], dtype=float)
        if k in ("alpha", "beta"):
            d = d / DEG
        res[k] = d
    return res
