"""What the machine did while the demo ran, and what most likely made cycles late.

A live cycle is late when the thread that should run (the loop at its deadline,
the player at a frame's time) is ready and does not run. On a Linux machine
three things take the CPUs from it, and ``/proc/stat`` and this process's own
CPU clock tell them apart:

* *host steal*: a virtual machine's host ran something else while one of its
  vCPUs wanted to run (the ``steal`` column of ``/proc/stat``);
* *another process's CPU*: the CPUs were busy (user, nice, system, irq,
  softirq) beyond what this process used;
* *the demo's own cycle cost*: this process itself (the loop, the player, the
  view) kept the CPUs, or one thread of it kept another waiting.

The view's thread takes a :class:`Sample` at each refresh (a tenth of a second);
:func:`attribute` then looks only at the samples around the cycles the run did
not keep (from the timeline's check and the loop's overrun incidents) and names
the largest of the three. It is a likely cause, measured, not a proof: the
sampling is a tenth of a second, a stall is a few milliseconds.
"""

from __future__ import annotations

import itertools
import math
import os
import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

PROC_STAT = "/proc/stat"
PROC = "/proc"

#: host steal worth naming, in CPUs (a tenth of one)
STEAL_CPUS = 0.1
#: other processes' CPU worth naming, in CPUs (half of one)
OTHERS_CPUS = 0.5


def _ticks() -> float:
    try:
        return float(os.sysconf("SC_CLK_TCK"))
    except (ValueError, OSError, AttributeError):
        return 100.0


def read_stat(text: str, hz: float) -> tuple[float, float] | None:
    """(busy, steal) CPU seconds of all CPUs from the text of ``/proc/stat``."""
    first = text.split("\n", 1)[0].split()
    if len(first) < 8 or first[0] != "cpu":
        return None
    try:
        user, nice, system, _idle, _iowait, irq, softirq = (int(x) for x in first[1:8])
        steal = int(first[8]) if len(first) > 8 else 0
    except ValueError:
        return None
    return (user + nice + system + irq + softirq) / hz, steal / hz


@dataclass(frozen=True)
class Sample:
    """The machine's CPU counters at one moment."""

    t: float  # on the loop's clock (scenario seconds)
    real: float  # monotonic seconds
    busy: float  # CPU seconds all CPUs have run anything (steal apart)
    steal: float  # CPU seconds the host took from this machine's CPUs
    own: float  # this process's CPU seconds


class Sampler:
    """Takes :class:`Sample` s; a machine without ``/proc/stat`` gives none."""

    def __init__(self, now: Callable[[], float], stat: str = PROC_STAT) -> None:
        self.now = now
        self.hz = _ticks()
        self.samples: list[Sample] = []
        self.cpus = os.cpu_count() or 1
        try:
            self._fd: int | None = os.open(stat, os.O_RDONLY)
        except OSError:
            self._fd = None
        self._procs0: dict[int, tuple[str, float]] = {}

    def sample(self) -> None:
        if self._fd is None:
            return
        try:
            got = read_stat(os.pread(self._fd, 512, 0).decode("ascii", "replace"), self.hz)
        except OSError:
            got = None
        if got is not None:
            self.samples.append(
                Sample(self.now(), time.monotonic(), got[0], got[1], time.process_time())
            )

    def start(self) -> None:
        self._procs0 = processes(self.hz)
        self.sample()

    def busiest(self) -> tuple[str, float] | None:
        """The other process that used the most CPU since :meth:`start`: (name, seconds)."""
        if not self._procs0:
            return None
        return busiest(self._procs0, processes(self.hz), os.getpid())

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def processes(hz: float, root: str = PROC) -> dict[int, tuple[str, float]]:
    """pid -> (command name, CPU seconds) of every process readable under ``root``."""
    out: dict[int, tuple[str, float]] = {}
    try:
        names = os.listdir(root)
    except OSError:
        return out
    for name in names:
        if not name.isdigit():
            continue
        try:
            with open(f"{root}/{name}/stat", "rb") as f:
                text = f.read().decode("ascii", "replace")
        except OSError:
            continue
        left, right = text.find("("), text.rfind(")")
        rest = text[right + 2 :].split()
        if left < 0 or len(rest) < 13:
            continue
        try:
            out[int(name)] = (text[left + 1 : right], (int(rest[11]) + int(rest[12])) / hz)
        except ValueError:
            continue
    return out


def busiest(
    before: dict[int, tuple[str, float]], after: dict[int, tuple[str, float]], own: int
) -> tuple[str, float] | None:
    """The process other than ``own`` whose CPU rose the most between two snapshots."""
    best: tuple[str, float] | None = None
    for pid, (name, cpu) in after.items():
        if pid == own:
            continue
        used = cpu - before.get(pid, (name, 0.0))[1]
        if used > 0 and (best is None or used > best[1]):
            best = (name, used)
    return best


@dataclass(frozen=True)
class Blame:
    """The likely cause of the cycles a run did not keep, in CPUs (of ``cpus``)."""

    kind: str  # "steal", "others", "own", or "unknown" (no samples)
    cycles: int  # the cycles it is about
    steal: float
    others: float
    own: float
    cpus: int
    loop_cpu_s: float  # the loop's CPU per cycle (99th percentile), real seconds
    budget_s: float  # half a period in real seconds: what a cycle may take
    busiest: tuple[str, float] | None = None
    load: str = ""

    def line(self) -> str:
        """One line: the cause, then the figures it was told from."""
        if self.kind == "unknown":
            return (
                f"Likely cause of the {self.cycles} late cycles: not measured (no /proc/stat "
                "samples around them)."
            )
        words = {
            "steal": "host steal (the machine's host ran something else on its CPUs)",
            "others": "another process's CPU",
            "own": "the demo's own cycle cost",
        }[self.kind]
        other = ""
        if self.busiest is not None:
            other = f" (the busiest: {self.busiest[0]}, {self.busiest[1]:.1f} s of CPU in the run)"
        load = f"; load average {self.load}" if self.load else ""
        text = (
            f"Likely cause of the {self.cycles} late cycles: {words}. Around them, other "
            f"processes kept {self.others:.1f} of the {self.cpus} CPUs busy{other}, this demo "
            f"{self.own:.1f}, host steal {self.steal:.2f}{load}; a loop cycle took "
            f"{self.loop_cpu_s * 1e3:.2f} ms of CPU (99th percentile) of the "
            f"{self.budget_s * 1e3:.2f} ms a cycle may take."
        )
        return text


def windows(
    samples: Sequence[Sample], spans: Iterable[tuple[float, float]]
) -> list[tuple[Sample, Sample]]:
    """The pairs of consecutive samples whose interval overlaps one of ``spans``."""
    ordered = sorted(spans)
    out = []
    for a, b in itertools.pairwise(samples):
        if any(s <= b.t and e >= a.t for s, e in ordered):
            out.append((a, b))
    return out


def attribute(
    samples: Sequence[Sample],
    spans: Sequence[tuple[float, float]],
    *,
    cycles: int,
    cpus: int,
    loop_cpu_s: float,
    budget_s: float,
    busiest: tuple[str, float] | None = None,
    load: str = "",
) -> Blame:
    """Name the likely cause of the late ``spans`` (loop-clock intervals) from ``samples``."""
    pairs = windows(samples, spans)
    real = sum(b.real - a.real for a, b in pairs)
    if not pairs or real <= 0:
        return Blame("unknown", cycles, math.nan, math.nan, math.nan, cpus, loop_cpu_s, budget_s)
    busy = sum(b.busy - a.busy for a, b in pairs) / real
    steal = sum(b.steal - a.steal for a, b in pairs) / real
    own = sum(b.own - a.own for a, b in pairs) / real
    others = max(0.0, busy - own)
    if steal >= STEAL_CPUS and steal >= others:
        kind = "steal"
    elif others >= OTHERS_CPUS and others >= own:
        kind = "others"
    elif loop_cpu_s > budget_s or own >= others:
        kind = "own"
    else:
        kind = "others"
    return Blame(kind, cycles, steal, others, own, cpus, loop_cpu_s, budget_s, busiest, load)


def p99(values: Sequence[float]) -> float:
    """The 99th percentile (nan of nothing)."""
    if len(values) < 2:
        return values[0] if values else math.nan
    return statistics.quantiles(values, n=100)[98]


def load_average(path: str = "/proc/loadavg") -> str:
    try:
        with open(path) as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return ""
