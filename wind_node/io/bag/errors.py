"""The exceptions of the bag package (ValueError: the CLI prints them as one line, exit 2)."""

from __future__ import annotations


class BagError(ValueError):
    """A bag that cannot be read or written as asked; the message is one line for the CLI."""


class BagWriteError(BagError):
    """Writing a bag failed (full disk, I/O error): the file keeps its whole chunks and no
    more is written; ``windcomp recover`` completes it."""


class MetadataError(BagError):
    """A bag's ``metadata.yaml`` that cannot be read or is no rosbag2 metadata (``windcomp
    recover`` rewrites it from the MCAP files)."""
