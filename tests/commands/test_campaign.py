"""Campaigns: `windcomp process` / `windcomp campaign` over a folder or a list of recordings, in
parallel (a local process pool, and Dask's distributed scheduler on a LocalCluster at 127.0.0.1)."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from msgs_adapters.convert import columns_to_air
from wind_node.analysis.campaign import find_recordings, make_jobs, run_campaign
from wind_node.analysis.sim import get_scenario, load_truth, simulate
from wind_node.analysis.sim.recording import write_simulation
from wind_node.io.bag import read_bag

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def windcomp(*args, **kw):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "wind_node", *args], capture_output=True, text=True, env=env, **kw
    )


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """A folder of two simulated flights (own installation files), one file that is no bag, one
    recording without INS: the bad ones must be reported while the good ones are processed."""
    d = tmp_path_factory.mktemp("archive")
    flights = {}
    for name, seed in (("flight_a", 1), ("flight_b", 2)):
        res = simulate(
            get_scenario(
                "demo",
                seed=seed,
                duration_scale=0.15,
                noise=False,
                rates={"temperature": 100.0, "humidity": 100.0},
            )
        )
        write_simulation(res, str(d / "campaign" / name))
        flights[name] = load_truth(str(d / "campaign" / name))
    (d / "campaign" / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(4000))
    res = simulate(get_scenario("demo", seed=3, duration_scale=0.05, noise=False))
    res.streams.pop("attitude")
    write_simulation(res, str(d / "campaign" / "no_ins"))
    return d, flights


def test_folder_discovery_names_every_recording(archive):
    d, _ = archive
    found = dict(find_recordings([str(d / "campaign")]))
    assert sorted(found) == ["broken", "flight_a", "flight_b", "no_ins"]
    assert found["flight_a"] == str(d / "campaign" / "flight_a" / "recording")
    jobs = {j["name"]: j for j in make_jobs("process", found.items(), str(d / "o"))}
    assert jobs["flight_b"]["config"] == str(d / "campaign" / "flight_b" / "installation.yaml")
    assert jobs["broken"]["config"] is None  # no installation beside it: that flight fails alone


def test_process_folder_in_parallel_reports_the_bad_and_processes_the_rest(archive, tmp_path):
    d, truths = archive
    out = tmp_path / "out"
    r = windcomp("process", str(d / "campaign"), "--out", str(out), "--jobs", "2")
    assert r.returncode == 2, r.stderr  # some flights failed
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("windcomp process: error:")]
    assert (
        len(errors) == 2
        and any("broken.mcap" in e for e in errors)
        and any("no_ins" in e and "/ins/imu" in e for e in errors)
    ), r.stderr
    assert "Traceback" not in r.stderr
    summary = json.loads((out / "campaign.json").read_text())
    status = {f["name"]: f["status"] for f in summary["flights"]}
    assert status == {"broken": "failed", "flight_a": "ok", "flight_b": "ok", "no_ins": "failed"}
    assert len({f["worker_pid"] for f in summary["flights"] if "worker_pid" in f}) == 2  # both cores
    recorded = 0.0
    for name, truth in truths.items():
        air = columns_to_air(read_bag(str(out / name)))
        t = truth.truth["t"]
        recorded += t[-1] - t[0]
        assert len(air["t"]) == len(t)  # every probe sample of the simulation, nothing lost
        ok = np.isfinite(air["u"])
        assert ok.mean() > 0.95
        assert np.max(np.abs(air["u"][ok] - truth.truth["u"][ok])) < 1e-3  # the true wind
        row = next(f for f in summary["flights"] if f["name"] == name)
        assert row["samples"] == len(t)
    assert summary["recorded_s"] == pytest.approx(recorded, rel=1e-3)
    assert summary["real_time_factor"] == pytest.approx(recorded / summary["wall_s"], rel=1e-6)
    assert "aggregate:" in r.stdout and "x real time" in r.stdout


def test_campaign_output_is_the_single_run_bit_for_bit(archive, tmp_path):
    d, _ = archive
    rec = str(d / "campaign" / "flight_a" / "recording")
    cfg = str(d / "campaign" / "flight_a" / "installation.yaml")
    lst = tmp_path / "flights.txt"
    lst.write_text(f"# one flight\n{rec}\n")
    r = windcomp("process", "--list", str(lst), "--config", cfg, "--out", str(tmp_path / "c"), "--quiet")
    assert r.returncode == 0, r.stderr
    r = windcomp("process", rec, "--config", cfg, "--out", str(tmp_path / "single"), "--quiet")
    assert r.returncode == 0, r.stderr
    a, b = read_bag(str(tmp_path / "c" / "flight_a")), read_bag(str(tmp_path / "single"))
    assert sorted(a) == sorted(b)
    for topic in a:
        for k in a[topic]:
            np.testing.assert_array_equal(a[topic][k], b[topic][k], err_msg=f"{topic} {k}")


def test_missing_recording_in_a_list_fails_alone(archive, tmp_path):
    d, _ = archive
    r = windcomp(
        "process",
        str(d / "campaign" / "flight_b" / "recording"),
        str(tmp_path / "nope"),
        "--config",
        str(d / "campaign" / "flight_b" / "installation.yaml"),
        "--out",
        str(tmp_path / "o"),
        "--jobs",
        "1",
        "--quiet",
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"windcomp process: error: {tmp_path / 'nope'}: no such recording"
    ]
    assert (tmp_path / "o" / "flight_b" / "metadata.yaml").exists()


def test_campaign_diagnose_on_two_flights(archive, tmp_path):
    """Noiseless flights with their true installation: nothing named, nothing unexplained, and
    each report about its own flight (its mean vertical wind that flight's, in the truth)."""
    d, truths = archive
    r = windcomp(
        "campaign",
        "diagnose",
        str(d / "campaign" / "flight_a"),
        str(d / "campaign" / "flight_b"),
        "--out",
        str(tmp_path / "diag"),
        "--extra",
        "--no-plots --folds 2",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    w = {name: float(np.mean(t.truth["w"])) for name, t in truths.items()}
    tol = 0.04  # m/s; the flights' turbulence gives them means 0.13 apart
    assert abs(w["flight_a"] - w["flight_b"]) > 2 * tol, w  # else the check below tells nothing
    for name in ("flight_a", "flight_b"):
        rep = json.loads((tmp_path / "diag" / name / "report.json").read_text())
        assert rep["explanations"] == [] and rep["unexplained"] is False, (name, rep["explanations"])
        assert rep["recording"].endswith(os.path.join(name, "recording")), rep["recording"]  # which flight
        got = rep["nuisances"]["mean_vertical_wind"]["mean"]
        assert abs(got - w[name]) < tol, (name, got, w)


def test_dask_local_cluster(archive, tmp_path):
    distributed = pytest.importorskip("distributed")
    d, truths = archive
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        protocol="tcp",
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        recs = find_recordings([str(d / "campaign")])
        jobs = make_jobs("process", recs, str(tmp_path / "dask"))
        seen = []
        summary = run_campaign(
            jobs,
            scheduler=cluster.scheduler_address,
            progress=lambda row, k, n: seen.append((row["name"], k, n)),
        )
    assert sorted(s[0] for s in seen) == sorted(n for n, _ in recs) and seen[-1][1:] == (4, 4)
    status = {f["name"]: f["status"] for f in summary["flights"]}
    assert status == {"broken": "failed", "flight_a": "ok", "flight_b": "ok", "no_ins": "failed"}
    for name, truth in truths.items():
        air = columns_to_air(read_bag(str(tmp_path / "dask" / name)))
        assert len(air["t"]) == len(truth.truth["t"])


def test_unreachable_scheduler_is_one_line(tmp_path, archive):
    pytest.importorskip("distributed")
    d, _ = archive
    t0 = time.monotonic()
    r = windcomp(
        "process",
        str(d / "campaign"),
        "--out",
        str(tmp_path / "o"),
        "--scheduler",
        "tcp://127.0.0.1:9",
        "--quiet",
    )
    assert r.returncode == 2
    assert r.stderr.strip() == (
        "windcomp process: error: tcp://127.0.0.1:9: cannot reach the Dask scheduler (connection refused)"
    )
    # a refused port is said at once, not after the Dask client's 10-s connect timeout
    assert time.monotonic() - t0 < 9.0


def test_process_imports_only_what_it_needs(archive, tmp_path):
    # the estimator's numpy path serves `process`: numba (0.4-2 s to import) is never loaded
    d, _ = archive
    f = d / "campaign" / "flight_a"
    code = (
        "import sys; from wind_node.cli import main; "
        f"rc = main(['process', {str(f / 'recording')!r}, '--config', {str(f / 'installation.yaml')!r}, "
        f"'--out', {str(tmp_path / 'o')!r}, '--quiet']); "
        "print(rc, 'numba' in sys.modules, 'scipy' in sys.modules)"
    )
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "0 False False"


def _one_error_line(r):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, r.stderr)
    return lines[0]


@pytest.mark.parametrize(
    "command, extra, option",
    [
        ("diagnose", "--no-plots --report {x}.json", "--report"),
        ("diagnose", "--rep={x}.json", "--report"),  # argparse's abbreviation too
        ("diagnose", "--write-config {x}.yaml", "--write-config"),
        ("diagnose", "--config {x}.yaml", "--config"),
        ("calibrate", "--out {x}.yaml", "--out"),
        ("calibrate", "--report {x}", "--report"),
    ],
)
def test_extra_cannot_move_a_flights_output(archive, tmp_path, command, extra, option):
    # the user's --report came after the campaign's and won: every flight's report went to one
    # file while campaign.json named OUTDIR/NAME/report.json, never written
    d, _ = archive
    x, out = tmp_path / "x", tmp_path / "o"
    r = windcomp(
        "campaign",
        command,
        str(d / "campaign" / "flight_a"),
        "--out",
        str(out),
        "--extra",
        extra.format(x=x),
        "--quiet",
        "--jobs",
        "1",
    )
    line = _one_error_line(r)
    assert "--extra: " + option in line, line
    assert not out.exists() and not list(tmp_path.glob("x*"))  # refused before any flight ran


@pytest.mark.parametrize(
    "command, extra, option",
    [
        ("diagnose", "--simulation {sim}", "--simulation"),
        ("calibrate", "--intervals {x}.yaml", "--intervals"),
        ("calibrate", "--ground-pressure 101000 --ground-altitude 10", "--ground-pressure"),
    ],
)
def test_one_flights_input_is_refused_for_several_flights(archive, tmp_path, command, extra, option):
    # diagnose --simulation SIM of flight_a compared flight_b with flight_a's simulation too, and
    # one flight's calibration intervals or tower fly-by reference fitted every flight with them
    d, _ = archive
    x = tmp_path / "x"
    (tmp_path / "x.yaml").write_text("[{label: a, t_start: 0, t_end: 10}]\n")
    sim = d / "campaign" / "flight_a" / "recording"
    flights = [str(d / "campaign" / "flight_a"), str(d / "campaign" / "flight_b")]
    out = tmp_path / "o"
    args = ("campaign", command, *flights, "--out", str(out), "--extra", extra.format(x=x, sim=sim))
    line = _one_error_line(windcomp(*args, "--quiet", "--jobs", "1"))
    assert f"--extra: {option} is one flight's input, and each of the 2 recordings would use it" in line
    assert not out.exists()
    if command == "diagnose":  # one flight: its own input, taken
        r = windcomp(
            "campaign", command, flights[0], "--out", str(out), "--extra", f"--no-plots --simulation {sim}"
        )
        assert r.returncode == 0, r.stderr
        rep = json.loads((out / "flight_a" / "report.json").read_text())
        assert rep["explanations"] == [] and rep["unexplained"] is False


def test_process_campaign_honours_extra(archive, tmp_path):
    d, _ = archive
    flight = str(d / "campaign" / "flight_a")
    for extra, option in (("--window 0 --bogus", "--window"), ("--bogus", "--bogus"), ("--jobs 2", "--jobs")):
        r = windcomp(
            "campaign", "process", flight, "--out", str(tmp_path / "bad"), "--extra", extra, "--quiet"
        )
        line = _one_error_line(r)
        assert line.startswith("windcomp process: error: --extra: ") and option in line, line
        assert not (tmp_path / "bad").exists()
    from wind_node.io.bag import bag_info

    for compression in ("lz4", "none"):  # the default is zstd: the option is visible in the bag
        out = tmp_path / compression
        r = windcomp(
            "campaign", "process", flight, "--out", str(out), "--extra", f"--compression {compression}"
        )
        assert r.returncode == 0, r.stderr
        assert bag_info(str(out / "flight_a"))["compression"] == [compression]


def test_extra_is_checked_once_before_any_flight(archive, tmp_path):
    # a typo was one failure a flight (after each had started), with a message naming no option
    d, _ = archive
    r = windcomp(
        "campaign",
        "diagnose",
        str(d / "campaign"),
        "--out",
        str(tmp_path / "o"),
        "--extra",
        "--folds two",
        "--jobs",
        "1",
    )
    line = _one_error_line(r)
    assert line.startswith("windcomp diagnose: error: --extra: argument --folds: invalid int"), line
    assert "(see windcomp diagnose --help)" in line and not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "form", [("--extra", "--block-s=2"), ("--extra=--block-s=2",), ("--extra", "--no-plots")]
)
def test_extra_takes_a_lone_option_in_both_forms(archive, tmp_path, form):
    # `--extra "--no-plots"` (README's form) was refused by argparse: one word starting with "--"
    d, _ = archive
    out = tmp_path / "o"
    r = windcomp(
        "campaign", "diagnose", str(d / "campaign" / "flight_a"), "--out", str(out), *form, "--quiet"
    )
    assert r.returncode == 0, r.stderr
    report = out / "flight_a" / "report.json"
    row = json.loads((out / "campaign.json").read_text())["flights"][0]
    assert row["output"] == str(report)
    block_s = json.loads(report.read_text())["block_s"]
    assert block_s == pytest.approx(2.0 if "block" in form[-1] else 1.0, abs=1e-3)


@pytest.mark.parametrize(
    "content, problem",
    [
        (b"\x94I\xd1)\x8a\xbe", "not UTF-8 text"),
        (b"", "names no recordings"),
        (b"# none\n\n", "names no recordings"),
    ],
)
def test_a_bad_list_file_is_named(tmp_path, content, problem):
    lst = tmp_path / "flights.list"
    lst.write_bytes(content)
    r = windcomp("process", "--list", str(lst), "--out", str(tmp_path / "o"), "--quiet")
    line = _one_error_line(r)
    assert line.startswith(f"windcomp process: error: {lst}: ") and problem in line, line
