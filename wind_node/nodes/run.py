"""``windcomp run --config CFG [--replay BAG]``: the whole live graph on one command.

One process, one executor: the driver nodes (each reading its port in its own thread), the wind
node, the cabin display feeds (web page, IWG1, Foxglove; ``--no-display`` to leave them out) and
optionally the recorder (``--record OUT``).

- **live**: the drivers read the ports of ``config/graph.yaml`` (or of the CFG's own driver
  sections); a driver whose port never answers replays its ``replay_file`` if it has one;
- **simulate** (``--simulate``, or when none of the configured ports exists, as on a machine
  without the serial hardware): the built-in simulated flight (``graph.scenario``, flown with
  the CFG's installation) is encoded in the drivers' byte formats and written in real time into
  pseudo-terminals that the very same drivers read;
- **replay** (``--replay BAG``): the recording's input topics are played (recorded timing,
  ``--rate``; 0 = as fast as the graph takes it, paced by ``/wind``) into the wind node.

A summary line every ``graph.summary_period_s`` (rates, wind, NaN count, driver modes); Ctrl-C or
SIGTERM stop the graph cleanly.
"""
from __future__ import annotations

import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from wind_node.config import load_config, load_sigmas, read_parameter_file, wind_node_parameters
from wind_node.display.options import display_params_from_args

from .common import Graph, install_stop_handlers

DEFAULT_GRAPH = Path(__file__).resolve().parents[2] / 'config' / 'graph.yaml'
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'caravan-boom.yaml'
GRAPH_DEFAULTS = {'drivers': ['probe', 'ins', 'aimms'], 'simulate_when_no_port': True,
                  'scenario': 'demo', 'seed': 0, 'duration_scale': 1.0, 'duration_s': 0.0,
                  'summary_period_s': 5.0, 'in_process_inputs': True,
                  'replay_batch_interval_s': 0.05}
DRIVER_NODES = {'probe': 'probe_driver', 'ins': 'ins_driver', 'aimms': 'aimms_driver'}
URL_SCHEMES = ('socket://', 'rfc2217://', 'loop://', 'spy://', 'alt://', 'hwgrep://', 'cp2110://')


class RunError(ValueError):
    """A graph that cannot start (one-line message)."""


def _section(doc: dict, node: str) -> dict:
    sec = doc.get(node) or {}
    if not isinstance(sec, dict):
        raise RunError(f'section {node} is not a mapping')
    return dict(sec.get('ros__parameters') or {})


def graph_parameters(config_path, graph_path=None) -> dict:
    """{node name: parameters} for the graph: ``graph_path`` (default config/graph.yaml when it
    exists) overridden key by key by the node sections of the installation file."""
    doc_cfg = read_parameter_file(config_path)
    gp = graph_path if graph_path is not None else (DEFAULT_GRAPH if DEFAULT_GRAPH.exists()
                                                    else None)
    doc_graph = read_parameter_file(gp) if gp is not None else {}
    names = set(doc_graph) | set(doc_cfg)
    out = {}
    for node in names:
        merged = _section(doc_graph, node)
        merged.update(_section(doc_cfg, node))
        out[node] = merged
    g = dict(GRAPH_DEFAULTS)
    g.update(out.get('graph', {}))
    unknown = set(g) - set(GRAPH_DEFAULTS)
    if unknown:
        raise RunError(f'graph: unknown parameter(s) {", ".join(sorted(unknown))}')
    bad = [d for d in g['drivers'] if d not in DRIVER_NODES]
    if bad:
        raise RunError(f'graph.drivers: unknown driver(s) {", ".join(bad)} '
                       f'(known: {", ".join(DRIVER_NODES)})')
    out['graph'] = g
    out['wind_node'] = wind_node_parameters(doc_cfg, str(config_path))
    return out


def port_present(port: str) -> bool:
    """True for a pyserial URL or an existing device path."""
    if not port:
        return False
    if port.startswith(URL_SCHEMES):
        return True
    return os.path.exists(port)


def make_driver(kind: str, params: dict, context, bus=None):
    if kind == 'probe':
        from wind_node.drivers.probe_node import ProbeDriver as cls
    elif kind == 'ins':
        from wind_node.drivers.ins_node import InsDriver as cls
    else:
        from wind_node.drivers.aimms_node import AimmsDriver as cls
    return cls(DRIVER_NODES[kind], params, context=context, bus=bus)


def simulated_flight(graph: dict, inst):
    """The built-in simulated flight, flown with installation ``inst``: a
    ``flight_cache.FlightSource`` (from the cache, or flown by a child process; ``.flight()``
    waits for it)."""
    from .flight_cache import FlightSource
    return FlightSource(graph['scenario'], int(graph['seed']), float(graph['duration_scale']),
                        inst.to_dict()).start()


def _recorder(out: str, params: dict, context, bus, drivers: dict, wind, player,
              replay_start_ns: int = 0):
    """The graph's recorder. With the bus it takes every topic that a node of this graph
    publishes (drivers, wind node, player) raw from the bus (queued in the publisher's thread,
    written every 0.1 s), each message once; DDS brings it the others (/diagnostics, publishers
    in other processes). Made after those nodes: the drivers wait for their topics' subscribers
    before reading (live), the simulated devices and the player start with the executor."""
    from .recorder import RecorderNode
    rp = dict(params.get('recorder', {}))
    rp['out'] = out
    local = _local_topics(bus, drivers, wind, player)
    if player is None:
        return RecorderNode('recorder', rp, context=context, bus=bus, local_topics=local)
    # a replay: one clock in the bag, the replay's (the recorded time being played); the
    # replayed topics and the wind node's outputs carry it in their stamps, the rest
    # (/diagnostics...) is logged at the time being played
    from msgs_adapters.topics import CLOCK_TOPIC

    def clock():
        return player.last_ns if player.last_ns is not None else replay_start_ns
    own = set(player.pubs) | set(wind.pubs.types) | {CLOCK_TOPIC}
    return RecorderNode('recorder', rp, context=context, bus=bus, local_topics=local,
                        clock=clock, clock_topics=own,
                        clock_name=f'replay: the recorded time of {player.p["bag"]}')


def _local_topics(bus, drivers: dict, wind, player) -> dict | None:
    """{topic: message type} that a node of this graph publishes on the bus (None: no bus)."""
    from msgs_adapters.topics import CLOCK_TOPIC
    if bus is None:
        return None
    local = {}
    for node in (*drivers.values(), wind):
        local.update(node.pubs.types)
    if player is not None:
        local.update({t: player.types[t] for t in player.pubs})
        if player.clock_pub is not None:
            local[CLOCK_TOPIC] = 'rosgraph_msgs/msg/Clock'
    return local


def _wind_params(section: dict) -> dict:
    from .wind import WIND_DEFAULTS
    return {k: v for k, v in section.items() if k in WIND_DEFAULTS}


def summary_line(elapsed: float, wind, drivers: dict, player=None) -> str:
    st = wind.stats
    rate = getattr(wind, '_summary_rate', 0.0)
    last = wind.last
    if last:
        u, v, w = last['u'], last['v'], last['w']
        speed = math.hypot(u, v)
        frm = math.degrees(math.atan2(-u, -v)) % 360.0
        txt = (f'wind {u:+6.2f} {v:+6.2f} {w:+5.2f} m/s ({speed:4.1f} m/s from {frm:3.0f} deg) '
               f'TAS {last["tas"]:5.1f} m/s')
    else:
        txt = 'no valid wind yet'
    modes = ' '.join(f'{k}:{d.mode}' for k, d in drivers.items())
    if player is not None:
        modes = (modes + ' ' if modes else '') + (
            f'replay:{"done" if player.done.is_set() else "playing"} ({player.published} msgs)')
    return (f'[{elapsed:6.1f} s] {rate:5.1f} Hz, {st["computed"]} samples ({st["nan"]} NaN) | '
            f'{txt} | {modes}')


def add_run_arguments(p) -> None:
    p.add_argument('--config', default=str(DEFAULT_CONFIG),
                   help=f'installation file (ROS 2 parameters YAML; default {DEFAULT_CONFIG.name})')
    p.add_argument('--replay', metavar='BAG', default=None,
                   help='replay this recording through the wind node instead of the drivers')
    p.add_argument('--simulate', action='store_true',
                   help='fly the built-in simulated flight even if ports exist')
    p.add_argument('--graph', default=None, metavar='YAML',
                   help=f'graph parameters (default {DEFAULT_GRAPH.name} of the config directory)')
    p.add_argument('--duration', type=float, default=None, metavar='S',
                   help='stop after S seconds (default: the flight or recording, or forever live)')
    p.add_argument('--rate', type=float, default=1.0,
                   help='replay/simulation speed over real time (replay: 0 = as fast as possible)')
    p.add_argument('--scenario', default=None, help='simulated flight (default graph.scenario)')
    p.add_argument('--record', metavar='OUT', default=None,
                   help='also record every topic into this bag')
    p.add_argument('--no-display', dest='display', action='store_false',
                   help='do not serve the cabin display feeds (web page, IWG1, Foxglove)')
    from wind_node.display.options import add_display_options
    add_display_options(p, with_config=False)
    p.add_argument('--domain-id', type=int, default=None, help='ROS domain id (default: ROS_DOMAIN_ID)')
    p.add_argument('--quiet', action='store_true', help='no summary lines')


def main_run(args) -> int:
    # threads (port readers, executor) hand the GIL over every 0.5 ms instead of 5 ms: a sample
    # that is ready does not wait for a reader thread's time slice
    sys.setswitchinterval(0.0005)
    inst = load_config(args.config)
    sigmas = load_sigmas(args.config)  # the covariance's input sigmas, as `windcomp process`
    params = graph_parameters(args.config, args.graph)
    graph = params['graph']
    if args.scenario:
        graph['scenario'] = args.scenario
    if not math.isfinite(args.rate) or args.rate < 0 or (args.rate == 0 and not args.replay):
        raise RunError(f'--rate must be a finite number > 0 (0 only with --replay), not '
                       f'{args.rate}')
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise RunError(f'--duration must be a finite number of seconds > 0, not {args.duration}')
    if args.replay and not os.path.exists(args.replay):
        raise RunError(f'{args.replay}: no such recording')
    if args.record and os.path.exists(args.record):
        raise RunError(f'{args.record} exists already; not overwriting')
    kinds = list(graph['drivers'])
    if args.replay:
        mode = 'replay'
    elif args.simulate or (graph['simulate_when_no_port'] and not any(
            port_present(str(params.get(DRIVER_NODES[k], {}).get('port', ''))) for k in kinds)):
        mode = 'simulate'
    else:
        mode = 'live'
    duration = args.duration if args.duration is not None else (graph['duration_s'] or None)
    # the simulated flight first: a child process flies it (a cache miss) while this one builds
    # the graph
    flight = simulated_flight(graph, inst) if mode == 'simulate' else None
    stop = threading.Event()
    install_stop_handlers(stop)

    say = (lambda *a: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr,
                                                                  flush=True))
    tmp = None
    devices = None
    player = None
    display = None
    from .wind import WindNode
    # drivers hand their records to the wind node in-process (wind_node.nodes.local_bus);
    # DDS still carries them to the recorder, the displays and other processes. A replay hands
    # the recording's payloads from the player to the wind node and the recorder, and the wind
    # node's outputs to the recorder, the same way (raw), DDS only for other processes.
    bus = None
    if graph['in_process_inputs']:
        from .local_bus import LocalBus
        bus = LocalBus()
    present = []
    if mode == 'replay':
        from msgs_adapters.convert import INPUT_TOPICS

        from .player import bag_topic_types
        types = bag_topic_types(args.replay)
        present = [t for t in INPUT_TOPICS if t in types]
        from wind_node.bag import BagReader
        with BagReader(args.replay, allow_truncated=True) as reader:
            replay_start_ns = reader.time_range()[0]
        if not present:
            raise RunError(f'{args.replay}: no input topic of the contract in the recording')
    with Graph(args.domain_id) as g:
        drivers = {}
        recorder = None
        player = None
        if mode == 'replay':  # before the wind node, which takes the player's topics from the bus
            from .player import PlayerNode
            pp = dict(params.get('player', {}))
            pp.update({'bag': args.replay, 'rate': float(args.rate), 'topics': present,
                       'pace_topic': '/wind' if args.rate == 0 and bus is None else '',
                       'min_subscribers': 2 if args.record else 1,
                       'wait_for_subscribers_s': 10.0})
            player = g.add(PlayerNode('player', pp, context=g.context, bus=bus, start=False))
        if mode == 'simulate':
            from .devices import FlightEncoder, SimulatedDevices
            res = flight.flight()
            enc = FlightEncoder(res.streams, res.truth, devices=kinds)
            tmp = tempfile.TemporaryDirectory(prefix='windcomp-sim-')
            devices = SimulatedDevices(enc, tmp.name, rate=args.rate, duration=duration)
            if duration is None:
                duration = enc.duration / args.rate + 2.0
            for k in kinds:
                if k not in devices.paths:
                    continue
                p = dict(params.get(DRIVER_NODES[k], {}))
                p.update({'port': devices.paths[k], 'replay': 'never', 'replay_file': ''})
                if args.rate != 1.0:  # device clocks run at rate x host time: stamp on receipt
                    p['stamping'] = 'receive'
                drivers[k] = g.add(make_driver(k, p, g.context, bus))
            say(f'run: no serial port answering: flying the simulated "{graph["scenario"]}" '
                f'flight ({enc.duration:.0f} s) through the drivers (pseudo-terminals)')
        elif mode == 'live':
            for k in kinds:
                p = dict(params.get(DRIVER_NODES[k], {}))
                if args.record:  # every byte read is recorded
                    p.setdefault('wait_for_subscribers_s', 3.0)
                drivers[k] = g.add(make_driver(k, p, g.context, bus))
        wp = _wind_params(params['wind_node'])
        if mode == 'replay' and bus is not None and args.rate == 0:
            # the player waits for each computation (same thread): bigger batches, fewer calls
            wp['min_batch_interval_s'] = max(wp.get('min_batch_interval_s', 0.0),
                                             float(graph['replay_batch_interval_s']))
        wind = g.add(WindNode(inst, wp, context=g.context, bus=bus, sigmas=sigmas))
        if args.record:
            recorder = g.add(_recorder(args.record, params, g.context, bus, drivers, wind,
                                       player, replay_start_ns if player is not None else 0))
        if recorder is not None:  # nothing published before the recorder listens
            _wait(lambda: all(wind.pubs.heard(t) for t in wind.pubs.pubs), 5.0)
        def serve_display():
            from wind_node.display.node import start_display
            # the graph's own topics from the bus (as the recorder), the others over DDS
            handle = start_display(g.context, dparams, bus=bus,
                                   local_topics=_local_topics(bus, drivers, wind, player) or ())
            if handle.web_url:
                say(f'run: cabin display on {handle.web_url}')
            return handle
        if args.display:
            dparams = {**params.get('display', {}), **display_params_from_args(args)}
        # live and simulated, the display (its import, its servers: ~1 s of CPU on a busy
        # host) starts after the drivers and the wind node run, off the way to the first /wind
        # (it may miss the first samples, as a display may skip); a replay's player waits
        # for it
        display_late = args.display and mode in ('live', 'simulate')
        if args.display and not display_late:
            display = serve_display()
        g.start()
        if player is not None:
            player.start()
        if devices is not None:
            # the drivers open their ptys (a read thread each) before the devices write
            _wait(lambda: all(d.mode == 'live' for d in drivers.values()), 0.3)
            devices.start()
        t0 = time.monotonic()
        last_summary = t0
        last_count = 0
        period = float(graph['summary_period_s'])
        try:
            if display_late:
                display = serve_display()
            say(f'run: {mode} graph up ({", ".join(drivers) or "player"} -> wind_node'
                f'{" -> recorder " + args.record if recorder else ""})')
            while not stop.wait(0.1):
                now = time.monotonic()
                if g.error is not None:
                    raise RunError(f'executor failed: {g.error}')
                if duration is not None and now - t0 >= duration:
                    break
                if devices is not None and devices.done.is_set() and now - t0 > 1.0 and \
                        _idle(wind, 1.0):
                    break
                if player is not None and player.done.is_set() and _idle(wind, 1.0):
                    if player.error:
                        raise RunError(f'replay failed: {player.error}')
                    break
                if now - last_summary >= period:
                    wind._summary_rate = (wind.stats['computed'] - last_count) / (now - last_summary)
                    last_count = wind.stats['computed']
                    last_summary = now
                    say(summary_line(now - t0, wind, drivers, player))
        finally:
            if devices is not None:
                devices.stop()
            if display is not None:
                display.stop()
            g.close()
            if tmp is not None:
                tmp.cleanup()
        elapsed = time.monotonic() - t0
        if g.ticker.errors:
            print(f'run: {g.ticker.errors} periodic callback errors, the last: '
                  f'{g.ticker.last_error}', file=sys.stderr)
        st = wind.stats
        print(f'run ({mode}): {st["computed"]} samples in {elapsed:.1f} s, {st["nan"]} NaN, '
              f'{st["computed_waiting"]} computed after max_wait'
              + (f'; recorded {recorder.writer.kept_messages if recorder.failed else recorder.total}'
                 f' messages -> {args.record}' if recorder else ''))
        if recorder is not None and recorder.failed:
            print(f'run: recording FAILED: {recorder.failed}; {recorder.dropped} messages '
                  f'dropped after the failure', file=sys.stderr)
            return 1
    return 0


def _wait(pred, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def _idle(wind, seconds: float) -> bool:
    """True when the wind node has had nothing pending for ``seconds`` of wall time."""
    now = time.monotonic()
    if wind.scans or any(f for f in wind.fifos.values()):
        wind._idle_since = None
        return False
    since = getattr(wind, '_idle_since', None)
    if since is None:
        wind._idle_since = now
        return False
    return now - since >= seconds


# the interface of wind_node.cli: add_arguments(parser), main(args)
add_arguments = add_run_arguments
main = main_run
