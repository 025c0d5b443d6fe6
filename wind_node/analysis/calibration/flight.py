"""A calibration flight: aligned inputs, manoeuvres, references, and the estimator re-run cheaply.

The estimator (``wind_node.physics.estimator``) is re-run for every trial installation; results are
cached per installation (the dataclass is frozen and hashable), the start installation's and the
last trial's for the whole flight, and the last one of a subset (``run_subset``: a step that needs
only some samples runs the estimator on those, which gives the same values, sample by sample).
Only ``pressure_delay_s`` and ``heading_offset_deg`` change the alignment, so a trial that changes
them re-aligns.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from wind_node.analysis.calibration import manoeuvres
from wind_node.analysis.calibration.common import (
    CalibrationError,
    Interval,
    interval_mask,
    sample_period,
)
from wind_node.physics import airdata, estimator
from wind_node.physics.constants import DEG, G0, R_DRY
from wind_node.physics.frames import body_to_ned, ned_to_body
from wind_node.physics.limits import in_range, value_in_range

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation


@dataclass(frozen=True)
class PressureReference:
    """A ground pressure reference for the tower fly-by (Mallaun Sect. 4.1, Eq. 12).

    p0: pressure at the reference (Pa); h0: its height (m, the datum of the INS altitude);
    T0: air temperature there (K) or None to use the aircraft's static temperature only.
    Straight-and-level legs within ``DetectionParams.flyby_height_m`` of h0 become absolute points.
    """

    p0: float
    h0: float
    T0: float | None = None
    kind = "ground"

    def __post_init__(self) -> None:
        if not all(math.isfinite(float(x)) for x in (self.p0, self.h0)) or (
            self.T0 is not None and not math.isfinite(float(self.T0))
        ):
            raise CalibrationError("ground reference pressure, altitude and temperature must be finite")
        if not value_in_range("p_ref", self.p0):
            raise CalibrationError(f"ground reference pressure {self.p0} Pa outside 300..1100 hPa")
        if self.T0 is not None and not (180.0 < self.T0 < 340.0):
            raise CalibrationError(f"ground reference temperature {self.T0} K outside 180..340 K")

    def describe(self) -> str:
        return f"tower fly-by against the ground pressure {self.p0:.0f} Pa at {self.h0:.0f} m"

    def at_probe(self, t: npt.ArrayLike, h: np.ndarray, Tv: np.ndarray) -> np.ndarray:
        """Reference static pressure at the probe (Pa): hydrostatic from the ground (Eq. 12)."""
        Tmean = Tv if self.T0 is None else 0.5 * (Tv + self.T0)
        return self.p0 * np.exp(-G0 * (h - self.h0) / (R_DRY * Tmean))


REFERENCE_TOPIC = "/reference/static_pressure"  # sensor_msgs/FluidPressure, Pa (contract extension)
REFERENCE_MAX_GAP_S = 1.0  # reference samples further apart are not interpolated across


class StaticPressureSeries:
    """A measured reference static pressure (a trailing cone, a second calibrated source) in time.

    t: stamps (s, the probe's clock); p: static pressure at the reference (Pa); dz_m: height of the
    reference above the probe's static ports (m, up; a trailing cone hangs below: dz < 0), constant.
    Every level block it covers becomes an absolute point of the static-source-error fit.
    Samples that cannot be physical (non-finite, outside 300..1100 hPa) are rejected and counted.
    """

    kind = "series"

    def __init__(
        self, t: npt.ArrayLike, p: npt.ArrayLike, dz_m: float = 0.0, name: str = REFERENCE_TOPIC
    ) -> None:
        t = np.asarray(t, dtype=float).ravel()
        p = np.asarray(p, dtype=float).ravel()
        if t.shape != p.shape:
            raise CalibrationError(f"{name}: {t.size} stamps but {p.size} pressures")
        if not math.isfinite(float(dz_m)) or abs(float(dz_m)) > 500.0:
            raise CalibrationError(f"reference height offset {dz_m} m is not finite or beyond 500 m")
        ok = np.isfinite(t) & in_range("p_ref", p)
        self.rejected = int(np.count_nonzero(~ok))
        t, p = t[ok], p[ok]
        if t.size < 2:
            raise CalibrationError(
                f"{name}: fewer than 2 usable reference pressures "
                f"({self.rejected} rejected as not finite or outside 300..1100 hPa)"
            )
        o = np.argsort(t, kind="stable")
        self.t, self.p = t[o], p[o]
        self.dz_m = float(dz_m)
        self.name = name

    def describe(self) -> str:
        extra = f", {self.rejected} samples rejected" if self.rejected else ""
        return (
            f"reference static pressure {self.name} ({self.t.size} samples, height offset "
            f"{self.dz_m:+.1f} m{extra})"
        )

    def at_probe(self, t: npt.ArrayLike, h: np.ndarray, Tv: np.ndarray) -> np.ndarray:
        """The reference reduced to the probe's height (Pa); NaN where it has a gap."""
        t = np.asarray(t, dtype=float)
        p = np.interp(t, self.t, self.p, left=np.nan, right=np.nan)
        j = np.clip(np.searchsorted(self.t, t), 1, self.t.size - 1)
        gap = (self.t[j] - self.t[j - 1]) > REFERENCE_MAX_GAP_S
        p = np.where(gap, np.nan, p)
        # the reference sits dz above the ports: the ports see more pressure when dz > 0
        return p * np.exp(G0 * self.dz_m / (R_DRY * Tv))


class Flight:
    """Aligned recording + manoeuvres + an estimator cache."""

    CACHE_FULL = 1  # whole-flight estimator outputs kept besides the start installation's
    CACHE_SUBSET = 1

    def __init__(
        self,
        aligned: dict[str, np.ndarray],
        inst: Installation,
        intervals: Iterable[Interval] | None = None,
        reference: PressureReference | StaticPressureSeries | None = None,
        detection: manoeuvres.DetectionParams = manoeuvres.DetectionParams(),
        streams: dict[str, dict[str, np.ndarray]] | None = None,
    ) -> None:
        self.streams = streams
        self.aligned = aligned
        self.t = np.asarray(aligned["t"], dtype=float)
        if self.t.size < 100:
            raise CalibrationError(f"recording too short for a calibration: {self.t.size} probe samples")
        self.dt = sample_period(self.t)
        self.reference = reference
        self.detection = detection
        self._cache: OrderedDict = OrderedDict()
        self._masks: dict = {}
        self._derived: dict = {}
        self._align_key = (inst.pressure_delay_s, inst.heading_offset_deg)
        self._subset_inputs: tuple | None = None  # (subset key, alignment key, aligned columns)
        self.inst0 = inst
        warm_kernel(self.t.size)
        air = self.run(inst)
        if not np.isfinite(air["tas"]).any():
            raise CalibrationError("no valid air data in the recording (all samples flagged)")
        if intervals is None:
            intervals = manoeuvres.detect(
                aligned, air, ground_altitude=getattr(reference, "h0", None), params=detection
            )
            self.detected = True
        else:
            intervals = manoeuvres.annotate(list(intervals), aligned, air)
            self.detected = False
        self.intervals = intervals
        self._leg_ids = {id(iv): k for k, iv in enumerate(intervals)}
        self.pairs = manoeuvres.reverse_heading_pairs(intervals, detection)
        self.sequences = manoeuvres.stabilised_sequences(self.t, intervals)

    @classmethod
    def from_streams(cls, streams: dict[str, dict[str, np.ndarray]], inst: Installation, **kw: Any) -> Flight:
        return cls(estimator.align(streams, inst), inst, streams=streams, **kw)

    # -- estimator -----------------------------------------------------------------------------
    def run(self, inst: Installation) -> dict[str, np.ndarray]:
        """The estimator's air columns for a trial installation (cached)."""
        if inst in self._cache:
            self._cache.move_to_end(inst)
            return self._cache[inst]
        air = estimator.estimate_aligned(self._aligned_for(inst), inst)
        self._cache[inst] = air
        self._trim()
        return air

    def _aligned_for(self, inst: Installation) -> dict[str, np.ndarray]:
        key = (inst.pressure_delay_s, inst.heading_offset_deg)
        if key == self._align_key:
            return self.aligned
        if self.streams is None:
            raise CalibrationError("changing the delay or heading offset needs the raw streams")
        return estimator.align(self.streams, inst)

    def _trim(self) -> None:
        # an entry is ~18 columns of the flight (100 MB for 2 h at 100 Hz): keep the start
        # installation (the checks compare with it at the end) and the last few trials; a step
        # re-uses at most its previous trial
        full = [k for k in self._cache if not isinstance(k, tuple) and k != self.inst0]
        while len(full) > self.CACHE_FULL:
            del self._cache[full.pop(0)]
        sub = [k for k in self._cache if isinstance(k, tuple)]
        while len(sub) > self.CACHE_SUBSET:
            del self._cache[sub.pop(0)]

    # -- selections ----------------------------------------------------------------------------
    def of(self, *labels: str) -> list[Interval]:
        return [iv for iv in self.intervals if iv.label in labels]

    def mask(self, *labels: str) -> np.ndarray:
        """Samples inside intervals of the labels (cached, read-only: combine with ``&``, never in place)."""
        key = tuple(sorted(labels))
        m = self._masks.get(key)
        if m is None:
            m = interval_mask(self.t, self.intervals, labels)
            m.flags.writeable = False
            self._masks[key] = m
        return m

    def leg_id(self, iv: Interval) -> int:
        """Position of an interval in ``self.intervals`` (-1 if it is not one of them)."""
        return self._leg_ids.get(id(iv), -1)

    def subset(self, idx: np.ndarray, aligned: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The aligned columns at sample indices `idx` (the estimator works sample by sample, so
        ``estimate_aligned(flight.subset(idx), inst)`` equals ``flight.run(inst)`` at idx)."""
        a = self.aligned if aligned is None else aligned
        n = self.t.size
        return {
            k: (v[idx] if isinstance(v, np.ndarray) and v.ndim == 1 and v.size == n else v)
            for k, v in a.items()
        }

    def run_subset(
        self, inst: Installation, idx: np.ndarray, key: str, cache: bool = True
    ) -> dict[str, np.ndarray]:
        """Estimator outputs at the sample indices `idx` only; `key` names the subset for the cache
        (``cache=False``: a trial that will not come again, kept out of memory)."""
        ck = (key, inst)
        if ck in self._cache:
            self._cache.move_to_end(ck)
            return self._cache[ck]
        if inst in self._cache:  # the whole flight is there already
            full = self._cache[inst]
            air = {
                k: (v[idx] if isinstance(v, np.ndarray) and v.ndim == 1 and v.size == self.t.size else v)
                for k, v in full.items()
            }
        else:
            # the last subset's inputs are kept: an iteration's trials differ only in installation
            akey = (inst.pressure_delay_s, inst.heading_offset_deg)
            if self._subset_inputs is None or self._subset_inputs[:2] != (key, akey):
                self._subset_inputs = (key, akey, self.subset(idx, self._aligned_for(inst)))
            air = estimator.estimate_aligned(self._subset_inputs[2], inst)
        if cache:
            self._cache[ck] = air
            self._trim()
        return air

    def n(self, seconds: float) -> int:
        return max(int(round(seconds / self.dt)), 1)

    # -- derived inputs ------------------------------------------------------------------------
    def probe_height(self, inst: Installation) -> np.ndarray:
        """Height of the probe's pressure ports (m): INS altitude minus the rotated lever arm's down part."""
        key = ("height",) + tuple(float(c) for c in inst.lever_arm)
        h = self._derived.get(key)
        if h is None:
            a = self.aligned
            lx, ly, lz = key[1:]
            z = np.zeros_like(self.t)
            _, _, d = body_to_ned(z + lx, z + ly, z + lz, a["roll"], a["pitch"], a["heading"])
            h = np.asarray(a["alt"], dtype=float) - d
            h.flags.writeable = False
            self._derived[key] = h
        return h

    def virtual_temperature(self, air: dict[str, np.ndarray]) -> np.ndarray:
        """Virtual temperature T_v (K) from the static temperature and humidity."""
        T = np.asarray(air["T_s"], dtype=float)
        e = np.clip(self.aligned["rh"], 0, 1.5) * airdata.saturation_vapour_pressure(T)
        with np.errstate(invalid="ignore", divide="ignore"):
            return T / (1.0 - e / np.asarray(air["p_s"]) * (1.0 - airdata.MW_OVER_MD))

    def wind_ned(self, air: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.asarray(air["v"]), np.asarray(air["u"]), -np.asarray(air["w"])

    def body_air_from_wind(
        self, air: dict[str, np.ndarray], wind_ref_ned: tuple[float, float, float], inst: Installation
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Aircraft velocity relative to the air (FRD) that a reference wind implies (Mallaun Eq. 15).

        ua = R^T (gs - wind) + omega x L, computed from the estimate by replacing its wind.
        """
        a = self.aligned
        n, e, d = self.wind_ned(air)
        dn, de, dd = n - wind_ref_ned[0], e - wind_ref_ned[1], d - wind_ref_ned[2]
        x, y, z = ned_to_body(dn, de, dd, a["roll"], a["pitch"], a["heading"])
        return air["ua_x"] + x, air["ua_y"] + y, air["ua_z"] + z


KERNEL_MIN_SAMPLES = 50_000  # 8 min at 100 Hz: the dozens of estimator runs pay for a compile


def warm_kernel(n: int) -> None:
    """Load the estimator's compiled kernel for a calibration of n samples.

    The estimator's "auto" keeps to numpy below 10^6 samples until the kernel is warm (for one
    short run loading numba costs more than it saves), but a calibration runs the estimator
    40-140 times over the flight or its pieces: on a 2-h flight (700k samples) numpy made
    ``windcomp calibrate`` ~3x slower in the estimator. Loading from numba's cache takes ~0.6 s.
    """
    if n < KERNEL_MIN_SAMPLES:
        return
    from wind_node.physics import kernel

    if not kernel.available() or kernel.is_warm():
        return
    try:
        kernel.warm_up()
    except Exception as exc:  # noqa: BLE001 - a compile failure: the numpy path serves
        kernel.disable(f"{type(exc).__name__}: {exc}".splitlines()[0])


def attitude_trig(aligned: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    """(sin, cos) of roll, then of pitch: what :func:`dw_d_offsets` needs of the attitude."""
    ph, th = np.asarray(aligned["roll"]), np.asarray(aligned["pitch"])
    return np.sin(ph), np.cos(ph), np.sin(th), np.cos(th)


def dw_d_offsets(
    air: dict[str, np.ndarray], aligned: dict[str, np.ndarray], trig: tuple[np.ndarray, ...] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(dw/d eps_b, dw/d eta_b), m/s per rad (Mallaun Eqs. A4, A5); ``trig``: the aligned
    columns' :func:`attitude_trig`, when the caller has it (an iteration over trials)."""
    al, be = np.asarray(air["alpha"]), np.asarray(air["beta"])
    tas = np.asarray(air["tas"])
    sa, ca, sb, cb = np.sin(al), np.cos(al), np.sin(be), np.cos(be)
    sp, cp, st, ct = attitude_trig(aligned) if trig is None else trig
    dwe = tas * (sa * cb * st + ca * cb * cp * ct)
    dwh = tas * (ca * sb * st + cb * sp * ct - sa * sb * cp * ct)
    return dwe, dwh


def valid(air: dict[str, np.ndarray]) -> np.ndarray:
    return (np.asarray(air["flags"]) & estimator.NAN_BITS) == 0


__all__ = [
    "Flight",
    "PressureReference",
    "StaticPressureSeries",
    "REFERENCE_TOPIC",
    "attitude_trig",
    "dw_d_offsets",
    "valid",
    "Interval",
    "DEG",
    "G0",
]
