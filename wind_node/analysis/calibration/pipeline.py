"""The whole calibration of one recording: detect, fit (DLR, UND, Aventech), check, propagate errors.

``calibrate_streams(streams, inst, ...)`` -> :class:`Outcome` with the fitted installation of the
chosen method, every step's result, the quality checks before and after, and the uncertainty.
No ROS, no files: the CLI (``cli.py``) reads the bag and writes the config and the report.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.calibration import aventech, checks, dlr, uncertainty, und
from wind_node.analysis.calibration.common import (
    METHODS,
    PARALLEL_MIN_SAMPLES,
    CalibrationError,
    Stopwatch,
    index_range,
)
from wind_node.analysis.calibration.flight import Flight, PressureReference
from wind_node.analysis.children import can_fork, start_in_child
from wind_node.physics import covariance, estimator

if TYPE_CHECKING:
    from wind_node.analysis.calibration.common import Interval, StepResult
    from wind_node.analysis.calibration.flight import StaticPressureSeries
    from wind_node.physics.installation import Installation


@dataclass
class Outcome:
    method: str
    initial: object
    fitted: object
    flight: Flight
    steps: dict = field(default_factory=dict)  # method -> [StepResult]
    fitted_by: dict = field(default_factory=dict)  # method -> Installation
    checks_before: list = field(default_factory=list)
    checks_after: list = field(default_factory=list)
    legs_before: dict = field(default_factory=dict)
    legs_after: dict = field(default_factory=dict)
    spectra: dict | None = None
    uncertainty: dict | None = None
    uncertainty_window: tuple | None = None
    sigmas: object = None
    timings: dict = field(default_factory=dict)  # stage -> wall seconds
    cpu_timings: dict = field(default_factory=dict)  # stage -> CPU seconds of this process

    def validity_lines(self) -> list[str]:
        """What the fitted static source error holds for and what it could not determine (for the
        written file's header and the terminal)."""
        st = next(
            (s for s in self.steps.get(self.method, []) if s.name == "static_source_error" and s.ok), None
        )
        if st is None:
            return self._mean_w_lines() + self._kept_lines()
        lo, hi = st.info["valid_q_c_pa"]
        out = [
            f"static_error_poly (degree {st.info['degree']}) valid for q_c {lo:.0f}..{hi:.0f} Pa "
            "(the flown range); outside it an extrapolation"
        ]
        rc = st.info.get("reference_conflict_pa")
        if rc:
            out.append(
                f"WARNING: the absolute level comes from the pressure reference, but {rc[2]} "
                f"reverse-heading pairs say it is {-rc[0]:+.0f} +- {rc[1]:.0f} Pa off: check the "
                "reference (pressure, height in the datum of /ins/fix)"
            )
        if not st.info["level_determined"]:
            why = st.info.get("level_missing", "no pressure reference")
            out.append(
                f"its absolute level is NOT determined by this flight ({why}): "
                f"dps = {st.found['dps_at_anchor_pa']:.1f} Pa at q_c = {st.info['anchor_q_c_pa']:.0f} Pa "
                "kept from the start file, the shape fitted relative to it"
            )
            rh = st.info.get("reverse_heading_level_pa")
            if rh:
                out.append(
                    f"check, not applied: {rh[2]} reverse-heading pairs say that level is "
                    f"{-rh[0]:+.0f} +- {rh[1]:.0f} Pa off, if the wind was steady over each pair"
                )
        return out + self._mean_w_lines() + self._kept_lines()

    def _kept_lines(self) -> list[str]:
        """The parameters the chosen method's steps could fit but none determined (refused,
        not applied, or not observable on this flight), and the delay, which no step fits: all
        as in the start file."""
        steps = self.steps.get(self.method, [])
        could = dict.fromkeys(k for s in steps for k in s.before)
        fitted = {k for s in steps if s.ok and s.applied for k in s.found}
        kept = [k for k in could if k not in fitted]
        out = []
        if kept:
            out.append(
                f"kept from the start file, not determined by this flight: {', '.join(kept)} "
                "(see each step's reason)"
            )
        out.append(
            f"pressure_delay_s {self.initial.pressure_delay_s:g} s kept from the start file (no step fits the delay)"
        )
        return out

    def _mean_w_lines(self) -> list[str]:
        """What the angle-of-attack offset assumes (dlr.widen_for_mean_w), when it was fitted."""
        from wind_node.analysis.calibration.dlr import MEAN_W_PRIOR

        st = next(
            (
                s
                for s in self.steps.get(self.method, [])
                if s.name == "flow_angle_offsets" and s.ok and "alpha_offset_deg_mean_w" in s.sigma
            ),
            None,
        )
        if st is None:
            return []
        per = st.sigma["alpha_offset_deg_mean_w"] / MEAN_W_PRIOR * 0.1
        return [
            f"alpha_offset_deg assumes no mean vertical wind on the straight legs (not observable "
            f"from this flight): 0.1 m/s of it is {per:.3f} deg; its sigma holds a {MEAN_W_PRIOR:g} m/s prior"
        ]

    def summary_lines(self) -> list[str]:
        out = []
        for m, steps in self.steps.items():
            for s in steps:
                out.append(f"[{m}] {s.summary()}")
        for c in self.checks_after:
            out.append(f"{c.status} {c.detail}")
        out += self.validity_lines()
        return out


def uncertainty_window(flight: Flight, max_s: float = 120.0) -> tuple[int, int] | None:
    """The longest straight-and-level leg (at most max_s) for the white-noise propagation."""
    legs = sorted(flight.of("straight_level", "tower_flyby"), key=lambda iv: -iv.duration)
    if not legs:
        return None
    iv = legs[0]
    a, b = index_range(flight.t, iv)
    b = min(b, a + flight.n(max_s))
    return a, b


def calibrate_streams(
    streams: dict[str, dict[str, np.ndarray]],
    inst: Installation,
    *,
    method: str = "dlr",
    intervals: Iterable[Interval] | None = None,
    reference: PressureReference | StaticPressureSeries | None = None,
    sigmas: covariance.InputSigmas | None = None,
    run_methods: Sequence[str] = METHODS,
    progress: Callable[[str], object] | None = None,
    do_checks: bool = True,
    do_uncertainty: bool = True,
) -> Outcome:
    """Calibrate a recording's streams starting from `inst`; returns an :class:`Outcome`."""
    if method not in METHODS:
        raise CalibrationError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
    say = progress or (lambda m: None)
    sw = Stopwatch()
    with sw("total"):
        out = _calibrate(
            streams,
            inst,
            sw,
            say,
            method,
            intervals,
            reference,
            sigmas,
            run_methods,
            do_checks,
            do_uncertainty,
        )
    out.timings, out.cpu_timings = sw.wall, sw.cpu
    return out


def _calibrate(
    streams: dict[str, dict[str, np.ndarray]],
    inst: Installation,
    sw: Stopwatch,
    say: Callable[[str], object],
    method: str,
    intervals: Iterable[Interval] | None,
    reference: PressureReference | StaticPressureSeries | None,
    sigmas: covariance.InputSigmas | None,
    run_methods: Sequence[str],
    do_checks: bool,
    do_uncertainty: bool,
) -> Outcome:
    with sw("detect"):
        say("aligning the streams and detecting the manoeuvres")
        flight = Flight.from_streams(streams, inst, intervals=intervals, reference=reference)
    counts = {}
    for iv in flight.intervals:
        counts[iv.label] = counts.get(iv.label, 0) + 1
    say(
        "found "
        + (", ".join(f"{n} {k}" for k, n in sorted(counts.items())) or "no manoeuvres")
        + f", {len(flight.pairs)} reverse-heading pairs"
    )
    out = Outcome(method=method, initial=inst, fitted=inst, flight=flight)
    order = list(dict.fromkeys([method] + [x for x in run_methods if x != method]))
    # the other methods in a forked child on the second core while this process runs the chosen
    # one and its checks: every method starts from the same flight and installation, so the
    # results are the same as one after the other
    others = (
        start_in_child(lambda: [_run_method(m, flight, inst, say, chosen=False) for m in order[1:]])
        if len(order) > 1 and _can_fork(flight)
        else None
    )
    for m in order if others is None else order[:1]:
        _store(out, sw, _run_method(m, flight, inst, say))
    out.fitted = out.fitted_by[method]
    if do_checks:
        with sw("checks"):
            say("quality checks")
            out.checks_before, out.legs_before, _ = checks.run_all(flight, inst)
            out.checks_after, out.legs_after, out.spectra = checks.run_all(flight, out.fitted)
    if others is not None:
        got = others()
        if got is None:  # the child failed: the same steps here
            got = [_run_method(m, flight, inst, say, chosen=False) for m in order[1:]]
        for r in got:
            _store(out, sw, r)
        out.steps = {m: out.steps[m] for m in order}
        out.fitted_by = {m: out.fitted_by[m] for m in order}
    out.sigmas = sigmas or sigmas_from_steps(out.steps.get("dlr", []))
    if do_uncertainty:
        win = uncertainty_window(flight)
        if win is not None:
            with sw("uncertainty"):
                say("white-noise error propagation")
                try:
                    _propagate(out, streams, inst, win)
                except ValueError as exc:  # the longest level leg without valid samples (a gap)
                    out.uncertainty = None
                    say(f"white-noise error propagation not computed: {exc}")
    return out


RUNNERS = {"dlr": dlr.calibrate, "und": und.calibrate, "aventech": aventech.calibrate}


def _run_method(
    m: str, flight: Flight, inst: Installation, say: Callable[[str], object], chosen: bool = True
) -> tuple[str, Installation, list[StepResult], float, float]:
    """One method's steps: (method, fitted installation, steps, wall s, CPU s). A method run
    beside the chosen one (for the report) that fails on this flight is refused with its reason,
    so that it never takes the chosen method's result with it."""
    import time

    w, c = time.perf_counter(), time.process_time()
    cannot = (ValueError, np.linalg.LinAlgError) + (() if chosen else (ArithmeticError, IndexError))
    try:
        fit, steps = RUNNERS[m](flight, inst, progress=say)
    except cannot as exc:  # a method that cannot run at all
        from wind_node.analysis.calibration.common import StepResult

        steps = [StepResult(m, m, f"{m.upper()} calibration").refuse(str(exc).splitlines()[0])]
        fit = inst
    return m, fit, steps, time.perf_counter() - w, time.process_time() - c


def _store(out: Outcome, sw: Stopwatch, r: tuple[str, Installation, list[StepResult], float, float]) -> None:
    m, fit, steps, wall, cpu = r
    out.steps[m] = steps
    out.fitted_by[m] = fit
    sw.wall[m] = sw.wall.get(m, 0.0) + wall
    sw.cpu[m] = sw.cpu.get(m, 0.0) + cpu


def _can_fork(flight: Flight) -> bool:
    """A child process is worth it: a long flight (and a fork is possible, see children.can_fork)."""
    return flight.t.size >= PARALLEL_MIN_SAMPLES and can_fork()


def _propagate(
    out: Outcome, streams: dict[str, dict[str, np.ndarray]], inst: Installation, win: tuple[int, int]
) -> None:
    flight = out.flight
    a, b = win
    aligned = (
        flight.aligned
        if out.fitted.pressure_delay_s == inst.pressure_delay_s
        else estimator.align(streams, out.fitted)
    )
    sub = {
        k: (v[a:b] if isinstance(v, np.ndarray) and v.shape[:1] == flight.t.shape else v)
        for k, v in aligned.items()
    }
    wn = uncertainty.white_noise_propagation(sub, out.fitted, out.sigmas)
    air = estimator.estimate_aligned(sub, out.fitted)
    an = covariance.analytic_sigmas(sub, air, out.fitted, out.sigmas)
    out.uncertainty = {
        "white_noise": wn,
        "analytic": an,
        "t_start": float(flight.t[a]),
        "t_end": float(flight.t[b - 1]),
        "autocov_w": uncertainty.autocovariance(air["w"], 30),
    }
    rng = np.random.default_rng(7)
    pert = estimator.estimate_aligned(
        uncertainty.perturb(sub, air, out.fitted, out.sigmas, covariance.SOURCES, rng), out.fitted
    )
    out.uncertainty["autocov_w_noisy"] = uncertainty.autocovariance(pert["w"], 30)
    out.uncertainty["series"] = {"t": sub["t"], "w": air["w"], "w_noisy": pert["w"]}
    out.uncertainty_window = (float(flight.t[a]), float(flight.t[b - 1]))


def sigmas_from_steps(
    steps: Iterable[StepResult], base: covariance.InputSigmas | None = None
) -> covariance.InputSigmas:
    """Input sigmas with the calibration terms of this flight where they are larger than Table 3's.

    The in-flight calibration uncertainties (eps_b, eta_b, beta gain) come from the fit's own
    sigma when it exceeds the default (Mallaun's flight-to-flight variability), so the published
    uncertainty is never smaller than the paper's.
    """
    s = base or covariance.InputSigmas()
    ch = {}
    for st in steps:
        if not st.ok:
            continue
        if st.name == "flow_angle_offsets":
            # the fit's scatter, not its mean-vertical-wind prior (dlr.widen_for_mean_w): that
            # ambiguity is the calibration's to report; the paper's flight-to-flight figure
            # (the default) already holds the mean vertical winds of its flights
            v = st.sigma.get("alpha_offset_deg_noise", st.sigma.get("alpha_offset_deg"))
            if v is not None and math.isfinite(v) and v > s.alpha_offset_deg:
                ch["alpha_offset_deg"] = float(v)
            v = st.sigma.get("beta_offset_deg")
            if v is not None and math.isfinite(v) and v > s.beta_offset_deg:
                ch["beta_offset_deg"] = float(v)
        if st.name == "sideslip_gain":
            v = st.sigma.get("beta_gain")
            g = st.found.get("beta_gain", 1.0)
            if v is not None and math.isfinite(v) and v / g > s.beta_rel:
                ch["beta_rel"] = float(v / g)
    return s.replace(**ch) if ch else s


__all__ = ["calibrate_streams", "Outcome", "PressureReference", "METHODS", "uncertainty_window"]
