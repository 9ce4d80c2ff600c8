"""``quadvote simulate``: a fault-injection scenario as a log of sensor frames.

The frames are encoded through the gateway config's DBC, exactly as the sensors
would send them; beside the log go its ground truth (``OUT.truth.csv``: per cycle
and variable, the true value, what each sensor measured, sent and flagged, and the
active faults) and the list of faults (``OUT.faults.json``). Formats: docs/replay.md.
"""

from __future__ import annotations

import argparse
import sys

from gateway.cli.argtypes import add_progress

HELP = "write the sensor frames of a fault-injection scenario as a BLF, ASC or candump log"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", metavar="SCENARIO.yaml", help="the scenario file")
    parser.add_argument("-c", "--config", required=True, metavar="CONFIG", help="gateway YAML")
    parser.add_argument(
        "-o", "--output", required=True, metavar="OUT.blf|.asc|.log", help="the log to write"
    )
    parser.add_argument(
        "--format", choices=("blf", "asc", "log"), help="log format (default: from the suffix)"
    )
    parser.add_argument(
        "--no-truth", action="store_true", help="write the log only, no ground truth files"
    )
    add_progress(parser)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gateway.daemon.builder import load
    from gateway.errors import InputError
    from gateway.files.logs.write import WRITE_FORMATS, refuse_inputs
    from gateway.tools.simulate import Simulation, load_scenario, truth_paths, write_simulation

    fmt = args.format
    if fmt is None:
        suffix = Path(args.output).suffix.lower()
        fmt = next((f for f, s in WRITE_FORMATS.items() if s == suffix), None)
        if fmt is None:
            raise InputError(
                f"{args.output}: cannot tell the format from {suffix or 'no suffix'!r}; "
                "use .blf, .asc or .log, or --format"
            )
    gw = load(args.config)
    config, db = gw.config, gw.db
    from gateway.tools.progress import Progress

    sim = Simulation(load_scenario(args.scenario), config, db)
    csv_path, json_path = truth_paths(args.output)
    outputs = [args.output] if args.no_truth else [args.output, csv_path, json_path]
    refuse_inputs(outputs, [args.scenario, *config.files])
    bar = Progress(args.progress, sim.n_cycles, unit=" cycles", desc="simulate")
    try:
        frames = write_simulation(sim, args.output, fmt, truth=not args.no_truth, progress=bar.to)
    finally:
        bar.close()
    print(
        f"{args.output}: {frames} frames, {sim.n_cycles} cycles at {sim.rate_hz:g} Hz"
        + ("" if args.no_truth else f"; ground truth in {csv_path} and {json_path}"),
        file=sys.stderr,
    )
    return 0
