"""The built-in simulated flight of ``windcomp run`` (no port answering, or ``--simulate``), kept
between runs.

Flying the demo flight costs ~0.3-0.5 s of CPU and importing the simulator ~0.5 s (numpy; the
default flight needs no scipy since issue 16: scipy.interpolate, .spatial and .fft cost ~1.7 s
more); on a fresh install it is on the start's path. The flight is a function of the
scenario, seed, duration scale, installation and the simulator's code, so its streams and truth
are kept in one ``.npz`` named by a hash of those (and of numpy's and scipy's versions) under
``WINDCOMP_CACHE_DIR`` (default ``$XDG_CACHE_HOME/windcomp``, else ``~/.cache/windcomp``; the
``KEEP`` newest flights are kept). A miss is flown by a child process started before the graph
is built (it overlaps the graph's imports and set-up on the other core) that writes the file;
if the child fails the flight is flown in this process (its error is then the one reported).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

KEEP = 8  # flights kept in the cache folder (newest by modification time)
_SIM_DIR = Path(__file__).resolve().parents[1] / 'analysis' / 'sim'
_CODE = (*sorted(_SIM_DIR.glob('*.py')), Path(__file__).resolve().parents[1] / 'physics' / 'installation.py')


class Flight:
    """What the simulated devices take of a flight: ``streams`` {stream: {column: array}} and
    ``truth`` {column: array} (``wind_node.analysis.sim.SimResult``'s)."""

    def __init__(self, streams: dict, truth: dict) -> None:
        self.streams = streams
        self.truth = truth


def cache_dir() -> Path:
    env = os.environ.get('WINDCOMP_CACHE_DIR')
    if env:
        return Path(env)
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'windcomp'


def _versions() -> str:
    from importlib import metadata

    out = [np.__version__]
    try:
        out.append(metadata.version('scipy'))
    except metadata.PackageNotFoundError:
        out.append('-')
    return ' '.join(out)


def flight_key(scenario: str, seed: int, duration_scale: float, installation: dict) -> str:
    """Hash of everything the flight depends on."""
    h = hashlib.sha256()
    h.update(
        json.dumps(
            [scenario, int(seed), float(duration_scale), installation, _versions()],
            sort_keys=True,
            default=str,
        ).encode()
    )
    for path in _CODE:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:32]


def fly(scenario: str, seed: int, duration_scale: float, installation: dict) -> Flight:
    """The flight, simulated here (imports the simulator)."""
    from wind_node.analysis.sim import get_scenario, simulate

    cfg = get_scenario(
        scenario, seed=int(seed), duration_scale=float(duration_scale), installation=installation
    )
    res = simulate(cfg)
    return Flight(res.streams, res.truth)


def save(flight: Flight, path: Path) -> None:
    """Write ``flight`` to ``path`` (via a temporary file beside it: a reader never sees half)."""
    arrays = {f's/{s}/{k}': np.asarray(v) for s, cols in flight.streams.items() for k, v in cols.items()}
    arrays.update({f't/{k}': np.asarray(v) for k, v in flight.truth.items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix='.flight-', suffix='.npz', dir=path.parent)
    try:
        with os.fdopen(fd, 'wb') as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def load(path: Path) -> Flight | None:
    """The flight in ``path``; None when it is missing or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            streams: dict = {}
            truth: dict = {}
            for name in z.files:
                kind, _, rest = name.partition('/')
                if kind == 's':
                    s, _, k = rest.partition('/')
                    streams.setdefault(s, {})[k] = z[name]
                elif kind == 't':
                    truth[rest] = z[name]
    except (OSError, ValueError, EOFError, KeyError):
        return None
    if 'probe' not in streams:
        return None
    return Flight(streams, truth)


def _prune(folder: Path, keep: int = KEEP) -> None:
    try:
        files = sorted(folder.glob('flight-*.npz'), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in files[keep:]:
            old.unlink()
    except OSError:
        pass


class FlightSource:
    """The flight of ``(scenario, seed, duration_scale, installation)``: from the cache, or being
    flown by a child process (``start``); ``flight()`` waits for it."""

    def __init__(self, scenario: str, seed: int, duration_scale: float, installation: dict) -> None:
        self.args = (scenario, int(seed), float(duration_scale), dict(installation))
        self.path = cache_dir() / f'flight-{flight_key(*self.args)}.npz'
        self.child: subprocess.Popen | None = None
        self.cached = False
        self._tmp = None

    def start(self) -> FlightSource:
        if self.path.exists():
            self.cached = True
            return self
        out = self.path
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            if not os.access(out.parent, os.W_OK):
                raise OSError('not writable')
        except OSError:  # no cache folder: the child writes a temporary file
            self._tmp = tempfile.TemporaryDirectory(prefix='windcomp-flight-')
            out = self.path = Path(self._tmp.name) / self.path.name
        root = str(Path(__file__).resolve().parents[2])
        env = dict(
            os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get('PYTHONPATH')) if p)
        )
        try:
            self.child = subprocess.Popen(
                [
                    sys.executable,
                    '-c',
                    'import sys; from wind_node.live.flight_cache import '
                    '_child_main; sys.exit(_child_main())',
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=env,
            )
            self.child.stdin.write(json.dumps([*self.args, str(out)]).encode())
            self.child.stdin.close()
        except OSError:
            self.child = None
        return self

    def flight(self) -> Flight:
        if self.child is not None:
            self.child.wait()
            self.child = None
        got = load(self.path) if self.path.exists() else None
        if got is None:  # no cache, the child failed or the file is damaged: fly it here
            got = fly(*self.args)
            try:
                save(got, self.path)
            except OSError:
                pass
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        else:
            _prune(self.path.parent)
        return got


def _child_main() -> int:
    scenario, seed, scale, inst, out = json.loads(sys.stdin.read())
    save(fly(scenario, seed, scale, inst), Path(out))
    return 0
