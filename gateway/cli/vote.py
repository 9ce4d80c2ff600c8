"""``quadvote vote``: the voter on a cycle-by-cycle CSV (NOTES.md formats)."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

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


def _read_input(name: str):
    from gateway.csvio import read_inputs

    if name == "-":
        return read_inputs(sys.stdin, "<stdin>")
    try:
        with open(name, encoding="utf-8", newline="") as f:
            return read_inputs(f, name)
    except OSError as exc:
        raise InputError(f"{name}: cannot read: {exc.strerror or exc}") from None


def _write_output(name: str, text: str) -> None:
    """Write in one go; a file is replaced atomically, never left half-written."""
    if name == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    target = Path(name)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent or ".")
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, target)
    except OSError as exc:
        raise InputError(f"{name}: cannot write: {exc.strerror or exc}") from None


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from gateway.csvio import output_rows
    from gateway.voter import VoterBank, load_params

    params = load_params(args.params)
    inputs = _read_input(args.input)
    if len(inputs) >= 3:
        step = float(np.median(np.diff(inputs.t)))
        period = 1.0 / params.rate_hz
        if step > 0 and abs(step - period) > 0.01 * period:
            print(
                f"warning: {args.input}: t steps by {step:g} s but rate_hz is "
                f"{params.rate_hz:g} (one row is one cycle of {period:g} s)",
                file=sys.stderr,
            )
    bank = VoterBank(params)
    outputs = bank.run(inputs.values, inputs.validities, inputs.reset)
    _write_output(args.output, "".join(output_rows(inputs.t, outputs)))
    return 0
