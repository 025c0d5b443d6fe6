"""The live graph of ``windcomp run`` (wind_node.commands.run), assembled for one of its modes.

One process, one executor: the driver nodes (each reading its port in its own thread), the wind
node, the cabin display feeds (web page, IWG1, Foxglove) and optionally the recorder.

- :func:`run_live`: the drivers read the ports of ``config/graph.yaml`` (or of the CFG's own
  driver sections); a driver whose port never answers replays its ``replay_file`` if it has one;
- :func:`run_simulated`: the built-in simulated flight (``graph.scenario``, flown with the CFG's
  installation) is encoded in the drivers' byte formats and written in real time into
  pseudo-terminals that the very same drivers read;
- :func:`run_replay`: the recording's input topics are played (recorded timing, ``rate``; 0 = as
  fast as the graph takes it, paced by ``/wind``) into the wind node.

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
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from wind_node.io.config import read_parameter_file, wind_node_parameters
from wind_node.live.graph import Graph, freeze_heap, install_stop_handlers
from wind_node.physics import kernel_cache

if TYPE_CHECKING:
    import rclpy
    from rclpy.node import Node

    from wind_node.live.flight_cache import FlightSource
    from wind_node.live.local_bus import LocalBus
    from wind_node.live.player import PlayerNode
    from wind_node.live.wind import WindNode
    from wind_node.physics.covariance import InputSigmas
    from wind_node.physics.installation import Installation

DEFAULT_GRAPH = Path(__file__).resolve().parents[2] / 'config' / 'graph.yaml'
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'caravan-boom.yaml'
GRAPH_DEFAULTS = {
    'drivers': ['probe', 'ins', 'aimms'],
    'simulate_when_no_port': True,
    'scenario': 'demo',
    'seed': 0,
    'duration_scale': 1.0,
    'duration_s': 0.0,
    'summary_period_s': 5.0,
    'in_process_inputs': True,
    'replay_batch_interval_s': 0.05,
}
DRIVER_NODES = {'probe': 'probe_driver', 'ins': 'ins_driver', 'aimms': 'aimms_driver'}
URL_SCHEMES = ('socket://', 'rfc2217://', 'loop://', 'spy://', 'alt://', 'hwgrep://', 'cp2110://')


class RunError(ValueError):
    """A graph that cannot start (one-line message)."""


def _section(doc: dict, node: str) -> dict:
    # messages start with the node's name: parameter_error then names the file
    sec = doc.get(node)
    if sec is None:
        return {}
    if not isinstance(sec, dict):
        raise RunError(f'{node}: section is not a mapping (expected {node}: ros__parameters: ...)')
    rp = sec.get('ros__parameters')
    if rp is None:
        return {}
    if not isinstance(rp, dict):
        raise RunError(f'{node}: ros__parameters is not a mapping of parameter names, got {rp!r}'[:200])
    return dict(rp)


def graph_parameters(
    config_path: str | os.PathLike,
    graph_path: str | os.PathLike | None = None,
    sources: dict[str, list[str]] | None = None,
) -> dict[str, dict]:
    """{node name: parameters} for the graph: ``graph_path`` (default config/graph.yaml when it
    exists) overridden key by key by the node sections of the installation file. ``sources``
    (a dict to fill): {node name: the files that have a section of it}, for
    :func:`parameter_error`."""
    doc_cfg = read_parameter_file(config_path)
    gp = graph_path if graph_path is not None else (DEFAULT_GRAPH if DEFAULT_GRAPH.exists() else None)
    doc_graph = read_parameter_file(gp) if gp is not None else {}
    names = set(doc_graph) | set(doc_cfg)
    out = {}
    for node in names:
        if sources is not None:
            sources[node] = [str(f) for f, doc in ((gp, doc_graph), (config_path, doc_cfg)) if node in doc]
        merged = _section(doc_graph, node)
        merged.update(_section(doc_cfg, node))
        out[node] = merged
    g = dict(GRAPH_DEFAULTS)
    g.update(out.get('graph', {}))
    unknown = set(g) - set(GRAPH_DEFAULTS)
    if unknown:
        raise RunError(f'graph: unknown parameter(s) {", ".join(sorted(unknown))}')
    from wind_node.live.params import check_range, coerce_parameter

    g = {k: coerce_parameter('graph', k, v, GRAPH_DEFAULTS[k]) for k, v in g.items()}
    big = sys.float_info.max  # finite
    for key, lo, hi, lo_ok in (
        ('seed', 0, big, True),
        ('summary_period_s', 0.0, big, False),
        ('replay_batch_interval_s', 0.0, 10.0, False),
        ('duration_s', 0.0, big, True),
    ):
        check_range('graph', key, g[key], lo, hi, lo_ok)
    if not g['drivers']:
        raise RunError(f'graph: parameter drivers is empty (one or more of {", ".join(DRIVER_NODES)})')
    bad = [d for d in g['drivers'] if d not in DRIVER_NODES]
    if bad:
        raise RunError(
            f'graph: drivers: unknown driver(s) {", ".join(bad)} ' f'(known: {", ".join(DRIVER_NODES)})'
        )
    out['graph'] = g
    out['wind_node'] = wind_node_parameters(doc_cfg, str(config_path))
    return out


def parameter_error(exc: ValueError, sources: dict[str, list[str]]) -> ValueError:
    """A node's parameter error (its message starts with the node's name) with the file(s) its
    parameters came from in front; another error as it is."""
    node = str(exc).split(':', 1)[0]
    files = sources.get(node)
    if not files:
        return exc
    return RunError(f'{" and ".join(files)}: {exc}')


def port_present(port: str) -> bool:
    """True for a pyserial URL or an existing device path."""
    if not port:
        return False
    if port.startswith(URL_SCHEMES):
        return True
    return os.path.exists(port)


def driver_class(kind: str) -> type:
    """The driver node class of ``kind`` (probe, ins, aimms), imported."""
    if kind == 'probe':
        from wind_node.live.drivers.probe_node import ProbeDriver as cls
    elif kind == 'ins':
        from wind_node.live.drivers.ins_node import InsDriver as cls
    else:
        from wind_node.live.drivers.aimms_node import AimmsDriver as cls
    return cls


def make_driver(kind: str, params: dict, context: rclpy.Context, bus: LocalBus | None = None) -> Node:
    """The driver node of ``kind`` (probe, ins, aimms) with ``params``."""
    return driver_class(kind)(DRIVER_NODES[kind], params, context=context, bus=bus)


def simulated_flight(graph: dict, inst: Installation) -> FlightSource:
    """The built-in simulated flight, flown with installation ``inst``: a
    ``flight_cache.FlightSource`` (from the cache, or flown by a child process; ``.flight()``
    waits for it)."""
    from wind_node.live.flight_cache import FlightSource

    return FlightSource(
        graph['scenario'], int(graph['seed']), float(graph['duration_scale']), inst.to_dict()
    ).start()


def _recorder(out: str, params: dict, context, bus, drivers: dict, wind, player, replay_start_ns: int = 0):
    """The graph's recorder. With the bus it takes every topic that a node of this graph
    publishes (drivers, wind node, player) raw from the bus (queued in the publisher's thread,
    written every 0.1 s), each message once; DDS brings it the others (/diagnostics, publishers
    in other processes). Made after those nodes: the drivers wait for their topics' subscribers
    before reading (live), the simulated devices and the player start with the executor."""
    from wind_node.live.recorder import RecorderNode

    rp = dict(params.get('recorder', {}))
    rp['out'] = out
    local = _local_topics(bus, drivers, wind, player)
    if player is None:
        try:
            return RecorderNode('recorder', rp, context=context, bus=bus, local_topics=local)
        except ValueError as exc:  # its bag writer's parameters: say whose
            raise ValueError(str(exc) if str(exc).startswith('recorder') else f'recorder: {exc}') from None
    # a replay: one clock in the bag, the replay's (the recorded time being played); the
    # replayed topics and the wind node's outputs carry it in their stamps, the rest
    # (/diagnostics...) is logged at the time being played
    from msgs_adapters.topics import CLOCK_TOPIC

    def clock():
        return player.last_ns if player.last_ns is not None else replay_start_ns

    own = set(player.pubs) | set(wind.pubs.types) | {CLOCK_TOPIC}
    return RecorderNode(
        'recorder',
        rp,
        context=context,
        bus=bus,
        local_topics=local,
        clock=clock,
        clock_topics=own,
        clock_name=f'replay: the recorded time of {player.p["bag"]}',
    )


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
    from wind_node.io.config import WIND_DEFAULTS

    return {k: v for k, v in section.items() if k in WIND_DEFAULTS}


SUMMARY_STALE_S = 2.0  # a last valid wind older than this (wall s) is not printed as current


def summary_line(elapsed: float, wind: WindNode, drivers: dict, player: PlayerNode | None = None) -> str:
    """The periodic summary: rate, samples, NaN count, last wind, the drivers' modes."""
    st = wind.stats
    rate = getattr(wind, '_summary_rate', 0.0)
    last = wind.last
    if last and last.get('age_s', 0.0) > SUMMARY_STALE_S:
        # the last valid sample is no current wind (an audit: printed for 25 s after the INS died)
        txt = f'wind -- (no valid sample for {last["age_s"]:.0f} s)'
    elif last:
        u, v, w = last['u'], last['v'], last['w']
        speed = math.hypot(u, v)
        frm = math.degrees(math.atan2(-u, -v)) % 360.0
        txt = (
            f'wind {u:+6.2f} {v:+6.2f} {w:+5.2f} m/s ({speed:4.1f} m/s from {frm:3.0f} deg) '
            f'TAS {last["tas"]:5.1f} m/s'
        )
    else:
        txt = 'no valid wind yet'
    modes = ' '.join(f'{k}:{d.mode}' for k, d in drivers.items())
    if player is not None:
        modes = (modes + ' ' if modes else '') + (
            f'replay:{"done" if player.done.is_set() else "playing"} ({player.published} msgs)'
        )
    return (
        f'[{elapsed:6.1f} s] {rate:5.1f} Hz, {st["computed"]} samples ({st["nan"]} NaN) | ' f'{txt} | {modes}'
    )


@dataclass
class RunPlan:
    """What ``windcomp run`` has read and checked, for the graph of one mode: the installation,
    the covariance's input sigmas, the merged node parameters (:func:`graph_parameters`), the
    speed over real time, the stop time (s of wall time; None: the flight, the recording, or
    forever live), the bag to record into, the display's parameters (None: no display)."""

    inst: Installation
    sigmas: InputSigmas
    params: dict[str, dict]
    rate: float = 1.0
    duration: float | None = None
    record: str | None = None
    display: dict | None = None
    domain_id: int | None = None
    quiet: bool = False

    @property
    def graph(self) -> dict:
        """The ``graph`` section (GRAPH_DEFAULTS overridden by the files)."""
        return self.params['graph']

    def say(self, msg: str) -> None:
        """A progress line on stderr (none with ``quiet``)."""
        if not self.quiet:
            print(msg, file=sys.stderr, flush=True)


def check_nodes(plan: RunPlan, kinds: Iterable[str], simulated: bool = False) -> None:
    """Every node's parameters checked as the nodes check them, before anything starts (no
    flight flown, no port opened, no bag created): ValueError starting with the node's name."""
    from wind_node.live.params import check_wind_parameters
    from wind_node.live.recorder import recorder_parameters

    for k in kinds:
        driver_class(k).check_parameters(DRIVER_NODES[k], _driver_params(plan, k, '' if simulated else None))
    check_wind_parameters(_wind_params(plan.params['wind_node']), 'wind_node')
    if plan.record:
        recorder_parameters('recorder', {**plan.params.get('recorder', {}), 'out': plan.record})


def _driver_params(plan: RunPlan, kind: str, sim_port: str | None = None) -> dict:
    """The parameters of driver ``kind`` in this plan; ``sim_port``: the simulated device's."""
    p = dict(plan.params.get(DRIVER_NODES[kind], {}))
    if sim_port is not None:
        p.update({'port': sim_port, 'replay': 'never', 'replay_file': ''})
        if plan.rate != 1.0:  # device clocks run at rate x host time: stamp on receipt
            p['stamping'] = 'receive'
    elif plan.record:  # every byte read is recorded
        p.setdefault('wait_for_subscribers_s', 3.0)
    return p


def run_live(plan: RunPlan) -> int:
    """The drivers read the ports of the configuration; returns the exit status."""
    check_nodes(plan, plan.graph['drivers'])
    stop = _stop_event()
    bus = _bus(plan)
    with Graph(plan.domain_id) as g:
        drivers = {}
        for k in plan.graph['drivers']:
            drivers[k] = g.add(make_driver(k, _driver_params(plan, k), g.context, bus))
        wind = _add_wind(g, plan, bus)
        recorder = _add_recorder(g, plan, bus, drivers, wind)
        g.start()
        return _serve(g, plan, 'live', stop, plan.duration, bus, wind, drivers, recorder, display_late=True)


def run_simulated(plan: RunPlan) -> int:
    """The built-in simulated flight (``graph.scenario``, flown with ``plan.inst``), encoded in
    the drivers' byte formats and written in real time (x ``plan.rate``) into pseudo-terminals
    that the very same drivers read; returns the exit status."""
    check_nodes(plan, plan.graph['drivers'], simulated=True)
    # the simulated flight first: a child process flies it (a cache miss) while this one builds
    # the graph
    flight = simulated_flight(plan.graph, plan.inst)
    stop = _stop_event()
    bus = _bus(plan)
    kinds = list(plan.graph['drivers'])
    duration = plan.duration
    with Graph(plan.domain_id) as g:
        from wind_node.live.devices import FlightEncoder, SimulatedDevices
        from wind_node.live.wind import WindNode  # noqa: F401

        # the nodes' modules imported above and here (the drivers' parsers, the wind node's
        # computation) while a fresh install's child process flies the flight, not after it
        for k in kinds:
            driver_class(k)
        try:
            res = flight.flight()
        except ValueError as exc:  # the scenario's own check of the graph's scenario, seed, scale
            raise RunError(f'graph: {exc}') from None
        enc = FlightEncoder(res.streams, res.truth, devices=kinds)
        tmp = tempfile.TemporaryDirectory(prefix='windcomp-sim-')
        devices = SimulatedDevices(enc, tmp.name, rate=plan.rate, duration=duration)
        if duration is None:
            duration = enc.duration / plan.rate + 2.0
        drivers = {}
        for k in kinds:
            if k not in devices.paths:
                continue
            p = _driver_params(plan, k, devices.paths[k])
            drivers[k] = g.add(make_driver(k, p, g.context, bus))
        plan.say(
            f'run: no serial port answering: flying the simulated "{plan.graph["scenario"]}" '
            f'flight ({enc.duration:.0f} s) through the drivers (pseudo-terminals)'
        )
        wind = _add_wind(g, plan, bus)
        recorder = _add_recorder(g, plan, bus, drivers, wind)
        g.start()
        # the drivers open their ptys (a read thread each) before the devices write
        wait_for(lambda: all(d.mode == 'live' for d in drivers.values()), 0.3)
        devices.start()
        return _serve(
            g,
            plan,
            'simulate',
            stop,
            duration,
            bus,
            wind,
            drivers,
            recorder,
            devices=devices,
            display_late=True,
            cleanup=tmp.cleanup,
        )


def run_replay(plan: RunPlan, bag: str) -> int:
    """The recording's input topics played (recorded timing, ``plan.rate``; 0 = as fast as the
    graph takes it) into the wind node; returns the exit status."""
    check_nodes(plan, ())
    stop = _stop_event()
    bus = _bus(plan)
    from msgs_adapters.convert import INPUT_TOPICS
    from wind_node.live.replay import bag_topic_types

    types = bag_topic_types(bag)
    present = [t for t in INPUT_TOPICS if t in types]
    from wind_node.io.bag import BagReader

    with BagReader(bag, allow_truncated=True) as reader:
        replay_start_ns = reader.time_range()[0]
    if not present:
        raise RunError(f'{bag}: no input topic of the contract in the recording')
    with Graph(plan.domain_id) as g:
        # before the wind node, which takes the player's topics from the bus
        from wind_node.live.player import PlayerNode

        pp = dict(plan.params.get('player', {}))
        pp.update(
            {
                'bag': bag,
                'rate': float(plan.rate),
                'topics': present,
                'pace_topic': '/wind' if plan.rate == 0 and bus is None else '',
                'min_subscribers': 2 if plan.record else 1,
                'wait_for_subscribers_s': 10.0,
            }
        )
        player = g.add(PlayerNode('player', pp, context=g.context, bus=bus, start=False))
        # the player waits for each computation (same thread): bigger batches, fewer calls
        batched = bus is not None and plan.rate == 0
        wind = _add_wind(g, plan, bus, batched=batched)
        recorder = _add_recorder(g, plan, bus, {}, wind, player, replay_start_ns)
        # the player waits for the display
        display = _start_display(g, plan, bus, {}, wind, player) if plan.display is not None else None
        g.start()
        player.start()
        return _serve(
            g, plan, 'replay', stop, plan.duration, bus, wind, {}, recorder, player=player, display=display
        )


def _stop_event() -> threading.Event:
    stop = threading.Event()
    install_stop_handlers(stop)
    return stop


def _bus(plan: RunPlan):
    """The in-process bus (``graph.in_process_inputs``), or None.

    Drivers hand their records to the wind node in-process (wind_node.live.local_bus); DDS still
    carries them to the recorder, the displays and other processes. A replay hands the
    recording's payloads from the player to the wind node and the recorder, and the wind node's
    outputs to the recorder, the same way (raw), DDS only for other processes."""
    if not plan.graph['in_process_inputs']:
        return None
    from wind_node.live.local_bus import LocalBus

    return LocalBus()


def _add_wind(g, plan: RunPlan, bus, batched: bool = False):
    from wind_node.live.wind import WindNode

    wp = _wind_params(plan.params['wind_node'])
    if batched:
        wp['min_batch_interval_s'] = max(
            wp.get('min_batch_interval_s', 0.0), float(plan.graph['replay_batch_interval_s'])
        )
    return g.add(WindNode(plan.inst, wp, context=g.context, bus=bus, sigmas=plan.sigmas))


def _add_recorder(g, plan: RunPlan, bus, drivers: dict, wind, player=None, replay_start_ns: int = 0):
    if not plan.record:
        return None
    recorder = g.add(
        _recorder(plan.record, plan.params, g.context, bus, drivers, wind, player, replay_start_ns)
    )
    # nothing published before the recorder listens
    wait_for(lambda: all(wind.pubs.heard(t) for t in wind.pubs.pubs), 5.0)
    return recorder


def _start_display(g, plan: RunPlan, bus, drivers: dict, wind, player):
    from wind_node.live.display.node import start_display

    # the graph's own topics from the bus (as the recorder), the others over DDS
    handle = start_display(
        g.context, plan.display, bus=bus, local_topics=_local_topics(bus, drivers, wind, player) or ()
    )
    if handle.web_url:
        plan.say(f'run: cabin display on {handle.web_url}')
    return handle


def _serve(
    g,
    plan: RunPlan,
    mode: str,
    stop: threading.Event,
    duration,
    bus,
    wind,
    drivers: dict,
    recorder,
    *,
    player=None,
    devices=None,
    display=None,
    display_late: bool = False,
    cleanup=None,
) -> int:
    """Run the started graph until the stop time, the end of the flight or recording, or a
    signal; the summary lines, the closing, the last report. Returns the exit status."""
    t0 = time.monotonic()
    last_summary = t0
    last_count = 0
    period = float(plan.graph['summary_period_s'])
    try:
        # live and simulated, the display (its import, its servers: ~1 s of CPU on a busy
        # host) starts after the drivers and the wind node run, off the way to the first /wind
        # (it may miss the first samples, as a display may skip)
        if display_late and plan.display is not None:
            display = _start_display(g, plan, bus, drivers, wind, player)
            freeze_heap(full=False)  # the display's objects too (the graph runs: no full collection)
        plan.say(
            f'run: {mode} graph up ({", ".join(drivers) or "player"} -> wind_node'
            f'{" -> recorder " + plan.record if recorder else ""})'
        )
        first_said = False
        while not stop.wait(0.1):
            now = time.monotonic()
            if not first_said and wind.comp.first_output is not None:
                first_said = True
                plan.say(first_output_line(wind.comp.first_output))
            if g.error is not None:
                raise RunError(f'executor failed: {g.error}')
            if duration is not None and now - t0 >= duration:
                break
            if devices is not None and devices.done.is_set() and now - t0 > 1.0 and _idle(wind, 1.0):
                break
            if player is not None and player.done.is_set() and _idle(wind, 1.0):
                if player.error:
                    raise RunError(f'replay failed: {player.error}')
                break
            if now - last_summary >= period:
                wind._summary_rate = (wind.stats['computed'] - last_count) / (now - last_summary)
                last_count = wind.stats['computed']
                last_summary = now
                plan.say(summary_line(now - t0, wind, drivers, player))
    finally:
        if devices is not None:
            devices.stop()
        if display is not None:
            display.stop()
        g.close()
        if cleanup is not None:
            cleanup()
    elapsed = time.monotonic() - t0
    if g.ticker.errors:
        print(
            f'run: {g.ticker.errors} periodic callback errors, the last: ' f'{g.ticker.last_error}',
            file=sys.stderr,
        )
    st = wind.stats
    print(
        f'run ({mode}): {st["computed"]} samples in {elapsed:.1f} s, {st["nan"]} NaN, '
        f'{st["computed_waiting"]} computed after max_wait'
        + (
            f'; recorded {recorder.writer.kept_messages if recorder.failed else recorder.total}'
            f' messages -> {plan.record}'
            if recorder
            else ''
        )
    )
    if recorder is not None and recorder.failed:
        print(
            f'run: recording FAILED: {recorder.failed}; {recorder.dropped} messages '
            f'dropped after the failure',
            file=sys.stderr,
        )
        return 1
    return 0


def process_age_s(at: float) -> float | None:
    """Seconds from this process's start (the kernel's record, 10-ms ticks) to ``at``
    (``time.monotonic()``); None where /proc does not tell (not Linux)."""
    try:
        with open('/proc/self/stat', 'rb') as fh:
            fields = fh.read().rsplit(b')', 1)[1].split()
        start = int(fields[19]) / os.sysconf('SC_CLK_TCK')  # starttime: s since boot
        since_boot = time.clock_gettime(time.CLOCK_BOOTTIME) - time.monotonic() + at
    except (OSError, ValueError, IndexError, AttributeError):
        return None
    return since_boot - start


def first_output_line(at: float) -> str:
    """The progress line of the first outputs, published at ``at`` (``time.monotonic()``)."""
    age = process_age_s(at)
    when = f'{age:.2f} s after the process start' if age is not None else 'out'
    return f'run: first /wind {when} (estimator: {kernel_cache.serving()})'


def wait_for(pred: Callable[[], bool], timeout: float) -> bool:
    """Poll ``pred`` every 20 ms for up to ``timeout`` s; its last value."""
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
