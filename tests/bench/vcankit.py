"""What the vcan bench tests share: the interface, can-utils, the daemon, captures.

Everything here drives real programs on a real kernel vcan: ``candump -L`` to
capture, ``canplayer`` to play sensor logs written with the project's own
codec, ``cangen`` and ``cansend`` for foreign and bad traffic, and
``python -m gateway run`` as the daemon in its own process. Only the interface
named by ``$QV_VCAN`` (``vcan0`` by default) is touched, and only inside the
machine the runner chose (this host if its kernel has vcan, else the VM).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import yaml

ROOT = Path(__file__).resolve().parents[2]
CONFIG_VM = Path(__file__).resolve().parent / "config" / "bench5.yaml"
IFACE = os.environ.get("QV_VCAN", "vcan0")
#: the second bus of the dual-bus drill (bus B; the first, A, is ``IFACE``)
IFACE2 = os.environ.get("QV_VCAN2", "vcan1")
TOOLS = ("candump", "cansend", "canplayer", "cangen", "ip")
RATE_HZ = 5.0
PERIOD = 1.0 / RATE_HZ
#: a flooding node runs at the lowest priority: on a real bus it is another ECU, not a
#: process taking the gateway's CPU (in the VM both share one emulated machine)
OTHER_NODE = ("nice", "-n", "19")
#: a frame of the sensor rig, not watched by the gateway: marks a log's start and end
MARK_ID = 0x7F0
#: the heartbeat (QV_Status) and health (QV_Health) frames' ids in the bench config
STATUS_ID, HEALTH_ID = 0x3F0, 0x3F2


def missing(ifaces: Sequence[str] = (IFACE,)) -> str | None:
    """Why the bench (on ``ifaces``) cannot run here (None: it can)."""
    for iface in ifaces:
        try:
            sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        except (AttributeError, OSError) as exc:
            return f"this kernel has no CAN sockets ({exc})"
        try:
            sock.bind((iface,))
        except OSError as exc:
            return f"no interface {iface} ({exc.strerror})"
        finally:
            sock.close()
    absent = [t for t in TOOLS if shutil.which(t) is None]
    if absent:
        return f"missing {', '.join(absent)} (apt-get install can-utils iproute2)"
    return None


def ip_link(state: str, iface: str = IFACE) -> None:
    """``ip link set <iface> up|down`` (needs CAP_NET_ADMIN: root in the VM)."""
    subprocess.run(["ip", "link", "set", iface, state], check=True)


# --------------------------------------------------------------------------- config


def config_vm(tmp: Path, name: str = "gw.yaml", **edits: Any) -> Path:
    """The 5 Hz bench copy, written to ``tmp`` with a record there and ``edits`` applied.

    ``edits`` are top-level keys; ``params_edit`` (a function of the variable
    name and its parameter mapping) changes voter parameters.
    """
    data = yaml.safe_load(CONFIG_VM.read_text())
    base = CONFIG_VM.parent
    data["dbc"] = str((base / data["dbc"]).resolve())
    data["bus"]["channel"] = IFACE
    data["record"] = str(tmp / "record.sqlite")
    params_edit: Callable[[str, dict], None] | None = edits.pop("params_edit", None)
    for var in data["variables"]:
        params = yaml.safe_load((base / var["params"]).read_text())
        if params_edit is not None:
            params_edit(var["name"], params)
        var["params"] = params
    data.update(edits)
    path = tmp / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def config_dual(tmp: Path, name: str = "gw-dual.yaml", **edits: Any) -> Path:
    """:func:`config_vm` on two redundant buses, A on ``IFACE`` and B on ``IFACE2``, as
    ``config/bench-dual.yaml`` has them (every sensor on both, outputs and status frames
    on both, the bus status frame ``QV_BusStatus`` with a page per bus)."""
    dual = yaml.safe_load((ROOT / "config" / "bench-dual.yaml").read_text())
    buses = dual["bus"]
    for bus, iface in zip(buses, (IFACE, IFACE2), strict=True):
        bus["channel"] = iface
        bus["log_channel"] = [bus["log_channel"][0], iface]
    return config_vm(tmp, name, bus=buses, bus_status=dual["bus_status"], **edits)


def load_vm(path: Path | None = None) -> tuple[Any, Any]:
    """(GatewayConfig, cantools Database) of the 5 Hz config."""
    from gateway.canbus.check import load_checked
    from gateway.files.config import load_config

    config = load_config(path or CONFIG_VM)
    db, _ = load_checked(config)
    return config, db


# --------------------------------------------------------------------------- sensor logs


def steady_rows(config: Any) -> list[list[float]]:
    """Four agreeing values per variable, mid-range (AOA: the paper's start values)."""
    rows = []
    for var in config.variables:
        if var.name == "AOA":
            rows.append([3.4, 3.2, 3.0, 2.9])
            continue
        lo, hi = var.params.range.lower, var.params.range.upper
        mid, span = (lo + hi) / 2, hi - lo
        rows.append([mid + span * d for d in (0.002, -0.002, 0.001, -0.001)])
    return rows


@dataclass
class Cycle:
    """One cycle of sensor frames to play: values (V, 4) and validities (V, 4)."""

    values: Sequence[Sequence[float]]
    valid: Sequence[Sequence[bool]]
    lanes: set[tuple[int, int]] | None = None  # (variable, lane) sent; None: all


def write_log(
    path: Path,
    cycles: Iterable[Cycle],
    config: Any,
    db: Any,
    mark: int = MARK_ID,
    tag: int | None = None,
    iface: str = IFACE,
) -> int:
    """A candump log of the cycles, ``PERIOD`` apart, framed by two ``mark`` frames.

    The closing mark is one period after the last cycle, so a log played in a
    loop (``canplayer -l i``) keeps its period across the seam. With ``tag``, each
    cycle's frames are followed by a frame of that (unwatched) id carrying the
    cycle's index (2 bytes, little-endian), so that a capture tells which cycle was
    the newest at each of the daemon's steps (:func:`rows_at`). Returns the number
    of cycles written.
    """
    from gateway.canbus.codec import InputEncoder

    enc = InputEncoder(config, db)
    lines = [f"(0.000000) {iface} {mark:03X}#01"]
    n = 0
    for k, cyc in enumerate(cycles):
        t = 0.001 + k * PERIOD
        keep = _sent_ids(config, db, cyc.lanes)
        frames = [
            msg
            for v in range(len(config.variables))
            for msg in enc.encode(v, cyc.values[v], cyc.valid[v])
        ]
        for msg in frames:
            if keep is None or msg.arbitration_id in keep:
                lines.append(f"({t:.6f}) {iface} {msg.arbitration_id:03X}#{bytes(msg.data).hex()}")
        if tag is not None:
            lines.append(f"({t:.6f}) {iface} {tag:03X}#{(k & 0xFFFF).to_bytes(2, 'little').hex()}")
        n = k + 1
    lines.append(f"({0.001 + n * PERIOD:.6f}) {iface} {mark:03X}#02")
    path.write_text("\n".join(lines) + "\n")
    return n


def _sent_ids(config: Any, db: Any, lanes: set[tuple[int, int]] | None) -> set[int] | None:
    if lanes is None:
        return None
    return {
        db.get_message_by_name(config.variables[v].sensors[i].message).frame_id for v, i in lanes
    }


def all_lanes(config: Any) -> set[tuple[int, int]]:
    return {(v, i) for v in range(len(config.variables)) for i in range(4)}


# --------------------------------------------------------------------------- processes


class Proc:
    """A child process, stopped (and reaped) when the test leaves it."""

    def __init__(
        self, argv: Sequence[str], log: Path | None = None, err: Path | None = None, **kw: Any
    ) -> None:
        self.argv = list(argv)
        self.log = log
        self.err = err  # stderr's own file (default: with stdout in ``log``)
        out = open(log, "w") if log is not None else subprocess.DEVNULL  # noqa: SIM115
        errs = open(err, "w") if err is not None else subprocess.STDOUT  # noqa: SIM115
        self.proc = subprocess.Popen(self.argv, stdout=out, stderr=errs, **kw)
        for f in (out, errs):
            if not isinstance(f, int):
                f.close()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log is not None else ""


class Notify:
    """A NOTIFY_SOCKET for the daemon, read all the time by a thread (as systemd does):
    READY=1, STATUS= ... in ``seen`` in the order the daemon sent them."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.2)
        self.seen: list[str] = []
        self._closed = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._closed:
            try:
                self.seen.append(self.sock.recv(4096).decode())
            except TimeoutError:
                continue
            except OSError:
                return

    def poll(self) -> list[str]:
        return list(self.seen)

    def wait_for(self, prefix: str, timeout: float, start: int = 0) -> str:
        """The first message from index ``start`` on with a line starting ``prefix``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for text in self.seen[start:]:
                if any(line.startswith(prefix) for line in text.splitlines()):
                    return text
            time.sleep(0.1)
        raise AssertionError(f"no {prefix!r} from the daemon within {timeout} s: {self.seen}")

    def close(self) -> None:
        self._closed = True
        self._thread.join(1.0)
        self.sock.close()


#: the wall-clock guard on the daemon's start and reloads: a hang guard only. Not the
#: daemon's own CPU time: a TCG guest has no steal time, so a process that is runnable
#: while the host does not run the guest is charged CPU it never had (measured at host
#: load 12-14: a start "used" 120 s of CPU where it needs about 10 s of an idle guest's)
HANG_S = 900.0
#: the daemon's steps a wait on the capture may take at most before it is a failure,
#: when the wait does not say otherwise; and how long no heartbeat at all is a hang
STALL_S = 120.0


class Daemon(Proc):
    """``python -m gateway run -c CONFIG`` with a notify socket; waits for READY=1."""

    def __init__(self, config: Path, tmp: Path, *extra: str, name: str = "daemon") -> None:
        self.notify = Notify(tmp / f"{name}.notify")
        env = {
            k: v for k, v in os.environ.items() if k not in ("JOURNAL_STREAM", "STATE_DIRECTORY")
        }
        env["NOTIFY_SOCKET"] = self.notify.path
        super().__init__(
            [sys.executable, "-m", "gateway", "run", "-c", str(config), *extra],
            log=tmp / f"{name}.out",
            env=env,
            cwd=str(ROOT),
        )
        try:
            self.wait_notify("READY=1")
        except AssertionError as exc:
            self.stop(signal.SIGKILL)
            raise AssertionError(f"the daemon never became ready: {exc}\n{self.text()}") from None

    def wait_notify(self, prefix: str, start: int = 0, contains: str = "") -> str:
        """The first notify message from index ``start`` on with a line starting ``prefix``
        (and containing ``contains``), waited for as long as the daemon lives (``HANG_S``
        at most: a hang guard, which no loaded host reaches)."""
        t0 = time.monotonic()
        while True:
            for text in self.notify.seen[start:]:
                if any(line.startswith(prefix) and contains in line for line in text.splitlines()):
                    return text
            if not self.alive():
                raise AssertionError(f"the daemon exited ({self.proc.returncode}) before {prefix}")
            if time.monotonic() - t0 > HANG_S:
                raise AssertionError(f"no {prefix} in {HANG_S:.0f} s: the daemon hangs")
            time.sleep(0.2)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int:
        rc = super().stop(sig, timeout)
        self.notify.close()
        return rc

    def rss_kib(self) -> int:
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        raise AssertionError("no VmRSS")


def player(log: Path, tmp: Path, loop: bool = False, name: str = "player") -> Proc:
    """``canplayer`` of a candump log (``-l i``: in a loop until stopped)."""
    argv = ["canplayer", "-I", str(log)] + (["-l", "i"] if loop else [])
    return Proc(argv, log=tmp / f"{name}.out")


class Tail:
    """The complete lines a growing file gained since the last call, each read once (on an
    emulated CPU, re-reading a growing capture would take the daemon's time)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._offset = 0
        self._partial = b""

    def lines(self) -> bytes:
        with self.path.open("rb") as f:
            f.seek(self._offset)
            chunk = f.read()
        self._offset += len(chunk)
        data = self._partial + chunk
        cut = data.rfind(b"\n") + 1
        self._partial = data[cut:]
        return data[:cut]


@dataclass(frozen=True)
class Frame:
    t: float  # candump's timestamp: the kernel's receive time, wall clock
    msg: can.Message


class Capture(Proc):
    """``candump -L -D`` of the interface (or ``ifaces``) into a file (``-D``: survives the
    link going down). Each frame's ``msg.channel`` is the interface it was captured on.

    Read incrementally: a test polling the capture parses each line once (on an
    emulated CPU, re-reading a growing capture would take the daemon's time). The
    daemon's steps are counted from its heartbeats on the first interface alone (with
    two buses it sends each heartbeat on both).
    """

    def __init__(
        self, tmp: Path, filters: str = "", name: str = "capture", ifaces: Sequence[str] = ()
    ) -> None:
        self.path = tmp / f"{name}.log"
        self.ifaces = list(ifaces) or [IFACE]
        specs = [i + (f",{filters}" if filters else "") for i in self.ifaces]
        super().__init__(["candump", "-L", "-D", *specs], log=self.path)
        self._seen: list[Frame] = []
        self._tail = Tail(self.path)
        time.sleep(0.3)  # candump binds before the test sends anything

    def frames(self) -> list[Frame]:
        self._seen.extend(parse_log(self._tail.lines().decode()))
        return self._seen

    def wait_for(
        self, pred: Callable[[Frame], bool], steps: int, after: float = 0.0, what: str = ""
    ) -> Frame:
        """The first captured frame after wall time ``after`` for which ``pred`` holds,
        within ``steps`` of the daemon's steps (its heartbeats, ``QV_Status``) after the
        wait began: a slow guest makes the wait longer, not a failure. A capture without
        any heartbeat for ``STALL_S`` is a failure (a daemon that stopped stepping, or is
        gone)."""
        start, beats, last_beat = len(self.frames()), 0, time.monotonic()
        while True:
            frames = self.frames()
            for f in frames[start:]:
                if f.t >= after and pred(f):
                    return f
                if is_beat(f, self.ifaces[0]):
                    beats += 1
                    last_beat = time.monotonic()
            start = len(frames)
            if beats > steps:
                raise AssertionError(f"no {what or 'such frame'} within {steps} daemon steps")
            if time.monotonic() - last_beat > STALL_S:
                raise AssertionError(f"no daemon heartbeat for {STALL_S:.0f} s")
            time.sleep(0.3)

    def wait_steps(self, steps: int) -> None:
        """Until the daemon has taken ``steps`` more steps (heartbeats in the capture)."""
        n = [0]

        def count(f: Frame) -> bool:
            if is_beat(f, self.ifaces[0]):
                n[0] += 1
            return n[0] >= steps

        self.wait_for(count, steps, what=f"{steps} heartbeats")


def is_beat(f: Frame, iface: str = IFACE) -> bool:
    """A heartbeat (``QV_Status``) of the daemon on ``iface``."""
    return f.msg.arbitration_id == STATUS_ID and not f.msg.is_extended_id and f.msg.channel == iface


def on(frames: Sequence[Frame], iface: str) -> list[Frame]:
    """The frames captured on ``iface``."""
    return [f for f in frames if f.msg.channel == iface]


def parse_log(text: str) -> list[Frame]:
    """candump ``-L`` lines: ``(ts) iface id#data``, ``id#R``, 8-digit ids extended."""
    out = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) != 3 or not parts[0].startswith("("):
            continue
        t = float(parts[0][1:-1])
        ident, _, data = parts[2].partition("#")
        value = int(ident, 16)
        ext = len(ident) == 8
        err = bool(value & 0x20000000)
        remote = data.startswith("R")
        payload = b"" if remote else bytes.fromhex(data)
        msg = can.Message(
            arbitration_id=value & (0x1FFFFFFF if ext else 0x7FF),
            is_extended_id=ext and not err,
            is_error_frame=err,
            is_remote_frame=remote,
            data=payload,
            dlc=len(payload),
            timestamp=t,
            channel=parts[1],
        )
        out.append(Frame(t, msg))
    return out


def decode(db: Any, frames: Sequence[Frame], name: str) -> list[tuple[float, dict[str, float]]]:
    """The frames of message ``name``, decoded as numbers: (t, signals)."""
    m = db.get_message_by_name(name)
    return [
        (f.t, m.decode(bytes(f.msg.data), decode_choices=False))
        for f in frames
        if f.msg.arbitration_id == m.frame_id
        and not f.msg.is_extended_id
        and not f.msg.is_error_frame
        and not f.msg.is_remote_frame
    ]


@contextlib.contextmanager
def bench(tmp: Path, filters: str = "", ifaces: Sequence[str] = ()) -> Iterator[list[Proc]]:
    """A capture running for the test (of ``ifaces``, default ``IFACE``), and a list where
    it puts the processes it starts: every one of them is stopped when the test ends,
    pass or fail."""
    procs: list[Proc] = []
    cap = Capture(tmp, filters, ifaces=ifaces)
    procs.append(cap)
    try:
        yield procs
    finally:
        for p in reversed(procs):
            p.stop(signal.SIGKILL if isinstance(p, Capture) else signal.SIGTERM)


def changes(
    rows: Sequence[tuple[float, dict[str, float]]], signal_name: str
) -> list[tuple[float, float]]:
    """(t, new value) each time ``signal_name`` changes, the first value included."""
    out: list[tuple[float, float]] = []
    for t, d in rows:
        if not out or d[signal_name] != out[-1][1]:
            out.append((t, d[signal_name]))
    return out


# --------------------------------------------------------------------------- offline replay


#: the daemon's log line with its slot grid on the wall clock (gateway/daemon/loop.py)
GRID_LINE = re.compile(
    r"slot grid: slot 0 ends at ([0-9.]+) on the wall clock, then one slot every ([0-9.e-]+) s"
)


def grid_of(log_text: str) -> tuple[float, float]:
    """(when slot 0 ends, the period), on the wall clock of the capture's stamps, from
    the daemon's own log: its deadlines exactly, where an estimate from its output
    frames would be off by the time a step takes in the guest."""
    m = GRID_LINE.search(log_text)
    if m is None:
        raise AssertionError("the daemon's log has no slot grid line")
    return float(m.group(1)), float(m.group(2))


def replay(
    config: Any,
    db: Any,
    frames: Sequence[Frame],
    grid: tuple[float, float],
    mode: str = "timer",
) -> tuple[list[list[bytes]], list[list[bytes]]]:
    """The daemon's output frames per step, live (captured) and offline.

    Offline is a :class:`~gateway.core.pipeline.Pipeline` fed the captured input
    frames in capture order, at their capture times (the kernel's receive stamps,
    which the daemon's loop sees too). Timer mode: it steps where the capture
    shows a step (the first variable's output frame), at that frame's time, on
    the frames received before the deadline of the slot that step closed, as the
    loop assigns them. Frame mode: it steps as the live stepper does, on the frame
    that completes a cycle (``Pipeline.ready``), at most once per slot of the
    daemon's grid, and at a slot's deadline where the capture shows a step that no
    frame triggered. ``grid``: the daemon's own (:func:`grid_of` its log). Returns
    (live, offline): for each step the payloads of the variables' output frames,
    in config order.
    """
    from gateway.core.pipeline import Pipeline

    pipeline = Pipeline(config, db)
    inputs = {f["can_id"] for f in pipeline.can_filters() if not f["extended"]}
    outputs = [db.get_message_by_name(v.output.message).frame_id for v in config.variables]
    origin, period = grid[0] - grid[1], grid[1]  # slot 0 begins a period before its end
    if mode == "frame":
        pipeline.expect_from(origin)
    live: list[list[bytes]] = []
    offline: list[list[bytes]] = []
    ahead = 0  # frame mode: offline steps taken before their output frame shows
    stepped_slot = -1
    pending: list[Frame] = []  # timer mode: received, not yet voted

    def slot(t: float) -> int:
        return int((t - origin) // period)

    for f in frames:
        m = f.msg
        if m.is_extended_id or m.is_error_frame or m.is_remote_frame:
            continue
        if m.arbitration_id in inputs:
            if mode == "timer":
                pending.append(f)
                continue
            pipeline.feed(m, f.t)
            if mode == "frame" and stepped_slot != slot(f.t) and pipeline.ready(f.t):
                offline.append([bytes(x.data) for x in pipeline.step(f.t).frames])
                stepped_slot, ahead = slot(f.t), ahead + 1
        elif m.arbitration_id == outputs[0]:
            live.append([bytes(m.data)])
            if pending:  # the step closed the slot the output went out in the slot after
                deadline = origin + slot(f.t) * period
                k = 0
                while k < len(pending) and pending[k].t < deadline:
                    pipeline.feed(pending[k].msg, pending[k].t)
                    k += 1
                del pending[:k]
            if ahead:
                ahead -= 1
            else:  # a deadline step: its slot is the one that just ended
                offline.append([bytes(x.data) for x in pipeline.step(f.t).frames])
        elif m.arbitration_id in outputs[1:] and live:
            live[-1].append(bytes(m.data))
    return live, offline


def events(config: Any, db: Any, steps: Sequence[Sequence[bytes]]) -> list[tuple[int, str, float]]:
    """(step, signal, new value) for every change of an output signal but the counters."""
    messages = [db.get_message_by_name(v.output.message) for v in config.variables]
    out: list[tuple[int, str, float]] = []
    prev: dict[str, float] = {}
    for k, payloads in enumerate(steps):
        for m, data in zip(messages, payloads, strict=True):
            for name, value in m.decode(data, decode_choices=False).items():
                if name.endswith("_Counter"):
                    continue
                if prev.get(name) != value:
                    out.append((k, name, value))
                    prev[name] = value
    return out


# --------------------------------------------------------------------------- the daemon's steps


@dataclass(frozen=True)
class Beat:
    """One step of the daemon as its heartbeat (``QV_Status``) and the health frame
    right after it (``QV_Health``) report it: the bench's clock. Counters since start."""

    t: float  # the heartbeat's capture time
    steps: int  # QV_Cycle, unwrapped: the daemon's steps so far
    overruns: int
    late: int
    skipped: int  # QV_SkippedDeadlines: slots skipped after overruns
    backlog: int  # QV_BacklogCycles: cycles that ended with frames still queued
    shed: int

    @property
    def slot(self) -> int:
        """The slot of the daemon's grid this step was in (steps plus skipped slots)."""
        return self.steps + self.skipped


def beats(db: Any, frames: Sequence[Frame], iface: str = IFACE) -> list[Beat]:
    """The daemon's steps in a capture, from its heartbeats on ``iface``, in order (QV_Cycle
    unwrapped past 65535; a restarted daemon's count starts again)."""
    status = db.get_message_by_name("QV_Status")
    health = db.get_message_by_name("QV_Health")
    out: list[Beat] = []
    pending: tuple[float, dict[str, float]] | None = None
    wraps, last = 0, -1
    for f in frames:
        m = f.msg
        if m.is_extended_id or m.is_error_frame or m.is_remote_frame or m.channel != iface:
            continue
        if m.arbitration_id == status.frame_id:
            pending = (f.t, status.decode(bytes(m.data), decode_choices=False))
        elif m.arbitration_id == health.frame_id and pending is not None:
            t, s = pending
            h = health.decode(bytes(m.data), decode_choices=False)
            cycle = int(s["QV_Cycle"])
            if cycle < last:  # wrapped past 65535, or a new daemon counting from 1
                wraps = wraps + 1 if last - cycle > 32768 else 0
            last = cycle
            out.append(
                Beat(
                    t,
                    cycle + wraps * 65536,
                    int(s["QV_Overruns"]),
                    int(s["QV_LateCycles"]),
                    int(h["QV_SkippedDeadlines"]),
                    int(h["QV_BacklogCycles"]),
                    int(h["QV_FramesShed"]),
                )
            )
            pending = None
    return out


def heartbeats(frames: Sequence[Frame], iface: str = IFACE) -> int:
    """How many heartbeats a capture has on ``iface`` (cheap: nothing decoded)."""
    return sum(is_beat(f, iface) for f in frames)


def beat_after(bs: Sequence[Beat], t: float) -> Beat:
    """The first step reported at or after capture time ``t``."""
    for b in bs:
        if b.t >= t:
            return b
    raise AssertionError(f"no heartbeat after t={t:.3f}")


def between(bs: Sequence[Beat], t0: float, t1: float) -> list[Beat]:
    return [b for b in bs if t0 <= b.t <= t1]


#: the share of skipped deadlines at which the daemon itself warns that it cannot hold
#: its rate (gateway.daemon.loop's rate check): past it, a window is not judged
def _rate_fraction() -> float:
    from gateway.daemon.loop import RATE_SKIPPED_FRACTION

    return RATE_SKIPPED_FRACTION


def judge(window: Sequence[Beat], what: str) -> tuple[int, int]:
    """(skipped deadlines, cycles with a backlog) of the daemon over ``window``; fails,
    saying so, when the daemon's own counters show that it did not keep its rate there
    (more skipped deadlines than its own rate check allows, or saturated counters): no
    bound on steps can then say whether ``what`` is right."""
    if len(window) < 2:
        raise AssertionError(f"cannot judge {what}: {len(window)} heartbeats in its window")
    a, b = window[0], window[-1]
    if max(b.skipped, b.backlog, b.overruns) >= 255:
        raise AssertionError(
            f"cannot judge {what}: the daemon's counters saturated (skipped {b.skipped}, "
            f"backlog {b.backlog}, overruns {b.overruns}): it could not keep its rate"
        )
    slots = b.slot - a.slot
    skipped = b.skipped - a.skipped
    if skipped > _rate_fraction() * slots:
        raise AssertionError(
            f"cannot judge {what}: the daemon could not keep {RATE_HZ:g} Hz here: it skipped "
            f"{skipped} of {slots} deadlines (QV_SkippedDeadlines), {b.overruns - a.overruns} "
            f"overruns, more than its own rate check's {_rate_fraction():.0%}"
        )
    return skipped, b.backlog - a.backlog


def rows_at(frames: Sequence[Frame], tag: int, until: float) -> int:
    """The newest cycle index a :func:`write_log` ``tag`` frame carried up to ``until``
    (-1: none yet)."""
    row = -1
    for f in frames:
        if f.t > until:
            break
        if f.msg.arbitration_id == tag and not f.msg.is_extended_id and len(f.msg.data) == 2:
            row = int.from_bytes(bytes(f.msg.data), "little")
    return row
