"""The cycle-by-cycle CSV formats of NOTES.md (the ``quadvote vote`` front end).

Input: a header, then one row per execution cycle, columns
``t,s1,s2,s3,s4,v1,v2,v3,v4,reset`` in any order (``v1..v4`` and ``reset`` may
be left out: then 1 and 0). Output: ``t,voted,faded,quality,valid1..4,inst1..4,
miscompare1..4,range1..4,flagged1..4,osc_possible1..4,osc1..4,split_suspected,
split_confirmed``, booleans as 0/1.

The whole input is read and checked before anything is written, so a bad
line (named with its number) never leaves a half-written output behind.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Iterator, Sequence

import numpy as np

from gateway.errors import InputError
from gateway.scenario import Scenario
from gateway.voter import VoterOutput

SIGNALS = ("s1", "s2", "s3", "s4")
VALIDITIES = ("v1", "v2", "v3", "v4")
INPUT_COLUMNS = ("t", *SIGNALS, *VALIDITIES, "reset")

PER_SIGNAL = ("valid", "inst", "miscompare", "range", "flagged", "osc_possible", "osc")
OUTPUT_COLUMNS: tuple[str, ...] = (
    "t",
    "voted",
    "faded",
    "quality",
    *(f"{name}{i}" for name in PER_SIGNAL for i in range(1, 5)),
    "split_suspected",
    "split_confirmed",
)


def _number(cell: str, column: str, where: str) -> float:
    text = cell.strip()
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{where}: column {column!r}: not a number: {cell!r}") from None


def _flag(cell: str, column: str, where: str) -> bool:
    value = _number(cell, column, where)
    if value == 1.0:
        return True
    if value == 0.0:
        return False
    raise InputError(f"{where}: column {column!r}: must be 0 or 1, got {cell!r}")


def read_inputs(lines: Iterable[str], source: str = "<input>") -> Scenario:
    """Parse the input CSV; any problem is an InputError naming ``source:line``."""
    reader = csv.reader(lines)
    try:
        header = next(reader)
    except StopIteration:
        raise InputError(f"{source}: empty file, expected a header line") from None
    except csv.Error as exc:
        raise InputError(f"{source}:1: {exc}") from None
    names = [h.strip() for h in header]
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen:
            raise InputError(f"{source}:1: column {name!r} appears twice")
        seen[name] = i
    unknown = [n for n in names if n not in INPUT_COLUMNS]
    if unknown:
        raise InputError(
            f"{source}:1: unknown column {unknown[0]!r} (expected {','.join(INPUT_COLUMNS)})"
        )
    for required in ("t", *SIGNALS):
        if required not in seen:
            raise InputError(f"{source}:1: missing column {required!r}")
    col_t = seen["t"]
    col_s = [seen[s] for s in SIGNALS]
    col_v = [seen.get(v) for v in VALIDITIES]
    col_r = seen.get("reset")
    width = len(names)

    t: list[float] = []
    vals: list[list[float]] = []
    valid: list[list[bool]] = []
    reset: list[bool] = []
    line = 1
    try:
        for row in reader:
            line = reader.line_num
            if not row or (len(row) == 1 and not row[0].strip()):
                continue  # blank line
            where = f"{source}:{line}"
            if len(row) != width:
                raise InputError(
                    f"{where}: expected {width} cells as in the header, got {len(row)}"
                )
            tk = _number(row[col_t], "t", where)
            if not math.isfinite(tk):
                raise InputError(f"{where}: column 't': must be finite, got {row[col_t]!r}")
            if t and tk < t[-1]:
                raise InputError(f"{where}: column 't': goes backwards ({tk:g} after {t[-1]:g})")
            t.append(tk)
            vals.append([_number(row[c], s, where) for c, s in zip(col_s, SIGNALS)])
            valid.append(
                [True if c is None else _flag(row[c], v, where) for c, v in zip(col_v, VALIDITIES)]
            )
            reset.append(False if col_r is None else _flag(row[col_r], "reset", where))
    except csv.Error as exc:
        raise InputError(f"{source}:{reader.line_num}: {exc}") from None
    return Scenario(
        rate_hz=None,
        t=np.asarray(t, dtype=np.float64),
        values=np.asarray(vals, dtype=np.float64).reshape(-1, 4),
        validities=np.asarray(valid, dtype=bool).reshape(-1, 4),
        reset=np.asarray(reset, dtype=bool),
    )


def _fmt(value: float) -> str:
    return repr(float(value))


def output_rows(t: Sequence[float], outputs: Sequence[VoterOutput], lane: int = 0) -> Iterator[str]:
    """CSV lines (with the header first) for one lane of a run's outputs."""
    yield ",".join(OUTPUT_COLUMNS) + "\n"
    for tk, o in zip(t, outputs):
        cells = [_fmt(tk), _fmt(o.voted[lane]), _fmt(o.faded[lane]), str(int(o.quality[lane]))]
        for name in PER_SIGNAL:
            cells.extend("1" if b else "0" for b in getattr(o, name)[lane])
        cells.append("1" if o.split_suspected[lane] else "0")
        cells.append("1" if o.split_confirmed[lane] else "0")
        yield ",".join(cells) + "\n"
