"""Writing a small output file whole or not at all."""

from __future__ import annotations

import os


def write_text_atomically(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it and a rename, so that a
    full disk or a kill leaves the old file (or none), never a cut one; ValueError naming the
    path (one line) when it cannot be written."""
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise ValueError(f"{path}: cannot write ({exc.strerror or exc}); nothing written") from None
