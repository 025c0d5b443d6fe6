"""``windcomp simulate``: the simulator's command-line entry (wired by wind_node/cli.py).

    windcomp simulate --scenario NAME --seed N --out DIR [--duration-scale X]
                      [--set section.field=VALUE ...] [--no-noise] [--save-streams] [--list]

writes DIR/truth.npz + DIR/truth.json (+ DIR/streams.npz with --save-streams) and hands the
streams to the recording writer the caller supplies (the rosbag2/MCAP writer).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml

from .scenarios import get_scenario, list_scenarios
from .simulate import simulate
from .truth_io import save_streams, save_truth

RECORDING_NAME = "recording"


def add_simulate_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    names = [n for n, _ in list_scenarios()]
    parser.add_argument("--scenario", choices=names, help="named flight: " + ", ".join(names))
    parser.add_argument("--seed", type=int, default=0, help="random seed (turbulence, noise)")
    parser.add_argument("--out", type=Path, help="output directory (recording + truth)")
    parser.add_argument("--duration-scale", type=float, default=1.0,
                        help="scale legs, holds and oscillation counts (0.01..10; default 1)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="override a config field, value in YAML, e.g. "
                             "installation.pressure_delay_s=0.05, rates.ins=200, "
                             "atmosphere.turbulence.sigma=[1,1,0.8], "
                             "extras.boom_vibration={freq_hz: 17.3, alpha_amp_deg: 0.2}")
    parser.add_argument("--no-noise", action="store_true", help="exact readings (no sensor noise)")
    parser.add_argument("--save-streams", action="store_true",
                        help="also write DIR/streams.npz (the readings as numpy arrays)")
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    return parser


def parse_overrides(items) -> dict:
    """['a.b=1', 'a.c.d=[1,2]'] -> {'a': {'b': 1, 'c': {'d': [1, 2]}}}; ValueError on bad items."""
    out: dict = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: expected SECTION.FIELD=VALUE")
        try:
            value = yaml.safe_load(val)
        except yaml.YAMLError:
            raise ValueError(f"--set {item!r}: value is not valid YAML") from None
        parts = key.strip().split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
            if not isinstance(d, dict):
                raise ValueError(f"--set {item!r}: {p} already set to a value")
        d[parts[-1]] = value
    return out


def build_config(args):
    """SimConfig from the parsed arguments (scenario, seed, scale, --set, --no-noise)."""
    ov = parse_overrides(args.set)
    if args.no_noise:
        ov["noise"] = False
    if "seed" in ov:
        raise ValueError("--set seed=...: use --seed")
    try:
        return get_scenario(args.scenario, seed=args.seed, duration_scale=args.duration_scale,
                            **ov)
    except TypeError as e:  # a field of the wrong kind
        raise ValueError(str(e)) from None


def main_simulate(args, write_recording=None) -> int:
    """Run ``windcomp simulate``. ``write_recording(streams, bag_path)`` writes the rosbag2
    recording (the bag helper's writer); without it only the truth (and streams.npz) is written.
    Returns the exit status; errors are one line on stderr."""
    err = sys.stderr
    if getattr(args, "list", False):
        for name, desc in list_scenarios():
            print(f"{name:14s} {desc}")
        return 0
    try:
        if not args.scenario or args.out is None:
            raise ValueError("--scenario and --out are required")
        cfg = build_config(args)
        t0 = time.monotonic()
        print(f"simulating {cfg.name} (seed {cfg.seed}) ...", file=err, flush=True)
        res = simulate(cfg)
        dur = res.segments[-1][2] - res.segments[0][1]
        n = res.truth["t"].size
        print(f"  {dur:.0f} s of flight, {n} probe samples, {len(res.segments)} segments, "
              f"in {time.monotonic() - t0:.1f} s", file=err, flush=True)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        save_truth(res, out)
        print(f"  truth: {out / 'truth.npz'}, {out / 'truth.json'}", file=err, flush=True)
        if args.save_streams:
            save_streams(res.streams, out / "streams.npz")
            print(f"  streams: {out / 'streams.npz'}", file=err, flush=True)
        if write_recording is not None:
            write_recording(res.streams, out / RECORDING_NAME)
            print(f"  recording: {out / RECORDING_NAME}", file=err, flush=True)
        else:
            print("  recording not written: no recording writer given", file=err, flush=True)
        return 0
    except (ValueError, OSError) as e:
        print(f"windcomp simulate: error: {e}", file=err)
        return 2


def main(argv=None) -> int:
    """Stand-alone entry (python -m wind_node.sim.cli) without a recording writer."""
    p = add_simulate_arguments(argparse.ArgumentParser(prog="windcomp simulate",
                                                       description=__doc__.splitlines()[0]))
    return main_simulate(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
