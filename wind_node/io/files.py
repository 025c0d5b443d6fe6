"""Writing a small output file whole or not at all."""

from __future__ import annotations

import os


def replace_atomically(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it (fsync'd) and a rename, so
    that a full disk or a kill leaves the old file (or none), never a cut one; the temporary is
    removed when the write fails (OSError raised as it came)."""
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_text_atomically(path: str | os.PathLike, text: str) -> None:
    """:func:`replace_atomically` for a command's output: ValueError naming the path (one line)
    when it cannot be written."""
    try:
        replace_atomically(path, text)
    except OSError as exc:
        raise ValueError(
            f"{os.fspath(path)}: cannot write ({exc.strerror or exc}); nothing written"
        ) from None
