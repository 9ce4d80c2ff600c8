"""``quadvote monitor`` running: a capture thread feeding the view model, and what shows it.

The capture thread takes frames from the bus (opened read-only through
:class:`gateway.canbus.bus.GatewayBus`: nothing is ever sent, and an interface
that goes away and comes back is reopened) or from a log paced as ``quadvote
play`` paces it (:class:`gateway.tools.play.Pacer`), and feeds
:class:`~gateway.tools.monitor.model.Monitor` under a lock. The main thread asks
for a view about ten times a second and shows it: on the terminal (rich's
``Live`` on the alternate screen, keys read in cbreak mode), as one snapshot
(``--once``) or as one JSON object per refresh (``--json``). Pausing freezes
the display, never the capture.

``r`` asks the gateway on this host for a Reset of the selected variable
through its local socket (``quadvote reset``'s client,
:func:`gateway.daemon.reset_socket.ask`), in a thread of its own, after a
confirmation; the gateway's answer (applied, or refused and why) is shown.
"""

from __future__ import annotations

import json
import os
import select
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, ClassVar

import can

from gateway.files.config import GatewayConfig
from gateway.tools.monitor.model import Monitor, View

if TYPE_CHECKING:  # the screen needs rich (the monitor extra); --json must not
    from gateway.tools.monitor.render import Screen

#: refreshes per second of the display and of --json
REFRESH_S = 0.1
#: a Reset answer stays on the footer this long (s)
NOTE_S = 15.0


class Capture:
    """Feeds a :class:`Monitor` from a frame source in a thread; ``now()`` on its clock."""

    def __init__(self, monitor: Monitor, now: Callable[[], float]) -> None:
        self.monitor = monitor
        self.lock = threading.Lock()
        self._now = now
        self.stop = threading.Event()
        self.ended = ""  # why the source ended ("" while it runs)
        self.error: BaseException | None = None
        self.thread: threading.Thread | None = None

    def now(self) -> float:
        return self._now()

    def sink(self, msg: can.Message, t: float) -> None:
        with self.lock:
            self.monitor.feed(msg, t)

    def view(self) -> View:
        with self.lock:
            return self.monitor.view(self.now())

    def start(self, body: Callable[[], None]) -> Capture:
        def run() -> None:
            try:
                body()
            except Exception as exc:  # shown by the caller, never a dead thread in silence
                self.error = exc
                self.ended = f"capture stopped: {exc}"

        self.thread = threading.Thread(target=run, name="monitor-capture", daemon=True)
        self.thread.start()
        return self

    def close(self) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join(2.0)


def from_bus(monitor: Monitor, config: GatewayConfig) -> tuple[Capture, str]:
    """Capture from the config's bus (BusError, one line, if it cannot be opened)."""
    from gateway.canbus.bus import GatewayBus

    bus = GatewayBus.open(config.bus)  # every id: inputs, outputs, status; never a send
    cap = Capture(monitor, bus.clock)
    monitor.start = bus.clock()

    def body() -> None:
        try:
            while not cap.stop.is_set():
                if not bus.connected:
                    bus.maybe_reconnect()
                bus.wait(bus.clock() + REFRESH_S, cap.sink)
        finally:
            bus.shutdown()

    return cap.start(body), bus.name


@dataclass
class _LogClock:
    """Log time now: the pacer's while the reader waits for the next frame (so time runs
    on through the log's pauses, as on the bus); the newest frame's while the reader is
    behind (a speed faster than this machine decodes: the view is never ahead of the
    frames it has); frozen at the last frame once the log has ended."""

    pacer: Any
    last: float
    waiting: bool = False
    done: bool = False

    def __call__(self) -> float:
        p = self.pacer
        if self.done or not self.waiting or p.wall0 is None:
            return self.last
        return float(p.t0 + p.skipped + (p.clock() - p.wall0) * p.speed)


def from_log(
    monitor: Monitor, frames: Iterable[tuple[can.Message, float]], origin: float, speed: float
) -> tuple[Capture, str]:
    """Capture from a log at ``speed`` times its pace (``quadvote play``'s pacing)."""
    from gateway.tools.play import Pacer

    pacer = Pacer(speed)
    clock = _LogClock(pacer, origin)
    cap = Capture(monitor, clock)
    monitor.start = origin

    def body() -> None:
        n = 0
        for msg, t in frames:
            if cap.stop.is_set():
                return
            due = pacer.deadline(t)
            clock.waiting = True
            while True:  # sleep to the frame's time in short steps: stop stays prompt
                left = due - pacer.clock()
                if left <= 0 or cap.stop.wait(min(left, REFRESH_S)):
                    break
            clock.waiting = False
            if cap.stop.is_set():
                return
            clock.last = t
            cap.sink(msg, t)
            n += 1
        clock.done = True
        cap.ended = f"log ended after {n} frames"

    return cap.start(body), "log"


# ------------------------------------------------------------------------------- outputs


def run_json(cap: Capture, out: IO[str], duration: float | None, interval: float) -> int:
    """One JSON object per refresh, until the duration, the log's end or a signal."""
    end = time.monotonic() + duration if duration is not None else None
    while True:
        finished = (
            bool(cap.ended) or cap.stop.is_set() or (end is not None and time.monotonic() >= end)
        )
        doc = cap.view().as_json()
        if cap.ended:
            doc["ended"] = cap.ended
        out.write(json.dumps(doc, separators=(",", ":")) + "\n")
        out.flush()
        if finished:
            return 0
        cap.stop.wait(interval)


def run_once(cap: Capture, out: IO[str], duration: float, screen: Screen, width: int) -> int:
    """Capture for ``duration`` (or to the log's end), then print one snapshot."""
    from gateway.tools.monitor.render import snapshot

    end = time.monotonic() + duration
    while not cap.ended and not cap.stop.is_set() and time.monotonic() < end:
        cap.stop.wait(REFRESH_S)
    screen.ended = cap.ended
    out.write(snapshot(cap.view(), screen, width))
    out.flush()
    return 0


class _Keys:
    """The terminal's keys in cbreak mode (echo off, no line buffering), restored on exit."""

    NAMES: ClassVar[dict[bytes, str]] = {
        b"\x1b[A": "up",
        b"\x1bOA": "up",
        b"\x1b[B": "down",
        b"\x1bOB": "down",
        b"\x1b[5~": "pgup",
        b"\x1b[6~": "pgdn",
        b"\x1b[D": "left",
        b"\x1b[C": "right",
        b" ": "space",
    }

    def __init__(self, fd: int) -> None:
        import termios
        import tty

        self.fd = fd
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)

    def read(self, timeout: float) -> list[str]:
        ready, _, _ = select.select([self.fd], [], [], max(timeout, 0.0))
        if not ready:
            return []
        data = os.read(self.fd, 64)
        keys = []
        i = 0
        while i < len(data):
            for seq, name in self.NAMES.items():
                if data.startswith(seq, i):
                    keys.append(name)
                    i += len(seq)
                    break
            else:
                keys.append(chr(data[i]) if data[i] < 128 else "")
                i += 1
        return keys

    def close(self) -> None:
        import termios

        termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)


class _Resetter:
    """``r``: asks for confirmation, then the gateway, in a thread; keeps the answer."""

    def __init__(self, config: GatewayConfig, socket: Path | None) -> None:
        from gateway.daemon.reset_socket import socket_path

        self.path = socket if socket is not None else socket_path(config)
        self.pending: str | None = None  # the variable waiting for a yes
        self.note = ""
        self.style = ""
        self.until = 0.0
        self._thread: threading.Thread | None = None

    def _say(self, text: str, style: str) -> None:
        self.note, self.style, self.until = text, style, time.monotonic() + NOTE_S

    def key(self, key: str, name: str) -> bool:
        """Handles ``key`` when it is the dialogue's; True when it was."""
        if self.pending is not None:
            variable, self.pending = self.pending, None
            if key in ("y", "Y"):
                self._ask(variable)
            else:
                self._say(f"Reset {variable}: not asked", "")
            return True
        if key != "r":
            if self.note and key:
                self.note = ""
            return False
        if self._thread is not None and self._thread.is_alive():
            return True
        if self.path is None:
            self._say(
                "Reset: this config gives the gateway no local Reset socket "
                "(reset_policy.local, or a record beside which it is made)",
                "bold red",
            )
            return True
        self.pending = name
        self.note = f"Reset {name}? y: yes, any other key: no (the gateway's socket {self.path})"
        self.style, self.until = "reverse", float("inf")
        return True

    def _ask(self, variable: str) -> None:
        from gateway.daemon.reset_socket import ask
        from gateway.errors import QuadvoteError

        self._say(f"Reset {variable}: asking the gateway ...", "")
        path = self.path
        assert path is not None

        def run() -> None:
            try:
                answer = ask(path, [variable], timeout=5.0)
            except QuadvoteError as exc:
                self._say(f"Reset {variable}: could not ask: {exc}", "bold red")
                return
            if "error" in answer:
                self._say(f"Reset {variable}: the gateway said: {answer['error']}", "bold red")
                return
            words = []
            for d in answer.get("decisions", []):
                if d.get("applied"):
                    words.append(f"{d['variable']}: applied")
                else:
                    words.append(f"{d['variable']}: refused: {d.get('reason', '')}")
            ok = all(d.get("applied") for d in answer.get("decisions", []))
            self._say("Reset " + "; ".join(words), "bold green" if ok else "bold red")

        self._thread = threading.Thread(target=run, name="monitor-reset", daemon=True)
        self._thread.start()

    def current(self) -> tuple[str, str]:
        if self.note and time.monotonic() > self.until:
            self.note = ""
        return self.note, self.style


def run_tui(
    cap: Capture,
    screen: Screen,
    config: GatewayConfig,
    socket: Path | None = None,
    interval: float = REFRESH_S,
) -> int:
    """The live view on the terminal until ``q``."""
    from rich.console import Console, Group
    from rich.live import Live

    from gateway.tools.monitor.render import lines

    console = Console(highlight=False, emoji=False)
    keys = _Keys(sys.stdin.fileno())
    resets = _Resetter(config, socket)
    n = len(config.variables)
    view = cap.view()
    try:
        with Live(console=console, screen=True, auto_refresh=False, transient=False) as live:
            next_draw = 0.0
            while not cap.stop.is_set():
                now = time.monotonic()
                if now >= next_draw:
                    if not screen.paused:
                        view = cap.view()
                    screen.ended = cap.ended
                    screen.note, screen.note_style = resets.current()
                    w, h = console.size
                    live.update(Group(*lines(view, screen, w, h)), refresh=True)
                    next_draw = now + interval
                for key in keys.read(next_draw - time.monotonic()):
                    name = config.variables[screen.selected].name
                    if resets.key(key, name):
                        next_draw = 0.0
                        continue
                    if key in ("q", "Q"):
                        return 0
                    if key == "space":
                        screen.paused = not screen.paused
                    elif key in ("up", "left", "k"):
                        screen.selected = (screen.selected - 1) % n
                    elif key in ("down", "right", "j"):
                        screen.selected = (screen.selected + 1) % n
                    elif key == "pgup":
                        screen.selected = max(0, screen.selected - screen.per_page)
                    elif key == "pgdn":
                        screen.selected = min(n - 1, screen.selected + screen.per_page)
                    next_draw = 0.0
            return 0
    except KeyboardInterrupt:
        return 0
    finally:
        keys.close()
