"""Flight simulator (forward model) of windcomp: truth → readings, independent of the estimator.

from wind_node.analysis.sim import get_scenario, simulate, save_truth
res = simulate(get_scenario("demo", seed=1))
res.streams   # readings: probe, temperature, humidity, attitude, velocity, fix
res.truth     # true wind, TAS, flow angles, ... at the probe's physical sample times
"""

from __future__ import annotations

import importlib
import sys
import types

# names -> submodule, imported on first use: ``wind_node.analysis.sim.probe`` (the diagnosis's forward
# model) then does not load the aircraft and programme
_WHERE = {
    "Atmosphere": "atmosphere",
    "Turbulence": "atmosphere",
    "e_sat": "atmosphere",
    "moist_air": "atmosphere",
    "Airframe": "aircraft",
    "BoomVibration": "probe",
    "TubeResonance": "probe",
    "probe_forward": "probe",
    "Programme": "programme",
    "Segment": "programme",
    "climb": "programme",
    "descent": "programme",
    "level": "programme",
    "pitch_osc": "programme",
    "reverse": "programme",
    "sideslip": "programme",
    "speed": "programme",
    "tower": "programme",
    "turn": "programme",
    "yaw_osc": "programme",
    "CARAVAN_INSTALLATION": "scenarios",
    "get_scenario": "scenarios",
    "list_scenarios": "scenarios",
    "Noise": "sensors",
    "Rates": "sensors",
    "DEFAULT_EPOCH": "simulate",
    "Extras": "simulate",
    "SimConfig": "simulate",
    "SimResult": "simulate",
    "simulate": "simulate",
    "TruthRecord": "simulate",
    "load_streams": "truth_io",
    "load_truth": "truth_io",
    "save_streams": "truth_io",
    "save_truth": "truth_io",
}


def __getattr__(name: str) -> object:
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


class _Package(types.ModuleType):
    """``wind_node.analysis.sim.simulate`` stays the function once its submodule is imported (the import
    system sets the package's attribute to the submodule; the eager form rebound it)."""

    def __setattr__(self, name: str, value: object) -> None:
        if name == "simulate" and isinstance(value, types.ModuleType):
            value = value.simulate
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_WHERE))


__all__ = [
    "Atmosphere",
    "Turbulence",
    "e_sat",
    "moist_air",
    "Airframe",
    "BoomVibration",
    "TubeResonance",
    "probe_forward",
    "Programme",
    "Segment",
    "climb",
    "descent",
    "level",
    "pitch_osc",
    "reverse",
    "sideslip",
    "speed",
    "tower",
    "turn",
    "yaw_osc",
    "CARAVAN_INSTALLATION",
    "get_scenario",
    "list_scenarios",
    "Noise",
    "Rates",
    "DEFAULT_EPOCH",
    "Extras",
    "SimConfig",
    "SimResult",
    "simulate",
    "TruthRecord",
    "load_streams",
    "load_truth",
    "save_streams",
    "save_truth",
]
