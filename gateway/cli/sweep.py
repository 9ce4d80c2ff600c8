"""``quadvote sweep``: many voter parameter sets over recorded logs, ranked by a score.

Every set is a lane of one voter bank stepped on what the gateway's own decode and
stepping core make of each log, in log time; logs with the simulator's ground truth
beside them are scored against it. On Dask with ``--workers N`` (a LocalCluster) or
``--scheduler ADDRESS`` (a running cluster), the ``fleet`` extra. Formats and the
scoring: docs/sweep.md; the cluster: docs/fleet.md. The ranked table goes to stdout,
warnings and failures to stderr; exit status 1 when some log failed.
"""

from __future__ import annotations

import argparse
import math
import sys

from gateway.cli.argtypes import add_gaps, add_progress, capped_workers, whole
from gateway.cli.argtypes import seconds as _seconds

HELP = "try many voter parameter sets on recorded logs and rank them by a score"


_positive = whole(1)
_count = whole(0)


def _weight(text: str) -> tuple[str, float]:
    from gateway.tools.sweep.report import WEIGHTS

    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"must be NAME=VALUE (got {text!r})")
    if name not in WEIGHTS:
        raise argparse.ArgumentTypeError(f"unknown weight {name!r} (weights: {', '.join(WEIGHTS)})")
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: must be a number (got {value!r})") from None
    if not (number >= 0 and math.isfinite(number)):
        raise argparse.ArgumentTypeError(f"{name}: must be 0 or more (got {value!r})")
    return name, number


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gateway.tools.sweep.engine import BLOCK
    from gateway.tools.sweep.report import WEIGHTS
    from gateway.tools.sweep.score import DISTURBANCES, WINDOW_S

    parser.add_argument("logs", nargs="+", metavar="LOG", help="log file(s), each swept alone")
    parser.add_argument("-c", "--config", required=True, metavar="CONFIG", help="gateway YAML")
    parser.add_argument("--grid", required=True, metavar="GRID.yaml", help="the parameter sets")
    parser.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output directory")
    parser.add_argument("--variable", metavar="NAME", help="the variable to sweep (the grid's)")
    parser.add_argument("--mode", choices=("timer", "frame"), help="stepping mode (config's)")
    parser.add_argument("--channel", metavar="C", help="the channel of a multi-channel log")
    parser.add_argument("--start", type=_seconds, metavar="S", help="from S s after a log's start")
    parser.add_argument("--stop", type=_seconds, metavar="S", help="until S s after a log's start")
    parser.add_argument(
        "--weight",
        type=_weight,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a score weight (repeat it): " + ", ".join(f"{k} ({v:g})" for k, v in WEIGHTS.items()),
    )
    parser.add_argument(
        "--window",
        type=_seconds,
        default=WINDOW_S,
        metavar="S",
        help=f"a fault's detection window lasts S s past its end (default {WINDOW_S:g})",
    )
    parser.add_argument(
        "--disturbance",
        default=",".join(DISTURBANCES),
        metavar="KINDS",
        help="fault kinds that are not faults to detect, comma-separated, or 'none' "
        f"(default {','.join(DISTURBANCES)})",
    )
    parser.add_argument(
        "--top", type=_count, default=10, metavar="N", help="rows of the ranked table (0: all)"
    )
    parser.add_argument(
        "--block",
        type=_positive,
        default=BLOCK,
        metavar="N",
        help=f"parameter sets per bank (default {BLOCK}; fewer when memory is short)",
    )
    fleet = parser.add_mutually_exclusive_group()
    fleet.add_argument(
        "--workers", type=_positive, metavar="N", help="run on a Dask LocalCluster of N processes"
    )
    fleet.add_argument(
        "--scheduler", metavar="ADDRESS", help="run on the Dask cluster at ADDRESS (tcp://...)"
    )
    parser.add_argument("--plot", action="store_true", help="draw the score over two parameters")
    add_gaps(parser)
    add_progress(parser)


def run(args: argparse.Namespace) -> int:
    from gateway.errors import ConfigError
    from gateway.tools.simulate.spec import SENSOR_FAULTS, VARIABLE_FAULTS
    from gateway.tools.sweep.run import sweep
    from gateway.tools.sweep.score import Scoring

    kinds = {*SENSOR_FAULTS, *VARIABLE_FAULTS}
    disturbances: tuple[str, ...] = ()
    if args.disturbance.strip() != "none":
        disturbances = tuple(k.strip() for k in args.disturbance.split(",") if k.strip())
        for k in disturbances:
            if k not in kinds:
                raise ConfigError(
                    f"--disturbance: unknown fault kind {k!r} (kinds: {', '.join(sorted(kinds))})"
                )
    plot = args.plot
    if plot:
        from gateway.tools.sweep.plot import EXTRA, available

        if not available():
            print(f"note: --plot needs matplotlib ({EXTRA}); everything else is written",
                  file=sys.stderr)  # fmt: skip
            plot = False

    def failure(log: str, reason: str) -> None:
        print(f"error: {reason if reason.startswith(log) else f'{log}: {reason}'}",
              file=sys.stderr)  # fmt: skip

    workers = capped_workers(args.workers, args.scheduler)  # warned now, not after the sweep
    result = sweep(
        args.config,
        args.logs,
        args.grid,
        args.output,
        variable=args.variable,
        mode=args.mode,
        channel=args.channel,
        start=args.start,
        stop=args.stop,
        max_gap=args.max_gap,
        carry_state=args.carry_state,
        scoring=Scoring(window_s=args.window, disturbances=disturbances),
        weights=dict(args.weight),
        block=args.block,
        workers=workers,
        scheduler=args.scheduler,
        progress=args.progress,
        plot=plot,
        top=args.top,
        on_failure=failure,
    )
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    ok = len(args.logs) - len(result.failed)
    if ok == 0:
        print(f"error: every log failed ({len(result.failed)}); nothing to rank", file=sys.stderr)
        return 1
    from gateway.tools.sweep.report import table_lines

    rate = result.lane_cycles / result.seconds if result.seconds > 0 else 0.0
    print(
        f"swept {result.spec.n_sets} parameter sets of {result.spec.variable} over {ok} "
        f"log{'s' if ok != 1 else ''}: {result.lane_cycles:,} lane-cycles in "
        f"{result.seconds:.1f} s ({rate / 1e6:.2f} M/s)"
    )
    print("\n".join(table_lines(result.table, result.columns, result.order, args.top)))
    print(f"(* the baseline; every set and figure in {result.outputs['sets']})")
    if result.failed:
        print(
            f"error: {len(result.failed)} of {len(args.logs)} logs failed; the results are "
            f"those of the other {ok}",
            file=sys.stderr,
        )
        return 1
    return 0
