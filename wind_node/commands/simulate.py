"""``windcomp simulate --scenario NAME --seed N --out DIR``: a simulated flight on disk.

DIR/recording/ is the recording (rosbag2, MCAP, the contract's input topics), DIR/truth.npz and
DIR/truth.json hold the truth (wind, TAS, flow angles, segments, the simulation's configuration),
DIR/installation.yaml is the truth installation as an installation file, so that
``windcomp process DIR/recording --config DIR/installation.yaml`` returns the true wind.
"""
from __future__ import annotations

import os

from msgs_adapters.convert import streams_to_columns
from wind_node.config import save_config


def add_arguments(p):
    from wind_node.sim import list_scenarios
    names = [n for n, _ in list_scenarios()]
    p.add_argument("--scenario", default="demo", choices=names,
                   help="flight programme: " + "; ".join(f"{n}: {d}" for n, d in list_scenarios()))
    p.add_argument("--seed", type=int, default=0, help="random seed (turbulence and noise)")
    p.add_argument("--out", required=True, help="output directory (must not exist or be empty)")
    p.add_argument("--duration-scale", type=float, default=1.0, help="stretch or shrink the programme")
    p.add_argument("--no-noise", action="store_true", help="exact readings (no sensor noise)")
    p.add_argument("--no-turbulence", action="store_true", help="laminar air")
    p.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="truth installation parameter, e.g. --set pressure_delay_s=0.05 (repeatable)")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))


def parse_settings(items):
    import yaml
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set needs PARAM=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def write_simulation(result, out, compression="zstd"):
    """Write a SimResult as DIR/recording + truth + installation.yaml; returns the message count."""
    from wind_node.bag import BagWriter
    from wind_node.sim import save_truth
    os.makedirs(out, exist_ok=True)
    if os.listdir(out):
        raise ValueError(f"{out} is not empty")
    n = 0
    with BagWriter(os.path.join(out, "recording"), compression=compression) as w:
        for topic, cols in streams_to_columns(result.streams).items():
            n += w.write_columns(topic, cols)
    save_truth(result, out)
    save_config(result.installation, os.path.join(out, "installation.yaml"),
                comment=f"truth installation of simulation {result.config.name} (seed {result.config.seed})")
    return n


def main(args):
    from wind_node.sim import get_scenario, simulate
    overrides = {}
    if args.no_noise:
        overrides["noise"] = False
    if args.no_turbulence:
        overrides["atmosphere"] = {"turbulence": {"sigma": (0.0, 0.0, 0.0)}}
    settings = parse_settings(args.set)
    if settings:
        overrides["installation"] = settings
    cfg = get_scenario(args.scenario, seed=args.seed, duration_scale=args.duration_scale, **overrides)
    res = simulate(cfg)
    n = write_simulation(res, args.out, args.compression)
    dur = res.truth["t"][-1] - res.truth["t"][0]
    print(f"simulated {args.scenario} (seed {args.seed}): {dur:.0f} s, {len(res.truth['t'])} probe scans, "
          f"{n} messages -> {args.out}/recording (truth: {args.out}/truth.npz, installation.yaml)")
    return 0
