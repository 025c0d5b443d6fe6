"""``windcomp run --config CFG [--replay BAG]``: the whole live graph on one command.

- **live**: the drivers read the ports of ``config/graph.yaml`` (or of the CFG's own driver
  sections);
- **simulate** (``--simulate``, or when none of the configured ports exists, as on a machine
  without the serial hardware): the built-in simulated flight through the very same drivers;
- **replay** (``--replay BAG``): the recording's input topics played into the wind node.

The graphs are assembled by wind_node.live.graph_assembly; ``--no-display`` leaves the cabin
display feeds out, ``--record OUT`` adds the recorder.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

from wind_node.io.config import load_config, load_sigmas
from wind_node.live.display.options import add_display_options, display_params_from_args
from wind_node.live.graph_assembly import (
    DEFAULT_CONFIG,
    DEFAULT_GRAPH,
    DRIVER_NODES,
    RunError,
    RunPlan,
    graph_parameters,
    parameter_error,
    port_present,
    run_live,
    run_replay,
    run_simulated,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp run``."""
    p = parser
    p.add_argument(
        '--config',
        default=str(DEFAULT_CONFIG),
        help=f'installation file (ROS 2 parameters YAML; default {DEFAULT_CONFIG.name})',
    )
    p.add_argument(
        '--replay',
        metavar='BAG',
        default=None,
        help='replay this recording through the wind node instead of the drivers',
    )
    p.add_argument(
        '--simulate', action='store_true', help='fly the built-in simulated flight even if ports exist'
    )
    p.add_argument(
        '--graph',
        default=None,
        metavar='YAML',
        help=f'graph parameters (default {DEFAULT_GRAPH.name} of the config directory)',
    )
    p.add_argument(
        '--duration',
        type=float,
        default=None,
        metavar='S',
        help='stop after S seconds (default: the flight or recording, or forever live)',
    )
    p.add_argument(
        '--rate',
        type=float,
        default=1.0,
        help='replay/simulation speed over real time (replay: 0 = as fast as possible)',
    )
    p.add_argument('--scenario', default=None, help='simulated flight (default graph.scenario)')
    p.add_argument('--record', metavar='OUT', default=None, help='also record every topic into this bag')
    p.add_argument(
        '--no-display',
        dest='display',
        action='store_false',
        help='do not serve the cabin display feeds (web page, IWG1, Foxglove)',
    )
    add_display_options(p, with_config=False)
    p.add_argument('--domain-id', type=int, default=None, help='ROS domain id (default: ROS_DOMAIN_ID)')
    p.add_argument('--quiet', action='store_true', help='no summary lines')


def main(args: argparse.Namespace) -> int:
    """Run the graph of the mode the options and the ports choose; the exit status (1: the
    recording failed)."""
    # threads (port readers, executor) hand the GIL over every 0.5 ms instead of 5 ms: a sample
    # that is ready does not wait for a reader thread's time slice
    sys.setswitchinterval(0.0005)
    inst = load_config(args.config)
    sigmas = load_sigmas(args.config)  # the covariance's input sigmas, as `windcomp process`
    sources: dict[str, list[str]] = {}
    try:
        return _run(args, inst, sigmas, sources)
    except ValueError as exc:  # a node's parameter: the file(s) it came from named
        raise parameter_error(exc, sources) from None


def _display_params(params: dict, args: argparse.Namespace) -> dict:
    """The display's parameters (the files' display section, the options over it), checked: an
    error of the options names them, one of the files' section the node (so the file)."""
    from wind_node.live.display.params import DisplayParams

    given = display_params_from_args(args)
    try:
        DisplayParams.from_mapping(given)
    except ValueError as exc:
        raise RunError(f'display options: {exc}') from None
    merged = {**params.get('display', {}), **given}
    try:
        DisplayParams.from_mapping(merged)
    except ValueError as exc:
        raise ValueError(f'display: {exc}') from None
    return merged


def _run(args: argparse.Namespace, inst, sigmas, sources: dict) -> int:
    params = graph_parameters(args.config, args.graph, sources)
    graph = params['graph']
    if args.scenario:
        graph['scenario'] = args.scenario
    if not math.isfinite(args.rate) or args.rate < 0 or (args.rate == 0 and not args.replay):
        raise RunError(f'--rate must be a finite number > 0 (0 only with --replay), not ' f'{args.rate}')
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise RunError(f'--duration must be a finite number of seconds > 0, not {args.duration}')
    if args.replay and not os.path.exists(args.replay):
        raise RunError(f'{args.replay}: no such recording')
    if args.record and os.path.exists(args.record):
        raise RunError(f'{args.record} exists already; not overwriting')
    plan = RunPlan(
        inst,
        sigmas,
        params,
        rate=args.rate,
        duration=args.duration if args.duration is not None else (graph['duration_s'] or None),
        record=args.record,
        domain_id=args.domain_id,
        quiet=args.quiet,
        display=_display_params(params, args) if args.display else None,
    )
    if args.replay:
        return run_replay(plan, args.replay)
    if args.simulate or (
        graph['simulate_when_no_port']
        and not any(
            port_present(str(params.get(DRIVER_NODES[k], {}).get('port', ''))) for k in graph['drivers']
        )
    ):
        return run_simulated(plan)
    return run_live(plan)
