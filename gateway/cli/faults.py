"""``quadvote faults``: list the maintenance record as an aligned table on stdout.

``-c CONFIG`` finds the record where the gateway on that config writes it
(:func:`gateway.files.record.record_path`, the same function the daemon uses, so a
config under ``/etc/quadvote`` leads to the unit's ``/var/lib/quadvote``).
Times are UTC wall times in ISO 8601; ``--monotonic`` adds the gateway's
monotonic cycle time, which lines events up within one run.
"""

from __future__ import annotations

import argparse
import sys

HELP = "list the maintenance record: faults declared/cleared, resets, starts, stops, reloads"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--db", metavar="PATH", help="the record (SQLite file)")
    src.add_argument(
        "-c",
        "--config",
        metavar="CONFIG",
        help="the record of the gateway on this config (as `quadvote run -c CONFIG` finds it)",
    )
    parser.add_argument(
        "--since",
        metavar="WHEN",
        help="an ISO 8601 date or time (UTC if no zone: 2024-05-01, 2024-05-01T10:00) "
        "or a duration ago: 10m, 2h, 1d, 3w",
    )
    parser.add_argument("--variable", metavar="NAME", help="only this variable's events")
    parser.add_argument(
        "--instance", metavar="NAME", help="only the rows of this gateway instance (config name)"
    )
    parser.add_argument(
        "--monotonic",
        action="store_true",
        help="add the T (s) column: the gateway's monotonic cycle time",
    )


def run(args: argparse.Namespace) -> int:
    from gateway.errors import ConfigError
    from gateway.files.record import format_table, parse_since, read_events, record_path

    if args.config is not None:
        from gateway.files.config import load_config

        config = load_config(args.config)
        path = record_path(config)
        if path is None:
            raise ConfigError(f"{config.source}: record: not set, so there is no record to list")
    else:
        path = args.db
    since = parse_since(args.since) if args.since else None
    rows = read_events(path, since=since, variable=args.variable, instance=args.instance)
    for line in format_table(rows, monotonic=args.monotonic):
        print(line)
    print(f"{len(rows)} entr{'y' if len(rows) == 1 else 'ies'} in {path}", file=sys.stderr)
    return 0
