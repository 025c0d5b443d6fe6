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


def _value_after(parser: argparse.ArgumentParser, option: str) -> None:
    """``OPTION VALUE`` with a VALUE such as ``--no-plots``: argparse takes a lone word starting
    with '-' for an option, so it is joined (``OPTION=VALUE``) before the parser sees it."""
    parse_known_args = parser.parse_known_args

    def parse(args=None, namespace=None):
        if args is None:
            return parse_known_args(args, namespace)
        args, out = list(args), []
        while args:
            a = args.pop(0)
            if a == "--":  # what follows is no option
                out += [a, *args]
                break
            out.append(f"{a}={args.pop(0)}" if a == option and args else a)
        return parse_known_args(out, namespace)

    parser.parse_known_args = parse  # the subcommand parser's, called by its parent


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
    p.add_argument(
        "--extra",
        default="",
        metavar='"OPTIONS"',
        help="further options of the command, quoted as one string (not those the campaign sets "
        "for each flight: --config, --out, --report, --write-config)",
    )
    _value_after(p, "--extra")
    add_campaign_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _parse_command(argv: list[str]) -> argparse.Namespace:
    from wind_node.cli import build_parser

    return build_parser(argv[0]).parse_args(argv)


def main(args: argparse.Namespace) -> int:
    """Run the campaign; exit status 0 when every flight succeeded, 2 when any failed."""
    from wind_node.cli import run_captured  # diagnose and calibrate run through their command line

    if args.jobs is not None and args.jobs < 1:
        raise CampaignError(f"--jobs must be >= 1, got {args.jobs}")
    try:
        extra = shlex.split(args.extra)
    except ValueError as exc:  # an unclosed quote: name the option
        raise CampaignError(f"--extra: {exc}") from exc
    return campaign_main(
        args.command,
        args.inputs,
        args.out,
        args.config,
        args.list,
        args.jobs,
        args.scheduler,
        extra,
        quiet=args.quiet,
        run_command=run_captured,
        parse_command=_parse_command,
    )
