"""The cycle-by-cycle CSV formats (the ``quadvote vote`` front end; docs/voter.md).

Input: a header, then one row per execution cycle, columns
``t,s1,s2,s3,s4,v1,v2,v3,v4,reset`` in any order (``v1..v4`` and ``reset`` may
be left out: then 1 and 0). Output: ``t,voted,faded,quality,valid1..4,inst1..4,
miscompare1..4,range1..4,flagged1..4,osc_possible1..4,osc1..4,split_suspected,
split_confirmed``, booleans as 0/1. The replay writes the same output columns first,
then the inputs the voter saw (``s1..s4,v1..v4,reset``, :class:`InputFormatter`); an
input CSV may hold the output columns too (they are not read), so a replay's CSV is
an input of ``quadvote vote`` as it is.

Rows are streamed (:func:`iter_rows`): memory does not grow with the file. Each
row is checked as it is read, and a bad one is an :class:`InputError` naming
``file:line``:

* text: UTF-8, with or without a byte-order mark; UTF-16 with its byte-order
  mark is read too; anything else (a byte that is not UTF-8, UTF-16 without a
  mark) is refused with the line;
* ``t`` must be finite and strictly increasing: a ``t`` equal to the row
  before it would vote two cycles at one instant, one smaller would vote time
  backwards; both are refused;
* a step of ``t`` longer than 1.5 periods is a *gap*: the rows are still voted as
  consecutive cycles (one row is one cycle, as the voter's persistence and healing
  counters count cycles), and :class:`RowCheck` warns, naming the first such row and
  the number of them.
"""

from __future__ import annotations

import codecs
import csv
import io
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from gateway.core.scenario import Scenario
from gateway.errors import InputError
from gateway.voter.roles import FLAG, QUALITY, VALUE, VOTER_ROLES, columns

SIGNALS = ("s1", "s2", "s3", "s4")
VALIDITIES = ("v1", "v2", "v3", "v4")
INPUT_COLUMNS = ("t", *SIGNALS, *VALIDITIES, "reset")

#: the time, then every role the voter computes, in the order of the role table
OUTPUT_COLUMNS: tuple[str, ...] = ("t", *(c for r in VOTER_ROLES for c in columns(r)))
OUTPUT_HEADER = ",".join(OUTPUT_COLUMNS) + "\n"

#: the columns after the output columns in a replay's CSV: the inputs the voter saw
REPLAY_INPUT_COLUMNS = (*SIGNALS, *VALIDITIES, "reset")

#: a step of t longer than this many periods is reported as a gap
GAP_PERIODS = 1.5


def csv_number(cell: str) -> float:
    """A CSV cell as a number, as ``float`` reads it but for one thing: ``1_0`` is not
    10 (Python's digit grouping; no CSV writer means that). ValueError if not one."""
    text = cell.strip()
    if "_" in text:
        raise ValueError(f"not a number: {cell!r}")
    return float(text)


def _number(cell: str, column: str, where: str) -> float:
    try:
        return csv_number(cell)
    except ValueError:
        raise InputError(f"{where}: column {column!r}: not a number: {cell!r}") from None


def _flag(cell: str, column: str, where: str) -> bool:
    value = _number(cell, column, where)
    if value == 1.0:
        return True
    if value == 0.0:
        return False
    raise InputError(f"{where}: column {column!r}: must be 0 or 1, got {cell!r}")


# ----------------------------------------------------------------------------- text


def text_lines(raw: IO[bytes], source: str) -> Iterator[str]:
    """The lines of a CSV given as bytes: UTF-8 (a byte-order mark is dropped) or UTF-16
    with its mark. A line that is not UTF-8 is an :class:`InputError` naming it."""
    buffered: Any = raw if hasattr(raw, "peek") else io.BufferedReader(raw)
    head = buffered.peek(4)[:4]
    if head.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            yield from io.TextIOWrapper(buffered, encoding="utf-16", newline="")
        except UnicodeDecodeError as exc:
            raise InputError(f"{source}: not valid UTF-16 text ({exc.reason})") from None
        return
    if len(head) >= 2 and b"\0" in head[:2]:
        raise InputError(
            f"{source}:1: looks like UTF-16 without a byte-order mark; save it as UTF-8"
        )
    for n, data in enumerate(buffered, 1):
        if n == 1 and data.startswith(codecs.BOM_UTF8):
            data = data[len(codecs.BOM_UTF8) :]
        try:
            yield data.decode("utf-8")
        except UnicodeDecodeError as exc:
            bad = data[exc.start : exc.start + 1].hex()
            raise InputError(
                f"{source}:{n}: not UTF-8 text (byte 0x{bad} at column {exc.start + 1}); "
                "save the file as UTF-8"
            ) from None


@dataclass(frozen=True)
class Row:
    """One input row: a cycle's four values, validities and Reset."""

    t: float
    values: tuple[float, float, float, float]
    validities: tuple[bool, bool, bool, bool]
    reset: bool
    line: int


@dataclass
class RowCheck:
    """What the rows' times looked like against the voter's period (for warnings)."""

    period: float | None = None
    rows: int = 0
    gaps: int = 0
    first_gap: str | None = None
    off_period: int = 0  # steps that differ from the period by more than 1 %
    first_off: str | None = None
    _last: float = field(default=-math.inf, repr=False)

    def see(self, t: float, where: str) -> None:
        if self.rows and self.period is not None:
            step = t - self._last
            if step > GAP_PERIODS * self.period:
                self.gaps += 1
                if self.first_gap is None:
                    self.first_gap = (
                        f"{where}: t jumps {step:g} s ({step / self.period:.0f} periods)"
                    )
            elif abs(step - self.period) > 0.01 * self.period:
                self.off_period += 1
                if self.first_off is None:
                    self.first_off = f"{where}: t steps by {step:g} s"
        self._last = t
        self.rows += 1

    def warnings(self, source: str) -> list[str]:
        out = []
        p = self.period
        if self.gaps and p is not None:
            out.append(
                f"{source}: {self.gaps} gaps in t longer than {GAP_PERIODS:g} periods "
                f"(first at {self.first_gap}); each row is still voted as the next cycle "
                f"of {p:g} s"
            )
        if self.off_period and p is not None:
            out.append(
                f"{source}: {self.off_period} steps of t differ from the period {p:g} s "
                f"(first at {self.first_off}); one row is one cycle"
            )
        return out


def iter_rows(lines: Iterable[str], source: str = "<input>") -> Iterator[Row]:
    """Parse the input CSV row by row; any problem is an InputError naming ``source:line``."""
    reader = csv.reader(lines)
    line = 1
    try:
        try:
            header = next(reader)
        except StopIteration:
            raise InputError(f"{source}: empty file, expected a header line") from None
        names = [h.strip() for h in header]
        if names and names[0].startswith("\ufeff"):  # a mark inside text already decoded
            names[0] = names[0][1:]
        seen: dict[str, int] = {}
        for i, name in enumerate(names):
            if name in seen:
                raise InputError(f"{source}:1: column {name!r} appears twice")
            seen[name] = i
        unknown = [n for n in names if n not in INPUT_COLUMNS and n not in OUTPUT_COLUMNS]
        if unknown:
            raise InputError(
                f"{source}:1: unknown column {unknown[0]!r} (expected {','.join(INPUT_COLUMNS)}, "
                "and the output columns of a replay's CSV, which are not read)"
            )
        for required in ("t", *SIGNALS):
            if required not in seen:
                raise InputError(f"{source}:1: missing column {required!r}")
        col_t = seen["t"]
        col_s = [seen[s] for s in SIGNALS]
        col_v = [seen.get(v) for v in VALIDITIES]
        col_r = seen.get("reset")
        width = len(names)
        prev = -math.inf
        prev_line = 0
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
            if tk < prev:
                raise InputError(f"{where}: column 't': goes backwards ({tk:g} after {prev:g})")
            if tk == prev:
                raise InputError(
                    f"{where}: column 't': {tk:g} repeats line {prev_line}'s "
                    "(one row is one cycle; two rows at one time cannot both be voted)"
                )
            prev, prev_line = tk, line
            values = tuple(_number(row[c], s, where) for c, s in zip(col_s, SIGNALS))
            valid = tuple(
                True if c is None else _flag(row[c], v, where) for c, v in zip(col_v, VALIDITIES)
            )
            reset = False if col_r is None else _flag(row[col_r], "reset", where)
            yield Row(tk, values, valid, reset, line)  # type: ignore[arg-type]
    except csv.Error as exc:
        raise InputError(f"{source}:{reader.line_num or line}: {exc}") from None


def read_inputs(lines: Iterable[str], source: str = "<input>") -> Scenario:
    """The whole input CSV as one :class:`Scenario` (tests; ``quadvote vote`` streams)."""
    t: list[float] = []
    vals: list[tuple[float, ...]] = []
    valid: list[tuple[bool, ...]] = []
    reset: list[bool] = []
    for row in iter_rows(lines, source):
        t.append(row.t)
        vals.append(row.values)
        valid.append(row.validities)
        reset.append(row.reset)
    return Scenario(
        rate_hz=None,
        t=np.asarray(t, dtype=np.float64),
        values=np.asarray(vals, dtype=np.float64).reshape(-1, 4),
        validities=np.asarray(valid, dtype=bool).reshape(-1, 4),
        reset=np.asarray(reset, dtype=bool),
    )


# --------------------------------------------------------------------------- output


def _fmt(value: float) -> str:
    return repr(float(value))


_BIT = ("0", "1")


def format_row(t: float, o: Any, lane: int = 0) -> str:
    """One output CSV line (with its newline) for ``lane`` of a :class:`VoterOutput`."""
    cells = [_fmt(t)]
    for role in VOTER_ROLES:
        x = getattr(o, role.name)[lane]
        if role.kind == VALUE:
            cells.append(_fmt(x))
        elif role.kind == QUALITY:
            cells.append(str(int(x)))
        elif role.lanes:
            cells.extend(_BIT[b] for b in x.tolist())
        else:
            cells.append(_BIT[bool(x)])
    return ",".join(cells) + "\n"


def output_rows(t: Sequence[float], outputs: Sequence[Any], lane: int = 0) -> Iterator[str]:
    """CSV lines (with the header first) for one lane of a run's outputs."""
    yield OUTPUT_HEADER
    for tk, o in zip(t, outputs):
        yield format_row(tk, o, lane)


class RowFormatter:
    """The output CSV lines of every lane of one :class:`VoterOutput` at once: the same text
    as :func:`format_row` per lane, with the flags of all lanes formatted by numpy in one
    go (a replay writes one line per variable per cycle: this is most of its CSV cost)."""

    def __init__(self) -> None:
        plan: list[tuple[str, list[str]]] = []
        for role in VOTER_ROLES:
            if role.kind == FLAG and plan and plan[-1][0] == FLAG:
                plan[-1][1].append(role.name)
            else:
                plan.append((role.kind, [role.name]))
        self.plan = plan

    def rows(self, t: float, o: Any) -> list[str]:
        lanes = len(o.quality)
        cells: list[list[str]] = [[repr(float(t))] * lanes]
        for kind, names in self.plan:
            if kind == VALUE:
                cells.append([repr(x) for x in np.asarray(getattr(o, names[0]), float).tolist()])
            elif kind == QUALITY:
                cells.append([str(int(x)) for x in np.asarray(getattr(o, names[0])).tolist()])
            else:
                bits = np.concatenate(
                    [np.asarray(getattr(o, n), dtype=bool).reshape(lanes, -1) for n in names],
                    axis=1,
                )
                width = bits.shape[1]
                buf = np.full((lanes, 2 * width - 1), ord(","), dtype=np.uint8)
                buf[:, 0::2] = bits.view(np.uint8) + ord("0")
                text = buf.tobytes().decode("ascii")
                w = 2 * width - 1
                cells.append([text[v * w : (v + 1) * w] for v in range(lanes)])
        return [",".join(parts) + "\n" for parts in zip(*cells)]

    def rows_many(
        self, t: Sequence[float], o: Any, tails: Sequence[Sequence[str]] | None = None
    ) -> list[str]:
        """The lines of many steps at once, one text per lane (its rows in step order): the
        text :meth:`rows` gives step by step. ``t``: the steps' times; ``o``: every
        :class:`VoterOutput` field with the steps first ((N, lanes) or (N, lanes, 4));
        ``tails``: per lane, what ends each row instead of the newline (a replay's input
        cells, :meth:`InputFormatter.cells_many`).
        Runs of fixed-width cells (bits, and a quality of one digit) are made as one
        block of text with numpy; the numbers are Python's ``repr``, as in :meth:`rows`."""
        n, lanes = np.shape(o.quality)
        if not n:
            return [""] * lanes
        columns: list[list[list[str]] | np.ndarray] = [[[repr(float(x)) for x in t]] * lanes]
        blocks: list[np.ndarray] = []  # the fixed-width cells since the last number

        def close() -> None:
            if blocks:
                joined = blocks[0] if len(blocks) == 1 else _join_blocks(blocks)
                columns.append(joined)
                blocks.clear()

        before: tuple[np.ndarray, list[list[str]]] | None = None  # the last numbers' column
        for kind, names in self.plan:
            if kind == VALUE:
                close()
                a = np.asarray(getattr(o, names[0]), float)
                text = _reprs(a, before)
                columns.append(text)
                before = (a, text)
            elif kind == QUALITY:
                q = np.asarray(getattr(o, names[0]), np.int64)
                if q.size and (q.min() < 0 or q.max() > 9):
                    close()
                    columns.append([list(map(str, column)) for column in q.T.tolist()])
                else:
                    blocks.append((np.swapaxes(q, 0, 1) + ord("0")).astype(np.uint8)[..., None])
            else:
                bits = np.concatenate(
                    [np.asarray(getattr(o, m), dtype=bool).reshape(n, lanes, -1) for m in names],
                    axis=2,
                )
                buf = np.full((lanes, n, 2 * bits.shape[2] - 1), ord(","), dtype=np.uint8)
                buf[:, :, 0::2] = np.swapaxes(bits, 0, 1).view(np.uint8) + ord("0")
                blocks.append(buf)
        close()
        texts = []
        for v in range(lanes):
            cells = []
            for c in columns:
                if isinstance(c, np.ndarray):
                    w = c.shape[2]
                    text = c[v].tobytes().decode("ascii")
                    cells.append([text[k * w : (k + 1) * w] for k in range(n)])
                else:
                    cells.append(c[v])
            if tails is None:
                texts.append("\n".join(map(",".join, zip(*cells))) + "\n")
            else:
                texts.append("".join(map(str.__add__, map(",".join, zip(*cells)), tails[v])))
        return texts


def _reprs(a: np.ndarray, before: tuple[np.ndarray, list[list[str]]] | None) -> list[list[str]]:
    """``repr`` of every number of ``a`` (N, lanes), per lane; a lane whose numbers are those
    of the column ``before`` (the faded value is the voted one but in a fading transition),
    the same in every bit, takes that column's texts (``repr`` is most of a row's cost)."""
    texts: list[list[str]] = []
    same = [False] * a.shape[1]
    if before is not None:
        b, texts = before
        same = ((a == b) & (np.signbit(a) == np.signbit(b))).all(axis=0).tolist()
    return [texts[v] if same[v] else list(map(repr, column))
            for v, column in enumerate(a.T.tolist())]  # fmt: skip


def _join_blocks(blocks: Sequence[np.ndarray]) -> np.ndarray:
    """Fixed-width cells side by side, a comma between each two: (lanes, N, width)."""
    lanes, n = blocks[0].shape[:2]
    comma = np.full((lanes, n, 1), ord(","), np.uint8)
    parts: list[np.ndarray] = []
    for b in blocks:
        parts += [comma, b] if parts else [b]
    return np.concatenate(parts, axis=2)


class InputFormatter:
    """The input cells of a replay's CSV rows (``,s1..s4,v1..v4,reset`` and the newline),
    every variable of one step at once: each value rounded to its signal's resolution
    (``decimals`` per variable and lane; None: the shortest repr that reads back the
    same float), validities and Reset as 0/1."""

    def __init__(self, decimals: Sequence[Sequence[int | None]]) -> None:
        self.decimals = [list(row) for row in decimals]
        self._none = [",nan,nan,nan,nan,0,0,0,0,0\n"] * len(self.decimals)

    def cells(self, inputs: Any) -> list[str]:
        """``inputs``: a :class:`gateway.core.pipeline.BankInputs` (None: none yet)."""
        if inputs is None:
            return self._none
        values, valid, reset = inputs
        out = []
        for v, (xs, ds) in enumerate(zip(values.tolist(), self.decimals, strict=True)):
            cells = [repr(x if d is None else round(x, d)) for x, d in zip(xs, ds, strict=True)]
            bits = valid[v].tolist()
            out.append(
                ","
                + ",".join(cells)
                + "".join(("," + _BIT[b]) for b in bits)
                + ("," + _BIT[bool(reset[v])])
                + "\n"
            )
        return out

    def cells_many(
        self, values: np.ndarray, valid: np.ndarray, reset: np.ndarray
    ) -> list[list[str]]:
        """The cells of many steps at once, per variable one text per step, as :meth:`cells`
        gives them step by step: ``values``, ``valid`` (N, V, 4) and ``reset`` (N, V) of
        the steps' :class:`gateway.core.pipeline.BankInputs` (the bits made with numpy)."""
        n, lanes = reset.shape
        bits = np.concatenate([np.asarray(valid, bool), np.asarray(reset, bool)[..., None]],
                              axis=2)  # fmt: skip
        buf = np.full((lanes, n, 11), ord(","), dtype=np.uint8)
        buf[:, :, 1:10:2] = np.swapaxes(bits, 0, 1).view(np.uint8) + ord("0")
        buf[:, :, 10] = ord("\n")
        out = []
        for v, ds in enumerate(self.decimals):
            columns = np.asarray(values[:, v, :], float).T.tolist()
            texts = [list(map(repr, xs)) if d is None else [repr(round(x, d)) for x in xs]
                     for xs, d in zip(columns, ds, strict=True)]  # fmt: skip
            tail = buf[v].tobytes().decode("ascii")
            ends = [tail[k * 11 : (k + 1) * 11] for k in range(n)]
            out.append(["," + ",".join(c) + e for *c, e in zip(*texts, ends)])
        return out
