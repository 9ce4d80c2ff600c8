"""A fleet of logs, each replayed on its own: in this process or on Dask workers.

``quadvote replay LOG... -o OUTDIR --workers N | --scheduler ADDRESS | --each``: the
unit of work is one log, replayed by :func:`gateway.tools.replay.replay` exactly as a
single ``quadvote replay LOG -o OUTDIR/NAME`` replays it (the same config, options and
files; nothing of one log reaches another), so a log's outputs do not depend on where
or beside which other logs it ran. A worker reads the config and the log from their
paths, which every worker must see (a shared file system), writes the log's outputs
into OUTDIR/NAME itself and sends back only the log's summary and its row of
``fleet.csv``. A worker lost mid-log is Dask's to handle: the scheduler runs the log
again elsewhere, and the files it writes are renamed into place only when complete
(:func:`gateway.files.logs.write.atomic_output`), so a half-written log is never left
(the temporary files of a killed attempt are removed when the fleet ends).

NAME is the log's stem (its name without the log suffixes, as a single replay names
its files); a stem already taken by a log before it on the command line gets ``.2``,
``.3``, ... (the first free one): ``a/x.blf b/x.blf`` write OUTDIR/x/ and OUTDIR/x.2/.

``fleet.csv`` has one row per log, in command-line order: the cycles, the time at each
quality per variable (from its per-cycle CSV), the faults declared per variable,
sensor and kind (from its events), the Resets applied and refused, the E2E failures,
the timeouts and the longest gap, what the reader skipped, and for a log that could
not be replayed, the reason. ``fleet.png`` (``plot``) ranks the logs by their time
below quality 4. docs/fleet.md.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gateway.errors import InputError, QuadvoteError
from gateway.files.logs import LogSet, read_logs
from gateway.files.logs.write import atomic_output, output_dir
from gateway.tools.progress import Progress
from gateway.tools.replay import PROGRESS_EVERY, ReplayOptions, output_stem, replay
from gateway.voter.roles import EVENT_ROLES

FLEET_CSV = "fleet.csv"
FLEET_PNG = "fleet.png"
#: the event states that declare something wrong (a fault, a validity lost, E2E failing)
DECLARED = ("declared", "lost", "failed")
#: the per-sensor kinds counted: the lane roles with events, then E2E verdicts
LANE_KINDS = (*(r.name for r in EVENT_ROLES if r.lanes), "e2e")
#: the per-variable kinds counted (the 2-by-2 split)
VARIABLE_KINDS = tuple(r.name for r in EVENT_ROLES if not r.lanes)
#: the columns of every log, before the variables'
LOG_COLUMNS = (
    "log", "dir", "status", "error", "format", "frames", "cycles", "duration_s", "events",
    "resets_applied", "resets_refused", "e2e_failures", "timeouts", "error_frames",
    "longest_gap_s", "truncated", "skipped", "below4_s",
)  # fmt: skip


def variable_columns(name: str) -> tuple[str, ...]:
    """A variable's columns: seconds at quality 0..4 and below 4, faults declared (all
    kinds), then per sensor and kind, then the variable's own kinds."""
    return (
        *(f"{name}.q{q}_s" for q in range(5)),
        f"{name}.below4_s",
        f"{name}.faults",
        *(f"{name}.s{s}.{k}" for s in range(1, 5) for k in LANE_KINDS),
        *(f"{name}.{k}" for k in VARIABLE_KINDS),
    )


def columns(names: Sequence[str]) -> tuple[str, ...]:
    """``fleet.csv``'s header for a config's variables (in config order)."""
    return (*LOG_COLUMNS, *(c for n in names for c in variable_columns(n)))


@dataclass(frozen=True)
class FleetSpec:
    """What every log shares: the config and the replay's options."""

    config: str  # absolute: workers resolve it themselves
    mode: str | None = None
    fmt: str | None = None
    channel: str | None = None
    start: float | None = None
    stop: float | None = None
    plot: bool = False  # each log's figures (where matplotlib is installed)
    columnar: bool | None = None  # the replay's path: None its choice, False per frame
    options: ReplayOptions | None = None  # gaps, state, Resets on cue, own frames: per log
    topic: str | None = None  # the Dask event topic a worker reports its frames on


@dataclass(frozen=True)
class LogUnit:
    """One log: its place on the command line, its path, its output directory."""

    index: int
    path: str  # absolute
    name: str  # the output directory's name under OUTDIR
    outdir: str  # absolute


@dataclass
class LogOutcome:
    """What one log's replay gave: its summary and row, or why it could not be replayed."""

    unit: LogUnit
    row: dict[str, str]
    summary: dict[str, Any] | None = None
    error: str | None = None
    seconds: float = 0.0  # on its worker (for the record; not in fleet.csv)
    cpu_seconds: float = 0.0  # the CPU time its process spent on it
    pid: int = 0  # the process that replayed it

    @property
    def below4_s(self) -> dict[str, float]:
        return dict((self.summary or {}).get("quality_below_4_s", {}))


@dataclass
class FleetResult:
    """The whole fleet: every log's outcome in command-line order, and the files."""

    outcomes: list[LogOutcome]
    outputs: dict[str, str]
    seconds: float = 0.0
    workers: int | None = None
    scheduler: str | None = None
    cpu_per_process: dict[int, float] = field(default_factory=dict)

    @property
    def failed(self) -> list[LogOutcome]:
        return [o for o in self.outcomes if o.error is not None]


def out_names(paths: Sequence[str | Path]) -> list[str]:
    """Each log's output directory name: its stem, or ``stem.K`` (K = 2, 3, ... the first
    not taken) when a log before it already took it."""
    taken: set[str] = set()
    names = []
    for p in paths:
        stem = output_stem([p])
        name, k = stem, 2
        while name in taken:
            name, k = f"{stem}.{k}", k + 1
        taken.add(name)
        names.append(name)
    return names


def plan(paths: Sequence[str | Path], outdir: str | Path) -> list[LogUnit]:
    out = Path(outdir).resolve()
    return [
        LogUnit(i, str(Path(p).resolve()), name, str(out / name))
        for i, (p, name) in enumerate(zip(paths, out_names(paths), strict=True))
    ]


# ----------------------------------------------------------------------------- one log


@dataclass
class _Counted(LogSet):
    """The log's frames as they are, ``tick(frames so far)`` every PROGRESS_EVERY (the
    columnar replay, which reads the source in chunks, calls it after each chunk)."""

    tick: Callable[[int], None] | None = None

    def __iter__(self) -> Iterator[Any]:
        tick = self.tick
        for n, item in enumerate(super().__iter__(), 1):
            yield item
            if n % PROGRESS_EVERY == 0 and tick is not None:
                tick(n)


def replay_log(
    spec: FleetSpec,
    unit: LogUnit,
    frames: Callable[[int], None] | None = None,
) -> LogOutcome:
    """Replay one log into its directory: the same function in a process and on a worker.
    A log that cannot be replayed (unreadable, corrupt, empty) is an outcome with the
    reason; ``frames(n)`` is told the frames read so far as it goes."""
    from gateway.daemon.builder import load
    from gateway.files.config.buses import log_channel_map

    began, cpu = time.perf_counter(), time.process_time()
    row = {"log": unit.path, "dir": unit.name}
    try:
        gw = load(spec.config, mode=spec.mode)
        logs = read_logs(
            [unit.path],
            channel=spec.channel,
            start=spec.start,
            stop=spec.stop,
            buses=log_channel_map(gw.config.buses),  # redundant buses: channel -> bus
        )
        summary = replay(
            gw,
            _Counted(logs.sources, logs.origin, frames),
            unit.outdir,
            log_names=[unit.path],
            fmt=spec.fmt,
            progress=False,
            options=spec.options,
            columnar=spec.columnar,
        )
        if spec.plot:
            from gateway.tools import plot

            if plot.available():
                stem = Path(unit.outdir) / output_stem([unit.path])
                plot.plot_replay(summary, stem, gw.config, gw.db)
        as_dict = json.loads(Path(summary.outputs["summary"]).read_text(encoding="utf-8"))
        row.update(row_of(as_dict))
        outcome = LogOutcome(unit, row, summary=as_dict)
    except (QuadvoteError, OSError) as exc:
        reason = _reason(exc)
        row.update(status="failed", error=reason)
        outcome = LogOutcome(unit, row, error=reason)
    outcome.seconds = time.perf_counter() - began
    outcome.cpu_seconds = time.process_time() - cpu
    outcome.pid = os.getpid()
    return outcome


def replay_task(spec: FleetSpec, unit: LogUnit) -> LogOutcome:
    """:func:`replay_log` on a Dask worker, its frames reported on ``spec.topic``."""
    frames = None
    if spec.topic is not None:
        from distributed import get_worker

        worker = get_worker()
        topic = spec.topic

        def frames(n: int) -> None:
            worker.log_event(topic, (unit.index, n))

    return replay_log(spec, unit, frames)


def _reason(exc: BaseException) -> str:
    if isinstance(exc, QuadvoteError):
        return str(exc)
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror or exc}"
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _seconds(x: float) -> str:
    return f"{x:.3f}"


def row_of(summary: dict[str, Any]) -> dict[str, str]:
    """A replayed log's cells of ``fleet.csv``, from what the replay wrote: its summary,
    its events and its per-cycle CSVs (the time at each quality)."""
    p = summary["pipeline"]
    reports = summary["logs"]
    rate = float(summary["rate_hz"])
    below = {k: float(v) for k, v in summary["quality_below_4_s"].items()}
    row = {
        "status": "ok",
        "error": "",
        "format": ",".join(r["format"] for r in reports),
        "frames": str(summary["frames_in"]),
        "cycles": str(summary["cycles"]),
        "duration_s": _seconds(summary["cycles"] / rate),
        "events": str(summary["events"]),
        "resets_applied": str(p.get("resets", 0)),
        "resets_refused": str(p.get("resets_refused", 0)),
        "e2e_failures": str(p.get("e2e_failures", 0)),
        "timeouts": str(p.get("timeouts", 0)),
        "error_frames": str(p.get("error_frames", 0)),
        "longest_gap_s": _seconds(max(float(r["longest_gap_s"]) for r in reports)),
        "truncated": "; ".join(r["truncated"] for r in reports if r["truncated"]),
        "skipped": str(
            sum(r["skipped_lines"] + sum(r["skipped_objects"].values()) for r in reports)
        ),
        "below4_s": _seconds(sum(below.values())),
    }
    declared = _declared(summary["outputs"]["events"])
    names = [k[4:] for k in summary["outputs"] if k.startswith("csv:")]
    for name in names:
        at = quality_seconds(summary["outputs"][f"csv:{name}"])
        for q in range(5):
            row[f"{name}.q{q}_s"] = _seconds(at[q])
        row[f"{name}.below4_s"] = _seconds(below.get(name, 0.0))
        total = 0
        for s in range(1, 5):
            for k in LANE_KINDS:
                n = declared[name, s, k]
                row[f"{name}.s{s}.{k}"] = str(n)
                total += n if k != "e2e" else 0
        for k in VARIABLE_KINDS:
            n = declared[name, None, k]
            row[f"{name}.{k}"] = str(n)
            total += n
        row[f"{name}.faults"] = str(total)
    return row


def _declared(events_path: str) -> Counter[tuple[str, int | None, str]]:
    """(variable, sensor, kind) -> times declared, from a replay's events file."""
    out: Counter[tuple[str, int | None, str]] = Counter()
    with open(events_path, encoding="utf-8") as f:
        for line in f:
            e = json.loads(line)
            if e["state"] in DECLARED:
                out[e["variable"], e["signal"], e["kind"]] += 1
    return out


def quality_seconds(csv_path: str) -> list[float]:
    """Seconds at quality 0..4 of one per-cycle CSV: each cycle's quality holds until the
    next cycle (the last one's, for no time), as the stepper counts time below 4."""
    at = [0.0] * 5
    with open(csv_path, encoding="utf-8") as f:
        head = f.readline().rstrip("\n").split(",")
        j = head.index("quality")
        prev_t: float | None = None
        prev_q = 4
        for line in f:
            cells = line.split(",", j + 1)
            t = float(cells[0])
            if prev_t is not None:
                at[prev_q] += t - prev_t
            prev_t, prev_q = t, int(cells[j])
    return at


# ----------------------------------------------------------------------------- the fleet


class _Bars:
    """Two bars: logs done (of all) and frames read (of every log running)."""

    def __init__(self, enabled: bool | None, logs: int) -> None:
        self.logs = Progress(enabled, logs, unit=" logs")
        self.frames = Progress(enabled, None, unit=" frames")
        self._seen: dict[int, int] = {}

    def seen(self, index: int, n: int) -> None:
        """Log ``index`` has read ``n`` frames (a log run again counts from where it was)."""
        gain = n - self._seen.get(index, 0)
        if gain > 0:
            self._seen[index] = n
            self.frames.add(gain)

    def done(self, outcome: LogOutcome) -> None:
        if outcome.summary is not None:
            self.seen(outcome.unit.index, int(outcome.summary["frames_in"]))
        self.logs.add(1)
        self.logs.note(Path(outcome.unit.path).name)

    def close(self) -> None:
        self.frames.close()
        self.logs.close()


def _local(spec: FleetSpec, units: Iterable[LogUnit], bars: _Bars) -> Iterator[LogOutcome]:
    for unit in units:

        def frames(n: int, index: int = unit.index) -> None:
            bars.seen(index, n)

        yield replay_log(spec, unit, frames)


def _dask(client: Any, spec: FleetSpec, units: Sequence[LogUnit]) -> Iterator[LogOutcome]:
    from gateway.tools.cluster import run_tasks

    def key(unit: LogUnit) -> str:
        return f"quadvote-replay-{unit.index}-{spec.topic}"

    for unit, result in run_tasks(client, replay_task, spec, units, key):
        if isinstance(result, LogOutcome):
            yield result
        else:  # its workers kept dying, or it was cancelled
            reason = _reason(result)
            row = {"log": unit.path, "dir": unit.name, "status": "failed", "error": reason}
            yield LogOutcome(unit, row, error=reason)


def fleet(
    config: str | Path,
    logs: Sequence[str | Path],
    outdir: str | Path,
    *,
    mode: str | None = None,
    fmt: str | None = None,
    channel: str | None = None,
    start: float | None = None,
    stop: float | None = None,
    plot: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | None = None,
    on_done: Callable[[LogOutcome], None] | None = None,
    columnar: bool | None = None,
    options: ReplayOptions | None = None,
) -> FleetResult:
    """Replay every log on its own into OUTDIR/NAME and write ``fleet.csv`` (and, with
    ``plot``, each log's figures and ``fleet.png``); on a Dask LocalCluster of
    ``workers`` processes, on the cluster at ``scheduler``, or else in this process.
    ``on_done(outcome)`` is told of each log as it ends, in the order they end.
    ``columnar``: each log's replay path, as :func:`gateway.tools.replay.replay`'s (None:
    the columnar one where it can replay the log, False: frame by frame); ``options``
    apply to each log on its own, as to a single replay (``reset_at`` in each log's own
    time from its first frame)."""
    from gateway.daemon.builder import load

    began = time.perf_counter()
    if not logs:
        raise InputError("no log files given")
    config_path = str(Path(config).resolve())
    names = [v.name for v in load(config_path, mode=mode).config.variables]  # checked once
    out = output_dir(outdir)
    units = plan(logs, out)
    spec = FleetSpec(
        config_path, mode, fmt, channel, start, stop, plot, columnar=columnar, options=options
    )
    outcomes: dict[int, LogOutcome] = {}
    with contextlib.ExitStack() as stack:
        bars = _Bars(progress, len(units))
        stack.callback(bars.close)
        if workers is not None or scheduler is not None:
            from gateway.tools.cluster import cluster

            client = stack.enter_context(cluster(workers, scheduler, task="replay"))
            spec = FleetSpec(**{**spec.__dict__, "topic": f"quadvote-replay-{uuid.uuid4().hex}"})
            client.subscribe_topic(spec.topic, lambda event: bars.seen(*event[1]))
            stack.callback(client.unsubscribe_topic, spec.topic)
            running: Iterator[LogOutcome] = _dask(client, spec, units)
        else:
            running = _local(spec, units, bars)
        for outcome in running:
            outcomes[outcome.unit.index] = outcome
            bars.done(outcome)
            if on_done is not None:
                on_done(outcome)
    ordered = [outcomes[u.index] for u in units]
    for u in units:  # what a worker killed mid-log left: its outputs' temporary files
        for tmp in Path(u.outdir).glob(f".{output_stem([u.path])}.*.tmp"):
            with contextlib.suppress(OSError):
                tmp.unlink()
    outputs = {"fleet": str(out / FLEET_CSV)}
    header = columns(names)
    with atomic_output(outputs["fleet"]) as f:
        f.write(",".join(header) + "\n")
        for o in ordered:
            f.write(",".join(_cell(o.row.get(c, "")) for c in header) + "\n")
    ok = [o for o in ordered if o.error is None]
    if plot and ok:
        from gateway.tools import plot as figures

        if figures.available():
            png = out / FLEET_PNG
            figures.plot_fleet(
                png,
                [o.unit.name for o in ok],
                [o.below4_s for o in ok],
                f"{len(ok)} logs ranked by their time below quality 4",
            )
            outputs["plot"] = str(png)
    cpu: dict[int, float] = {}
    for o in ordered:
        cpu.setdefault(o.pid, 0.0)
        cpu[o.pid] += o.cpu_seconds
    return FleetResult(
        ordered,
        outputs,
        seconds=time.perf_counter() - began,
        workers=workers,
        scheduler=scheduler,
        cpu_per_process=cpu,
    )


def _cell(text: str) -> str:
    """A CSV cell: quoted when it holds a comma, a quote or a line break (a reason)."""
    if any(c in text for c in ',"\n\r'):
        return '"' + text.replace('"', '""') + '"'
    return text


__all__ = [
    "FLEET_CSV",
    "FLEET_PNG",
    "FleetResult",
    "FleetSpec",
    "LogOutcome",
    "LogUnit",
    "columns",
    "fleet",
    "out_names",
    "plan",
    "quality_seconds",
    "replay_log",
    "row_of",
]
