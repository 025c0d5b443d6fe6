"""Top level of the flight simulator: ``simulate(SimConfig) -> SimResult``.

The forward chain, all in the simulator's own code (independent of the estimator):
programme → aircraft state (INS point) → probe position and air velocity (lever arm, mean wind,
frozen turbulence) → TAS, α, β → moist-air thermodynamics → probe forward model with the truth
installation → effects outside the contract (optional) → sensor noise → streams.

Stream columns follow the internal data model (SI, radians, NED/FRD); every ``t`` is an absolute
stamp in seconds (``epoch`` + time from the programme start). The probe pressures of physical time
t carry the stamp t + pressure_delay_s; the truth is given at the probe's physical sample times
(stamp − pressure_delay_s), which are the estimator's output times.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from wind_node.analysis.sim.aircraft import Airframe, FlightModel, rotate
from wind_node.analysis.sim.atmosphere import (
    Atmosphere,
    SlowAir,
    Turbulence,
    TurbulenceField,
    moist_air,
    slow_process,
)
from wind_node.analysis.sim.probe import (
    BoomVibration,
    StaticRollError,
    TubeResonance,
    dynamic_pressure,
    mach_number,
    probe_forward,
    total_temperature,
)
from wind_node.analysis.sim.programme import Programme, build
from wind_node.analysis.sim.sensors import Noise, Rates, add_noise, generators, slow_generator
from wind_node.physics.installation import Installation

DEFAULT_EPOCH = datetime(2026, 6, 1, 10, 0, 0, tzinfo=UTC).timestamp()


@dataclass(frozen=True)
class Extras:
    """Effects outside the contract's installation parameters (for the diagnosis tests)."""

    tube_resonance: TubeResonance | None = None
    boom_vibration: BoomVibration | None = None
    static_roll_error: StaticRollError | None = None

    def merged(self, d: dict) -> Extras:
        """Apply a mapping {name: None | True | {field: value}} (True = default settings);
        a mapping merges into an effect already set. ValueError on unknown names or fields."""
        kinds = {
            "tube_resonance": TubeResonance,
            "boom_vibration": BoomVibration,
            "static_roll_error": StaticRollError,
        }
        if not isinstance(d, dict):
            raise ValueError("extras needs a mapping of effect name to settings")
        kw = {}
        for k, v in d.items():
            if k not in kinds:
                raise ValueError(f"unknown extra {k!r} (one of {', '.join(kinds)})")
            if v is None or v is False:
                kw[k] = None
                continue
            cur = getattr(self, k) or kinds[k]()
            if v is True:
                v = {}
            if isinstance(v, kinds[k]):
                kw[k] = v
                continue
            if not isinstance(v, dict):
                raise ValueError(f"extras.{k} needs a mapping of fields")
            names = {f.name for f in dataclasses.fields(kinds[k])}
            bad = set(v) - names
            if bad:
                raise ValueError(f"extras.{k}: unknown field(s) {sorted(bad)}")
            kw[k] = dataclasses.replace(
                cur, **{kk: (tuple(vv) if isinstance(vv, list) else vv) for kk, vv in v.items()}
            )
        return dataclasses.replace(self, **kw)


@dataclass(frozen=True)
class SimConfig:
    """Everything a simulated flight depends on. ``installation`` is the truth installation the
    probe model applies forward; ``fly_relative_to_wind`` False makes the programme's speed and
    heading relative to the ground (the wind then shows fully in α, β and TAS)."""

    programme: Programme
    atmosphere: Atmosphere = field(default_factory=Atmosphere)
    installation: Installation = field(default_factory=Installation)
    airframe: Airframe = field(default_factory=Airframe)
    noise: Noise = field(default_factory=Noise)
    rates: Rates = field(default_factory=Rates)
    seed: int = 0
    epoch: float = DEFAULT_EPOCH
    extras: Extras = field(default_factory=Extras)
    fly_relative_to_wind: bool = True
    name: str = "custom"

    def replace(self, **changes: Any) -> SimConfig:
        return dataclasses.replace(self, **changes)

    def validate(self) -> None:
        """The checks :func:`simulate` makes first (ValueError, one line), for a caller that
        wants them before any output."""
        _validate(self)

    def to_dict(self) -> dict:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SimConfig:
        return config_from_dict(d)


@dataclass
class TruthRecord:
    """What really happened in a simulation: ``truth`` columns at the probe's physical times;
    ``segments``: (label, t_start, t_end) in absolute seconds, one per window;
    ``segment_labels[i]`` the label of window i (``truth['segment']`` indexes these);
    ``segment_info``: per window dict (kind, group, t_steady window, manoeuvre values);
    ``installation``; ``config``; ``epoch`` (s). ``truth_io.load_truth`` gives one back."""

    truth: dict
    segments: list
    segment_labels: list
    segment_info: list
    installation: Installation
    config: SimConfig
    epoch: float


@dataclass
class SimResult(TruthRecord):
    """The truth record and ``streams``: the readings (dict of dicts of float64 arrays)."""

    streams: dict


TRUTH_COLUMNS = {
    "t": "s, absolute: the probe's physical sample time (stamp - pressure_delay_s)",
    "u": "m/s, true wind at the probe toward east",
    "v": "m/s, toward north",
    "w": "m/s, upward",
    "tas": "m/s",
    "alpha": "rad",
    "beta": "rad",
    "p_s": "Pa, static pressure at the probe",
    "q_c": "Pa, true impact pressure",
    "T_s": "K, static temperature",
    "mach": "-",
    "rh": "0..1",
    "r_gas": "J/(kg K), moist",
    "kappa": "-, moist",
    "roll": "rad",
    "pitch": "rad",
    "heading": "rad, true, [0, 2pi)",
    "p": "rad/s body FRD",
    "q": "rad/s",
    "r": "rad/s",
    "v_n": "m/s INS ground velocity NED",
    "v_e": "m/s",
    "v_d": "m/s",
    "ua_x": "m/s air velocity at the probe, body FRD",
    "ua_y": "m/s",
    "ua_z": "m/s",
    "alt": "m, INS reference point",
    "alt_probe": "m",
    "lat": "deg",
    "lon": "deg",
    "north": "m from start",
    "east": "m from start",
    "alpha_i": "deg, indicated (incl. boom vibration)",
    "beta_i": "deg",
    "dps": "Pa, static source error p_si - p_s",
    "segment": "index into segments / segment_labels",
}


def _validate(cfg: SimConfig) -> None:
    if not isinstance(cfg.programme, Programme):
        raise ValueError("SimConfig.programme must be a Programme")
    for name, cls in (
        ("atmosphere", Atmosphere),
        ("installation", Installation),
        ("airframe", Airframe),
        ("noise", Noise),
        ("rates", Rates),
        ("extras", Extras),
    ):
        if not isinstance(getattr(cfg, name), cls):
            raise ValueError(f"SimConfig.{name} must be a {cls.__name__}")
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {cfg.seed!r}")
    if not isinstance(cfg.fly_relative_to_wind, bool):
        raise ValueError("fly_relative_to_wind must be true or false")
    ex = cfg.extras
    if ex.tube_resonance is not None and not isinstance(ex.tube_resonance, TubeResonance):
        raise ValueError("extras.tube_resonance must be a TubeResonance")
    if ex.boom_vibration is not None and not isinstance(ex.boom_vibration, BoomVibration):
        raise ValueError("extras.boom_vibration must be a BoomVibration")
    if ex.static_roll_error is not None:
        if not isinstance(ex.static_roll_error, StaticRollError):
            raise ValueError("extras.static_roll_error must be a StaticRollError")
        ex.static_roll_error.validate()
    cfg.atmosphere.validate()
    cfg.installation.validate()
    cfg.airframe.validate()
    cfg.noise.validate()
    cfg.rates.validate()
    if cfg.extras.tube_resonance is not None:
        cfg.extras.tube_resonance.validate(cfg.rates.probe)
    if cfg.extras.boom_vibration is not None:
        cfg.extras.boom_vibration.validate()
    if isinstance(cfg.epoch, bool) or not isinstance(cfg.epoch, (int, float)) or not math.isfinite(cfg.epoch):
        raise ValueError("epoch must be a finite number of seconds")


class _World:
    """Flight model + atmosphere + turbulence: the true air at the probe at any time."""

    def __init__(self, cfg: SimConfig, rng_turb: np.random.Generator) -> None:
        atm = cfg.atmosphere
        self.cfg = cfg
        self.atm = atm
        self.inst = cfg.installation
        self.L = np.asarray(self.inst.lever_arm, dtype=float)
        af = cfg.airframe

        def trim(
            V: float, h: float
        ) -> float:  # lift part of the trim angle of attack (rad), for sizing the porpoise
            a = float(af.trim_alpha(V, float(atm.density(h))))
            return a - math.radians(af.alpha_zero_lift_deg)

        self.prog = build(cfg.programme, atm.ground_alt, trim)
        # margins independent of the installation (delay <= 2 s, lever arm <= 50 m per axis) so
        # that the turbulence realisation of a seed does not change with them
        self.fm = FlightModel(self.prog, atm, cfg.airframe, cfg.fly_relative_to_wind, 5.0)
        self.field = None
        if atm.turbulence.active:
            tt = np.array([self.fm.t_lo, self.fm.t_hi])
            s_lo, s_hi = self.prog.path_length(tt)
            lev = 100.0
            v_min = max(20.0, min([cfg.programme.tas] + self._programme_speeds()))
            fs = max(cfg.rates.probe, cfg.rates.temperature)
            ds = float(np.clip(0.4 * v_min / fs, 0.02, 0.5))
            self.field = TurbulenceField(atm.turbulence, s_lo - lev, s_hi + lev, ds, rng_turb)
        else:
            rng_turb.standard_normal(1)  # keep the generator's use independent of the switch
        self.slow = None
        if atm.varies:
            # a generator of its own: switching the slow air on changes nothing else
            self.slow = SlowAir(atm, self.fm.t_lo, self.fm.t_hi, slow_generator(cfg.seed, 0))

    def _programme_speeds(self) -> list[float]:
        return [s.params["tas"] for s in self.cfg.programme.segments if s.kind == "speed"]

    def air(self, t: np.ndarray, rates: bool = True) -> dict:
        """True state at relative times t: the INS-point state plus the air at the probe."""
        st = self.fm.state(t, rates=rates)
        R = st["R_nb"]
        r_ned = rotate(R, self.L)
        h_p = st["h"] - r_ned[2]
        wind, _ = self.atm.mean_wind(h_p)
        wind[2] -= self.atm.w_mean
        if self.slow is not None:
            wind += self.slow(t)
        if self.field is not None:
            cg = np.cos(st["gamma"])
            e = np.stack([cg * np.cos(st["chi"]), cg * np.sin(st["chi"]), -np.sin(st["gamma"])])
            s_p = st["s"] + np.sum(r_ned * e, axis=0)
            along, right, up = self.field(s_p)
            cx, sx = np.cos(st["chi"]), np.sin(st["chi"])
            wind[0] += along * cx - right * sx
            wind[1] += along * sx + right * cx
            wind[2] -= up
        out = {
            "state": st,
            "h_p": h_p,
            "wind": wind,
            "p_s": self.atm.pressure(h_p),
            "T_s": self.atm.temperature(h_p),
            "rh": self.atm.humidity(h_p),
        }
        if rates:
            v_p = st["v_ned"] + rotate(R, np.cross(st["omega_b"].T, self.L).T)
            ua = rotate(R, v_p - wind, inverse=True)
            out["ua"] = ua
            out["tas"] = np.sqrt(np.sum(ua * ua, axis=0))
            out["alpha"] = np.arctan2(ua[2], ua[0])
            out["beta"] = np.arctan2(ua[1], ua[0])
            R_g, kap, _, _ = moist_air(out["p_s"], out["T_s"], out["rh"])
            out["r_gas"], out["kappa"] = R_g, kap
            out["q_c"] = dynamic_pressure(out["tas"], out["p_s"], out["T_s"], R_g, kap)
            out["mach"] = mach_number(out["q_c"], out["p_s"], kap)
        return out


def _grid(duration: float, rate: float) -> np.ndarray:
    n = int(math.floor(duration * rate + 1e-9))
    if n < 2:
        raise ValueError(f"programme of {duration:.2f} s too short for a {rate} Hz stream")
    return np.arange(n) / rate


def simulate(config: SimConfig) -> SimResult:
    """Run the forward model. Raises ValueError with a one-line reason for a bad config."""
    _validate(config)
    cfg = config
    rng = generators(cfg.seed)
    world = _World(cfg, rng["turbulence"])
    inst = cfg.installation
    nz = cfg.noise
    T = world.prog.duration
    ep = cfg.epoch
    rates = cfg.rates

    # ---- probe (stamps uniform, values from physical time stamp - delay)
    stamps = _grid(T, rates.probe)
    t_phys = stamps - inst.pressure_delay_s
    air = world.air(t_phys)
    a_probe, b_probe = air["alpha"], air["beta"]
    if cfg.extras.boom_vibration is not None:
        da, db = cfg.extras.boom_vibration.angles(t_phys)
        a_probe, b_probe = a_probe + da, b_probe + db
    fwd = probe_forward(a_probe, b_probe, air["q_c"], air["mach"], inst)
    clean = {
        "p_si": air["p_s"] + fwd["dps"],
        "q_ci": fwd["q_ci"],
        "dp_alpha": fwd["dp_alpha"],
        "dp_beta": fwd["dp_beta"],
    }
    if cfg.extras.static_roll_error is not None:
        clean["p_si"] = clean["p_si"] + cfg.extras.static_roll_error.delta(air["state"]["roll"])
    tube = cfg.extras.tube_resonance
    if tube is not None:
        for ch in tube.channels:
            clean[ch] = tube.apply(clean[ch], rates.probe)
    probe = {"t": stamps + ep}
    for ch in ("p_si", "q_ci", "dp_alpha", "dp_beta"):
        probe[ch] = add_noise(clean[ch], nz.sigma(ch), rng[ch])

    # ---- temperature and humidity (sensors in the probe housing, no pneumatic delay)
    t_T = _grid(T, rates.temperature)
    air_T = world.air(t_T)
    T_tot = total_temperature(air_T["T_s"], air_T["mach"], air_T["kappa"], inst.temperature_recovery)
    temperature = {"t": t_T + ep, "T_total": add_noise(T_tot, nz.sigma("T_total"), rng["T_total"])}
    t_H = _grid(T, rates.humidity)
    air_H = world.air(t_H, rates=False)
    rh = np.clip(add_noise(air_H["rh"], nz.sigma("rh"), rng["rh"]), 0.0, 1.0)
    humidity = {"t": t_H + ep, "rh": rh}

    # ---- INS
    t_I = _grid(T, rates.ins)
    st_I = air["state"] if np.array_equal(t_I, t_phys) else world.fm.state(t_I)
    att = {"t": t_I + ep}
    att["roll"] = add_noise(st_I["roll"], nz.sigma("roll"), rng["roll"])
    att["pitch"] = add_noise(st_I["pitch"], nz.sigma("pitch"), rng["pitch"])
    hdg = st_I["heading"] + math.radians(inst.heading_offset_deg)
    att["heading"] = np.mod(add_noise(hdg, nz.sigma("heading"), rng["heading"]), 2.0 * math.pi)
    for i, ch in enumerate(("p", "q", "r")):
        att[ch] = add_noise(st_I["omega_b"][i], nz.sigma(ch), rng[ch])
    for i, ch in enumerate(("a_x", "a_y", "a_z")):
        att[ch] = add_noise(st_I["f_b"][i], nz.sigma(ch), rng[ch])
    vel = {"t": t_I + ep}
    for i, ch in enumerate(("v_n", "v_e", "v_d")):
        vel[ch] = add_noise(st_I["v_ned"][i], nz.sigma(ch), rng[ch])
    if nz.enabled and nz.velocity_slow > 0:
        slow_v = slow_process(t_I, nz.velocity_slow_time_s, slow_generator(cfg.seed, 2), 3)
        for i, ch in enumerate(("v_n", "v_e", "v_d")):
            vel[ch] = vel[ch] + nz.velocity_slow * slow_v[i]

    t_F = _grid(T, rates.fix)
    st_F = world.fm.state(t_F, rates=False)
    fm = world.fm
    m_per_deg_lat = math.radians(1.0) * (fm._M + world.prog.alt0)
    m_per_deg_lon = math.radians(1.0) * (fm._N + world.prog.alt0) * math.cos(math.radians(world.prog.lat0))
    fix = {
        "t": t_F + ep,
        "lat": add_noise(st_F["lat"], nz.sigma("lat") / m_per_deg_lat, rng["lat"]),
        "lon": add_noise(st_F["lon"], nz.sigma("lon") / m_per_deg_lon, rng["lon"]),
        "alt": add_noise(st_F["h"], nz.sigma("alt"), rng["alt"]),
    }
    if nz.enabled and nz.alt_slow > 0:
        fix["alt"] = (
            fix["alt"]
            + nz.alt_slow * slow_process(t_F, nz.alt_slow_time_s, slow_generator(cfg.seed, 1), 1)[0]
        )

    streams = {
        "probe": probe,
        "temperature": temperature,
        "humidity": humidity,
        "attitude": att,
        "velocity": vel,
        "fix": fix,
    }

    # ---- truth at the probe's physical times
    st = air["state"]
    wind = air["wind"]
    windows = world.prog.windows
    starts = np.array([w.t_start for w in windows])
    seg = np.clip(np.searchsorted(starts, t_phys, "right") - 1, 0, len(windows) - 1)
    truth = {
        "t": t_phys + ep,
        "u": wind[1].copy(),
        "v": wind[0].copy(),
        "w": -wind[2],
        "tas": air["tas"],
        "alpha": air["alpha"],
        "beta": air["beta"],
        "p_s": air["p_s"],
        "q_c": air["q_c"],
        "T_s": air["T_s"],
        "mach": air["mach"],
        "rh": air["rh"],
        "r_gas": air["r_gas"],
        "kappa": air["kappa"],
        "roll": st["roll"],
        "pitch": st["pitch"],
        "heading": st["heading"],
        "p": st["omega_b"][0],
        "q": st["omega_b"][1],
        "r": st["omega_b"][2],
        "v_n": st["v_ned"][0],
        "v_e": st["v_ned"][1],
        "v_d": st["v_ned"][2],
        "ua_x": air["ua"][0],
        "ua_y": air["ua"][1],
        "ua_z": air["ua"][2],
        "alt": st["h"],
        "alt_probe": air["h_p"],
        "lat": st["lat"],
        "lon": st["lon"],
        "north": st["north"],
        "east": st["east"],
        "alpha_i": fwd["alpha_i"],
        "beta_i": fwd["beta_i"],
        "dps": fwd["dps"],
        "segment": seg.astype(np.int32),
    }
    truth = {
        k: (
            np.ascontiguousarray(v, dtype=np.int32)
            if k == "segment"
            else np.ascontiguousarray(v, dtype=np.float64)
        )
        for k, v in truth.items()
    }
    for s in streams.values():
        for k in s:
            s[k] = np.ascontiguousarray(s[k], dtype=np.float64)

    segments = [(w.label, w.t_start + ep, w.t_end + ep) for w in windows]
    info = []
    for w in windows:
        d = w.to_dict(ep)
        if "t_steady" in d["info"]:
            d["info"]["t_steady"] = [x + ep for x in d["info"]["t_steady"]]
        info.append(d)
    return SimResult(
        streams=streams,
        truth=truth,
        segments=segments,
        segment_labels=[w.label for w in windows],
        segment_info=info,
        installation=inst,
        config=cfg,
        epoch=ep,
    )


# ------------------------------------------------------------------ (de)serialisation
def _plain(x: object) -> Any:
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        if hasattr(x, "to_dict") and not isinstance(x, SimConfig):
            return _plain(x.to_dict())
        return {f.name: _plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def config_to_dict(cfg: SimConfig) -> dict:
    """Plain (JSON-able) form of a SimConfig."""
    return _plain(cfg)


def _tuplify(v: object) -> object:
    if isinstance(v, list):
        return tuple(_tuplify(x) for x in v)
    return v


def _dc(cls: type, d: object) -> Any:
    if d is None:
        return None
    if isinstance(d, cls):
        return d
    if not isinstance(d, dict):
        raise ValueError(f"{cls.__name__} needs a mapping, got {d!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {sorted(unknown)}")
    return cls(**{k: _tuplify(v) for k, v in d.items()})


def config_from_dict(d: dict) -> SimConfig:
    """Inverse of config_to_dict; raises ValueError naming the first bad part."""
    if not isinstance(d, dict) or "programme" not in d:
        raise ValueError("simulation config needs a 'programme'")
    atm = dict(d.get("atmosphere", {}))
    if "turbulence" in atm:
        atm["turbulence"] = _dc(Turbulence, atm["turbulence"])
    ex = dict(d.get("extras", {}) or {})
    kw = {
        "programme": Programme.from_dict(d["programme"]),
        "atmosphere": _dc(Atmosphere, atm),
        "installation": Installation.from_dict(d.get("installation", {})),
        "airframe": _dc(Airframe, d.get("airframe", {})),
        "noise": _dc(Noise, d.get("noise", {})),
        "rates": _dc(Rates, d.get("rates", {})),
        "extras": Extras(
            tube_resonance=_dc(TubeResonance, ex.get("tube_resonance")),
            boom_vibration=_dc(BoomVibration, ex.get("boom_vibration")),
            static_roll_error=_dc(StaticRollError, ex.get("static_roll_error")),
        ),
    }
    for k in ("seed", "epoch", "fly_relative_to_wind", "name"):
        if k in d:
            kw[k] = d[k]
    return SimConfig(**kw)
