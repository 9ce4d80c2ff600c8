"""The live view on stderr: the four inputs, the vote, and why each lane is out of it.

In a terminal it is a block of lines redrawn in place, laid out for the width the
terminal has at each redraw (wide: every reason with its paper section; narrow:
the reasons alone; every line fits, so nothing wraps). Elsewhere (a pipe, the
journal) it is a log: one line each time a lane leaves or rejoins the vote or a
fault event happens, so a reader of the log sees the same story.
"""

from __future__ import annotations

import math
import re
import textwrap
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TextIO

from gateway.core.pipeline import FaultEvent
from gateway.tools.demo.reasons import lane_status
from gateway.tools.demo.timeline import Cycle, Timeline
from gateway.tools.monitor.lanes import lane_text

#: from this width on, the wide layout
WIDE = 120

_ESC = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


@dataclass(frozen=True)
class Progress:
    """What the view says about the run itself."""

    speed: float
    slots: int
    skipped: int = 0  # deadlines skipped so far
    late: int = 0  # late wake-ups so far
    virtual: bool = False


def fit(line: str, width: int) -> str:
    """``line`` cut to ``width`` columns (the last one an ellipsis when cut)."""
    if width <= 0 or len(line) <= width:
        return line
    return line[: max(width - 1, 0)] + "…"


def valid_bits(cycle: Cycle, v: int) -> str:
    return "".join("1" if b else "0" for b in cycle.out.valid[v])


def event_words(event: FaultEvent) -> str:
    sig = "" if event.signal is None else f"S{event.signal} "
    return f"{sig}{event.kind} {event.state}"


def render(
    cycle: Cycle, timeline: Timeline, width: int, progress: Progress, variable: int = 0
) -> list[str]:
    """The view of one cycle of one variable, every line at most ``width - 1`` wide."""
    v = variable
    out = cycle.out
    name = timeline.names[v]
    wide = width >= WIDE
    lanes = [lane_status(cycle, timeline, v, i) for i in range(4)]
    used = " ".join(f"S{s.signal}" for s in lanes if s.voted) or "none"
    duration = timeline.slots * timeline.period
    head = f"t = {cycle.t:6.2f} s of {duration:.0f}"
    vote = (
        f"{name}: voted {float(out.voted[v]):6.2f}  faded {float(out.faded[v]):6.2f}  "
        f"quality {int(out.quality[v])} ({used})  valid {valid_bits(cycle, v)}"
    )
    clock = "virtual clock" if progress.virtual else f"{progress.speed:g}x"
    if wide:
        run = f"cycle {cycle.slot + 1} of {progress.slots} at {clock}"
        if progress.skipped:
            run += f", NOT in real time: {progress.skipped} deadlines skipped"
        if progress.late:
            run += f", {progress.late} late wake-ups"
    else:
        run = f"cycle {cycle.slot + 1}/{progress.slots} at {clock}"
        if progress.skipped:
            run += f"; NOT real time: {progress.skipped} skipped"
        if progress.late:
            run += f", {progress.late} late"
    lines = [f"{head}   {vote}" if wide else head, f"  {run}" if wide else f"  {vote}"]
    lines += [lane_text(s, wide) for s in lanes]
    last = timeline.last_event
    lines.append(
        f"  last event: {last[0]:.2f} s  {event_words(last[1])}" if last else "  last event: none"
    )
    if wide:
        lines.append(
            "  quality: how many signals the vote used (§2.5); valid: the consolidated "
            "validities of S1..S4 (§2.4); OUT: left out of this cycle's vote, and why"
        )
    else:
        lines.append(f"  {run}")
    return [fit(line, width - 1) for line in lines]


class Terminal:
    """Draws the view in place on a terminal, or writes it as a log elsewhere."""

    def __init__(self, stream: TextIO, tty: bool) -> None:
        self.stream = stream
        self.tty = tty
        self._drawn: list[str] = []  # the block on screen now
        self._lock = threading.Lock()  # the view (main thread) and log lines (their thread)

    def _rows(self, width: int) -> int:
        """Screen rows the drawn block takes at ``width`` (more if the terminal shrank)."""
        return sum(
            max(1, math.ceil(len(_ESC.sub("", line)) / max(width, 1))) for line in self._drawn
        )

    def draw(self, lines: Sequence[str], width: int) -> None:
        """Replace the block on screen with ``lines`` (terminal only)."""
        with self._lock:
            self._draw(lines, width)

    def _draw(self, lines: Sequence[str], width: int) -> None:
        # line by line (erase line, write): an erase to the end of the screen from its top
        # would push the screen into tmux's history, and old blocks would pile up there
        up = self._rows(width)
        text = (f"\x1b[{up}F" if up else "\r") + "".join(f"\x1b[2K{line}\n" for line in lines)
        extra = up - len(lines)
        if extra > 0:  # the old block was taller: blank its rows, back to below the new one
            text += "\x1b[2K\n" * extra + f"\x1b[{extra}F"
        self.stream.write(text)
        self.stream.flush()
        self._drawn = list(lines)

    def note(self, line: str, width: int | None = None) -> None:
        """A line that stays: above the block in a terminal, a log line elsewhere."""
        if self.tty:
            line = "\n".join(
                textwrap.fill(part, max((width or 80) - 1, 20), subsequent_indent="  ")
                for part in line.split("\n")
            )
        with self._lock:
            if self.tty and self._drawn:
                block = self._drawn
                self._draw([], width or 80)
                self.stream.write(line + "\n")
                self._draw(block, width or 80)
            else:
                self.stream.write(line + "\n")
                self.stream.flush()


class LogFeed:
    """The log form of the view: one line per change of a lane's place in the vote or
    per fault event, with the inputs and the vote of that cycle."""

    def __init__(self, timeline: Timeline) -> None:
        self.timeline = timeline
        self.seen = 0  # the next slot to look at
        self._prev: tuple[bytes, ...] | None = None

    def lines(self) -> list[str]:
        """The lines for the cycles recorded since the last call."""
        tl = self.timeline
        newest = tl.newest
        out = []
        for k in range(self.seen, newest + 1):
            cycle = tl.cycle(k)
            if cycle is None:
                continue
            key = tuple(a.tobytes() for a in (cycle.out.used, cycle.out.valid, cycle.valid_in))
            if key != self._prev or cycle.events:
                for v in range(len(self.timeline.names)):
                    out.append(self.line(cycle, v))
            self._prev = key
        self.seen = newest + 1
        return out

    def line(self, cycle: Cycle, v: int) -> str:
        tl = self.timeline
        lanes = [lane_status(cycle, tl, v, i) for i in range(4)]
        inputs = " ".join(f"{s.value:.2f}" for s in lanes)
        why = [
            f"S{s.signal} {'voted' if s.voted else 'out'}"
            + (": " + ", ".join(r.words(sections=False) for r in s.reasons) if s.reasons else "")
            for s in lanes
            if not s.voted or s.reasons
        ]
        events = "; ".join(event_words(e) for e in cycle.events if e.variable == tl.names[v])
        o = cycle.out
        text = (
            f"t={cycle.t:6.2f} s  {tl.names[v]}  inputs {inputs}  voted {float(o.voted[v]):.2f}  "
            f"quality {int(o.quality[v])}  valid {valid_bits(cycle, v)}"
        )
        if why:
            text += "  " + "; ".join(why)
        if events:
            text += f"  [{events}]"
        return text
