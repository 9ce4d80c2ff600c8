"""``quadvote vote``: the voter on a cycle-by-cycle CSV (formats in docs/voter.md).

Rows are read, voted and written one at a time, so memory does not grow with the
file. To a file (``-o``), the output appears only when the whole input has been
voted (a temporary file renamed into place, keeping an existing file's mode): a
bad line leaves an existing output as it was. To stdout, rows are written as they
are voted, and a bad line stops the output there with exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from typing import IO, Any

from gateway.errors import InputError

HELP = "vote a cycle-by-cycle CSV (t,s1..s4,v1..v4,reset) and write the outputs as CSV"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--params", "-p", required=True, metavar="PARAMS.yaml", help="voter parameter file"
    )
    parser.add_argument("input", metavar="INPUT.csv", help="input CSV, or - for stdin")
    parser.add_argument(
        "-o", "--output", default="-", metavar="OUTPUT.csv", help="output CSV (default: stdout)"
    )


@contextlib.contextmanager
def _input_lines(name: str) -> Iterator[Any]:
    from gateway.files.csvio import text_lines

    if name == "-":
        yield text_lines(sys.stdin.buffer, "<stdin>")
        return
    from gateway.files.bounded import open_regular

    with open_regular(name, InputError, "CSV file") as f:  # not /dev/zero, not a FIFO
        yield text_lines(f, name)


@contextlib.contextmanager
def _output(name: str) -> Iterator[IO[str]]:
    from gateway.files.logs.write import atomic_output

    if name == "-":
        yield sys.stdout
        sys.stdout.flush()
        return
    with atomic_output(name) as f:
        yield f


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from gateway.files.csvio import OUTPUT_HEADER, RowCheck, format_row, iter_rows
    from gateway.files.paramfile import load_params
    from gateway.voter import VoterBank

    params = load_params(args.params)
    if args.output != "-":
        from gateway.files.logs.write import refuse_inputs

        refuse_inputs([args.output], [args.params, None if args.input == "-" else args.input])
    source = "<stdin>" if args.input == "-" else args.input
    bank = VoterBank(params)
    check = RowCheck(period=1.0 / params.rate_hz)
    values = np.empty((1, 4))
    valid = np.empty((1, 4), dtype=bool)
    reset = np.zeros(1, dtype=bool)
    with _input_lines(args.input) as lines, _output(args.output) as out:
        out.write(OUTPUT_HEADER)
        for row in iter_rows(lines, source):
            check.see(row.t, f"line {row.line}")
            values[0] = row.values
            valid[0] = row.validities
            reset[0] = row.reset
            out.write(format_row(row.t, bank.step(values, valid, reset)))
    for warning in check.warnings(source):
        print(f"warning: {warning}", file=sys.stderr)
    return 0
