"""``quadvote replay``: recorded logs through the gateway's own path, in log time.

The same decode, stepping core, bank step and encode as ``quadvote run``, with the
log's timestamps as the clock: no sleeping, two replays byte-identical. Outputs and
policies: docs/replay.md. The summary goes to stdout, warnings to stderr.
"""

from __future__ import annotations

import argparse
import sys

from gateway.cli.argtypes import add_progress
from gateway.cli.argtypes import seconds as _seconds

HELP = "replay recorded CAN logs through the gateway (log time) and write what it voted"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", metavar="LOG", help="log file(s), merged in time order")
    parser.add_argument("-c", "--config", required=True, metavar="CONFIG", help="gateway YAML")
    parser.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output directory")
    parser.add_argument(
        "--mode", choices=("timer", "frame"), help="stepping mode (default: config's)"
    )
    parser.add_argument(
        "--format", choices=("blf", "asc", "log"), help="output log format (default: the input's)"
    )
    parser.add_argument("--channel", metavar="C", help="the channel of a multi-channel log")
    parser.add_argument(
        "--start", type=_seconds, metavar="S", help="from S s after the first frame"
    )
    parser.add_argument(
        "--stop", type=_seconds, metavar="S", help="until S s after the first frame"
    )
    parser.add_argument("--plot", action="store_true", help="draw the paper's figures as PNG")
    parser.add_argument("--record", metavar="DB", help="append the fault events to this record")
    add_progress(parser)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gateway.daemon.builder import load
    from gateway.files.logs import read_logs
    from gateway.tools.replay import _utc, output_stem, replay

    gateway = load(args.config, mode=args.mode)
    logs = read_logs(args.logs, channel=args.channel, start=args.start, stop=args.stop)
    trace = None
    plotting = False
    if args.plot:
        from gateway.tools import plot

        plotting = plot.available()
        if plotting:
            trace = plot.InputTrace([v.name for v in gateway.config.variables])
        else:
            print(
                "note: --plot needs matplotlib (pip install 'quadvote[plot]'); "
                "everything else is written",
                file=sys.stderr,
            )
    record = None
    if args.record:
        import time

        from gateway.files.record import Record, instance_name

        # the clock of the log's times: a dated log's events get the log's time as wall time
        record = Record(args.record, instance_name(gateway.config), clock=time.time)
    # after 1990 (and before the year 10000): seconds since 1970, not a log of offsets
    dated = _utc(logs.origin) is not None
    try:
        if record is not None:
            record.log(
                "replay",
                f"start: {', '.join(Path(p).name for p in args.logs)}",
                t=logs.origin if dated else None,
            )
        summary = replay(
            gateway,
            logs,
            args.output,
            log_names=args.logs,
            fmt=args.format,
            record=record,
            progress=args.progress,
            trace=trace,
        )
        if record is not None:
            record.log(
                "replay",
                f"end: {', '.join(Path(p).name for p in args.logs)}: {summary.cycles} cycles, "
                f"{summary.events} events",
                t=logs.origin + summary.cycles * gateway.settings.period_s if dated else None,
            )
    finally:
        if record is not None:
            record.close()
    if plotting and trace is not None:
        from gateway.tools.plot import plot_variable

        stem = Path(args.output) / output_stem(args.logs)
        for v, name in enumerate(trace.names):
            x, t = trace.of(v)
            plot_variable(summary.outputs[f"csv:{name}"], stem, name, x, t)
    for line in summary.lines():
        (sys.stderr if line.startswith("warning:") else sys.stdout).write(line + "\n")
    return 0
