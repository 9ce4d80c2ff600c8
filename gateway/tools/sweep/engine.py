"""The sweep's units of work and how they run: in this process, or on Dask workers.

A **unit** is one log times one block of parameter sets. It is all a worker needs to
know: the paths of the config and the log (workers read them themselves from a path
they share; no frame travels through the scheduler), the grid (a few numbers: sets
are computed from their number) and the block's range of sets. What comes back is a
small table per lane (:class:`gateway.tools.sweep.score.LaneMetrics`).

:func:`run_unit` is the same function in both places. A process keeps the last logs
it decoded (:func:`log_inputs`), so the blocks of one log decode it once. Results
are spilled to a directory as they arrive and read back in (log, block) order, so
the outputs do not depend on the order in which units finish, and memory does not
grow with the number of logs.
"""

from __future__ import annotations

import math
import os
import pickle
import shutil
import tempfile
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gateway.errors import ConfigError, InputError
from gateway.tools.sweep.capture import Inputs, capture
from gateway.tools.sweep.grid import Grid
from gateway.tools.sweep.score import LaneMetrics, Scoring, step_lanes
from gateway.tools.sweep.truth import Fault, Truth, find_truth, load_truth
from gateway.voter import Params

#: parameter sets per block by default: the bank's best throughput per lane
BLOCK = 4096
#: of the memory available, what one block may take
MEMORY_SHARE = 0.25
#: logs whose decoded inputs a process keeps
KEEP_LOGS = 2


@dataclass(frozen=True)
class SweepSpec:
    """What every unit shares: the config, the variable, the grid, how to read and score."""

    config: str  # the gateway config's path (absolute: workers resolve it themselves)
    variable: str
    grid: Grid
    extra_baseline: bool  # the baseline is not a set of the grid: it is set number len(grid)
    mode: str | None = None
    channel: str | None = None
    start: float | None = None
    stop: float | None = None
    scoring: Scoring = field(default_factory=Scoring)
    max_gap: float | None = None  # a longer pause is a gap (None: the replay's default)
    carry_state: bool = False  # the voter state across a gap (default: power-on)

    @property
    def n_sets(self) -> int:
        return len(self.grid) + int(self.extra_baseline)

    def params(self, base: Params, i: int) -> Params:
        if i < len(self.grid):
            return self.grid.params(base, i)
        return self.grid.baseline_params(base)

    def name(self, i: int) -> str:
        if i < len(self.grid):
            return self.grid.name(i)
        return "config" if self.grid.baseline is None else "baseline"


@dataclass(frozen=True)
class Unit:
    """One log times one block of sets [start, stop)."""

    log: int  # the log's place on the command line
    path: str
    block: int
    start: int
    stop: int


@dataclass
class LogInfo:
    """What a unit found about its log."""

    path: str
    steps: int
    period: float
    first_t: float
    truth: str | None  # the ground truth CSV scored against, None without
    faults: tuple[Fault, ...]  # the scored faults (ground truth only)
    report: dict[str, Any]
    pipeline: dict[str, int]
    warnings: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return self.steps * self.period


@dataclass
class UnitResult:
    unit: Unit
    log: LogInfo
    metrics: LaneMetrics
    seconds: float  # the unit's time on its worker (for the record; not in the tables)
    cpu_seconds: float = 0.0  # the CPU time its process spent on it


# ----------------------------------------------------------------------------- one unit

_gateways: dict[tuple[str, str | None], tuple[tuple[int, int], Any]] = {}
_inputs: OrderedDict[tuple[Any, ...], tuple[Inputs, Truth | None, list[str]]] = OrderedDict()


def gateway_of(config: str, mode: str | None) -> Any:
    """The config built once per process (again when the file changed)."""
    from gateway.daemon.builder import load

    st = os.stat(config)
    stamp = (st.st_mtime_ns, st.st_size)
    key = (config, mode)
    held = _gateways.get(key)
    if held is None or held[0] != stamp:
        held = (stamp, load(config, mode=mode))
        _gateways[key] = held
    return held[1]


def log_inputs(
    spec: SweepSpec, path: str, progress: Callable[[int, int], None] | None = None
) -> tuple[Inputs, Truth | None, list[str]]:
    """The variable's inputs from one log, its ground truth, notes; kept for a few logs."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such log file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    key = (
        spec.config, spec.mode, spec.variable, spec.channel, spec.start, spec.stop,
        spec.max_gap, spec.carry_state, path, st.st_mtime_ns, st.st_size,
    )  # fmt: skip
    held = _inputs.get(key)
    if held is not None:
        _inputs.move_to_end(key)
        return held
    gw = gateway_of(spec.config, spec.mode)
    notes: list[str] = []
    paths = find_truth(path)
    truth = None
    if paths is not None:
        truth = load_truth(*paths, spec.variable, gw.settings.rate_hz)
        if truth is None:
            notes.append(
                f"{path}: its ground truth does not simulate {spec.variable}: scored without"
            )
    inputs = capture(
        gw,
        path,
        spec.variable,
        channel=spec.channel,
        start=spec.start,
        stop=spec.stop,
        progress=progress,
        max_gap=spec.max_gap,
        carry_state=spec.carry_state,
    )
    held = (inputs, truth, notes)
    _inputs[key] = held
    while len(_inputs) > KEEP_LOGS:
        _inputs.popitem(last=False)
    return held


def run_unit(
    spec: SweepSpec,
    unit: Unit,
    progress: Callable[[float], None] | None = None,
    frames: Callable[[int, int], None] | None = None,
) -> UnitResult:
    """Step the unit's sets on its log: the same function in a process and on a worker.

    ``progress(fraction)`` is called as the steps go (the fraction of the unit's steps
    done), ``frames(bytes_read, size)`` as the log is decoded (in-process only)."""
    began, cpu = time.perf_counter(), time.process_time()
    gw = gateway_of(spec.config, spec.mode)
    base = gw.config.variable(spec.variable).params
    inputs, truth, notes = log_inputs(spec, unit.path, frames)
    lanes = [spec.params(base, i) for i in range(unit.start, unit.stop)]
    lanes.append(spec.grid.baseline_params(base))  # the deviation's reference
    width = len(lanes)
    done = [0]

    def tick(steps: int) -> None:
        done[0] += steps
        if progress is not None:
            progress(done[0] / max(1, inputs.steps))

    metrics = step_lanes(inputs, lanes, truth, spec.scoring, tick if progress else None)
    info = LogInfo(
        path=unit.path,
        steps=inputs.steps,
        period=inputs.period,
        first_t=inputs.first_t,
        truth=None if truth is None else truth.csv_path,
        faults=metrics.faults,
        report=inputs.log,
        pipeline=inputs.pipeline,
        warnings=[*inputs.warnings, *notes],
    )
    return UnitResult(
        unit,
        info,
        metrics.take(slice(0, width - 1)),
        time.perf_counter() - began,
        time.process_time() - cpu,
    )


# ----------------------------------------------------------------------------- planning


def bytes_per_lane(window_cycles: int, faults: int = 64) -> int:
    """A lane's memory while stepped: its state and windows, the step's temporaries,
    the chunk of indications held for the measurements, the detection tables."""
    from gateway.tools.sweep.score import CHUNK

    state = 8 * 4 * 24 + 4 * window_cycles  # per-signal fields, the windows' rings
    temporaries = 8 * 4 * 64  # one step's intermediate (4, B) arrays
    chunk = (CHUNK + 1) * 21 + CHUNK * 9  # indications, voted value and quality
    return state + temporaries + chunk + faults * 9


def available_memory() -> int:
    """Bytes this machine can give now (MemAvailable; the physical pages elsewhere)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError):
        return 1 << 32


def block_size(n_sets: int, block: int, memory: int, per_lane: int) -> int:
    """Sets per block: at most ``block``, and no more than a share of ``memory`` holds."""
    cap = max(1, int(memory * MEMORY_SHARE) // max(1, per_lane))
    return max(1, min(block, cap, n_sets))


def plan(logs: Sequence[str], n_sets: int, block: int) -> list[Unit]:
    """The units, log by log, the blocks of one log one after the other."""
    units = []
    blocks = math.ceil(n_sets / block)
    for i, path in enumerate(logs):
        for b in range(blocks):
            start = b * block
            units.append(Unit(i, path, b, start, min(n_sets, start + block)))
    return units


# ----------------------------------------------------------------------------- running


Outcome = tuple[Unit, "UnitResult | BaseException"]


def run_local(
    spec: SweepSpec,
    units: Sequence[Unit],
    progress: Callable[[float], None] | None = None,
    note: Callable[[Unit, tuple[int, int] | None], None] | None = None,
) -> Iterator[Outcome]:
    """Every unit in this process, in order; a log that fails skips its other blocks.

    ``progress(units)`` as the work goes, in units (fractions of one as it is done: the
    log's decoding is the first half of a unit that decodes it, the stepping the rest);
    ``note(unit, (bytes_read, size))`` as the log is decoded, then ``note(unit, None)``
    as its lanes step."""
    failed: set[int] = set()
    for unit in units:
        if unit.log in failed:
            continue
        at = [0.0, 0.0]  # the unit's progress so far; where the stepping starts

        def move(to: float, at: list[float] = at) -> None:
            if progress is not None and to > at[0]:
                progress(to - at[0])
            at[0] = max(at[0], to)

        def frames(done: int, size: int, unit: Unit = unit, at: list[float] = at) -> None:
            at[1] = 0.5  # this unit decodes its log: half of it
            move(0.5 * done / max(1, size))
            if note is not None:
                note(unit, (done, size))

        def steps(fraction: float, unit: Unit = unit, at: list[float] = at) -> None:
            if at[0] <= at[1] and note is not None:
                note(unit, None)
            move(at[1] + (1.0 - at[1]) * fraction)

        try:
            result = run_unit(spec, unit, steps, frames)
            move(1.0)
            yield unit, result
        except (InputError, ConfigError, OSError) as exc:
            failed.add(unit.log)
            yield unit, exc


class Parts:
    """Unit results spilled to a directory of their own, read back in a fixed order."""

    def __init__(self, outdir: Path) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix=".sweep-parts.", dir=outdir))

    def _path(self, log: int, block: int) -> Path:
        return self.dir / f"{log}.{block}.pickle"

    def put(self, result: UnitResult) -> None:
        with open(self._path(result.unit.log, result.unit.block), "wb") as f:
            pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)

    def get(self, log: int, block: int) -> UnitResult:
        with open(self._path(log, block), "rb") as f:
            result: UnitResult = pickle.load(f)
        return result

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


__all__ = [
    "BLOCK",
    "LogInfo",
    "Parts",
    "SweepSpec",
    "Unit",
    "UnitResult",
    "available_memory",
    "block_size",
    "bytes_per_lane",
    "gateway_of",
    "log_inputs",
    "plan",
    "run_local",
    "run_unit",
]
