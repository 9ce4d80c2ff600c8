"""A whole sweep: validate, plan the units, run them here or on Dask, write the outputs.

Outputs, in OUTDIR (docs/sweep.md):

* ``sweep.csv``: every set, with the values of the swept keys, its rank and every
  figure added up over the logs;
* ``sweep.logs.csv``: every set on every log;
* ``sweep.detections.csv``: every set and every scored fault of the ground truth:
  detected or not, the delay and the indication that detected it;
* ``sweep.summary.json``: what was swept on what, how, the logs (and those that
  failed, with the reason), the best set, the share of the score each key explains;
* ``sweep.png`` with ``plot``.

Each file is written to a temporary name and renamed into place when complete.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gateway.errors import ConfigError, InputError, QuadvoteError
from gateway.files.logs.write import atomic_output
from gateway.tools.progress import Bar as _Bar
from gateway.tools.sweep import report
from gateway.tools.sweep.engine import (
    BLOCK,
    Outcome,
    Parts,
    SweepSpec,
    UnitResult,
    available_memory,
    block_size,
    bytes_per_lane,
    gateway_of,
    plan,
    run_local,
)
from gateway.tools.sweep.grid import Grid, load_grid
from gateway.tools.sweep.score import Scoring


@dataclass
class SweepResult:
    """What a sweep did: the ranking, the files, the logs that failed."""

    spec: SweepSpec
    table: report.SetTable
    columns: dict[str, np.ndarray]
    order: np.ndarray  # set numbers, best first
    outputs: dict[str, str]
    summary: dict[str, Any]
    failed: list[tuple[str, str]] = field(default_factory=list)  # (log, reason)
    warnings: list[str] = field(default_factory=list)
    lane_cycles: int = 0
    seconds: float = 0.0
    unit_seconds: float = 0.0
    unit_cpu_seconds: float = 0.0

    @property
    def best(self) -> int:
        return int(self.order[0])


def choose_variable(config: Any, grid: Grid, variable: str | None) -> str:
    """``--variable``, else the grid's ``variable``, else the config's only one."""
    names = [v.name for v in config.variables]
    name = variable or grid.variable
    if name is None:
        if len(names) == 1:
            return names[0]
        raise ConfigError(
            f"{grid.source}: variable: the config has {len(names)} variables "
            f"({', '.join(names)}); name the one to sweep (variable: in the grid, or --variable)"
        )
    if name not in names:
        where = "--variable" if variable else f"{grid.source}: variable"
        raise ConfigError(f"{where}: no variable {name!r} in {config.source} ({', '.join(names)})")
    return name


def sweep(
    config: str | Path,
    logs: Sequence[str | Path],
    grid: str | Path | Grid,
    outdir: str | Path,
    *,
    variable: str | None = None,
    mode: str | None = None,
    channel: str | None = None,
    start: float | None = None,
    stop: float | None = None,
    scoring: Scoring | None = None,
    weights: Mapping[str, float] | None = None,
    block: int = BLOCK,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | None = None,
    plot: bool = False,
    top: int = 10,
    on_failure: Callable[[str, str], None] | None = None,
) -> SweepResult:
    """Sweep the grid's sets over ``logs``; see the module docstring for the outputs.

    ``workers``/``scheduler``: run the units on a Dask LocalCluster of that many
    processes, or on the cluster at that address; otherwise in this process.
    ``on_failure(log, reason)`` is told of each log that fails, as it happens.
    """
    began = time.perf_counter()
    scoring = scoring or Scoring()
    w = dict(report.WEIGHTS)
    w.update(weights or {})
    config_path = str(Path(config).resolve())
    gw = gateway_of(config_path, mode)
    g = grid if isinstance(grid, Grid) else load_grid(grid)
    name = choose_variable(gw.config, g, variable)
    base = gw.config.variable(name).params
    checked = g.validate(base)
    spec = SweepSpec(
        config=config_path,
        variable=name,
        grid=g,
        extra_baseline=checked.baseline is None,
        mode=mode,
        channel=channel,
        start=start,
        stop=stop,
        scoring=scoring,
    )
    baseline = len(g) if checked.baseline is None else checked.baseline
    paths = [str(Path(p).resolve()) for p in logs]
    if not paths:
        raise InputError("no log files given")
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: not a directory")
    out.mkdir(parents=True, exist_ok=True)
    per_lane = bytes_per_lane(checked.window_cycles)

    with contextlib.ExitStack() as stack:
        client = None
        if workers is not None or scheduler is not None:
            from gateway.tools.sweep import fleet

            client = stack.enter_context(fleet.cluster(workers, scheduler))
            memory = fleet.worker_memory(client) or available_memory()
            size = block_size(spec.n_sets, block, memory, per_lane)
            threads = fleet.worker_threads(client)
            # a unit for every worker thread: the sets of fewer logs than threads are split
            # further (each block of a log costs a pass of the bank's per-step overhead)
            want = math.ceil(threads / len(paths))
            if math.ceil(spec.n_sets / size) < want:
                size = max(1, math.ceil(spec.n_sets / want))
        else:
            size = block_size(spec.n_sets, block, available_memory(), per_lane)
        units = plan(paths, spec.n_sets, size)
        parts = Parts(out)
        stack.callback(parts.close)
        if client is not None:
            from gateway.tools.sweep import fleet

            bar = _Bar(progress, " units", len(units))
            outcomes: Iterator[Outcome] = fleet.run_dask(client, spec, units, bar.update)
        else:
            bar = _Bar(progress, " lane-cycles", None)
            blocks = math.ceil(spec.n_sets / size)

            def note(unit: Any, frames: int | None) -> None:
                name = Path(unit.path).name
                where = f"log {unit.log + 1}/{len(paths)} {name}"
                if frames is not None:
                    bar.note(f"{where}: decoding, {frames:,} frames")
                else:
                    bar.note(f"{where}: block {unit.block + 1}/{blocks}")

            outcomes = run_local(spec, units, bar.update, note)
        stack.callback(bar.close)
        failed: dict[int, str] = {}
        infos: dict[int, Any] = {}
        done: dict[int, int] = {}
        lane_cycles = 0
        unit_s = unit_cpu_s = 0.0
        for unit, outcome in outcomes:
            if isinstance(outcome, UnitResult):
                parts.put(outcome)
                infos.setdefault(unit.log, outcome.log)
                done[unit.log] = done.get(unit.log, 0) + 1
                lane_cycles += outcome.log.steps * (unit.stop - unit.start)
                unit_s += outcome.seconds
                unit_cpu_s += outcome.cpu_seconds
            elif unit.log not in failed:
                reason = str(outcome) if isinstance(outcome, QuadvoteError) else _reason(outcome)
                failed[unit.log] = reason
                if on_failure is not None:
                    on_failure(paths[unit.log], reason)
        bar.close()
        blocks = math.ceil(spec.n_sets / size)
        ok = [i for i in range(len(paths)) if i not in failed and done.get(i, 0) == blocks]
        result = _finish(spec, base, paths, ok, failed, infos, parts, blocks, size, w, out,
                         baseline, plot, top)  # fmt: skip
    result.lane_cycles = lane_cycles
    result.seconds = time.perf_counter() - began
    result.unit_seconds, result.unit_cpu_seconds = unit_s, unit_cpu_s
    result.summary["run"] = {
        "units": len(units),
        "block": size,
        "workers": workers,
        "scheduler": scheduler,
        "lane_cycles": lane_cycles,
        "seconds": result.seconds,
        "unit_seconds": unit_s,  # the units' own times, added up (on their workers)
        "unit_cpu_seconds": unit_cpu_s,  # and the CPU time their processes spent
    }
    with atomic_output(out / "sweep.summary.json") as f:
        json.dump(result.summary, f, indent=1, default=_json_default)
        f.write("\n")
    return result


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _finish(
    spec: SweepSpec,
    base: Any,
    paths: list[str],
    ok: list[int],
    failed: Mapping[int, str],
    infos: Mapping[int, Any],
    parts: Parts,
    blocks: int,
    size: int,
    weights: Mapping[str, float],
    out: Path,
    baseline: int,
    plot: bool,
    top: int,
) -> SweepResult:
    n = spec.n_sets
    totals = report.Totals(n)
    outputs = {
        "sets": str(out / "sweep.csv"),
        "logs": str(out / "sweep.logs.csv"),
        "detections": str(out / "sweep.detections.csv"),
        "summary": str(out / "sweep.summary.json"),
    }
    if ok:
        with (
            atomic_output(outputs["logs"]) as logs_f,
            atomic_output(outputs["detections"]) as det_f,
        ):
            logs_f.write(report.logs_header())
            det_f.write(report.DETECTION_HEADER)
            for i in ok:
                for b in range(blocks):
                    r = parts.get(i, b)
                    cols = report.log_columns(r.metrics, weights)
                    truth = r.metrics.has_truth
                    totals.add(r.unit.start, r.unit.stop, cols, truth)
                    report.write_log_rows(logs_f, paths[i], r.unit.start, cols, truth)
                    report.write_detections(det_f, paths[i], r.unit.start, r.metrics, r.log.faults)
    cols = totals.columns()
    order = report.ranking(cols["score"])
    table = _set_table(spec, base, baseline)
    if ok:
        with atomic_output(outputs["sets"]) as f:
            report.write_sets(f, table, cols, order)
    shares = report.explained(table.values, cols["score"]) if ok else np.zeros(len(table.keys))
    warnings = [w for i in ok for w in infos[i].warnings]
    summary: dict[str, Any] = {
        "config": spec.config,
        "variable": spec.variable,
        "grid": spec.grid.source,
        "sets": n,
        "keys": list(table.keys),
        "baseline": baseline,
        "scoring": {
            "window_s": spec.scoring.window_s,
            "disturbances": list(spec.scoring.disturbances),
            "weights": dict(weights),
        },
        "logs": [_log_entry(paths[i], infos.get(i), failed.get(i)) for i in range(len(paths))],
        "explained": {k: float(s) for k, s in zip(table.keys, shares, strict=True)},
        "warnings": warnings,
        "outputs": {k: v for k, v in outputs.items() if ok or k == "summary"},
    }
    if ok:
        best = int(order[0])
        summary["best"] = {
            "set": best,
            "name": table.names[best],
            "score": float(cols["score"][best]),
            "values": {k: float(v) for k, v in zip(table.keys, table.values[best], strict=True)},
        }
        if plot:
            from gateway.tools.sweep.plot import plot_score

            png = out / "sweep.png"
            axes = plot_score(
                png,
                table.keys,
                table.values,
                cols["score"],
                shares,
                best,
                f"{spec.variable}: {n} sets over {len(ok)} logs",
            )
            outputs["plot"] = str(png)
            summary["outputs"]["plot"] = str(png)
            summary["plot_axes"] = list(axes)
    return SweepResult(
        spec=spec,
        table=table,
        columns=cols,
        order=order,
        outputs=outputs,
        summary=summary,
        failed=[(paths[i], r) for i, r in sorted(failed.items())],
        warnings=warnings,
    )


def _set_table(spec: SweepSpec, base: Any, baseline: int) -> report.SetTable:
    grid = spec.grid
    keys = grid.keys
    flat = {
        f"{section}.{leaf}": value
        for section, values in base.to_mapping().items()
        if isinstance(values, dict)
        for leaf, value in values.items()
    }
    values = np.zeros((spec.n_sets, len(keys)))
    names = []
    for i in range(spec.n_sets):
        if i < len(grid):
            over = dict(grid.overrides(i))
        elif isinstance(grid.baseline, tuple):
            over = dict(grid.baseline)
        else:
            over = {}
        values[i] = [over.get(k, flat[k]) for k in keys]
        names.append(spec.name(i))
    return report.SetTable(keys, values, names, baseline)


def _log_entry(path: str, info: Any, reason: str | None) -> dict[str, Any]:
    entry: dict[str, Any] = {"path": path, "status": "failed" if reason else "ok"}
    if reason:
        entry["reason"] = reason
    if info is not None and not reason:
        entry.update(
            steps=info.steps,
            duration_s=info.duration_s,
            truth=info.truth,
            faults=[
                {
                    "index": f.index,
                    "kind": f.kind,
                    "signal": f.signal,
                    "start_s": f.start_s,
                    "end_s": f.end_s,
                }
                for f in info.faults
            ],
            pipeline=info.pipeline,
            report=info.report,
            warnings=info.warnings,
        )
    return entry


def _json_default(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    return str(x)


__all__ = ["SweepResult", "choose_variable", "sweep"]
