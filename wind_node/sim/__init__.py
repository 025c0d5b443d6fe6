"""Flight simulator (forward model) of windcomp: truth → readings, independent of the estimator.

    from wind_node.sim import get_scenario, simulate, save_truth
    res = simulate(get_scenario("demo", seed=1))
    res.streams   # readings: probe, temperature, humidity, attitude, velocity, fix
    res.truth     # true wind, TAS, flow angles, ... at the probe's physical sample times
"""
from .atmosphere import Atmosphere, Turbulence, e_sat, moist_air
from .aircraft import Airframe
from .probe import BoomVibration, TubeResonance, probe_forward
from .programme import (Programme, Segment, climb, descent, level, pitch_osc, reverse, sideslip,
                        speed, tower, turn, yaw_osc)
from .scenarios import CARAVAN_INSTALLATION, get_scenario, list_scenarios
from .sensors import Noise, Rates
from .simulate import DEFAULT_EPOCH, Extras, SimConfig, SimResult, simulate
from .truth_io import TruthRecord, load_streams, load_truth, save_streams, save_truth

__all__ = ["Atmosphere", "Turbulence", "e_sat", "moist_air", "Airframe", "BoomVibration",
           "TubeResonance", "probe_forward", "Programme", "Segment", "climb", "descent", "level",
           "pitch_osc", "reverse", "sideslip", "speed", "tower", "turn", "yaw_osc",
           "CARAVAN_INSTALLATION", "get_scenario", "list_scenarios", "Noise", "Rates",
           "DEFAULT_EPOCH", "Extras", "SimConfig", "SimResult", "simulate", "TruthRecord",
           "load_streams", "load_truth", "save_streams", "save_truth"]
