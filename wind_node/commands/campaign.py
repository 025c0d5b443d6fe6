"""``windcomp campaign COMMAND INPUT... --out DIR``: one command (process, diagnose, calibrate) over
many recordings, in parallel (wind_node.analysis.campaign)."""

from __future__ import annotations

import argparse
import shlex

from wind_node.analysis.campaign import (
    COMMANDS,
    CONFIG_NAME,
    CampaignError,
    add_campaign_options,
    campaign_main,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp campaign``."""
    p = parser
    p.add_argument("command", choices=COMMANDS, help="the command to run on every recording")
    p.add_argument("inputs", nargs="*", metavar="INPUT", help="recordings, or folders of them")
    p.add_argument(
        "--config",
        help=f"installation file for every flight (default: each flight's "
        f"{CONFIG_NAME} beside its recording)",
    )
    p.add_argument("--out", required=True, help="output directory (one entry a flight + campaign.json)")
    p.add_argument("--extra", default="", help="further options of the command, quoted as one string")
    add_campaign_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def main(args: argparse.Namespace) -> int:
    """Run the campaign; exit status 0 when every flight succeeded, 2 when any failed."""
    from wind_node.cli import run_captured  # diagnose and calibrate run through their command line

    if args.jobs is not None and args.jobs < 1:
        raise CampaignError(f"--jobs must be >= 1, got {args.jobs}")
    return campaign_main(
        args.command,
        args.inputs,
        args.out,
        args.config,
        args.list,
        args.jobs,
        args.scheduler,
        shlex.split(args.extra),
        quiet=args.quiet,
        run_command=run_captured,
    )
