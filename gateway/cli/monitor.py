"""``quadvote monitor``: a live, voter-aware view of a running bench, from the bus alone.

Reads frames only (the sensors', the gateway's outputs, heartbeat, health and E2E
status frames), so it needs nothing of the daemon's process or files and works
beside a gateway on another machine on the same bus, or on a log. The terminal
view needs rich (the ``monitor`` extra); ``--json`` does not. docs/monitor.md.
"""

from __future__ import annotations

import argparse
import signal
import sys

from gateway.cli.argtypes import positive, positive_seconds, whole

HELP = "watch a running gateway from the bus: lanes, faults, split, Reset, health, events"

NO_TERMINAL = (
    "quadvote monitor needs a terminal ({what} is not one): use --once for one snapshot "
    "as text, or --json for one JSON object per refresh"
)
NO_RICH = (
    "quadvote monitor's terminal view needs rich: pip install 'quadvote[monitor]' "
    "(--json works without it)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-c", "--config", required=True, metavar="CONFIG", help="gateway YAML")
    parser.add_argument("--interface", help="python-can interface (overrides bus.interface)")
    parser.add_argument("--channel", help="channel, e.g. vcan0 (overrides bus.channel)")
    parser.add_argument(
        "--log", metavar="FILE", help="watch a recorded log instead of the bus (play's pacing)"
    )
    parser.add_argument(
        "--speed", type=positive, default=1.0, metavar="X", help="--log: X times its pace"
    )
    out = parser.add_mutually_exclusive_group()
    out.add_argument("--once", action="store_true", help="print one snapshot as text and exit")
    out.add_argument("--json", action="store_true", help="one JSON object per refresh on stdout")
    parser.add_argument(
        "--duration",
        type=positive_seconds,
        metavar="S",
        help="--once: capture S s first (default 1; a log: to its end); --json: stop after S s",
    )
    parser.add_argument(
        "--interval",
        type=positive_seconds,
        default=0.1,
        metavar="S",
        help="refresh every S s (default 0.1)",
    )
    parser.add_argument(
        "--width", type=whole(40), default=100, metavar="N", help="--once: N columns (default 100)"
    )
    parser.add_argument(
        "--socket",
        metavar="PATH",
        help="r: the gateway's local Reset socket (default: the config's)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gateway.canbus.check import load_checked
    from gateway.errors import QuadvoteError
    from gateway.files.config import load_config
    from gateway.tools.monitor.app import from_bus, from_log, run_json, run_once, run_tui
    from gateway.tools.monitor.model import Monitor

    interactive = not (args.once or args.json)
    if interactive:
        for what, stream in (("stdout", sys.stdout), ("stdin", sys.stdin)):
            if not stream.isatty():
                raise QuadvoteError(NO_TERMINAL.format(what=what))
    if not args.json:
        try:
            import rich  # noqa: F401
        except ImportError:
            raise QuadvoteError(NO_RICH) from None
    config = load_config(args.config).with_bus(args.interface, args.channel)
    db, _report = load_checked(config)
    monitor = Monitor(config, db)
    if args.log is not None:
        from gateway.files.logs import read_logs

        logs = read_logs([args.log])
        cap, source = from_log(monitor, logs, logs.origin, args.speed)
        source = f"log {Path(args.log).name} at {args.speed:g}x"
    else:
        cap, source = from_bus(monitor, config)
    signal.signal(signal.SIGTERM, lambda *_: cap.stop.set())
    try:
        if args.json:  # no screen: rich is not needed (nor imported)
            try:
                return run_json(cap, sys.stdout, args.duration, args.interval)
            except KeyboardInterrupt:
                return 0
        from gateway.tools.monitor.render import Screen

        screen = Screen(source=source, origin=monitor.start)
        if args.once:
            duration = (
                args.duration
                if args.duration is not None
                else (float("inf") if args.log is not None else 1.0)
            )
            return run_once(cap, sys.stdout, duration, screen, args.width)
        socket = Path(args.socket) if args.socket else None
        return run_tui(cap, screen, config, socket, args.interval)
    finally:
        cap.close()
        if cap.error is not None and not isinstance(cap.error, QuadvoteError):
            print(f"error: the capture stopped: {cap.error}", file=sys.stderr)
