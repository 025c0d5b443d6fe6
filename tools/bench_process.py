#!/usr/bin/env python3
"""Benchmark: `windcomp process` on a long 100 Hz recording (default 30 minutes), against a
message-by-message rosbags + numpy pipeline in the same invocation.

Simulates a flight of the requested length (the calibration programme stretched to fit), writes
it as a recording, then runs, each in its own child process (interpreter start included):
  process   `windcomp process REC --config CFG --out OUT` (--repeat times);
  baseline  what a user writes with rosbags: its Reader and ``deserialize_cdr`` a message, the
            fields into Python lists, windcomp's estimator and covariance (numpy path) on the
            whole flight, every output message built and ``serialize_cdr``'d and written with
            rosbags' Writer (MCAP storage), one message at a time.
Prints wall time, CPU time, real-time factor, peak RSS and the ratio process / baseline.
With --hours 2 it shows that memory stays flat as the recording grows.
--compare CHECKOUT also times that checkout's `windcomp process` (another branch's worktree, e.g.
main), alternating with this one's runs, and prints the ratio.
Usage: python3 tools/bench_process.py [--hours 0.5] [--repeat 3] [--no-baseline] [--keep DIR]
       [--recording DIR (a kept one: DIR/flight)] [--compare CHECKOUT]
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time


def make_recording(hours, where):
    """Simulate the calibration programme stretched to about ``hours`` and write it to ``where``."""
    from wind_node.analysis.sim import get_scenario, simulate
    from wind_node.analysis.sim.recording import write_simulation

    # the programme's turns do not stretch: find the scale by proportional steps on the result
    scale, res = 1.0, None
    for _ in range(3):
        res = simulate(get_scenario("calibration", seed=1, duration_scale=scale))
        dur = res.truth["t"][-1] - res.truth["t"][0]
        if abs(dur - hours * 3600) < 0.02 * hours * 3600:
            break
        scale = min(10.0, scale * hours * 3600 / dur)
    t0 = time.perf_counter()
    res = simulate(get_scenario("calibration", seed=1, duration_scale=scale))
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    n = write_simulation(res, where)
    t_write = time.perf_counter() - t0
    dur = res.truth["t"][-1] - res.truth["t"][0]
    return dur, len(res.truth["t"]), n, t_sim, t_write


def _field_paths(ts, msgtype, prefix=""):
    """[(column key, attribute path, kind)] of a message type, in the column names of
    msgs_adapters.cdr ('stamp_ns', 'frame_id', dotted fields, arrays whole)."""
    from rosbags.typesys.store import Nodetype

    out = []
    for name, (nt, detail) in ts.fielddefs[msgtype][1]:
        if nt == Nodetype.NAME and detail == "std_msgs/msg/Header":
            out.append(("stamp_ns", prefix + name, "stamp"))
            out.append(("frame_id", prefix + name + ".frame_id", "base"))
        elif nt == Nodetype.NAME:
            out.extend(
                (("" if not k.startswith(prefix) else "") + k, a, kind)
                for k, a, kind in _field_paths(ts, detail, prefix + name + ".")
            )
        elif nt in (Nodetype.BASE, Nodetype.ARRAY):
            out.append((prefix + name, prefix + name, "base" if nt == Nodetype.BASE else "array"))
    return out


def _get(msg, path):
    for part in path.split("."):
        msg = getattr(msg, part)
    return msg


def _build(ts, msgtype, cols, i, prefix=""):
    """A rosbags message object from row i of message columns (missing fields: zero)."""
    import numpy as np
    from rosbags.typesys.store import Nodetype

    types = ts.types
    kw = {}
    for name, (nt, detail) in ts.fielddefs[msgtype][1]:
        key = prefix + name
        if nt == Nodetype.NAME and detail == "std_msgs/msg/Header":
            ns = int(cols["stamp_ns"][i])
            fid = cols["frame_id"][i] if "frame_id" in cols else ""
            kw[name] = types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](
                    sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
                ),
                frame_id=str(fid),
            )
        elif nt == Nodetype.NAME:
            kw[name] = _build(ts, detail, cols, i, key + ".")
        elif nt == Nodetype.BASE:
            kind = detail[0]
            v = cols[key][i] if key in cols else (0 if kind != "string" else "")
            kw[name] = str(v) if kind == "string" else (float(v) if kind.startswith("float") else int(v))
        elif nt == Nodetype.ARRAY:
            size = detail[1]
            kw[name] = (
                np.asarray(cols[key][i], dtype=np.float64)
                if key in cols
                else np.zeros(size, dtype=np.float64)
            )
        else:
            kw[name] = []
    return types[msgtype](**kw)


def baseline(rec, cfg, out):
    """The message-by-message rosbags + numpy pipeline (see the module docstring)."""
    import numpy as np
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from msgs_adapters.convert import INPUT_TOPICS, OUTPUT_TOPICS, air_to_columns, columns_to_streams
    from msgs_adapters.topics import topic_spec
    from wind_node.io.config import load_config, load_sigmas
    from wind_node.physics.pipeline import estimate_streams

    ts = get_typestore(Stores.ROS2_JAZZY)
    inst, sigmas = load_config(cfg), load_sigmas(cfg)
    lists, paths = {}, {}
    with Reader(rec) as reader:
        conns = [c for c in reader.connections if c.topic in INPUT_TOPICS]
        for c in conns:
            paths[c.topic] = _field_paths(ts, c.msgtype)
            lists[c.topic] = {k: [] for k, _a, _kind in paths[c.topic]}
        for conn, _t, raw in reader.messages(connections=conns):
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            cols = lists[conn.topic]
            for key, path, kind in paths[conn.topic]:
                if kind == "stamp":
                    st = _get(msg, path).stamp
                    cols[key].append(st.sec * 1_000_000_000 + st.nanosec)
                else:
                    cols[key].append(_get(msg, path))
    columns = {}
    for topic, cols in lists.items():
        columns[topic] = {
            k: (
                np.array(v, dtype=np.int64)
                if k == "stamp_ns"
                else np.array(v, dtype=object)
                if k == "frame_id"
                else np.array(v)
            )
            for k, v in cols.items()
        }
    air = estimate_streams(columns_to_streams(columns), inst, sigmas, backend="numpy")
    outcols = air_to_columns(air)
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic in OUTPUT_TOPICS:
            msgtype = topic_spec(topic).msgtype
            conn = writer.add_connection(topic, msgtype, typestore=ts)
            cols = outcols[topic]
            for i in range(len(cols["stamp_ns"])):
                writer.write(
                    conn, int(cols["stamp_ns"][i]), ts.serialize_cdr(_build(ts, msgtype, cols, i), msgtype)
                )
    return len(air["t"])


# `python3 -m wind_node ARGS` that writes its own peak RSS (VmHWM of its address space) at exit.
# (A child's ru_maxrss counts the RSS of the fork it was exec'd from, i.e. this benchmark's own
# ~0.7 GB after simulating the flight: it said 697 MB for a command whose peak is ~330 MB.)
_WITH_HWM = (
    "import atexit, os, runpy, sys\n"
    "def _hwm():\n"
    "    with open('/proc/self/status') as f:\n"
    "        kb = next(int(x.split()[1]) for x in f if x.startswith('VmHWM'))\n"
    "    with open(os.environ['WINDCOMP_BENCH_HWM'], 'w') as f:\n"
    "        f.write(str(kb))\n"
    "atexit.register(_hwm)\n"
    "sys.argv = ['windcomp', *sys.argv[1:]]\n"
    "runpy.run_module('wind_node', run_name='__main__', alter_sys=True)\n"
)


def installed(tree):
    """Byte-compile a checkout's packages, as ``pip install`` does: the timed commands then load
    their modules as a user's install does (a shell with PYTHONDONTWRITEBYTECODE, as this
    machine's, would otherwise compile every module from source at every start)."""
    import compileall

    for pkg in ("wind_node", "msgs_adapters"):
        compileall.compile_dir(os.path.join(tree, pkg), quiet=1)


def user_env(env=None):
    """``env`` (default this process's) as a user's shell has it: byte code may be written
    (PYTHONDONTWRITEBYTECODE dropped)."""
    return {k: v for k, v in (os.environ if env is None else env).items() if k != "PYTHONDONTWRITEBYTECODE"}


def _child(cmd, env=None, cwd=None):
    """Run ``cmd`` in a child process: (wall s, CPU s, peak RSS MB of that child, stdout).
    A ``python -m wind_node ...`` command reports its own peak (``_WITH_HWM``). The child runs
    in ``user_env(env)``."""
    env = user_env(env)
    hwm_file = None
    if cmd[1:3] == ["-m", "wind_node"] and os.path.exists("/proc/self/status"):
        fd, hwm_file = tempfile.mkstemp(prefix="hwm_")
        os.close(fd)
        cmd = [cmd[0], "-c", _WITH_HWM, *cmd[3:]]
        env = dict(env, WINDCOMP_BENCH_HWM=hwm_file)
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, env=env, cwd=cwd)
        _, status, ru = os.wait4(p.pid, 0)  # this child's own resource usage
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if p.returncode != 0:
            raise SystemExit(err.read().strip()[-2000:])
        peak = ru.ru_maxrss / 1024
        if hwm_file is not None:
            with open(hwm_file) as f:
                text = f.read().strip()
            os.remove(hwm_file)
            if text:  # (empty: the command ended with os._exit; ru_maxrss is all there is)
                peak = int(text) / 1024
        return wall, ru.ru_utime + ru.ru_stime, peak, out.read().strip()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--keep", help="keep the recording in this directory")
    ap.add_argument("--recording", help="use the flight kept in DIR (DIR/flight) instead of simulating")
    ap.add_argument("--compare", help="also time this checkout's windcomp process (alternating)")
    ap.add_argument("--baseline-child", nargs=3, metavar=("REC", "CFG", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.baseline_child:
        print(f"baseline: {baseline(*args.baseline_child)} samples")
        return
    tmp = args.keep or args.recording or tempfile.mkdtemp(prefix="bench_process_")
    flight = os.path.join(tmp, "flight")
    try:
        if args.recording:
            from wind_node.io.bag import bag_info

            info = bag_info(os.path.join(flight, "recording"))
            dur, msgs = info["duration_s"], info["message_count"]
            print(f"recording: {dur / 3600:.2f} h, {msgs:,} messages (kept)")
        else:
            dur, scans, msgs, t_sim, t_write = make_recording(args.hours, flight)
            size = sum(os.path.getsize(os.path.join(dp, f)) for dp, _, fs in os.walk(flight) for f in fs)
            print(
                f"recording: {dur / 3600:.2f} h, {scans:,} probe scans, {msgs:,} messages, {size / 1e6:.0f} MB "
                f"(simulated in {t_sim:.1f} s, written in {t_write:.1f} s)"
            )
        rec, cfg = os.path.join(flight, "recording"), os.path.join(flight, "installation.yaml")
        installed(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        if args.compare:
            installed(os.path.abspath(args.compare))
        runs, other = [], []
        base = None
        for i in range(args.repeat):
            if args.compare:  # the other checkout first, then this one: the same host state
                out = tempfile.mkdtemp(prefix="compared_", dir=tmp)
                shutil.rmtree(out)
                env = dict(os.environ, PYTHONPATH=os.path.abspath(args.compare))
                # run from the checkout: `python -m` puts the current directory first on the path
                wall, cpu, peak, _ = _child(
                    [
                        sys.executable,
                        "-m",
                        "wind_node",
                        "process",
                        rec,
                        "--config",
                        cfg,
                        "--out",
                        out,
                        "--quiet",
                    ],
                    env=env,
                    cwd=os.path.abspath(args.compare),
                )
                shutil.rmtree(out, ignore_errors=True)
                other.append(wall)
                print(
                    f"{args.compare} process: {wall:.2f} s wall, {cpu:.2f} s CPU "
                    f"({dur / wall:,.0f} x real time), peak RSS {peak:,.0f} MB"
                )
            out = tempfile.mkdtemp(prefix="processed_", dir=tmp)
            shutil.rmtree(out)
            wall, cpu, peak, text = _child(
                [sys.executable, "-m", "wind_node", "process", rec, "--config", cfg, "--out", out, "--quiet"]
            )
            shutil.rmtree(out, ignore_errors=True)
            runs.append(wall)
            print(
                f"windcomp process: {wall:.2f} s wall, {cpu:.2f} s CPU ({dur / wall:,.0f} x real time), "
                f"peak RSS {peak:,.0f} MB"
            )
            if i == 0 and not args.no_baseline:  # between the process runs: the same host state
                out = os.path.join(tmp, "baseline_out")
                shutil.rmtree(out, ignore_errors=True)
                bwall, bcpu, _, _ = _child(
                    [sys.executable, os.path.abspath(__file__), "--baseline-child", rec, cfg, out]
                )
                shutil.rmtree(out, ignore_errors=True)
                base = bwall
                print(
                    f"baseline (rosbags message by message + numpy): {bwall:.2f} s wall, {bcpu:.2f} s CPU "
                    f"({dur / bwall:,.0f} x real time)"
                )
        best = min(runs)
        line = f"windcomp process best {best:.2f} s = {dur / best:,.0f} x real time"
        if base:
            line += (
                f"; {base / best:.1f} x the baseline (median run {base / sorted(runs)[len(runs) // 2]:.1f} x)"
            )
        print(line)
        if other:
            print(
                f"{args.compare}: best {min(other):.2f} s; this checkout {min(other) / best:.2f} x "
                f"faster (best against best), {sum(other) / sum(runs):.2f} x (total)"
            )
    finally:
        if not args.keep and not args.recording:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
