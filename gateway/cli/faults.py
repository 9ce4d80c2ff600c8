"""``quadvote faults``: list the maintenance record as an aligned table on stdout."""

from __future__ import annotations

import argparse
import sys

HELP = "list the maintenance record: faults declared/cleared, resets, starts, stops, reloads"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--db", metavar="PATH", help="the record (SQLite file)")
    src.add_argument("-c", "--config", metavar="CONFIG", help="take the record path from a config")
    parser.add_argument(
        "--since",
        metavar="WHEN",
        help="ISO 8601 time (UTC if no zone) or a duration ago: 10m, 2h, 1d",
    )
    parser.add_argument("--variable", metavar="NAME", help="only this variable's events")


def run(args: argparse.Namespace) -> int:
    from gateway.errors import ConfigError
    from gateway.record import format_table, parse_since, read_events

    if args.config is not None:
        from gateway.config import load_config

        config = load_config(args.config)
        if config.record is None:
            raise ConfigError(f"{config.source}: record: not set, so there is no record to list")
        path = config.record
    else:
        path = args.db
    since = parse_since(args.since) if args.since else None
    rows = read_events(path, since=since, variable=args.variable)
    for line in format_table(rows):
        print(line)
    print(f"{len(rows)} entr{'y' if len(rows) == 1 else 'ies'} in {path}", file=sys.stderr)
    return 0
