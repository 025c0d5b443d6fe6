"""The one exception of the bag package."""

from __future__ import annotations


class BagError(ValueError):
    """A bag that cannot be read or written as asked; the message is one line for the CLI."""


class BagWriteError(BagError):
    """Writing a bag failed (full disk, I/O error): the file keeps its whole chunks and no
    more is written; ``windcomp recover`` completes it."""
