"""The mismatch diagnosis: locate, explain, model and say when it cannot.

``diagnose(streams, inst, ...)`` compares a recording with a reference (see ``reference``):

1. **Simulate / compare.** The estimator runs with the installation file; block means (1 s) of
   wind, static pressure and temperature, TAS and flow angles are turned into residual channels
   by the reference (self-simulation under the steady-wind, zero-mean-vertical-wind and
   hydrostatic constraints; a given simulation; or a stored solution).
2. **Jacobian.** For every parameter of every effect of the contract's list, the estimator runs
   again with the parameter moved both ways (central differences); the same reference map gives
   the parameter's signature on every residual channel. One mechanism for all 13 effects.
3. **Nuisances and noise.** The atmosphere's and the sensors' slow errors (``nuisance``: mean
   vertical wind, wind drift and shear, GPS altitude) are columns with priors, fitted with every
   candidate (their uncertainty marginalised into the effects' sigma). Each channel's random part
   (turbulence + noise) is an AR(p) model with a variance inflation for the correlation left at
   long lags (``stats.NoiseModel``), estimated on the residual left after fitting every candidate
   and nuisance at once, and whitened with it.
4. **Explain.** Greedy forward selection: each candidate effect (with the effects already chosen)
   is fitted on all manoeuvre folds but one and scored on the held-out one; the effect that
   removes the most held-out chi^2 per parameter is kept when it passes the in-sample and
   out-of-sample thresholds, is identifiable (standard error below a third of a plausible size
   for each kept parameter), physical (bounds, at most ``max_scale_ratio`` plausible sizes) and
   consistent across channels (its fit makes no channel clearly worse). Effects a nuisance
   explains as well are recorded as ``undetermined``; per candidate, ``identifiability`` gives
   the correlated nuisances and effects. After each choice the estimator re-runs with
   the fitted file (a Gauss-Newton step), so the next effect is judged on what is really left.
5. **Locate** (before and after) and the **spectral** check: systematic structure per channel and
   manoeuvre, and narrow spectral lines in the reading residuals, give the mismatch list and,
   when something systematic remains after the explanations, ``unexplained``.
"""

from __future__ import annotations

import importlib
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.diagnosis import effects as E
from wind_node.analysis.diagnosis import locate as L
from wind_node.analysis.diagnosis import nuisance as NU
from wind_node.analysis.diagnosis.data import Blocks, Evaluator, block_drivers, single_blas, thread_map
from wind_node.analysis.diagnosis.reference import Projector, Reference
from wind_node.analysis.diagnosis.segments import block_labels, segment, windows
from wind_node.analysis.diagnosis.selfsim import reading_residuals, recorded, simulate_recording
from wind_node.analysis.diagnosis.stats import ChannelNoise, FoldGram, NoiseModel, selection_interval
from wind_node.physics.constants import DEG, T0_C

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation

# a located mismatch left after the explanations makes the recording "unexplained" beyond this
# many times its detection threshold (the threshold is ~5 sigma for the noise model, which
# carries the turbulence's correlation)
STRONG = 1.5
# the self reference's own approximation (simulated recording vs the estimator's inverse, window
# means, hydrostatics) leaves biases of a few per cent of an effect's plausible size that no noise
# model sees: added in quadrature to every stated sigma against a (self-)simulation. Measured on
# the calm-air cells of the concealed grid (tools/concealed_cases.py --grid): without it +-2 sigma
# covered the truth in 22 of 25 fits there.
MODEL_SIGMA_FLOOR = 0.05
HUBER_C = 3.0  # whitened residual beyond which a block's weight falls as 1/|z|
# a parameter whose standard error exceeds this share of its plausible size is not determined by
# the flight (dropped from its effect, see Diagnosis._prune)
IDENTIFIABLE_RATIO = 1.0 / 3.0
# smallest innovation sigma per residual channel (units of reference.UNITS)
SIGMA_FLOOR = {
    "wind_along": 0.02,
    "wind_cross": 0.02,
    "wind_up": 0.02,
    "tas": 0.02,
    "alpha": 0.003,
    "beta": 0.003,
    "p_s": 0.3,
    "T_s": 0.01,
    "p_si": 0.3,
    "q_ci": 0.3,
    "dp_alpha": 0.3,
    "dp_beta": 0.3,
    "T_total": 0.01,
}


@dataclass
class Options:
    """Settings of the diagnosis (times in s)."""

    block_s: float = 1.0
    window_s: float = 180.0  # mean wind steady over about this long
    max_segment_s: float = 30.0  # longer manoeuvres are cut into pieces (cross-validation groups)
    folds: int = 5
    effects: tuple = E.EFFECT_IDS
    # an effect is named when its in-sample chi^2 gain exceeds tau_in (+ tau_in_per per extra
    # parameter) and its held-out gain exceeds tau_cv (+ tau_cv_per), in >= min_fold_wins folds
    tau_in: float = 40.0
    tau_in_per: float = 15.0
    tau_cv: float = 25.0
    tau_cv_per: float = 10.0
    min_fold_wins: int = 2
    max_fold_share: float = 0.8  # no more of the held-out gain from a single fold
    min_heldout_pct: float = 10.0  # share of the held-out systematic residual it must remove
    max_scale_ratio: float = 3.0  # a fitted change beyond this many plausible sizes is not physical
    gn_iterations: int = 2
    spectral: bool = True
    max_explanations: int = 4
    nuisances: bool = True  # fit the atmosphere's and sensors' slow errors beside the effects
    tau_worse: float = 16.0  # chi^2 by which a fit may make one channel worse (4 sigma) ...
    worse_share: float = 0.1  # ... plus this share of its total gain

    def naming_threshold(self, k: int) -> float:
        """In-sample chi^2 gain an effect of k parameters must pass to be named."""
        return self.tau_in + self.tau_in_per * (k - 1)


@dataclass
class Candidate:
    effect: str
    params: list  # Param objects kept (identifiable)
    dropped: list  # names not identifiable
    delta: np.ndarray = None
    sigma: np.ndarray = None
    dchi2: float = 0.0
    gain_cv: float = 0.0
    fold_wins: int = 0
    admissible: bool = True
    reason: str = ""
    score: float = 0.0
    cv_base: float = 0.0
    n_rows: float = 0.0
    fold_share: float = 0.0

    @property
    def cv_pct(self) -> float:
        """Held-out gain as a share of the held-out chi^2 above the noise level (%)."""
        excess = max(self.cv_base - self.n_rows, self.gain_cv, 1e-9)
        return 100.0 * self.gain_cv / excess


@dataclass
class Explanation:
    effect: str
    params: list
    delta: np.ndarray
    sigma: np.ndarray
    dchi2: float
    gain_cv: float
    cv_fraction: float
    fold_wins: int
    values_before: dict = field(default_factory=dict)
    values_after: dict = field(default_factory=dict)
    # per parameter: the 95 % interval (lo, hi) of its value after the fit, selection-adjusted
    # (None for a switch); ``selection_adjusted``: the adjustment reaches beyond +-2 sigma
    intervals: list = field(default_factory=list)
    selection_adjusted: bool = False


class Diagnosis:
    """All results of one diagnosis (see :func:`diagnose`); ``report()`` gives the JSON dict.

    After ``run()``: ``explanations`` (best first), ``inst_fit`` (the installation with them),
    ``mismatches`` / ``remaining`` (before / after), ``lines`` (spectral), ``unexplained``.
    """

    def report(self, plots: dict[str, str] | None = None) -> dict:
        """The JSON report (dict); ``plots``: {effect: PNG path} to record in it."""
        from wind_node.analysis.diagnosis.report import build

        return build(self, plots)

    def __init__(
        self,
        streams: dict[str, dict[str, np.ndarray]],
        inst: Installation,
        *,
        simulation: dict[str, dict[str, np.ndarray]] | None = None,
        solution: dict[str, np.ndarray] | None = None,
        options: Options | None = None,
        progress: Callable[[str], object] | None = None,
        name: str = "recording",
    ) -> None:
        self.t_start = time.perf_counter()
        self.opt = options or Options()
        self.inst0 = inst
        self.name = name
        self.progress = progress or (lambda msg: None)
        from wind_node.analysis.diagnosis.data import check_inputs

        self.input_gaps = check_inputs(streams, name)
        self.progress("estimating with the installation file")
        try:
            self.ev = Evaluator(streams, inst)
        except ValueError as exc:  # which recording
            raise ValueError(f"{name}: {exc}") from None
        a, out = self.ev.aligned, self.ev.out
        self.blocks = Blocks(out["t"], self.ev.valid, self.opt.block_s)
        if self.blocks.nb < 2 * self.opt.folds:  # too few blocks to hold out manoeuvres
            span = float(np.ptp(out["t"])) if len(out["t"]) else 0.0
            raise ValueError(
                f"{name}: {span:.0f} s of recording hold {self.blocks.nb} blocks of {self.opt.block_s:g} s, "
                f"fewer than the {2 * self.opt.folds} that {self.opt.folds}-fold cross-validation needs "
                "(--block-s, --folds)"
            )
        self.drv = block_drivers(self.blocks, a, out, inst)
        bv = self.blocks.valid & np.isfinite(self.drv["heading"])
        self.segs = segment(self.drv, bv, self.blocks.block_s, self.opt.max_segment_s, folds=self.opt.folds)
        self.labels, self.seg_of = block_labels(self.segs, self.blocks.nb)
        self.wins = windows(self.segs, bv, self.drv["alt"], self.blocks.block_s, self.opt.window_s)
        self.mode = (
            "solution" if solution is not None else ("simulation" if simulation is not None else "self")
        )
        self.sim_readings = None
        self._build_reference(bv, simulation, solution)
        self.nb = self.blocks.nb
        self.channels = self.ref.channels
        self.nc = len(self.channels)

    # ------------------------------------------------------------------ reference
    def _build_reference(self, bv, simulation, solution):
        alt = self.drv["alt"]
        note = ""
        if self.mode == "solution":
            tgt, chans, ok = self._solution_target(solution)
            valid = bv & ok
            self.ref = Reference(
                "solution",
                chans,
                self.drv["heading"],
                valid,
                target=tgt,
                note="compared with the recording's stored solution",
            )
            self.p_scale_full = None
            return
        has_alt = self.ev.has_alt
        alt_use = alt if has_alt else np.full_like(alt, np.nan)
        wp = Projector(self.wins, bv, alt_use, 50.0)
        tp = Projector(self.wins, bv, alt_use, 5.0)
        pp = Projector(self.wins, bv, alt_use, 200.0)
        chans = ["wind_along", "wind_cross", "wind_up", "T_s"]
        if has_alt:
            self.p_scale_full = self.ev.p_scale
            p_scale = self.blocks.mean(self.p_scale_full)
            p_scale = np.where(np.isfinite(p_scale), p_scale, 1.0)
            chans.insert(3, "p_s")
        else:
            self.p_scale_full = None
            p_scale = np.ones(self.blocks.nb)
            note = "no altitude stream: static pressure not compared"
        tgt = None
        valid = bv
        if self.mode == "simulation":
            tgt, ok, shift, sim_read = self._simulation_target(simulation)
            valid = bv & ok
            self.sim_readings = sim_read
            note = "compared with the given simulation" + (
                f" (its clock shifted by {shift:.1f} s to the recording's start)" if shift else ""
            )
        self.ref = Reference(
            self.mode,
            chans,
            self.drv["heading"],
            valid,
            wind_proj=wp,
            p_proj=pp,
            t_proj=tp,
            p_scale=p_scale,
            target=tgt,
            note=note,
        )

    def _solution_target(self, sol):
        t = self.ev.out["t"]
        st = np.asarray(sol["t"], dtype=float)
        order = np.argsort(st)
        st = st[order]

        def at(x):
            x = np.asarray(x, dtype=float)[order]
            return np.interp(t, st, x, left=np.nan, right=np.nan)

        tgt_full = {}
        chans = []
        if "u" in sol and "v" in sol:
            tgt_full["u"], tgt_full["v"] = at(sol["u"]), at(sol["v"])
            chans += ["wind_along", "wind_cross"]
        for key, name, f in (("TASX", "tas", 1.0), ("ATTACK", "alpha", DEG), ("SSLIP", "beta", DEG)):
            if key in sol:
                tgt_full[name] = at(sol[key]) * f
                chans.append(name)
        if "ATX" in sol:
            tgt_full["T_s"] = at(sol["ATX"]) + T0_C
            chans.append("T_s")
        if not chans:
            raise ValueError("the stored solution has none of u/v, TASX, ATTACK, SSLIP, ATX")
        tgt = {k: self.blocks.mean(v) for k, v in tgt_full.items()}
        ok = np.ones(self.blocks.nb, dtype=bool)
        for v in tgt.values():
            ok &= np.isfinite(v)
        return tgt, chans, ok

    def _simulation_target(self, sim_streams):
        try:
            sev = Evaluator(sim_streams, self.inst0, phi_ref=self.ev.phi_ref)
        except ValueError as exc:
            raise ValueError(f"the simulation (--simulation): {exc}") from None
        t = self.ev.out["t"]
        ts = sev.out["t"]
        shift = 0.0
        lo, hi = max(t[0], ts[0]), min(t[-1], ts[-1])
        if hi - lo < 0.5 * (t[-1] - t[0]):
            shift = float(t[0] - ts[0])
        tsr = ts + shift
        tgt = {}
        for k in sev.base:
            x = np.where(sev.valid, sev.base[k], np.nan)
            tgt[k] = self.blocks.mean(np.interp(t, tsr, x, left=np.nan, right=np.nan))
        ok = np.ones(self.blocks.nb, dtype=bool)
        for v in tgt.values():
            ok &= np.isfinite(v)
        sim_read = {}
        rec_s = recorded(sev.aligned, sev.out)
        for k, v in rec_s.items():
            sim_read[k] = np.interp(t, tsr, np.asarray(v, dtype=float), left=np.nan, right=np.nan)
        return tgt, ok, shift, sim_read

    # ------------------------------------------------------------------ residuals
    def block_means(self, cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: self.blocks.mean(cols[k]) for k in cols}

    def residual(
        self, inst: Installation, with_blocks: bool = False
    ) -> np.ndarray | tuple[np.ndarray, dict[str, np.ndarray]]:
        """Stacked residual (channel-major) for an installation (and the block means)."""
        bm = self.block_means(self.ev.run(inst))
        r = self.ref.stack(self.ref.residual(bm))
        return (r, bm) if with_blocks else r

    def residual_dict(self, r: np.ndarray) -> dict[str, np.ndarray]:
        return {c: r[i * self.nb : (i + 1) * self.nb] for i, c in enumerate(self.channels)}

    def _jacobian_source(self):
        """Evaluator the signatures are computed on.

        Against a stored solution of the same data, the recording itself (both sides hold the
        same turbulence). Otherwise the self-simulated recording: a signature computed on the
        recorded flow would contain the turbulence (a gust moves alpha_i as much as a
        manoeuvre does) and its fit would be biased towards explaining turbulence; computed on the
        simulated flow it holds only what the manoeuvres and the installation make."""
        if self.mode == "solution":
            return self.ev
        a, out = self.ev.aligned, self.ev.out
        bm = self.block_means(self.ev.base)
        pscale = self.p_scale_full if self.p_scale_full is not None else np.ones_like(out["t"])
        sim = simulate_recording(a, out, self.inst0, self.ref, self.blocks, bm, pscale)
        src = self.ev.streams
        streams = {k: src[k] for k in ("attitude", "velocity", "fix", "humidity") if k in src}
        probe = {"t": np.asarray(src["probe"]["t"], dtype=float)}
        for k in ("p_si", "q_ci", "dp_alpha", "dp_beta"):
            probe[k] = np.where(self.ev.valid, sim[k], np.nan)
        streams["probe"] = probe
        streams["temperature"] = {
            "t": np.asarray(out["t"], dtype=float),
            "T_total": np.where(np.isfinite(sim["T_total"]), sim["T_total"], a["T_total"]),
        }
        self.selfsim = sim
        return Evaluator(streams, self.inst0, phi_ref=self.ev.phi_ref)

    def _jacobian(self):
        """Signature of every parameter of every applicable effect: central differences of the
        block channels (one-sided for the switch), through the reference's linear map. The
        parameters run in threads (each is two estimator runs on the whole recording)."""
        inst = self.inst0
        jev = self.jev
        meta = [
            (eid, p)
            for eid in self.opt.effects
            if E.applicable(E.EFFECTS[eid], inst)
            for p in E.EFFECTS[eid].params
        ]

        def column(item):
            eid, p = item
            if E.EFFECTS[eid].switch:
                diff = jev.difference(E.with_values(inst, [(p, 1.0)]), inst)
                f = 1.0
            else:
                h = p.step
                diff = jev.difference(E.shifted(inst, [p], [h]), E.shifted(inst, [p], [-h]))
                f = 1.0 / (2.0 * h)
            return self._linear_residual(diff) * f

        # the parameters that re-align the inputs (delay, heading) cost most: first
        order = sorted(
            range(len(meta)), key=lambda j: meta[j][1].field not in ("pressure_delay_s", "heading_offset_deg")
        )
        cols = thread_map(column, [meta[j] for j in order])
        J = np.empty((cols[0].size, len(meta)))
        for j, c in zip(order, cols):
            J[:, j] = c
        return J, meta

    def _linear_residual(self, diff: dict[str, np.ndarray]) -> np.ndarray:
        """Stacked residual change of a difference of two estimator runs (full rate), through
        the reference's linear map."""
        return self.ref.stack(self.ref.residual(self.block_means(diff), linear=True))

    # ------------------------------------------------------------------ main
    def run(self, on_step: Callable[[str, Diagnosis], object] | None = None) -> Diagnosis:
        """Signatures, nuisances, noise model, selection, re-estimation and locate (all steps);
        ``on_step(name, self)`` after "prepared" (the signatures: from here on one thread does
        most of the work) and "fitted" (the explanations final, nothing located yet: what needs
        only the fit, e.g. the plots, can start there)."""
        step = on_step or (lambda name, d: None)
        self.prepare()
        step("prepared", self)
        self.progress("selecting explanations (cross-validated by manoeuvre)")
        self._select()
        self.progress("modelling: re-estimating with the fitted effects")
        self._finalise()
        step("fitted", self)
        self.progress("locating mismatches")
        self._locate()
        self.elapsed = time.perf_counter() - self.t_start
        return self

    def prepare(self) -> Diagnosis:
        """The steps before the selection: the file's residual, every effect's signature, the
        nuisance columns with their priors, the noise model and the robust row weights."""
        self.progress(
            f"{self.blocks.nb} blocks of {self.blocks.block_s:.3g} s, {len(self.segs)} "
            f"manoeuvre segments, {len(self.wins)} wind windows"
        )
        self.r0 = self.residual(self.inst0)
        self.progress("simulating the recording and computing every effect's signature")
        self.jev = self._jacobian_source()
        self.J, self.meta = self._jacobian()
        self.n_eff = self.J.shape[1]
        self.col_of = {}
        for j, (eid, _p) in enumerate(self.meta):
            self.col_of.setdefault(eid, []).append(j)
        # the atmosphere's and the sensors' slow errors: columns with priors, always fitted
        N, nmeta = NU.columns(self) if self.opt.nuisances else (None, [])
        self.nuis_groups = {}
        if N is not None:
            self.J = np.concatenate([self.J, N], axis=1)
            for k, m in enumerate(nmeta):
                self.nuis_groups.setdefault(m.group, []).append(self.n_eff + k)
            self.meta = self.meta + [(m.group, m) for m in nmeta]
        self.nuis_idx = list(range(self.n_eff, self.J.shape[1]))
        self.scales = np.array([p.scale for _, p in self.meta])
        self.prior = 1.0 / (10.0 * self.scales) ** 2
        self.prior[self.nuis_idx] = 1.0 / self.scales[self.nuis_idx] ** 2
        valid_rows = np.tile(self.ref.valid, self.nc)
        self.noise = NoiseModel(self.nc, self.nb, self.ref.valid, self.blocks.block_s)
        self._fit_noise()
        rows_ok = self.noise.rows_valid & valid_rows
        used = sorted({s.fold for s in self.segs})
        remap = {f: i for i, f in enumerate(used)}  # contiguous fold numbers
        for s in self.segs:
            s.fold = remap[s.fold]
        fold_b = np.full(self.nb, -1)
        for s in self.segs:
            fold_b[s.b0 : s.b1] = s.fold
        self.nfolds = max(1, len(used))
        self.fold_rows = np.where(rows_ok, np.tile(fold_b, self.nc), -1)
        # Huber weights from the residual left by all candidates together: a block far outside
        # the noise that no listed effect can fit (a gust, a glitch, one odd manoeuvre) does not
        # get to choose the explanation
        z = self.noise.whiten(self.r_saturated)
        az = np.abs(z)
        self.row_weight = np.where(az > HUBER_C, HUBER_C / np.maximum(az, 1e-300), 1.0)
        self.row_weight[~rows_ok] = 0.0
        self.Jw = self.noise.whiten(self.J) * np.sqrt(self.row_weight)[:, None]
        return self

    def linear_fit(self, effect: str, r: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(change of each parameter of ``effect`` that best explains the residual ``r``, its
        sigma): one effect with every nuisance, the fit the first round of the selection makes
        (``r`` defaults to the file's residual; after :meth:`prepare`). Units of effects.Param."""
        fg, _ = self._gram(self.r0 if r is None else r)
        idx = self.col_of[effect]
        d, _, cov = fg.fit(self.nuis_idx + idx)
        n = len(self.nuis_idx)
        return d[n:], np.sqrt(np.maximum(np.diag(cov)[n:], 0.0))

    def _fit_noise(self):
        """Noise model per channel on the residual left after fitting every candidate and every
        nuisance at once."""
        r = self.r0
        nm = self.noise
        for c in range(self.nc):  # first pass: plain scale, no correlation
            x = r[c * self.nb : (c + 1) * self.nb][self.ref.valid]
            s = max(float(np.std(x)) if x.size else 1.0, 1e-9)
            nm.sigma[c] = s
            nm.scale[c] = np.array([s])
        for _ in range(2):
            Jw = nm.whiten(self.J)
            rw = nm.whiten(r)
            prec = 1.0 / (3.0 * self.scales) ** 2
            prec[self.nuis_idx] = self.prior[self.nuis_idx]
            G = Jw.T @ Jw + np.diag(prec)
            d = -np.linalg.lstsq(G, Jw.T @ rw, rcond=None)[0]
            # agreement better than the channel's resolution cannot be asked for (a stored
            # solution of the same data differs from ours in averaging and rounding)
            nm.fit(r + self.J @ d, floors=[SIGMA_FLOOR.get(ch, 0.0) for ch in self.channels])
            for c, ch in enumerate(self.channels):
                nm.set_floor(c, SIGMA_FLOOR.get(ch, 0.0))
        self.r_saturated = r + self.J @ d

    def _gram(self, r):
        rw = self.noise.whiten(r) * np.sqrt(self.row_weight)
        rw[self.fold_rows < 0] = 0.0
        return FoldGram(
            self.Jw,
            rw,
            self.fold_rows,
            self.nfolds,
            self.prior,
            channel_of_row=np.repeat(np.arange(self.nc), self.nb),
        ), rw

    def _prune(self, fg, base_idx, eids):
        """Columns of the effects that the data determine: the least determined parameter is
        dropped until every standard error is below a third of its plausible size."""
        idx = [j for e in eids for j in self.col_of[e]]
        dropped = []
        while idx:
            _, _, cov = fg.fit(base_idx + idx)
            se = np.sqrt(np.maximum(np.diag(cov)[len(base_idx) :], 0.0))
            ratio = se / self.scales[idx]
            w = int(np.argmax(ratio))
            if ratio[w] <= IDENTIFIABLE_RATIO:
                break
            dropped.append(self.meta[idx[w]][1].name)
            idx.pop(w)
        return idx, dropped

    def _evaluate(self, fg, base_idx, eids, inst_now, cv_base=None):
        """Fit a group of effects (one, or a pair) on top of the chosen ones and judge it."""
        opt = self.opt
        eids = (eids,) if isinstance(eids, str) else tuple(eids)
        idx, dropped = self._prune(fg, base_idx, eids)
        cand = Candidate("+".join(eids), [self.meta[j][1] for j in idx], dropped)
        cand.members = eids
        cand.idx = idx
        missing = [e for e in eids if not any(self.meta[j][0] == e for j in idx)]
        if missing:
            cand.admissible = False
            cand.reason = "not identifiable from the manoeuvres flown"
            return cand, idx
        d, chi, cov = fg.fit(base_idx + idx)
        _, chi_b, _ = fg.fit(base_idx)
        cv_b, per_b = cv_base if cv_base is not None else fg.cv(base_idx)
        cv_m, per_m = fg.cv(base_idx + idx)
        k = len(idx)
        de = d[len(base_idx) :]
        cand.delta = de
        cand.sigma = np.sqrt(np.maximum(np.diag(cov)[len(base_idx) :], 0.0))
        cand.dchi2 = chi_b - chi
        cand.gain_cv = cv_b - cv_m
        gains = per_b - per_m
        cand.fold_wins = int(np.count_nonzero(gains > 1.0))
        pos = float(np.sum(np.maximum(gains, 0.0)))
        cand.fold_share = float(np.max(gains)) / pos if pos > 0 else 1.0
        cand.cv_base = cv_b
        cand.n_rows = float(fg.n.sum())
        # held-out gain, less a charge per parameter and the squared change in units of its
        # plausible size (a Gaussian prior): it decides between explanations the data cannot
        # tell apart (an angle-of-attack offset or gain when alpha_i hardly changes)
        cand.score = cand.gain_cv - 10.0 * k - float(np.sum((de / self.scales[idx]) ** 2))
        for _j, p, dv in zip(idx, cand.params, de):
            if p.field == "moist_air":
                if not (0.5 <= dv <= 1.6):
                    cand.admissible = False
                    cand.reason = f"moist-air signature fitted at {dv:.2f} of its size (needs about 1)"
                continue
            total = E.value(inst_now, p) + dv
            if not (p.lo <= total <= p.hi):
                cand.admissible = False
                cand.reason = f"{p.name} would be {total:.4g}, outside {p.lo:g}..{p.hi:g}"
            elif abs(total - E.value(self.inst0, p)) > opt.max_scale_ratio * p.scale:
                cand.admissible = False
                cand.reason = (
                    f"{p.name} would change by {dv:+.3g} {p.unit}, implausibly large "
                    f"(over {opt.max_scale_ratio:g} x {p.scale:g})"
                )
        if cand.admissible and fg.Gc is not None and len(self.channels) > 1:
            # one physical effect explains every channel it moves: a fit that buys its gain in
            # one channel by making another clearly worse (a static-pressure pattern fitted with
            # a lever arm that the wind contradicts) is not that effect
            d_b, _, _ = fg.fit(base_idx)
            worse = fg.channel_chi2(base_idx + idx, d) - fg.channel_chi2(base_idx, d_b)
            tol = opt.tau_worse + opt.worse_share * max(cand.dchi2, 0.0)
            bad = [(self.channels[c], float(w)) for c, w in enumerate(worse) if w > tol]
            if bad:
                cand.admissible = False
                ch, w = max(bad, key=lambda x: x[1])
                cand.reason = (
                    f"its fit makes the {ch} residual worse (chi2 +{w:.0f}): the pattern "
                    f"is not this effect"
                )
        if cand.admissible:
            if cand.dchi2 < opt.naming_threshold(k):
                cand.admissible = False
                cand.reason = f"in-sample gain chi2 {cand.dchi2:.1f} below threshold"
            elif cand.gain_cv < opt.tau_cv + opt.tau_cv_per * (k - 1):
                cand.admissible = False
                cand.reason = f"held-out gain chi2 {cand.gain_cv:.1f} below threshold"
            elif cand.fold_wins < min(opt.min_fold_wins, self.nfolds):
                cand.admissible = False
                cand.reason = f"improves only {cand.fold_wins} held-out fold(s)"
            elif self.nfolds >= 3 and cand.fold_share > opt.max_fold_share:
                cand.admissible = False
                cand.reason = (
                    f"{100 * cand.fold_share:.0f} % of its held-out gain comes from one "
                    f"fold: it explains one manoeuvre, not a systematic pattern"
                )
            elif cand.cv_pct < opt.min_heldout_pct:
                cand.admissible = False
                cand.reason = f"removes only {cand.cv_pct:.0f} % of the held-out systematic " f"residual"
        return cand, idx

    def _split(self, cand, base_idx, fg):
        """A chosen pair as two single candidates (each with its share of the pair's gain)."""
        out = []
        cv_b = fg.cv(base_idx)
        for e in cand.members:
            other = [j for j in cand.idx if self.meta[j][0] != e]
            mine = [j for j in cand.idx if self.meta[j][0] == e]
            c = Candidate(e, [self.meta[j][1] for j in mine], [])
            pos = [cand.idx.index(j) for j in mine]
            c.delta, c.sigma = cand.delta[pos], cand.sigma[pos]
            cv_o, _ = fg.cv(base_idx + other)
            c.gain_cv = cv_o - fg.cv(base_idx + cand.idx)[0]
            _, chi_o, _ = fg.fit(base_idx + other)
            _, chi_m, _ = fg.fit(base_idx + cand.idx)
            c.dchi2 = chi_o - chi_m
            c.fold_wins = cand.fold_wins
            c.cv_base, c.n_rows = cv_o, cand.n_rows
            c.score = cand.score
            c.pair = cand.name if hasattr(cand, "name") else cand.effect
            out.append((c, mine))
        out.sort(key=lambda ci: -ci[0].gain_cv)
        return out, cv_b

    def _select(self):
        opt = self.opt
        chosen = []  # (eid, idx)
        inst_now = self.inst0
        r_now = self.r0
        self.rounds = []
        self.fits = []
        self.pair_rounds = []
        self.history = []  # the installation after each chosen effect (sequential fits)
        self.undetermined = []  # Candidates the nuisances explain as well (see _undetermined)
        self.round_of = []  # per chosen effect, its round in self.rounds
        self.rejected = []  # Candidates chosen on the linear fit that re-estimation refuted
        excluded = set()
        while len(chosen) < opt.max_explanations:
            fg, _ = self._gram(r_now)
            base_idx = self.nuis_idx + [j for _, idx in chosen for j in idx]
            cvb = fg.cv(base_idx)
            cands = []
            left = [e for e in self.col_of if not any(e == c for c, _ in chosen) and e not in excluded]
            for eid in left:
                cands.append(self._evaluate(fg, base_idx, eid, inst_now, cvb))
            self.rounds.append([c for c, _ in cands])
            ok = [(c, i) for c, i in cands if c.admissible]
            if not ok and self.nuis_idx:
                self._undetermined(fg, chosen, left, inst_now, cands)
            if ok:
                best, idx = max(ok, key=lambda ci: ci[0].score)
                picks = [(best, idx)]
            else:
                # two effects that only together explain the residual (e.g. a gain and an
                # offset of one angle): each must add held-out gain to the other
                single_cv = {c.effect: c.gain_cv for c, _ in cands}
                pairs = []
                for i, e1 in enumerate(left):
                    for e2 in left[i + 1 :]:
                        c, idx = self._evaluate(fg, base_idx, (e1, e2), inst_now, cvb)
                        if not c.admissible:
                            continue
                        if (
                            min(c.gain_cv - single_cv.get(e1, 0.0), c.gain_cv - single_cv.get(e2, 0.0))
                            < opt.tau_cv
                        ):
                            continue
                        pairs.append((c, idx))
                self.pair_rounds.append([c for c, _ in pairs])
                if len(chosen) + 2 > opt.max_explanations or not pairs:
                    break
                best, _ = max(pairs, key=lambda ci: ci[0].score)
                picks, _ = self._split(best, base_idx, fg)
                for c, _ in picks:
                    c.alternatives_round = len(self.rounds) - 1
            for c, idx in picks:
                chosen.append((c.effect, idx))
                self.fits.append(c)
                self.round_of.append(len(self.rounds) - 1)
            # Gauss-Newton: re-estimate with all chosen effects, refit on what is left
            inst_prev, r_prev = inst_now, r_now
            inst_now, r_now = self._gauss_newton(chosen, inst_now, r_now, iterations=1)
            why = self._refuted(
                picks, fg, self._realised(r_prev, inst_now, inst_prev, r_now), inst_now, best.dchi2
            )
            if why:
                # the linear fit promised what the re-estimated installation does not deliver
                # (nonlinear, or a combination that only works to first order): not named
                for c, _ in picks:
                    chosen.pop()
                    self.fits.pop()
                    self.round_of.pop()
                    excluded.add(c.effect)
                best.admissible = False
                best.reason = why
                self.rejected.append(best)
                for c in self.rounds[-1]:
                    if c.effect in {pc.effect for pc, _ in picks}:
                        c.admissible, c.reason = False, why
                inst_now, r_now = inst_prev, r_prev
                continue
            if len(picks) == 2:
                first = [self.meta[j][1] for j in picks[0][1]]
                self.history.append(E.with_values(inst_prev, [(p, E.value(inst_now, p)) for p in first]))
            self.history.append(inst_now)
        self.chosen = chosen
        self.inst_selected = inst_now

    def _realised(self, r_prev, inst_now, inst_prev, r_now):
        """The recorded residual after a pick as its check sees it, less the rescaling of the
        recorded gusts that a flow-angle gain brings with it. The file's alpha_gain 0.73 for the
        true 0.78 shrinks the recorded vertical gusts by 6 %; the right gain gives them back,
        which the self reference, with no gusts, counts against it: a concealed upwash in calm air
        realised 37 of the 75 its signature promised (38 of them the gusts' rescaling) and was
        refuted. The part of the recorded change beyond the change on the simulated flow (where
        the signatures come from) that is a multiple of the residual itself, per channel and at
        most 1.5x the gains' relative change, is that rescaling and is taken out; anything else
        the recorded flow does differently stays (a lever arm fitted to a sin(roll) static
        error realises -137 of 701 on the recorded flow and is refuted). Only for picks that
        change alpha_gain or beta_gain, and not against a stored solution (same gusts both
        sides)."""
        gains = [
            (getattr(inst_now, f) - getattr(inst_prev, f)) / getattr(inst_prev, f)
            for f in ("alpha_gain", "beta_gain")
            if getattr(inst_prev, f) != 0.0
        ]
        cap = 1.5 * max((abs(g) for g in gains), default=0.0)
        if self.jev is self.ev or cap == 0.0:
            return r_now
        extra = r_now - r_prev - self._linear_residual(self.jev.difference(inst_now, inst_prev))
        out = r_now.copy()
        use = self.fold_rows >= 0
        for c in range(self.nc):
            sl = slice(c * self.nb, (c + 1) * self.nb)
            m = use[sl] & np.isfinite(r_prev[sl]) & np.isfinite(extra[sl])
            den = float(np.dot(r_prev[sl][m], r_prev[sl][m]))
            if den <= 0.0:
                continue
            kappa = float(np.clip(np.dot(extra[sl][m], r_prev[sl][m]) / den, -cap, cap))
            out[sl] = r_now[sl] - kappa * r_prev[sl]
        return out

    def _refuted(self, picks, fg, r_after, inst_after, predicted):
        """Why the effect(s) just chosen do not hold once the installation is re-estimated with
        them ('' if they do): a parameter beyond its physical range or plausible size, a realised
        chi^2 gain (nuisances refitted on both sides) below the naming threshold or below half
        the linear prediction, or a channel made clearly worse."""
        opt = self.opt
        for _c, idx in picks:
            for j in idx:
                p = self.meta[j][1]
                if p.field == "moist_air":
                    continue
                v, v0 = E.value(inst_after, p), E.value(self.inst0, p)
                if not (p.lo <= v <= p.hi) or abs(v - v0) > opt.max_scale_ratio * p.scale * (1 + 1e-9):
                    return (
                        f"re-estimated with the pick, {p.name} would change by {v - v0:+.3g} "
                        f"{p.unit}, implausibly large (over {opt.max_scale_ratio:g} x {p.scale:g})"
                    )
        # the new residual against the same whitened columns (no new Gram matrices)
        rw = self.noise.whiten(r_after) * np.sqrt(self.row_weight)
        rw[self.fold_rows < 0] = 0.0
        ch_row = np.repeat(np.arange(self.nc), self.nb)
        chi_a, per_a = fg.refit(self.Jw, rw, self.nuis_idx, ch_row)
        d_b, chi_b, _ = fg.fit(self.nuis_idx)
        gain = chi_b - chi_a
        k = sum(len(idx) for _, idx in picks)
        need = max(opt.naming_threshold(k), 0.5 * predicted)
        if gain < need:
            return (
                f"re-estimated with the pick, the chi2 gain is {gain:.0f} (the linear fit "
                f"promised {predicted:.0f}): the pattern is not this effect"
            )
        if fg.Gc is not None and len(self.channels) > 1:
            worse = per_a - fg.channel_chi2(self.nuis_idx, d_b)
            tol = opt.tau_worse + opt.worse_share * max(gain, 0.0)
            bad = [(self.channels[c], float(w)) for c, w in enumerate(worse) if w > tol]
            if bad:
                ch, w = max(bad, key=lambda x: x[1])
                return (
                    f"re-estimated with the pick, the {ch} residual is worse (chi2 +{w:.0f}): "
                    f"the pattern is not this effect"
                )
        return ""

    def _apply(self, inst, idx, d):
        """Installation moved by d along the columns idx (bounds respected; switch set on)."""
        changes = []
        for j, dv in zip(idx, d):
            p = self.meta[j][1]
            if p.field == "moist_air":
                changes.append((p, 1.0 if (E.value(inst, p) + dv) >= 0.5 else 0.0))
            else:
                changes.append((p, float(np.clip(E.value(inst, p) + dv, p.lo, p.hi))))
        return E.with_values(inst, changes)

    def _gauss_newton(self, chosen, inst, r, iterations):
        idx = [j for _, ix in chosen for j in ix]
        for _ in range(iterations):
            fg, _ = self._gram(r)
            live = [j for j in idx if not (self.meta[j][1].field == "moist_air" and inst.moist_air)]
            if not live:
                break
            d, _, _ = fg.fit(self.nuis_idx + live)
            inst = self._apply(inst, live, d[len(self.nuis_idx) :])
            r = self.residual(inst)
        return inst, r

    def _finalise(self):
        opt = self.opt
        chosen = self.chosen
        if chosen and "scipy.optimize" not in sys.modules:
            # the intervals' root finder (stats.selection_interval): its import (~0.4 s) runs
            # beside the re-estimation below, whose estimator runs release the GIL
            threading.Thread(target=_import_quietly, args=("scipy.optimize",), daemon=True).start()
        inst = self.inst_selected
        r = self.residual(inst)
        if chosen:
            inst, r = self._gauss_newton(chosen, inst, r, iterations=opt.gn_iterations)
        self.inst_fit = inst
        self.r_fit = r
        # parameter uncertainty and the cross-validated gains of the final set, effect by effect
        fg, _ = self._gram(r)
        all_idx = [j for _, ix in chosen for j in ix]
        nn = len(self.nuis_idx)
        d_all, _, cov = fg.fit(self.nuis_idx + all_idx)
        # the nuisances' estimate with the explanations: the atmosphere's part of the residual
        self.nuis_fit = d_all[:nn]
        keep, self.nuis_implausible = self._plausible(self.nuis_fit)
        self.r_fit_clean = self._clean(r, np.where(keep, self.nuis_fit, 0.0))
        fg0, _ = self._gram(self.r0)
        d0, _, _ = fg0.fit(self.nuis_idx)
        self.nuis_before = d0
        keep0, _ = self._plausible(d0)
        self.r0_clean = self._clean(self.r0, np.where(keep0, d0, 0.0))
        self.explanations = []
        inst_prev = self.inst0
        pos = nn
        for k, (eid, idx) in enumerate(chosen):
            params = [self.meta[j][1] for j in idx]
            sig = np.sqrt(np.maximum(np.diag(cov)[pos : pos + len(idx)], 0.0))
            if self.mode != "solution":
                sig = np.sqrt(sig**2 + (MODEL_SIGMA_FLOOR * self.scales[idx]) ** 2)
            pos += len(idx)
            # before/after: this effect added to the better-ranked ones, as fitted in its round
            inst_k = self.history[k]
            cand = self.fits[k]
            ex = Explanation(
                eid,
                params,
                np.array([E.value(inst_k, p) - E.value(inst_prev, p) for p in params]),
                sig,
                cand.dchi2,
                cand.gain_cv,
                cand.cv_pct,
                cand.fold_wins,
            )
            ex.values_before = {p.name: E.value(self.inst0, p) for p in params}
            ex.values_after = {p.name: E.value(inst, p) for p in params}
            self._intervals(ex, cand)
            ex.values_alone = {p.name: E.value(inst_k, p) for p in params}
            ex.inst_before = inst_prev
            ex.inst_after = inst_k
            ex.r_before, ex.bm_before = self.residual(inst_prev, with_blocks=True)
            ex.r_after, ex.bm_after = self.residual(inst_k, with_blocks=True)
            ex.alternatives = [
                (c.effect, c.score) for c in self.rounds[self.round_of[k]] if c.admissible and c.effect != eid
            ]
            ex.score = cand.score
            ex.J = self.J[:, idx]
            self.explanations.append(ex)
            inst_prev = inst_k
        named = {ex.effect for ex in self.explanations}
        for k, ex in enumerate(self.explanations):
            ex.alternatives = [a for a in ex.alternatives if a[0] not in named]
            base = [j for _, ix in chosen[:k] for j in ix]
            ex.identifiability = self._identify(ex.effect, chosen[k][1], base, fg)
            # named together with an effect of nearly the same signature: only the pair is
            # determined (an alpha offset and an upwash when alpha hardly changes)
            ex.pair_correlation = max(
                [
                    NU.group_correlation(fg.Gt, chosen[k][1], ix, [])
                    for j, (_, ix) in enumerate(chosen)
                    if j != k
                ]
                or [0.0]
            )
        # what this flight can and cannot tell, per candidate of the first round
        self.identifiability = {}
        for c in self.rounds[0] if self.rounds else []:
            if c.effect in self.col_of:
                self.identifiability[c.effect] = self._identify(
                    c.effect, getattr(c, "idx", None) or self.col_of[c.effect], [], fg
                )

    def _intervals(self, ex, cand):
        """The 95 % interval of each fitted value: +-2 sigma, widened towards the file's value
        by the selection (an effect is named only when its in-sample gain passed ``tau_in``, so
        one named just past it was likely pushed there by the noise): the truncated-Gaussian
        pivot of ``stats.selection_interval`` on the effect's gain, applied to each of its
        parameters as a fraction of its fitted change (for a multi-parameter effect an
        approximation along the fitted direction)."""
        opt = self.opt
        n = len(ex.params)
        z = float(np.sqrt(max(cand.dchi2, 0.0)))
        c = float(np.sqrt(opt.naming_threshold(n)))
        f_lo = f_hi = 0.0  # no gain: +-2 sigma, reaching to the file's value
        if z > 0.0:
            lo_z, hi_z = selection_interval(z, c)
            f_lo, f_hi = lo_z / z, hi_z / z
        ex.intervals = []
        ex.selection_adjusted = False
        for p, sg in zip(ex.params, ex.sigma):
            if p.field == "moist_air":
                ex.intervals.append(None)
                continue
            before, after = ex.values_before[p.name], ex.values_after[p.name]
            d = after - before
            lo, hi = after - 2.0 * float(sg), after + 2.0 * float(sg)
            a, b = sorted((before + f_lo * d, before + f_hi * d))
            if a < lo or b > hi:
                ex.selection_adjusted = True
            ex.intervals.append((min(lo, a), max(hi, b)))

    def _plausible(self, d_n):
        """(mask of nuisance columns whose group is within its prior, {group: RMS / prior} of
        the groups that are not): a GPS altitude error of 1.3 m where 0.5 m is plausible is a
        static-pressure pattern, not the GPS."""
        keep = np.ones(len(self.nuis_idx), dtype=bool)
        bad = {}
        for g, cols in self.nuis_groups.items():
            pos = [self.nuis_idx.index(j) for j in cols]
            ratio = float(np.sqrt(np.mean((d_n[pos] / self.scales[cols]) ** 2)))
            if ratio > NU.MAX_PRIOR_RATIO:
                keep[pos] = False
                bad[g] = ratio
        return keep, bad

    def _clean(self, r, d_n):
        """Residual less the nuisances' estimate (what the atmosphere and sensors did)."""
        if not self.nuis_idx:
            return r
        return r + self.J[:, self.nuis_idx] @ d_n

    def _identify(self, eid, idx, base, fg):
        """[(alternative, correlation)] best first: each nuisance group and each other effect
        whose signature on this flight is correlated with this effect's (columns idx), given the
        effects ranked above it (base)."""
        G = fg.Gt
        out = []
        for g, cols in self.nuis_groups.items():
            rho = NU.group_correlation(G, idx, cols, base)
            out.append((g, rho))
            for a in NU.ALIASES.get(g, ()):
                out.append((a, rho))
        for e2, cols in self.col_of.items():
            if e2 == eid:
                continue
            rho = NU.group_correlation(G, idx, cols, base)
            out.append((e2, rho))
        best = {}
        for a, rho in out:
            best[a] = max(best.get(a, 0.0), rho)
        return sorted(best.items(), key=lambda kv: -kv[1])

    def _undetermined(self, fg, chosen, left, inst_now, cands):
        """Effects that would pass every test if the air were as the plain self reference
        assumes (no nuisance columns), but not once the nuisances are fitted: this flight cannot
        tell them from the atmosphere. Recorded (never applied) with the nuisance that mimics
        them and the manoeuvre that would decide."""
        base_eff = [j for _, idx in chosen for j in idx]
        cvb = fg.cv(base_eff)
        for c, _ in cands:
            if c.effect not in self.col_of:
                continue
            naive, idx = self._evaluate(fg, base_eff, c.effect, inst_now, cvb)
            if not naive.admissible or not idx:
                continue
            alts = [
                (g, NU.group_correlation(fg.Gt, idx, cols, base_eff)) for g, cols in self.nuis_groups.items()
            ]
            alts.sort(key=lambda a: -a[1])
            if not alts or alts[0][1] < 0.5:
                continue
            naive.nuisance_alternatives = alts
            naive.with_nuisances = c
            if not any(u.effect == naive.effect for u in self.undetermined):
                self.undetermined.append(naive)

    # ------------------------------------------------------------------ locate
    def _reading_channels(self, inst):
        """Full-rate residuals of the probe readings, TAS and flow angles against the reference."""
        a, out = self.ev.run_full(inst)
        rec = recorded(a, out)
        if self.mode == "self":
            bm = self.block_means(self.ev._columns(a, out, inst))
            sim = simulate_recording(
                a,
                out,
                inst,
                self.ref,
                self.blocks,
                bm,
                self.p_scale_full if self.p_scale_full is not None else np.ones_like(out["t"]),
            )
        elif self.mode == "simulation":
            sim = self.sim_readings
        else:
            return {}
        res = reading_residuals(rec, sim)
        if self.p_scale_full is None and self.mode == "self":
            res.pop("p_si", None)
        return res

    def _locate(self):
        ch_units = dict(self.ref.units)
        # what is located is what neither the explanations nor the atmosphere account for
        res_before = self.residual_dict(self.r0_clean)
        res_after = self.residual_dict(self.r_fit_clean)
        if self.explanations:  # two estimator runs and forward simulations: in threads
            self.full_before, self.full_after = thread_map(
                self._reading_channels, [self.inst0, self.inst_fit]
            )
        else:
            self.full_before = self.full_after = self._reading_channels(self.inst0)
        extra_b = {k: np.nan_to_num(self.blocks.mean(v)) for k, v in self.full_before.items()}
        extra_a = {k: np.nan_to_num(self.blocks.mean(v)) for k, v in self.full_after.items()}
        from wind_node.analysis.diagnosis.selfsim import UNITS as RU

        for k in extra_b:
            if k in ch_units:
                continue
            res_before[k] = extra_b[k]
            res_after[k] = extra_a[k]
            ch_units[k] = RU[k]
        self.loc_units = ch_units
        valid = self.ref.valid
        # noise models from the explained residual (the same for before and after)
        self.loc_noise = {}
        for k in res_after:
            if k in self.channels:
                # the fit's own model: estimated with every candidate and nuisance fitted out, so
                # a pattern that nothing explains is not taken for correlated noise
                c = self.channels.index(k)
                self.loc_noise[k] = self.noise.channel(c)
                continue
            self.loc_noise[k] = ChannelNoise.fitted(
                res_after[k], valid, self.blocks.block_s, SIGMA_FLOOR.get(k, 0.0)
            )
        self.res_before_blocks = res_before
        self.res_after_blocks = res_after
        bs = self.blocks.block_s
        # before and after in one pass: the same regressors and noise models
        self.mismatches, self.remaining = L.locate(
            [res_before, res_after], self.loc_noise, self.segs, self.drv, valid, self.blocks.t, ch_units, bs
        )
        self.lines = []
        if self.opt.spectral and self.full_after:
            self.lines = L.spectral_lines(self.full_after, self.ev.valid, self.blocks.dt)
        fit_ch = set(self.channels)
        # what remains must be clearly significant and larger than the channel's resolution
        # a wind residual that follows only time (a trend within one leg) is the air changing
        # between the nuisance's knots, not the installation: listed, not "unexplained"
        strong = [
            m
            for m in self.remaining
            if m["channel"] in fit_ch
            and m["chi2"] > STRONG * m["threshold"]
            and m["rms"] > 2.0 * SIGMA_FLOOR.get(m["channel"], 0.0)
            and not (m["channel"].startswith("wind_") and set(m["drivers"]) <= {"time", "mean"})
        ]
        self.unexplained = bool(self.lines) or bool(strong) or bool(self.nuis_implausible)
        self.remaining_strong = strong


def _import_quietly(name: str) -> None:
    try:
        importlib.import_module(name)
    except Exception:  # noqa: BLE001 - the import where it is needed says what is wrong
        pass


def diagnose(
    streams: dict[str, dict[str, np.ndarray]],
    inst: Installation,
    *,
    simulation: dict[str, dict[str, np.ndarray]] | None = None,
    solution: dict[str, np.ndarray] | None = None,
    options: Options | None = None,
    progress: Callable[[str], None] | None = None,
    name: str = "recording",
    on_step: Callable[[str, Diagnosis], object] | None = None,
) -> Diagnosis:
    """Run the whole diagnosis; ``.report()`` of the result gives the JSON report.

    streams: the recording (internal data model); inst: the installation file's Installation;
    simulation: streams of a given simulated recording of the same flight (optional);
    solution: a stored solution of the same recording, dict with t (s) and any of u, v (m/s),
    TASX (m/s), ATTACK, SSLIP (deg), ATX (deg C) (e.g. NCAR's, from the importer);
    on_step: called with a step's name and the diagnosis after some steps (see
    :meth:`Diagnosis.run`).
    """
    with single_blas():  # small matrices: one BLAS thread (see data.single_blas)
        return Diagnosis(
            streams,
            inst,
            simulation=simulation,
            solution=solution,
            options=options,
            progress=progress,
            name=name,
        ).run(on_step)
