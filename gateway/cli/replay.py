"""``quadvote replay``: recorded logs through the gateway's own path, in log time.

The same decode, stepping core, bank step and encode as ``quadvote run``, with the
log's timestamps as the clock: no sleeping, two replays byte-identical. Outputs and
policies: docs/replay.md. The summary goes to stdout, warnings to stderr.

With ``--each``, ``--workers N`` or ``--scheduler ADDRESS`` the logs are a fleet: each
is replayed on its own into OUTDIR/NAME, in this process or on Dask, with ``fleet.csv``
beside them (docs/fleet.md); exit status 1 when some log failed.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from gateway.cli.argtypes import add_gaps, add_progress, capped_workers, times, whole
from gateway.cli.argtypes import seconds as _seconds

if TYPE_CHECKING:
    from gateway.tools.replay import ReplayOptions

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
    add_gaps(parser)
    parser.add_argument(
        "--reset-at",
        type=times,
        action="extend",
        metavar="T[,T...]",
        help="apply a Reset at these times (s from the first frame) through the Reset gate, "
        "as quadvote reset does live",
    )
    parser.add_argument(
        "--reset-variable",
        dest="reset_variables",
        action="append",
        metavar="V",
        help="the --reset-at Resets for this variable only (repeat it; default: every one "
        "the local source may reset)",
    )
    parser.add_argument(
        "--keep-own-frames",
        action="store_true",
        help="keep input frames with the gateway's own output, status and health ids in the "
        "output log (default: left out and counted)",
    )
    parser.add_argument(
        "--plot", action="store_true", help="draw the paper's figures, one PNG per variable"
    )
    parser.add_argument("--record", metavar="DB", help="append the fault events to this record")
    parser.add_argument(
        "--per-frame",
        action="store_true",
        help="replay frame by frame, not on the columnar path (docs/replay.md)",
    )
    add_progress(parser)
    # -- the fleet (docs/fleet.md): each log on its own, here or on Dask -------------------
    parser.add_argument(
        "--each",
        action="store_true",
        help="replay each log on its own into OUTDIR/NAME, with OUTDIR/fleet.csv",
    )
    cluster = parser.add_mutually_exclusive_group()
    cluster.add_argument(
        "--workers", type=whole(1), metavar="N", help="--each on a Dask LocalCluster of N processes"
    )
    cluster.add_argument(
        "--scheduler", metavar="ADDRESS", help="--each on the Dask cluster at ADDRESS (tcp://...)"
    )


def run(args: argparse.Namespace) -> int:
    if args.each or args.workers is not None or args.scheduler is not None:
        return run_fleet(args)
    from pathlib import Path

    from gateway.daemon.builder import load
    from gateway.files.config.buses import log_channel_map
    from gateway.files.logs import read_logs
    from gateway.tools.replay import _utc, output_stem, replay

    gateway = load(args.config, mode=args.mode)
    logs = read_logs(
        args.logs,
        channel=args.channel,
        start=args.start,
        stop=args.stop,
        buses=log_channel_map(gateway.config.buses),  # redundant buses: channel -> bus
    )
    options = _options(args)
    plotting = False
    if args.plot:
        from gateway.tools import plot

        plotting = plot.available()
        if not plotting:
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
            options=options,
            columnar=False if args.per_frame else None,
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
    if plotting:
        from gateway.tools.plot import plot_replay

        stem = Path(args.output) / output_stem(args.logs)
        for k, png in enumerate(plot_replay(summary, stem, gateway.config, gateway.db)):
            summary.outputs[f"plot:{k}"] = str(png)
    for line in summary.lines():
        (sys.stderr if line.startswith("warning:") else sys.stdout).write(line + "\n")
    return 0


def _options(args: argparse.Namespace) -> ReplayOptions:
    """The options beyond the gateway's own path, the same for one log and for a fleet."""
    from gateway.tools.replay import ReplayOptions

    return ReplayOptions(
        max_gap=args.max_gap,
        carry_state=args.carry_state,
        reset_at=tuple(args.reset_at or ()),
        reset_variables=tuple(args.reset_variables) if args.reset_variables else None,
        keep_own_frames=args.keep_own_frames,
    )


def run_fleet(args: argparse.Namespace) -> int:
    """The logs as a fleet: a line per log as it ends, the failures on stderr."""
    from gateway.errors import InputError
    from gateway.tools.replay_fleet import LogOutcome, fleet

    if args.record:
        raise InputError(
            "--record: a fleet's logs are replayed apart (on Dask, by other processes); "
            "replay them one at a time to append their events to a record"
        )
    plot = args.plot
    if plot:
        from gateway.tools import plot as figures

        if not figures.available():
            print("note: --plot needs matplotlib (pip install 'quadvote[plot]'); "
                  "everything else is written", file=sys.stderr)  # fmt: skip
            plot = False

    def done(o: LogOutcome) -> None:
        if o.error is not None:
            reason = o.error if o.error.startswith(o.unit.path) else f"{o.unit.path}: {o.error}"
            print(f"error: {reason}", file=sys.stderr)
            return
        s = o.summary or {}
        below = sum((s.get("quality_below_4_s") or {}).values())
        print(f"{o.unit.name}: {s.get('cycles', 0)} cycles, {s.get('frames_in', 0)} frames "
              f"in, {s.get('events', 0)} fault events, {below:.2f} s below quality 4")  # fmt: skip

    result = fleet(
        args.config,
        args.logs,
        args.output,
        mode=args.mode,
        fmt=args.format,
        channel=args.channel,
        start=args.start,
        stop=args.stop,
        plot=plot,
        workers=capped_workers(args.workers, args.scheduler),
        scheduler=args.scheduler,
        progress=args.progress,
        on_done=done,
        columnar=False if args.per_frame else None,
        options=_options(args),
    )
    n, failed = len(result.outcomes), len(result.failed)
    print(f"replayed {n - failed} of {n} logs in {result.seconds:.1f} s: "
          f"{result.outputs['fleet']}")  # fmt: skip
    if failed:
        print(f"error: {failed} of {n} logs failed; fleet.csv gives the reasons", file=sys.stderr)
        return 1
    return 0
