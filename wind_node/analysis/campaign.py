"""Campaigns: one command (process, diagnose, calibrate) over many recordings, in parallel
(wind_node.commands.campaign and .process).

``windcomp campaign COMMAND INPUT... --out DIR`` (and ``windcomp process`` given several
recordings or a folder of them) finds the recordings (a folder is searched for rosbag2
directories and ``.mcap`` files; ``--list FILE`` names one a line), runs the command on each in a
pool of worker processes (``--jobs``, default one a core; a worker keeps its imports and the
numba kernel for the flights that follow), prints a line as each flight ends and one summary:
per-flight status, samples, seconds, and the campaign's aggregate real-time factor (recorded
seconds of the successful flights / campaign wall time). A recording that fails is reported
(one line naming it and the problem) and the others go on; the exit status is 2 when any failed.
``--extra "OPTIONS"`` (the command's own options) is parsed once, before any flight, by that
command's parser; options the campaign sets for each flight (--config, --out, --report, and
diagnose's --write-config) are refused there, and so, for a campaign of several flights, are
those that name one flight's own input (diagnose's --simulation; calibrate's --intervals and
tower fly-by reference, --ground-*): each flight would be compared or fitted with it.

``--scheduler ADDRESS`` hands the flights to a running Dask distributed scheduler instead
(``pip install -e '.[cluster]'``; the workers need windcomp installed and the recordings and DIR on
a file system they share). The local pool is the standard library's ``ProcessPoolExecutor``.

Outputs: ``DIR/NAME`` (process: the output bag; diagnose: ``DIR/NAME/report.json`` and its plots;
calibrate: ``DIR/NAME/fitted.yaml`` and its report) and ``DIR/campaign.json`` (the summary).
NAME is the recording's path relative to the folder it was found in (``/`` -> ``-``, a trailing
``recording`` component, as ``windcomp simulate`` names it, and ``.mcap`` dropped).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import TextIO

COMMANDS = ("process", "diagnose", "calibrate")
RECORDING_SUFFIXES = (".mcap",)
NCAR_SUFFIXES = (".nc", ".cdf", ".netcdf")  # diagnose also takes NCAR RAF files
CONFIG_NAME = "installation.yaml"  # a flight's own installation file, as `windcomp simulate` writes it


class CampaignError(ValueError):
    """A campaign that cannot start (one-line message)."""


_OWN = "is the campaign's own option (give it to the campaign, not in --extra)"
# options --extra may not set (by dest): the campaign sets them for each flight, or they would
# name one file for every flight (each overwriting the last)
_NOT_IN_EXTRA = {
    "process": {
        "config": ("--config", _OWN),
        "out": ("--out", "is set by the campaign for each flight (OUTDIR/NAME)"),
        "list": ("--list", _OWN),
        "jobs": ("--jobs", _OWN),
        "scheduler": ("--scheduler", _OWN),
    },
    "diagnose": {
        "config": ("--config", _OWN),
        "report": ("--report", "is set by the campaign for each flight (OUTDIR/NAME/report.json)"),
        "write_config": ("--write-config", "would be one file for every flight (each overwriting the last)"),
    },
    "calibrate": {
        "config": ("--config", _OWN),
        "out": ("--out", "is set by the campaign for each flight (OUTDIR/NAME/fitted.yaml)"),
        "report": ("--report", "would be one folder for every flight (each overwriting the last)"),
    },
}
PROCESS_OPTIONS = ("window", "compression")  # what a process job applies (_run_process)
# options that name one flight's own input (by dest): with several flights each would use it
_ONE_FLIGHTS_INPUT = {
    "diagnose": {"simulation": "--simulation"},
    "calibrate": {
        "intervals": "--intervals",
        "ground_pressure": "--ground-pressure",
        "ground_altitude": "--ground-altitude",
        "ground_temperature": "--ground-temperature",
    },
}


# ------------------------------------------------------------------ finding the recordings
def _is_bag_dir(path):
    if not os.path.isdir(path):
        return False
    if os.path.lexists(os.path.join(path, "metadata.yaml")):  # a broken one too: a bag, refused as one
        return True
    # a bag cut off before its metadata: MCAP files and no folders (a folder of flights has them)
    entries = os.listdir(path)
    return any(f.endswith(RECORDING_SUFFIXES) for f in entries) and not any(
        os.path.isdir(os.path.join(path, f)) for f in entries
    )


def _is_recording_file(path, command):
    suffixes = RECORDING_SUFFIXES + (NCAR_SUFFIXES if command == "diagnose" else ())
    return os.path.isfile(path) and path.lower().endswith(suffixes)


def is_campaign_input(path: str) -> bool:
    """True when ``path`` is a folder of recordings rather than one recording."""
    return os.path.isdir(path) and not _is_bag_dir(path)


def find_recordings(
    inputs: Sequence[str], command: str = "process", list_file: str | None = None
) -> list[tuple[str, str]]:
    """[(name, path)] of the recordings named by ``inputs`` (recordings or folders searched for
    them) and ``list_file`` (one path a line, # comments); names unique, in the order given."""
    paths = list(inputs) + (_list_entries(list_file) if list_file else [])
    found = []
    for p in paths:
        if is_campaign_input(p):
            hits = []
            for root, dirs, files in os.walk(p):
                dirs.sort()
                for d in list(dirs):
                    if _is_bag_dir(os.path.join(root, d)):
                        hits.append(os.path.join(root, d))
                        dirs.remove(d)  # a bag's own files are not recordings of their own
                hits.extend(
                    os.path.join(root, f)
                    for f in sorted(files)
                    if _is_recording_file(os.path.join(root, f), command)
                )
            top = os.path.basename(os.path.normpath(os.path.abspath(p)))
            for h in sorted(hits):
                rel = os.path.relpath(h, p)
                found.append((_name(os.path.join(top, rel) if rel == "recording" else rel), h))
        else:
            # a named recording that does not exist is that flight's failure, not the campaign's
            parts = os.path.normpath(os.path.abspath(p)).split(os.sep)
            found.append(
                (_name(os.path.join(*parts[-2:])) if parts[-1] == "recording" else _name(parts[-1]), p)
            )
    if not found:
        where = list(inputs) + ([list_file] if list_file else [])
        raise CampaignError(f"{', '.join(where) or 'no input'}: no recordings found")
    seen, out = {}, []
    for name, path in found:
        k = seen.get(name, 0)
        seen[name] = k + 1
        out.append((name if k == 0 else f"{name}_{k + 1}", path))
    return out


def _list_entries(list_file):
    """The paths a list file names (relative ones to its folder); CampaignError names the file."""
    try:
        with open(list_file, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise CampaignError(f"{list_file}: cannot read the list ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:  # a ValueError: would be a message naming no file
        raise CampaignError(
            f"{list_file}: not a list of recordings (not UTF-8 text at byte {exc.start})"
        ) from exc
    base = os.path.dirname(os.path.abspath(list_file))
    paths = []
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            paths.append(line if os.path.isabs(line) else os.path.join(base, line))
    if not paths:
        raise CampaignError(f"{list_file}: the list names no recordings")
    return paths


def _name(rel):
    parts = [q for q in os.path.normpath(rel).split(os.sep) if q not in ("", ".")]
    if len(parts) > 1 and parts[-1] == "recording":
        parts = parts[:-1]
    name = "-".join(parts) or "recording"
    for suf in RECORDING_SUFFIXES + NCAR_SUFFIXES:
        if name.lower().endswith(suf):
            name = name[: -len(suf)]
    return name


def flight_config(path: str, config: str | None) -> str | None:
    """The installation file of a flight: ``config`` if given, else ``installation.yaml`` beside
    the recording (in its folder, or in the recording directory itself); None when there is none."""
    if config:
        return config
    here = os.path.dirname(os.path.abspath(os.path.normpath(path)))
    for d in (here, os.path.abspath(path)):
        c = os.path.join(d, CONFIG_NAME)
        if os.path.isfile(c):
            return c
    return None


def flight_argv(
    command: str, recording: str, config: str | None, output: str, extra: Sequence[str]
) -> list[str]:
    """A flight's command line (for process only what :func:`check_extra` parses)."""
    if command == "process":
        return ["process", recording, "--out", output, *(["--config", config] if config else []), *extra]
    out_option = "--report" if command == "diagnose" else "--out"
    return [command, recording, "--config", config or "", out_option, output, "--quiet", *extra]


def _parse(parse_command, argv, command):
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            return parse_command(argv)
    except SystemExit as exc:
        lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
        if exc.code in (0, None) or not lines:  # --help
            msg = "-h/--help is no option for a flight"
        else:  # the parser's one line, minus its own "windcomp CMD: error: " and "(see ...)"
            msg = lines[-1].split(": error: ", 1)[-1].split(" (see windcomp", 1)[0]
        raise CampaignError(f"--extra: {msg} (see windcomp {command} --help)") from None


def check_extra(
    command: str, extra: Sequence[str], parse_command: Callable[[list[str]], argparse.Namespace]
) -> dict:
    """Parse ``extra`` once, up front, with ``command``'s own parser, as each flight's command
    line will have it (``parse_command(argv) -> Namespace``, a usage error printed and SystemExit,
    as wind_node.cli's parser does). CampaignError (one line) for a bad option, one the campaign
    sets for each flight, or (process) one a process job does not apply. Returns {dest: value}
    of what ``extra`` changes."""
    if command not in COMMANDS:
        raise CampaignError(f"{command}: not a campaign command ({', '.join(COMMANDS)})")
    rec, cfg, out = "<recording>", "<config>", "<output>"
    base = vars(_parse(parse_command, flight_argv(command, rec, cfg, out, []), command))
    got = vars(_parse(parse_command, flight_argv(command, rec, cfg, out, list(extra)), command))
    changed = {k: v for k, v in got.items() if k not in base or base[k] != v}
    for dest in changed:
        option, why = _NOT_IN_EXTRA[command].get(dest, (None, None))
        if option is None and command == "process" and dest not in (*PROCESS_OPTIONS, "quiet"):
            option, why = f"--{dest.replace('_', '-')}", "is not applied by a campaign's process"
        if option:
            raise CampaignError(f"--extra: {option} {why}")
    return changed


def make_jobs(
    command: str,
    recordings: Iterable[tuple[str, str]],
    out_dir: str,
    config: str | None = None,
    extra: Sequence[str] = (),
    options: dict | None = None,
) -> list[dict]:
    """One job dict a recording (what :func:`run_flight` takes); a process job takes ``options``
    (:data:`PROCESS_OPTIONS`, see :func:`check_extra`), not ``extra``."""
    if command == "process" and extra:  # _run_process would ignore them
        raise CampaignError("process jobs take options, not --extra (see check_extra)")
    return [
        {
            "command": command,
            "name": name,
            "input": path,
            "config": flight_config(path, config),
            "out": os.path.join(os.path.abspath(out_dir), name),
            "extra": list(extra),
            "options": dict(options or {}),
        }
        for name, path in recordings
    ]


# ------------------------------------------------------------------ one flight (in a worker)
def _duration_s(path):
    try:
        from wind_node.io.bag import bag_info

        return float(bag_info(path)["duration_s"])
    except Exception:  # noqa: BLE001 - an NCAR file or an unreadable bag: no duration
        return None


def _run_process(job):
    from wind_node.analysis.processing import process_recording
    from wind_node.io.config import load_config, load_sigmas

    o = job["options"]
    from wind_node.io.bag import remove_failed_output

    inst = load_config(job["config"])
    with remove_failed_output(job["out"]):  # a failed flight leaves nothing that blocks a rerun
        res = process_recording(
            job["input"],
            inst,
            job["out"],
            o.get("window", 120.0),
            o.get("compression", "zstd"),
            None,
            load_sigmas(job["config"]),
            # the writing in a thread: the pool's workers fill the cores already, and a forked
            # writer a flight gained nothing measurable even at --jobs 1 (3 flights of 31.6 min,
            # alternating: 9.37-9.61 s thread, 9.15-10.15 s child)
            child_writer=False,
        )
    return {"samples": res["samples"], "flags": res["flags"], "inputs": res["inputs"], "output": job["out"]}


def _run_cli(job, run_command):
    """diagnose / calibrate through their own command-line entry (every option they have):
    ``run_command(argv) -> (exit status, output)`` (wind_node.cli.run_captured)."""
    os.makedirs(job["out"], exist_ok=True)
    output = os.path.join(job["out"], "report.json" if job["command"] == "diagnose" else "fitted.yaml")
    argv = flight_argv(job["command"], job["input"], job["config"], output, job["extra"])
    if run_command is None:
        raise ValueError(f"{job['command']}: no command runner given to the campaign")
    try:
        status, text = run_command(argv)
    except SystemExit as exc:
        raise ValueError(f"bad options for {job['command']}: {' '.join(job['extra'])}") from exc
    if status != 0:
        raise ValueError(
            text.strip().splitlines()[-1] if text.strip() else f"{job['command']} exited with status {status}"
        )
    if not os.path.isfile(output):  # an option that moved it (check_extra refuses those)
        raise ValueError(f"{job['command']} wrote no {output}")
    return {"output": output}


def run_flight(job: dict, run_command: Callable[[list[str]], tuple[int, str]] | None = None) -> dict:
    """Run one job; never raises: returns its summary row (status 'ok' or 'failed' + message).
    ``run_command`` runs a diagnose or calibrate job's command line (wind_node.cli.run_captured)."""
    t0 = time.perf_counter()
    row = {
        "name": job["name"],
        "input": job["input"],
        "command": job["command"],
        "status": "ok",
        "message": "",
        "worker_pid": os.getpid(),
    }
    try:
        if not os.path.exists(job["input"]):
            raise ValueError("no such recording")
        if not job["config"]:
            raise ValueError(f"no installation file (give --config, or put {CONFIG_NAME} beside it)")
        if os.path.exists(job["out"]) and job["command"] == "process":
            raise ValueError(f"{job['out']} exists (remove it or choose another --out)")
        row.update(_run_process(job) if job["command"] == "process" else _run_cli(job, run_command))
    except Exception as exc:  # noqa: BLE001 - a bad flight is reported; the others go on
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        row.update(status="failed", message=msg)
    row["seconds"] = time.perf_counter() - t0
    row["duration_s"] = _duration_s(job["input"]) if row["status"] == "ok" else None
    return row


# ------------------------------------------------------------------ running a campaign
def _run_local(jobs, n_jobs, on_done, run_command):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    if n_jobs <= 1 or len(jobs) == 1:
        for job in jobs:
            on_done(run_flight(job, run_command))
        return
    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    broken = []  # a worker killed (out of memory, a signal) breaks the pool and its pending flights
    with ProcessPoolExecutor(max_workers=min(n_jobs, len(jobs)), mp_context=ctx) as pool:
        futures = {pool.submit(run_flight, job, run_command): job for job in jobs}
        for fut in as_completed(futures):
            try:
                on_done(fut.result())
            except BrokenProcessPool:
                broken.append(futures[fut])
    for job in broken:  # again, each alone in a fresh process: the one that kills it is found
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
            try:
                on_done(pool.submit(run_flight, job, run_command).result())
            except BrokenProcessPool:
                on_done(_failed(job, "its worker process died (out of memory, or a signal)"))


def _refused_at_once(address: str) -> None:
    """A tcp:// scheduler whose port refuses the connection is said so at once: Dask's Client
    retries a refused connection until its 10-s timeout."""
    from urllib.parse import urlsplit

    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme != "tcp" or parts.hostname is None or parts.port is None:
        return
    try:
        socket.create_connection((parts.hostname, parts.port), timeout=2.0).close()
    except ConnectionRefusedError as exc:
        raise CampaignError(f"{address}: cannot reach the Dask scheduler (connection refused)") from exc
    except OSError:
        return  # unreachable another way (timeout, no route): Dask's own connect says it


def _run_dask(jobs, address, on_done, run_command):
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise CampaignError(
            "--scheduler needs Dask's distributed scheduler: " "pip install -e '.[cluster]'"
        ) from exc
    _refused_at_once(address)
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise CampaignError(f"{address}: cannot reach the Dask scheduler ({exc})") from exc
    with client:
        futures = [
            client.submit(
                run_flight, job, run_command, key=f"windcomp-{job['command']}-{job['name']}-{i}", pure=False
            )
            for i, job in enumerate(jobs)
        ]
        by_key = {f.key: job for f, job in zip(futures, jobs)}
        for fut in as_completed(futures):
            try:
                on_done(fut.result())
            except Exception as exc:  # noqa: BLE001 - a worker lost (KilledWorker) and such
                on_done(_failed(by_key[fut.key], f"{type(exc).__name__}: {exc}".splitlines()[0]))


def _failed(job, message):
    return {
        "name": job["name"],
        "input": job["input"],
        "command": job["command"],
        "status": "failed",
        "message": message,
        "seconds": None,
        "duration_s": None,
    }


def run_campaign(
    jobs: list[dict],
    n_jobs: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[dict, int, int], None] | None = None,
    run_command: Callable[[list[str]], tuple[int, str]] | None = None,
) -> dict:
    """Run ``jobs`` (from :func:`make_jobs`) locally on ``n_jobs`` worker processes (default one a
    core) or on the Dask scheduler at ``scheduler``; ``progress(row, done, total)`` after each;
    ``run_command`` runs the diagnose and calibrate jobs (see :func:`run_flight`).
    Returns the summary dict (rows in the jobs' order, totals, aggregate real-time factor)."""
    n_jobs = n_jobs or os.cpu_count() or 1
    rows = {}
    t0 = time.perf_counter()

    def on_done(row):
        rows[row["name"]] = row
        if progress:
            progress(row, len(rows), len(jobs))

    if scheduler:
        _run_dask(jobs, scheduler, on_done, run_command)
    else:
        _run_local(jobs, n_jobs, on_done, run_command)
    wall = time.perf_counter() - t0
    ordered = [rows[j["name"]] for j in jobs]
    ok = [r for r in ordered if r["status"] == "ok"]
    recorded = sum(r["duration_s"] or 0.0 for r in ok)
    samples = sum(r.get("samples", 0) for r in ok)
    return {
        "command": jobs[0]["command"] if jobs else None,
        "flights": ordered,
        "ok": len(ok),
        "failed": len(ordered) - len(ok),
        "wall_s": wall,
        "recorded_s": recorded,
        "samples": samples,
        "real_time_factor": recorded / wall if wall > 0 else None,
        "samples_per_s": samples / wall if wall > 0 else None,
        "workers": "dask " + scheduler if scheduler else n_jobs,
    }


def format_row(row: dict) -> str:
    """One flight's summary line."""
    if row["status"] != "ok":
        return f"{row['name']}: FAILED ({row['input']}: {row['message']})"
    s = f"{row['name']}: ok in {row['seconds']:.2f} s"
    if row.get("samples"):
        s += f", {row['samples']} samples"
    if row.get("duration_s"):
        s += f", {row['duration_s']:.0f} s recorded ({row['duration_s'] / row['seconds']:,.0f}x real time)"
    return s


def print_summary(summary: dict, out: TextIO = sys.stdout) -> None:
    """The campaign's summary (:func:`run_campaign`) on ``out``."""
    print(
        f"campaign {summary['command']}: {summary['ok']} ok, {summary['failed']} failed, "
        f"{summary['wall_s']:.2f} s wall on {summary['workers']} worker(s)",
        file=out,
    )
    for row in summary["flights"]:
        print("  " + format_row(row), file=out)
    if summary["real_time_factor"]:
        line = (
            f"  aggregate: {summary['recorded_s'] / 3600:.2f} h recorded in {summary['wall_s']:.2f} s"
            f" = {summary['real_time_factor']:,.0f}x real time"
        )
        if summary["samples"]:
            line += f", {summary['samples_per_s'] / 1e6:.2f} M samples/s"
        print(line, file=out)


def campaign_main(
    command: str,
    inputs: list[str],
    out_dir: str,
    config: str | None = None,
    list_file: str | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    extra: Sequence[str] = (),
    options: dict | None = None,
    quiet: bool = False,
    run_command: Callable[[list[str]], tuple[int, str]] | None = None,
    parse_command: Callable[[list[str]], argparse.Namespace] | None = None,
) -> int:
    """The campaign commands' body; returns the exit status (0 all ok, 2 any failed).
    ``extra`` is checked first with ``parse_command`` (see :func:`check_extra`); for process it
    becomes ``options``."""
    changed: dict = {}
    if extra:
        if parse_command is None:
            raise CampaignError(f"--extra: no parser of {command}'s options given to the campaign")
        changed = check_extra(command, extra, parse_command)
        if command == "process":
            options = {**(options or {}), **{k: changed[k] for k in PROCESS_OPTIONS if k in changed}}
            extra = ()
    recordings = find_recordings(inputs, command, list_file)
    if len(recordings) > 1:
        for dest, option in _ONE_FLIGHTS_INPUT.get(command, {}).items():
            if dest in changed:
                raise CampaignError(
                    f"--extra: {option} is one flight's input, and each of the {len(recordings)} "
                    f"recordings would use it (run windcomp {command} on that flight alone)"
                )
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise CampaignError(f"{out_dir}: exists and is not a directory")
    os.makedirs(out_dir, exist_ok=True)
    job_list = make_jobs(command, recordings, out_dir, config, extra, options)
    if not quiet:
        print(f"campaign {command}: {len(job_list)} recording(s) -> {out_dir}", file=sys.stderr)

    def progress(row, done, total):
        if not quiet:
            print(f"  [{done}/{total}] {format_row(row)}", file=sys.stderr, flush=True)

    summary = run_campaign(job_list, jobs, scheduler, progress, run_command)
    with open(os.path.join(out_dir, "campaign.json"), "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=1)
    print_summary(summary)
    for row in summary["flights"]:
        if row["status"] != "ok":
            print(f"windcomp {command}: error: {row['input']}: {row['message']}", file=sys.stderr)
    return 2 if summary["failed"] else 0


def add_campaign_options(p: argparse.ArgumentParser) -> None:
    """The options every campaign takes (also `windcomp process`'s)."""
    p.add_argument("--list", metavar="FILE", help="a file naming recordings, one a line")
    p.add_argument(
        "--jobs", type=int, default=None, help="worker processes for several recordings (default: one a core)"
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the recordings on this Dask distributed scheduler (tcp://HOST:PORT)",
    )
