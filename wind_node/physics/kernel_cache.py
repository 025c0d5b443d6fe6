"""What a live node needs to know of the compiled kernel (``kernel.py``) before importing numba:
whether numba's cache can hold it at all, the child process that builds the cache, and which
estimator path serves. No numba here: on a fresh install numba's import (~0.5 s of CPU) would
serve nothing in that run (the kernel is compiled by a child, numpy serves), so a live node
imports ``kernel`` only when a cache may be there."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from types import ModuleType

KERNEL_MODULE = __name__.rsplit(".", 1)[0] + ".kernel"
_SOURCE_DIR = os.path.dirname(os.path.abspath(__file__))
_background: list = []  # the cache-building child, once a process


def loaded() -> ModuleType | None:
    """The kernel module when this process has imported it, else None (never imports it)."""
    return sys.modules.get(KERNEL_MODULE)


def warm(part: str = "is_warm") -> bool:
    """Whether the kernel module is imported and ``part`` of it loaded: ``"is_warm"`` (the batch
    kernel), ``"scan_warm"`` (the live scan), ``"covariance_warm"`` (the one-sample covariance);
    the kernel's own functions of those names. Never imports it (numba)."""
    module = loaded()
    return module is not None and getattr(module, part)()


def surely_uncompiled() -> bool:
    """True only when numba's cache certainly holds no compiled kernel: numba is installed and
    its JIT on, and no ``kernel.*.nbi`` index is where numba keeps this source's cache (under
    ``NUMBA_CACHE_DIR`` when set, else in the writable ``__pycache__`` beside the source).
    False whenever unsure (another cache locator, an unreadable directory): the caller then
    imports the kernel and asks numba itself."""
    if loaded() is not None or importlib.util.find_spec("numba") is None:
        return False
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return False
    root = os.environ.get("NUMBA_CACHE_DIR")
    try:
        if root:
            if not os.path.isdir(root):
                return True
            return not any(_indexes(files) for _, _, files in os.walk(root))
        if not os.access(_SOURCE_DIR, os.W_OK):  # numba would use a user-wide directory
            return False
        cache = os.path.join(_SOURCE_DIR, "__pycache__")
        return not os.path.isdir(cache) or not _indexes(os.listdir(cache))
    except OSError:
        return False


def _indexes(names: list[str]) -> bool:
    return any(n.startswith("kernel.") and n.endswith(".nbi") for n in names)


def start_compile() -> subprocess.Popen | None:
    """Start (once a process) the child that compiles the kernel into numba's cache, at nice +10
    (its ~30 s of a core yield to the graph's threads); returns it, or None when it did not start
    or was started before."""
    if _background:
        return None
    root = os.path.dirname(os.path.dirname(_SOURCE_DIR))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
    code = "import os; os.nice(10); from wind_node.physics import kernel; kernel.warm_up()"
    try:
        child = subprocess.Popen(
            [sys.executable, "-c", code],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except OSError:
        return None
    _background.append(child)
    return child


def compile_status() -> str | None:
    """The compile child's state as /diagnostics says it, or None when none was started."""
    if not _background:
        return None
    if _background[0].poll() is None:
        return "numpy (kernel compiling in a child process)"
    if _background[0].returncode == 0:
        return "numpy (kernel compiled: used from the next start)"
    return f"numpy (kernel compile failed, status {_background[0].returncode})"


def serving() -> str:
    """Which estimator path a live node's scan takes (``kernel.serving`` once the kernel module is
    imported; before, the compile child's state or 'numpy')."""
    module = loaded()
    if module is not None:
        return module.serving()
    return compile_status() or "numpy"


__all__ = [
    "loaded",
    "warm",
    "surely_uncompiled",
    "start_compile",
    "compile_status",
    "serving",
    "KERNEL_MODULE",
]
