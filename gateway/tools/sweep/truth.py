"""The simulator's ground truth beside a log, for one variable.

``quadvote simulate -o RUN.blf`` writes ``RUN.truth.csv`` (per cycle and variable the
true value, what each sensor measured, the active faults) and ``RUN.faults.json``
(the injected faults as intervals of cycles) beside the log (docs/replay.md). A
sweep scores a log against them when both are there. Cycle ``k`` is the one whose
frames left at ``start_s + k / rate_hz + phase_s``; the step that voted them is
found from the slot grid (:func:`Truth.cycles_of`).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gateway.errors import InputError
from gateway.files.csvio import csv_number
from gateway.tools.simulate import TRUTH_COLUMNS, truth_paths


@dataclass(frozen=True)
class Fault:
    """One injected fault of the swept variable."""

    index: int  # its place in the fault list (faults.json order)
    signal: int | None  # 1..4, None for a fault of the whole variable (split)
    kind: str
    first_cycle: int
    end_cycle: int  # exclusive
    rate_hz: float

    @property
    def start_s(self) -> float:
        return self.first_cycle / self.rate_hz

    @property
    def end_s(self) -> float:
        return self.end_cycle / self.rate_hz

    def label(self) -> str:
        where = "variable" if self.signal is None else f"signal {self.signal}"
        return f"{self.kind} on {where} at {self.start_s:g} s"


@dataclass
class Truth:
    """The ground truth of one variable in one simulated log."""

    csv_path: str
    json_path: str
    rate_hz: float
    start_s: float
    phase_s: float
    cycles: int
    truth: np.ndarray  # (cycles,) the true value per cycle, NaN where the CSV has none
    faults: tuple[Fault, ...]

    def cycles_of(self, slots: np.ndarray, first_t: float, period: float) -> np.ndarray:
        """The cycle whose frames each slot voted: the slot grid starts half a period
        before the first frame, so slot j is centred on ``first_t + j * period``."""
        c0 = round((first_t - self.start_s - self.phase_s) / period)
        return np.asarray(slots, dtype=np.int64) + c0


def find_truth(log: str | Path) -> tuple[Path, Path] | None:
    """(truth CSV, faults JSON) beside ``log`` when both exist, None when neither does;
    only one of them is an InputError (a ground truth half there cannot be trusted)."""
    csv_path, json_path = truth_paths(log)
    have = csv_path.is_file(), json_path.is_file()
    if not any(have):
        return None
    if not all(have):
        missing = csv_path if not have[0] else json_path
        raise InputError(f"{log}: ground truth incomplete: {missing} is missing")
    return csv_path, json_path


def load_truth(csv_path: Path, json_path: Path, variable: str, rate_hz: float) -> Truth | None:
    """The ground truth of ``variable``, None if the scenario did not simulate it."""
    doc = _read_json(json_path)
    try:
        rate = float(doc["rate_hz"])
        start_s = float(doc["start_s"])
        phase_s = float(doc["phase_s"])
        cycles = int(doc["cycles"])
        items = list(doc["faults"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{json_path}: not a fault list of quadvote simulate ({exc})") from None
    if not math.isclose(rate, rate_hz, rel_tol=1e-12):
        raise InputError(
            f"{json_path}: simulated at {rate:g} Hz but the config steps at {rate_hz:g} Hz"
        )
    faults = []
    for j, f in enumerate(items):
        try:
            if f["variable"] != variable:
                continue
            signal = None if f["signal"] is None else int(f["signal"])
            faults.append(
                Fault(j, signal, str(f["kind"]), int(f["first_cycle"]), int(f["end_cycle"]), rate)
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{json_path}: faults[{j}]: {exc}") from None
    truth = _read_truth(csv_path, variable, rate, cycles)
    if truth is None:
        return None
    return Truth(
        str(csv_path), str(json_path), rate, start_s, phase_s, cycles, truth, tuple(faults)
    )


def _read_json(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not JSON: {exc}") from None


def _read_truth(path: Path, variable: str, rate: float, cycles: int) -> np.ndarray | None:
    truth = np.full(cycles, np.nan)
    found = False
    try:
        with open(path, encoding="utf-8", newline="") as f:
            reader = csv.reader(f)
            head = next(reader, None)
            if head is None or tuple(head[:3]) != TRUTH_COLUMNS[:3]:
                raise InputError(f"{path}:1: not a ground truth of quadvote simulate (header)")
            for line, row in enumerate(reader, 2):
                if len(row) < 3 or row[1] != variable:
                    continue
                try:
                    k = round(csv_number(row[0]) * rate)
                    value = csv_number(row[2])
                except ValueError:
                    raise InputError(f"{path}:{line}: not a number in t or truth") from None
                if 0 <= k < cycles:
                    truth[k] = value
                    found = True
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text ({exc.reason})") from None
    return truth if found else None


__all__ = ["Fault", "Truth", "find_truth", "load_truth"]
