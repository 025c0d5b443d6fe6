"""The Aventech form (Delene & Kruse Eqs. 1-3) fitted by linear regression.

alpha = a0 + a_alpha r_a + a_beta r_b,  beta = b0 + b_alpha r_a + b_beta r_b,
C_p = c0 + c_alpha r_a + c_beta r_b,  dps = C_p q_ci,  with r_a = dp_alpha/q_ci, r_b = dp_beta/q_ci.

References, per 1-s block of the non-turning flight:
- dps: the pressure reference (tower fly-by absolute, hydrostatic per stabilised sequence relative:
  C_p q_ci = c0 q_ci + c_alpha dp_alpha + c_beta dp_beta is linear, one constant per sequence);
- alpha_ref: the angle that makes w = 0; beta_ref: Eq. 17 with the mean wind of the nearby level
  flight (the aircraft velocity relative to that wind, in body axes).
Angles in degrees. The regression runs after the pressure fit, so TAS in the references is the
fitted one.
"""
from __future__ import annotations

import numpy as np

from .common import DEG, Blocks, StepResult, fixed_blocks, index_range, replace_inst
from .dlr import _absolute_dps, _body_air_slice, _lstsq, _reduced_pressure, _sequence_index, reference_wind
from .flight import Flight, dw_d_offsets, valid

LABELS = ("straight_level", "tower_flyby", "speed_change", "pitch_oscillation", "yaw_oscillation",
          "sideslip_step")


def calibrate(flight: Flight, inst, progress=None, block_s=1.0):
    """Fit the nine Aventech coefficients; returns (installation in aventech form, [StepResult])."""
    say = progress or (lambda m: None)
    res = StepResult("aventech", "aventech", "Aventech form by regression (D&K Eqs. 1-3)")
    res.before = {"aventech_coefficients": list(inst.aventech_coefficients)}
    ivs = flight.of(*LABELS)
    if not ivs:
        res.refuse("no straight (non-turning) flight found")
        return inst, [res]
    from .und import to_aventech
    cur = replace_inst(to_aventech(inst), static_error_poly=(0.0, 0.0, 0.0, 0.0),
                       static_error_beta_poly=(0.0, 0.0, 0.0), static_error_alpha_poly=(0.0, 0.0, 0.0))
    a = flight.aligned
    q_ci = np.asarray(a["q_ci"], dtype=float)
    dpa, dpb = np.asarray(a["dp_alpha"], dtype=float), np.asarray(a["dp_beta"], dtype=float)
    nb = flight.n(block_s)
    seq_of = _sequence_index(flight)
    # Eq. 3: pressure
    say("Aventech 1/2: static pressure coefficient (Eq. 3)")
    air = flight.run(cur)
    good = valid(air)
    y_rel, _ = _reduced_pressure(flight, cur, air)
    y_abs = _absolute_dps(flight, cur, air)
    blocks = [(iv, sl) for iv in ivs for sl in fixed_blocks(*index_range(flight.t, iv), nb)]
    B = Blocks([sl for _, sl in blocks])
    ok = B.all_good(good)
    mq, ma, mb, mrel = (B.plain_mean(x) for x in (q_ci, dpa, dpb, y_rel))
    mabs = B.plain_mean(y_abs) if y_abs is not None else None
    rows = []
    for k, (iv, sl) in enumerate(blocks):
        if not ok[k]:
            continue
        if iv.label == "tower_flyby" and y_abs is not None:
            rows.append((mq[k], ma[k], mb[k], mabs[k], -1))
        elif id(iv) in seq_of:
            rows.append((mq[k], ma[k], mb[k], mrel[k], seq_of[id(iv)]))
    R = np.array(rows)
    groups = sorted({int(g) for g in R[:, 4] if g >= 0})
    X = np.column_stack([R[:, 0], R[:, 1], R[:, 2]] + [(R[:, 4] == g).astype(float) for g in groups])
    has_abs = bool(np.any(R[:, 4] < 0))
    if not has_abs:
        # without an absolute reference c0 q_ci is not separable from the sequence constants
        # unless q_ci varies within sequences (speed changes): keep the column anyway
        pass
    cp, covp, resp, sp = _lstsq(X, R[:, 3])
    c = (float(cp[0]), float(cp[1]), float(cp[2]))
    co = list(cur.aventech_coefficients)
    co[6:9] = c
    cur = replace_inst(cur, aventech_coefficients=tuple(co))
    # Eqs. 1-2: flow angles
    say("Aventech 2/2: flow-angle coefficients (Eqs. 1-2)")
    air = flight.run(cur)
    good = valid(air)
    dwe, _ = dw_d_offsets(air, a)
    a_ref = (np.asarray(air["alpha"]) - np.asarray(air["w"]) / dwe) / DEG
    ra, rb = dpa / q_ci, dpb / q_ci
    b_ref = []  # per block, with the reference wind of its own interval
    for iv in ivs:
        i0, i1 = index_range(flight.t, iv)
        nblk = (i1 - i0) // nb
        if nblk == 0:
            continue
        wn, we, wd, _ = reference_wind(flight, air, 0.5 * (iv.t_start + iv.t_end))
        ux, uy, _ = _body_air_slice(flight, air, slice(i0, i0 + nblk * nb), (wn, we, wd))
        b_ref.append(np.degrees(np.arctan2(uy, ux)).reshape(nblk, nb).mean(axis=1))
    b_ref = np.concatenate(b_ref) if b_ref else np.zeros(0)
    ok = B.all_good(good)
    P = np.column_stack([B.plain_mean(x) for x in (ra, rb, a_ref)] + [b_ref])[ok]
    Xa = np.column_stack([np.ones(len(P)), P[:, 0], P[:, 1]])
    ca, cova, resa, sa = _lstsq(Xa, P[:, 2])
    cb, covb, resb, sb = _lstsq(Xa, P[:, 3])
    co[0:3] = [float(x) for x in ca]
    co[3:6] = [float(x) for x in cb]
    cur = replace_inst(cur, aventech_coefficients=tuple(co))
    names = ("a0", "a_alpha", "a_beta", "b0", "b_alpha", "b_beta", "c0", "c_alpha", "c_beta")
    sig = list(np.sqrt(np.diag(cova))) + list(np.sqrt(np.diag(covb))) + list(np.sqrt(np.diag(covp)[:3]))
    res.ok = True
    res.applied = True
    res.found = {"aventech_coefficients": co}
    res.sigma = {n: float(s) for n, s in zip(names, sig)}
    res.sigma.update(alpha_residual_deg=sa, beta_residual_deg=sb, pressure_residual_pa=sp)
    res.n_points = len(P)
    res.intervals = ivs
    if not has_abs:
        res.notes.append("no absolute pressure reference: c0 rests on speed changes within sequences")
    if np.ptp(P[:, 1]) < 0.05:
        res.notes.append("r_beta hardly varies (no sideslip manoeuvres): a_beta, b_beta poorly determined")
    res.notes.append(f"{len(P)} one-second blocks; residuals alpha {sa:.3f} deg, beta {sb:.3f} deg, "
                     f"pressure {sp:.1f} Pa")
    res.points = {"alpha_ref": P[:, 2], "alpha_fit": Xa @ ca, "beta_ref": P[:, 3], "beta_fit": Xa @ cb}
    return cur, [res]
