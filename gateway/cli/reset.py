"""``quadvote reset``: ask a running gateway to Reset its voters, through its local socket.

The gateway decides, with the same policy as a Reset from the bus (rate limit,
inhibit conditions; docs/config.md), and answers per variable: applied, or
refused and why. Both are recorded with the asker as the source
(``local:uid=1000(alice),pid=4242``). Exit status 0 when every variable asked
for was reset, 1 when any was refused, 2 when the gateway could not be asked.
"""

from __future__ import annotations

import argparse
import json

from gateway.cli.argtypes import positive_seconds

HELP = "ask the running gateway to Reset its voters (all, or --variable NAME ...)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "-c", "--config", metavar="CONFIG", help="the gateway's config: its socket from it"
    )
    where.add_argument("--socket", metavar="PATH", help="the gateway's local Reset socket")
    parser.add_argument(
        "--variable",
        dest="variables",
        metavar="NAME",
        nargs="+",
        action="extend",
        help="reset these variables only (default: every one the local source may reset)",
    )
    parser.add_argument(
        "--timeout",
        type=positive_seconds,
        default=10.0,
        metavar="S",
        help="wait this long for the answer (default 10 s)",
    )
    parser.add_argument("--json", action="store_true", help="print the gateway's answer as JSON")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gateway.daemon.reset_socket import ask, socket_path
    from gateway.errors import LocalResetError

    if args.config is not None:
        from gateway.files.config import load_config

        config = load_config(args.config)
        path = socket_path(config)
        if path is None:
            local = config.reset_policy.local
            why = (
                f"{local.key} is off"
                if not local.enabled
                else f"it has no {local.key}.socket, no record and no runtime directory"
            )
            raise LocalResetError(f"{args.config}: this gateway takes no local Reset: {why}")
    else:
        path = Path(args.socket)
    answer = ask(path, args.variables, timeout=args.timeout)
    if args.json:
        print(json.dumps(answer, indent=1))
    if "error" in answer:
        raise LocalResetError(f"{answer.get('instance', path)}: {answer['error']}")
    refused = 0
    for d in answer["decisions"]:
        if d["applied"]:
            line = f"{d['variable']}: applied"
        else:
            refused += 1
            line = f"{d['variable']}: refused: {d['reason']}"
        if not args.json:
            print(line)
    return 1 if refused else 0
