"""``windcomp info BAG``: what a recording holds (the ``ros2 bag info`` equivalent)."""

from __future__ import annotations

import argparse
import json
import sys

from wind_node.io.bag.errors import BagError
from wind_node.io.bag.info import format_info
from wind_node.io.bag.reader import bag_info


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp info``."""
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--json', action='store_true', help='print the summary as JSON')


def main(args: argparse.Namespace) -> int:
    """Print the summary of ``args.bag``; exit status 0, or 2 with a one-line reason on
    stderr."""
    try:
        info = bag_info(args.bag)
    except (BagError, OSError) as exc:
        print(f'windcomp info: error: {str(exc).splitlines()[0]}', file=sys.stderr)
        return 2
    print(json.dumps(info, indent=1) if args.json else format_info(info))
    return 0
