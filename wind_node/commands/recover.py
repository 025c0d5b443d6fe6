"""``windcomp recover BAG``: make a recording cut off mid-write (power cut, kill) readable again
(wind_node.io.bag.recover)."""

from __future__ import annotations

import argparse
import sys

# (the package's name, not the module's: importing wind_node.io.bag.recover first would leave
# the package attribute ``recover`` the module, and ``from wind_node.io.bag import recover``
# elsewhere would get it instead of the function)
from wind_node.io.bag import recover
from wind_node.io.bag.errors import BagError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp recover``."""
    parser.add_argument('bag', help='bag directory (or .mcap file) left by a killed recorder')
    parser.add_argument(
        '--no-backup', action='store_true', help='do not keep the damaged file as <name>.mcap.orig'
    )


def main(args: argparse.Namespace) -> int:
    """Recover ``args.bag``; prints one line; exit status 0, or 2 with the reason on stderr."""
    try:
        report = recover(args.bag, keep_original=not args.no_backup)
    except (BagError, OSError) as exc:
        print(f'windcomp recover: error: {str(exc).splitlines()[0]}', file=sys.stderr)
        return 2
    print(report.line())
    return 0
