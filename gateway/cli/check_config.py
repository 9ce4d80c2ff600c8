"""``quadvote check-config FILE``: validate a gateway config against its DBC.

Prints every error and warning (``error: FILE: KEY: reason``) to stderr and a
one-line summary to stdout when the config is fine. Exit 0 when fine, 1 when
there are warnings under ``--strict``, 2 on any error.
"""

from __future__ import annotations

import argparse
import sys

HELP = "validate a gateway config (and its DBC): messages, signals, scales, ids, rates"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", metavar="FILE", help="gateway config (YAML)")
    parser.add_argument(
        "--strict", action="store_true", help="treat warnings as errors (exit status 1)"
    )


def run(args: argparse.Namespace) -> int:
    from gateway.config import load_config
    from gateway.dbc import check, format_id, load_dbc

    config = load_config(args.config)
    db = load_dbc(config.dbc)
    report = check(config, db)
    for p in report.errors:
        print(f"error: {report.line(p)}", file=sys.stderr)
    for p in report.warnings:
        print(f"warning: {report.line(p)}", file=sys.stderr)
    if report.errors:
        n = len(report.errors)
        print(f"error: {config.source}: {n} error{'s' * (n != 1)}", file=sys.stderr)
        return 2
    sensors = {s.message for v in config.variables for s in v.sensors}
    status = ""
    if config.status is not None:
        msg = db.get_message_by_name(config.status.message)
        status = f", status {msg.name} ({format_id(msg)})"
    warn = f", {len(report.warnings)} warning(s)" if report.warnings else ""
    print(
        f"{config.source}: OK: {len(config.variables)} variable(s) "
        f"({', '.join(v.name for v in config.variables)}), {len(sensors)} input frames"
        f"{status}, {config.bus.interface} {config.bus.channel}"
        f"{' FD' if config.bus.fd else ''}, {config.rate_hz:g} Hz {config.mode} mode{warn}"
    )
    if report.warnings and args.strict:
        return 1
    return 0
