"""The sweep's figures per set and log, the score, the ranking and the files written.

Per log (``sweep.logs.csv``) every set gets the measurements of
:mod:`gateway.tools.sweep.score` and a score; per set (``sweep.csv``) they are added up
over the logs (counts and times summed, largest values the largest) and the score
is the sum of the logs' scores. The score is a cost, lower is better (docs/sweep.md):

    with ground truth:     missed * W_missed + false_alarms * W_false_alarm
                           + total_delay_s * W_delay + max_error * W_error
                           + below4_s * W_degraded
    without ground truth:  declared * W_false_alarm + max_deviation * W_error
                           + below4_s * W_degraded

Every float is written with ``repr`` (the shortest text that reads back to the same
double), so two sweeps agree in their files exactly when they agree in their numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from gateway.tools.sweep.score import DECLARED, INDICATIONS, LaneMetrics
from gateway.tools.sweep.truth import Fault

#: score weights and their defaults (``--weight NAME=VALUE``)
WEIGHTS: dict[str, float] = {
    "missed": 10.0,  # per fault not detected
    "false_alarm": 5.0,  # per declaration nothing explains (every one, without ground truth)
    "delay": 1.0,  # per second of detection delay
    "error": 1.0,  # per unit of the largest error (the deviation, without ground truth)
    "degraded": 0.01,  # per second at quality below 4
}

#: the columns that only a log with a ground truth has
TRUTH_METRICS = (
    "faults",
    "detected",
    "missed",
    "false_alarms",
    "mean_delay_s",
    "max_delay_s",
    "total_delay_s",
    "max_error",
)
#: the measurement columns, per log and per set, after the set's own columns
METRICS = (
    "score",
    *TRUTH_METRICS,
    "max_deviation",
    "declared",
    *(f"declared_{k}" for k in DECLARED),
    "duration_s",
    *(f"time_q{q}_s" for q in range(5)),
    "below4_s",
)
TRUTH_ONLY = frozenset(TRUTH_METRICS)
#: columns of whole numbers (written without a decimal point; empty where not applicable)
COUNTS = frozenset(
    {"logs", "logs_truth", "faults", "detected", "missed", "false_alarms", "declared"}
    | {f"declared_{k}" for k in DECLARED}
)
DETECTION_HEADER = "set,log,fault,kind,signal,start_s,end_s,detected,delay_s,by\n"


def log_columns(m: LaneMetrics, weights: Mapping[str, float]) -> dict[str, np.ndarray]:
    """One log's figures for each lane of a block, and its score."""
    p = m.period
    n = m.lanes
    cols: dict[str, np.ndarray] = {}
    steps = np.full(n, m.steps, dtype=np.int64)
    cols["duration_s"] = steps * p
    for q in range(5):
        cols[f"time_q{q}_s"] = m.quality_steps[q] * p
    cols["below4_s"] = (steps - m.quality_steps[4]) * p
    for d, kind in enumerate(DECLARED):
        cols[f"declared_{kind}"] = m.declared[d]
    cols["declared"] = m.declared.sum(axis=0)
    cols["max_deviation"] = m.max_deviation
    w = weights
    if m.has_truth:
        delay = m.delay_cycles
        hit = delay >= 0
        detected = hit.sum(axis=0)
        total = np.where(hit, delay, 0).sum(axis=0)
        cols["faults"] = np.full(n, len(m.faults), dtype=np.int64)
        cols["detected"] = detected
        cols["missed"] = len(m.faults) - detected
        cols["false_alarms"] = m.false_alarms
        cols["total_delay_s"] = total * p
        with np.errstate(invalid="ignore", divide="ignore"):
            cols["mean_delay_s"] = np.where(detected > 0, total * p / detected, np.nan)
        cols["max_delay_s"] = (
            np.where(hit, delay, -1).max(axis=0) * p if len(m.faults) else np.full(n, -1.0)
        )
        cols["max_delay_s"] = np.where(cols["max_delay_s"] >= 0, cols["max_delay_s"], np.nan)
        cols["max_error"] = m.max_error
        error = np.nan_to_num(m.max_error, nan=0.0)
        cols["score"] = (
            cols["missed"] * w["missed"]
            + cols["false_alarms"] * w["false_alarm"]
            + cols["total_delay_s"] * w["delay"]
            + error * w["error"]
            + cols["below4_s"] * w["degraded"]
        )
    else:
        cols["score"] = (
            cols["declared"] * w["false_alarm"]
            + m.max_deviation * w["error"]
            + cols["below4_s"] * w["degraded"]
        )
    return cols


class Totals:
    """Per set, the figures of every log added up, in the order of the logs."""

    def __init__(self, n_sets: int) -> None:
        self.n = n_sets
        self.logs = np.zeros(n_sets, dtype=np.int64)
        self.logs_truth = np.zeros(n_sets, dtype=np.int64)
        self.sums = {
            k: np.zeros(n_sets)
            for k in (
                "score",
                "total_delay_s",
                "duration_s",
                "below4_s",
                *(f"time_q{q}_s" for q in range(5)),
            )
        }
        self.counts = {
            k: np.zeros(n_sets, dtype=np.int64)
            for k in (
                "faults",
                "detected",
                "missed",
                "false_alarms",
                "declared",
                *(f"declared_{k}" for k in DECLARED),
            )
        }
        self.maxima = {
            k: np.full(n_sets, np.nan) for k in ("max_delay_s", "max_error", "max_deviation")
        }

    def add(self, start: int, stop: int, cols: Mapping[str, np.ndarray], truth: bool) -> None:
        s = slice(start, stop)
        self.logs[s] += 1
        if truth:
            self.logs_truth[s] += 1
        for k, a in self.sums.items():
            if k in cols:
                a[s] += cols[k]
        for k, c in self.counts.items():
            if k in cols:
                c[s] += cols[k]
        for k, mx in self.maxima.items():
            if k in cols:
                mx[s] = np.fmax(mx[s], cols[k])

    def columns(self) -> dict[str, np.ndarray]:
        cols: dict[str, np.ndarray] = {}
        cols.update(self.sums)
        cols.update(self.counts)
        cols.update(self.maxima)
        with np.errstate(invalid="ignore", divide="ignore"):
            detected = self.counts["detected"]
            cols["mean_delay_s"] = np.where(
                detected > 0, self.sums["total_delay_s"] / detected, np.nan
            )
        cols["logs"] = self.logs
        cols["logs_truth"] = self.logs_truth
        none = self.logs_truth == 0
        for k in TRUTH_ONLY:
            cols[k] = np.where(none, np.nan, cols[k].astype(np.float64))
        return cols


def ranking(score: np.ndarray) -> np.ndarray:
    """Set numbers, best (lowest score) first; ties in the order of the sets."""
    return np.lexsort((np.arange(score.size), score))


def count(value: Any) -> str:
    """A CSV cell of a count: the whole number, empty where it does not apply (NaN)."""
    x = float(value)
    return "" if math.isnan(x) else str(int(x))


def cell(value: Any) -> str:
    """A CSV cell: integers as they are, floats by repr, NaN empty."""
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    x = float(value)
    return "" if math.isnan(x) else repr(x)


@dataclass
class SetTable:
    """What the per-set CSV and the ranked table show about the sets themselves."""

    keys: tuple[str, ...]  # the swept keys
    values: np.ndarray  # (n_sets, len(keys)) each set's value of each key
    names: list[str]
    baseline: int


def write_sets(
    f: IO[str],
    table: SetTable,
    cols: Mapping[str, np.ndarray],
    order: np.ndarray,
) -> None:
    """``sweep.csv``: every set, in set order, with its rank."""
    rank = np.empty(order.size, dtype=np.int64)
    rank[order] = np.arange(1, order.size + 1)
    head = ["set", "name", "baseline", *table.keys, "rank", "logs", "logs_truth", *METRICS]
    f.write(",".join(head) + "\n")
    names = ("logs", "logs_truth", *METRICS)
    metric_cols = [(count if k in COUNTS else cell, cols[k]) for k in names]
    for i in range(order.size):
        cells = [str(i), _text(table.names[i]), "1" if i == table.baseline else "0"]
        cells += [cell(v) for v in table.values[i]]
        cells.append(str(int(rank[i])))
        cells += [fmt(c[i]) for fmt, c in metric_cols]
        f.write(",".join(cells) + "\n")


def write_log_rows(
    f: IO[str], log: str, start: int, cols: Mapping[str, np.ndarray], truth: bool
) -> None:
    """Rows of ``sweep.logs.csv`` for one block of one log."""
    n = cols["score"].shape[0]
    metric_cols = [
        cols[k] if (truth or k not in TRUTH_ONLY) and k in cols else None for k in METRICS
    ]
    name = _text(log)
    mark = "1" if truth else "0"
    lines = []
    for j in range(n):
        cells = [str(start + j), name, mark]
        cells += ["" if c is None else cell(c[j]) for c in metric_cols]
        lines.append(",".join(cells) + "\n")
    f.write("".join(lines))


def logs_header() -> str:
    return ",".join(["set", "log", "truth", *METRICS]) + "\n"


def write_detections(
    f: IO[str], log: str, start: int, m: LaneMetrics, faults: Sequence[Fault]
) -> None:
    """Rows of ``sweep.detections.csv``: each set and scored fault of one block and log."""
    if not faults:
        return
    name = _text(log)
    p = m.period
    described = [
        f"{fault.index},{fault.kind},{'' if fault.signal is None else fault.signal},"
        f"{fault.start_s!r},{fault.end_s!r}"
        for fault in faults
    ]
    delay = m.delay_cycles
    kind = m.detect_kind
    lines = []
    for j in range(m.lanes):
        for fi, text in enumerate(described):
            d = int(delay[fi, j])
            tail = f"1,{d * p!r},{INDICATIONS[int(kind[fi, j])]}" if d >= 0 else "0,,"
            lines.append(f"{start + j},{name},{text},{tail}\n")
    f.write("".join(lines))


def _text(value: str) -> str:
    """A CSV text cell, quoted when it must be."""
    if any(c in value for c in ',"\n\r'):
        return '"' + value.replace('"', '""') + '"'
    return value


# ----------------------------------------------------------------------------- the table


def table_lines(
    table: SetTable,
    cols: Mapping[str, np.ndarray],
    order: np.ndarray,
    top: int,
) -> list[str]:
    """The ranked table: the best ``top`` sets (all with 0), and the baseline's row."""
    truth = bool(np.any(cols["logs_truth"] > 0))
    head = ["rank", "set", *table.keys, "score"]
    fields: list[tuple[str, str]] = []
    if truth:
        fields += [
            ("missed", "missed"),
            ("false_alarms", "false alarms"),
            ("mean_delay_s", "mean delay s"),
            ("max_error", "max error"),
        ]
    fields += [
        ("declared", "declared"),
        ("max_deviation", "max deviation"),
        ("below4_s", "below 4 s"),
    ]
    head += [label for _, label in fields]
    shown = list(order[: top or order.size])
    if table.baseline not in shown:
        shown.append(table.baseline)
    rank = {int(s): r for r, s in enumerate(order, 1)}
    rows = []
    for s in shown:
        s = int(s)
        label = str(s) + (f" {table.names[s]}" if table.names[s] else "")
        if s == table.baseline:
            label += " *"
        row = [str(rank[s]), label, *(f"{v:g}" for v in table.values[s])]
        row.append(_fmt(cols["score"][s]))
        row += [_fmt(cols[k][s]) for k, _ in fields]
        rows.append(row)
    widths = [max(len(h), *(len(r[c]) for r in rows)) for c, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
    for r in rows:
        lines.append("  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)))
    return lines


def _fmt(x: Any) -> str:
    v = float(x)
    if math.isnan(v):
        return "-"
    if v.is_integer() and abs(v) < 1e9:
        return str(int(v))
    return f"{v:.4g}"


# ----------------------------------------------------------------------------- what matters


def explained(values: np.ndarray, score: np.ndarray) -> np.ndarray:
    """For each key, the share of the score's variance its values explain (the
    correlation ratio: between-group sum of squares over the total)."""
    total = float(((score - score.mean()) ** 2).sum())
    out = np.zeros(values.shape[1])
    if total == 0 or score.size < 2:
        return out
    for k in range(values.shape[1]):
        col = values[:, k]
        uniq, inverse = np.unique(col, return_inverse=True)
        if uniq.size < 2:
            continue
        sums = np.bincount(inverse, weights=score)
        counts = np.bincount(inverse)
        means = sums / counts
        out[k] = float((counts * (means - score.mean()) ** 2).sum()) / total
    return out


__all__ = [
    "DETECTION_HEADER",
    "METRICS",
    "WEIGHTS",
    "SetTable",
    "Totals",
    "cell",
    "explained",
    "log_columns",
    "logs_header",
    "ranking",
    "table_lines",
    "write_detections",
    "write_log_rows",
    "write_sets",
]
