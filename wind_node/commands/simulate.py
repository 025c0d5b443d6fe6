"""``windcomp simulate --scenario NAME --seed N --out DIR``: a simulated flight on disk.

    windcomp simulate --scenario NAME --seed N --out DIR [--duration-scale X]
                      [--set section.field=VALUE ...] [--no-noise] [--save-streams] [--list]

writes DIR/truth.npz + DIR/truth.json (+ DIR/streams.npz with --save-streams), DIR/recording/
(rosbag2, MCAP, the contract's input topics) and DIR/installation.yaml (the truth installation as
an installation file: wind_node.analysis.sim.recording), so that
``windcomp process DIR/recording --config DIR/installation.yaml`` returns the true wind.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from wind_node.analysis.sim.overrides import build_config
from wind_node.analysis.sim.recording import RECORDING_NAME, save_installation, write_recording
from wind_node.analysis.sim.scenarios import list_scenarios
from wind_node.analysis.sim.simulate import simulate
from wind_node.analysis.sim.truth_io import save_streams, save_truth


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp simulate``."""
    names = [n for n, _ in list_scenarios()]
    parser.add_argument("--scenario", choices=names, help="named flight: " + ", ".join(names))
    parser.add_argument("--seed", type=int, default=0, help="random seed (turbulence, noise)")
    parser.add_argument("--out", type=Path, help="output directory (recording + truth)")
    parser.add_argument(
        "--duration-scale",
        type=float,
        default=1.0,
        help="scale legs, holds and oscillation counts (0.01..10; default 1)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override a config field, value in YAML, e.g. "
        "installation.pressure_delay_s=0.05, rates.ins=200, "
        "atmosphere.turbulence.sigma=[1,1,0.8], "
        "extras.boom_vibration={freq_hz: 17.3, alpha_amp_deg: 0.2}",
    )
    parser.add_argument("--no-noise", action="store_true", help="exact readings (no sensor noise)")
    parser.add_argument(
        "--save-streams",
        action="store_true",
        help="also write DIR/streams.npz (the readings as numpy arrays)",
    )
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    parser.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))


def main(args: argparse.Namespace) -> int:
    """Simulate and write the flight; exit status 0, or 2 with a one-line reason on stderr."""
    err = sys.stderr
    if getattr(args, "list", False):
        for name, desc in list_scenarios():
            print(f"{name:14s} {desc}")
        return 0
    try:
        if not args.scenario or args.out is None:
            raise ValueError("--scenario and --out are required")
        cfg = build_config(args)
        cfg.validate()
        out = Path(args.out)
        if (out / RECORDING_NAME).exists():  # before anything is written over the old flight
            raise ValueError(f"{out / RECORDING_NAME} exists already: choose another --out")
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.monotonic()
        print(f"simulating {cfg.name} (seed {cfg.seed}) ...", file=err, flush=True)
        res = simulate(cfg)
        dur = res.segments[-1][2] - res.segments[0][1]
        n = res.truth["t"].size
        print(
            f"  {dur:.0f} s of flight, {n} probe samples, {len(res.segments)} segments, "
            f"in {time.monotonic() - t0:.1f} s",
            file=err,
            flush=True,
        )
        save_truth(res, out)
        print(f"  truth: {out / 'truth.npz'}, {out / 'truth.json'}", file=err, flush=True)
        if args.save_streams:
            save_streams(res.streams, out / "streams.npz")
            print(f"  streams: {out / 'streams.npz'}", file=err, flush=True)
        write_recording(res.streams, out / RECORDING_NAME, args.compression)
        save_installation(cfg.installation, str(out), f"{cfg.name} (seed {cfg.seed})")
        print(f"  recording: {out / RECORDING_NAME}", file=err, flush=True)
        return 0
    except (ValueError, OSError) as e:
        print(f"windcomp simulate: error: {e}", file=err)
        return 2
