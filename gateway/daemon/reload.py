"""A SIGHUP reload read, checked and built in another process, so that it can never take
a slot from the loop.

A reload parsed in a thread of the daemon shared the interpreter lock with the loop:
a valid config followed by 50 MB of comments made a gap of 448 ms between two steps,
a YAML alias bomb held the lock until the host ran out of memory (SIGTERM ignored,
no stop row), and on a CPU-starved guest a plain SIGHUP lost slots whenever the
parsing thread was preempted while it held the lock. So the whole reload runs
elsewhere:

* the **reload server**, a process of its own started with the daemon (before its
  real-time settings: it runs at normal priority, with none of the daemon's locked
  memory), has imported the gateway once; each reload is a fork of it, a *worker*;
* the worker reads the file, checks it against its DBC and builds the gateway
  (:func:`gateway.daemon.builder.load`, the same code as at start), its address
  space bounded (``RLIMIT_AS``: what it has when it starts plus
  ``reload.memory_mb``), so that a config that would need more fails there with a
  ``MemoryError``, not in the host; the server kills it past ``reload.timeout_s``
  and answers that the reload was abandoned;
* the worker hands the built gateway back pickled, whole (config, DBC, pipeline),
  in small pieces (:func:`dumps`); the daemon unpickles them on the loop's thread,
  in the time each slot leaves after its step, and swaps the gateway in
  (:class:`Handover`): no parsing, no checking, no building in the daemon;
* a thread of the daemon waits for the answer (a blocking read, the interpreter
  lock released); stopping (SIGTERM) kills the server and its worker, so the daemon
  stops promptly, with its stop row.

Not multiprocessing's fork server: its children import the daemon's main script
again (``__mp_main__``), which runs whatever an unguarded script does at import.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import pickle
import queue
import resource
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FunctionType, MappingProxyType
from typing import Any

import numpy as np

from gateway.daemon import rt
from gateway.daemon.builder import Gateway
from gateway.errors import QuadvoteError

log = logging.getLogger(__name__)

#: the reload server's and its workers' nice value (the lowest)
RELOAD_NICE = 19

#: the reload's defaults (the config's ``reload`` section)
TIMEOUT_S = 10.0
MEMORY_MB = 512

#: the child's payload is applied in a slot only if the time left in it is at least this
#: many times what unpickling it took in the child (and this much more, for the swap)
SLACK_FACTOR = 3.0
SLACK_MARGIN_S = 0.001
#: ... but a reload is never held back longer than this (then it costs a slot, said)
HOLD_MAX_S = 2.0

# -- the hand-over: pickling a built gateway --------------------------------------------


def _mapping_proxy(items: dict[Any, Any]) -> MappingProxyType[Any, Any]:
    return MappingProxyType(items)


def _view(
    owner: Any, offset: int, shape: tuple[int, ...], strides: tuple[int, ...], dtype: Any
) -> np.ndarray:
    """An array on the memory of ``owner`` again (an array, or a buffer such as an
    ``array.array``): pickle copies every array on its own."""
    return np.ndarray(shape, dtype, buffer=owner, offset=offset, strides=strides)


def _address(a: np.ndarray) -> int:
    return int(a.__array_interface__["data"][0])


class _Pickler(pickle.Pickler):
    """Pickles what the config and the codec hold beyond plain pickle: read-only mappings
    (``MappingProxyType``), the codec's closures and generated functions (each says how
    it is made again: its ``qv_reduce``), and numpy views: pickle copies every array on
    its own, so a view (the pipeline writes many arrays through flat or per-lane views
    of them) would come over as an array of its own, no longer written with its base;
    here it comes over as a view of its base, pickled once."""

    def reducer_override(self, obj: Any) -> Any:
        kind = type(obj)
        if kind is MappingProxyType:
            return (_mapping_proxy, (dict(obj),))
        if kind is FunctionType:
            how = getattr(obj, "qv_reduce", None)
            if how is not None:
                return how
        elif kind is np.ndarray and obj.base is not None:
            root = obj
            while isinstance(root.base, np.ndarray):
                root = root.base
            # what owns the memory: an array of its own, or a buffer the arrays were made
            # on (np.frombuffer of an array.array: the sample table's)
            owner = root if root.base is None else root.base
            while isinstance(owner, memoryview):  # numpy keeps a view of the buffer
                owner = owner.obj
            if owner is obj:
                return NotImplemented
            if isinstance(owner, np.ndarray):
                if type(owner) is not np.ndarray or not owner.flags.c_contiguous:
                    raise pickle.PicklingError("a view of an array that is not C-contiguous")
                start = _address(owner)
            else:
                start = _address(np.frombuffer(owner, dtype=np.uint8))
            offset = _address(obj) - start
            return (_view, (owner, offset, obj.shape, obj.strides, obj.dtype))
        return NotImplemented


def _parts(gateway: Gateway) -> list[Any]:
    """The pieces a gateway is pickled in, smallest first, the gateway last: each DBC
    message, each variable's config, each piece of the pipeline. One pickler writes them
    all, so a later piece refers to the earlier ones (its memo), and the parent's one
    unpickler reads them one by one: none costs more than a fraction of a millisecond
    (a whole 16-variable gateway at once: 25 to 50 ms)."""
    parts: list[Any] = [*gateway.db.messages, gateway.db, *gateway.config.variables]
    parts.append(gateway.config)
    for value in vars(gateway.pipeline).values():
        if isinstance(value, dict):
            parts.extend(value.values())
        elif isinstance(value, (list, tuple)):
            parts.extend(value)
        elif hasattr(value, "__dict__"):
            parts.extend(vars(value).values())
        parts.append(value)
    parts.append(gateway)
    return parts


def dumps(gateway: Gateway) -> tuple[bytes, list[float]]:
    """``gateway`` pickled in pieces (:func:`_parts`), and what unpickling each should take.

    The estimate is each piece's size times the median cost of a byte, unpickled here:
    one piece timed alone can be 100 times its due when this process is preempted
    (measured: 16 ms for a 0.3 ms piece on a loaded machine)."""
    parts = _parts(gateway)
    buf = io.BytesIO()
    pickler = _Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL)
    ends = []
    for part in parts:
        pickler.dump(part)
        ends.append(buf.tell())
    payload = buf.getvalue()
    sizes = [b - a for a, b in zip([0, *ends[:-1]], ends, strict=True)]
    reader = pickle.Unpickler(io.BytesIO(payload))
    rates = []
    for size in sizes:
        mark = time.perf_counter()
        reader.load()
        rates.append((time.perf_counter() - mark) / size)
    rate = sorted(rates)[len(rates) // 2]
    return payload, [rate * size for size in sizes]


# -- the reload server and its workers ------------------------------------------------
#
# A process of its own (``python -c "...serve()"``), started with the daemon, that has
# imported the gateway once; each reload is a fork of it (a worker), bounded in memory,
# killed past its time bound. Frames on its stdin and stdout: 8 bytes of length, then a
# pickle (or, after an "ok" head, the payload's bytes).


@dataclass(frozen=True)
class Request:
    """What a worker reads: the file and the command line's overrides, the warnings
    already logged (each is logged once, not again on every reload), its bounds."""

    path: str
    interface: str | None
    channel: str | int | None
    mode: str | None
    warned: frozenset[str]
    memory_mb: int
    timeout_s: float


_LEN = struct.Struct(">Q")
#: how long past its own bound the parent waits for the server's answer
GRACE_S = 5.0
#: PR_SET_PDEATHSIG (linux/prctl.h): a worker dies with its server
_PR_SET_PDEATHSIG = 1


def _write_frame(fd: int, data: bytes) -> None:
    view = memoryview(_LEN.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view) :]


def _read_exactly(fd: int, n: int) -> bytes | None:
    chunks = []
    while n:
        chunk = os.read(fd, min(n, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def _read_frame(fd: int) -> bytes | None:
    head = _read_exactly(fd, _LEN.size)
    if head is None:
        return None
    return _read_exactly(fd, _LEN.unpack(head)[0])


def _limit_memory(extra_mb: int) -> None:
    """Bound the address space at what this process has now plus ``extra_mb``."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            pages = int(f.read().split()[0])
        now = pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        now = 0
    limit = now + extra_mb * 1024 * 1024
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def _die_with_parent() -> None:
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def _work(fd: int, request: Request) -> None:
    """A worker: build the gateway, pickle it, send it to ``fd``; or send the error."""
    _die_with_parent()
    _limit_memory(request.memory_mb)
    from gateway.daemon import builder

    try:
        started = time.perf_counter()
        warned = set(request.warned)
        gateway = builder.load(
            request.path,
            interface=request.interface,
            channel=request.channel,
            mode=request.mode,
            warned=warned,
        )
        payload, costs = dumps(gateway)
        built_s = time.perf_counter() - started
        head = ("ok", sorted(warned - request.warned), built_s, costs)
        _write_frame(fd, pickle.dumps(head))
        _write_frame(fd, payload)
        return
    except MemoryError:
        text = (
            f"{request.path}: needs more than reload.memory_mb = {request.memory_mb} MB "
            "to read and build (a YAML alias bomb?)"
        )
    except QuadvoteError as exc:
        text = str(exc)
    except Exception as exc:  # a bug must not end the running gateway: said, not raised
        text = f"{type(exc).__name__}: {exc}"
    _write_frame(fd, pickle.dumps(("error", text)))


def _serve_one(request: Request) -> bool:
    """One reload in a worker, answered on stdout; False when stdin closed (exit)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the worker
        code = 0
        try:
            os.close(r)
            _work(w, request)
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    os.close(w)
    received = bytearray()
    deadline = time.monotonic() + request.timeout_s
    answer: list[bytes] = []
    alive = True
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                text = (
                    f"{request.path}: not read and built within reload.timeout_s = "
                    f"{request.timeout_s:g} s; its worker was stopped"
                )
                answer = [pickle.dumps(("abandoned", text))]
                break
            ready, _, _ = select.select([r, 0], [], [], left)
            if 0 in ready:  # the daemon: a cancel, or gone
                msg = _read_frame(0)
                if msg is None:
                    alive = False
                answer = [pickle.dumps(("cancelled",))]
                break
            if r in ready:
                chunk = os.read(r, 1 << 20)
                if chunk:
                    received += chunk
                    continue
                answer = _frames(bytes(received))
                if not answer:
                    _, status = os.waitpid(pid, 0)
                    pid = 0
                    code = os.waitstatus_to_exitcode(status)
                    text = f"{request.path}: the reload's worker ended without an answer ({code})"
                    answer = [pickle.dumps(("error", text))]
                break
    finally:
        os.close(r)
        if pid:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
            with contextlib.suppress(OSError):
                os.waitpid(pid, 0)
    if alive:
        for frame in answer:
            _write_frame(1, frame)
    return alive


def _frames(data: bytes) -> list[bytes]:
    """The whole frames in ``data`` (a head, and after an "ok" head its payload)."""
    out = []
    at = 0
    while at + _LEN.size <= len(data):
        (n,) = _LEN.unpack_from(data, at)
        if at + _LEN.size + n > len(data):
            break
        out.append(data[at + _LEN.size : at + _LEN.size + n])
        at += _LEN.size + n
    if out and pickle.loads(out[0])[0] == "ok" and len(out) < 2:
        return []
    return out


def serve() -> None:
    """The reload server's main: requests on stdin, answers on stdout, until stdin closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the daemon's to handle
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    logging.disable(logging.CRITICAL)  # warnings go back in the answer; the daemon logs
    rt.normal_scheduling()
    # the lowest priority, inherited by every worker: where the loop has no real-time
    # priority (none configured, a guest's emulated CPUs) a reload takes only the CPU the
    # loop leaves, never the time of a slot (measured on a starved guest: an overrun)
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, RELOAD_NICE)
    from gateway.daemon import builder  # noqa: F401  (imported once, for every worker)

    while True:
        msg = _read_frame(0)
        if msg is None:
            return
        kind, *rest = pickle.loads(msg)
        if kind == "reload" and not _serve_one(rest[0]):
            return


class Server:
    """The daemon's side of the reload server: started once (:func:`prepare`), again
    when it died; one reload at a time."""

    def __init__(self) -> None:
        self._proc: subprocess.Popen[bytes] | None = None
        self._lock = threading.Lock()

    def running(self) -> subprocess.Popen[bytes]:
        with self._lock:
            proc = self._proc
            if proc is None or proc.poll() is not None:
                env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
                proc = subprocess.Popen(
                    [sys.executable, "-c", "from gateway.daemon.reload import serve; serve()"],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    env=env,
                    close_fds=True,
                )
                self._proc = proc
            return proc

    def busy(self) -> bool:
        """A worker at work (the server has a child process)."""
        with self._lock:
            proc = self._proc
        if proc is None or proc.poll() is not None:
            return False
        try:
            with open(f"/proc/{proc.pid}/task/{proc.pid}/children", encoding="ascii") as f:
                return bool(f.read().split())
        except OSError:
            return False

    def kill(self) -> None:
        """Stop the server and its worker at once (the daemon is stopping)."""
        with self._lock:
            proc = self._proc
        if proc is not None:
            with contextlib.suppress(OSError):
                proc.kill()

    def ask(self, request: Request) -> Outcome:
        """One reload: the request, then its answer (blocking: the job's thread)."""
        proc = self.running()
        assert proc.stdin is not None and proc.stdout is not None
        out, inp = proc.stdout.fileno(), proc.stdin.fileno()
        try:
            _write_frame(inp, pickle.dumps(("reload", request)))
            ready, _, _ = select.select([out], [], [], request.timeout_s + GRACE_S)
            head = _read_frame(out) if ready else None
            if head is None:
                self.kill()
                return Outcome(error=f"{request.path}: the reload server did not answer")
            kind, *rest = pickle.loads(head)
            if kind == "ok":
                payload = _read_frame(out)
                if payload is None:
                    return Outcome(error=f"{request.path}: the reload server ended")
                warnings, built_s, costs = rest
                return Outcome(payload, list(warnings), float(built_s), list(costs))
            if kind == "cancelled":
                return Outcome(error="stopping")
            return Outcome(error=str(rest[0]), abandoned=kind == "abandoned")
        except OSError as exc:  # the server killed (stopping), or gone
            self.kill()
            return Outcome(error=f"{request.path}: the reload server is gone ({exc.strerror})")


_SERVER = Server()


def prepare() -> None:
    """Start the reload server (at start-up, before the real-time settings: it and its
    workers then run at normal priority, without the daemon's locked memory)."""
    _SERVER.running()


# -- the parent -------------------------------------------------------------------------


@dataclass
class Outcome:
    """A reload's answer: a payload to apply, or why there is none."""

    payload: bytes | None = None
    warnings: list[str] = field(default_factory=list)
    built_s: float = 0.0  # the worker's read, check, build and pickle
    costs: list[float] = field(default_factory=list)  # unpickling each piece, estimated
    error: str | None = None
    abandoned: bool = False  # past its time bound: the worker was killed
    waited_s: float = 0.0  # from the start to the answer


class Job:
    """One reload: its request, and its answer once the reloader's thread has it."""

    def __init__(self, request: Request, server: Server) -> None:
        self.request = request
        self.outcome: Outcome | None = None
        self._server = server
        self._done = threading.Event()
        self._cancelled = False

    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        return self._done.wait(timeout)

    def cancel(self) -> None:
        """Stop the worker at once (the daemon is stopping): the server goes with it."""
        self._cancelled = True
        if not self._done.is_set():
            self._server.kill()

    def run(self) -> None:
        """On the reloader's thread: ask the server, wait for its answer."""
        started = time.monotonic()
        if self._cancelled:
            outcome = Outcome(error="stopping")
        else:
            try:
                outcome = self._server.ask(self.request)
            except Exception as exc:  # no process could be started: said, not raised
                outcome = Outcome(error=f"cannot start the reload: {type(exc).__name__}: {exc}")
        outcome.waited_s = time.monotonic() - started
        self.outcome = outcome
        self._done.set()


class Reloader:
    """What SIGHUP starts: the same file with the same command-line overrides, read,
    checked and built by a worker of the reload server, within ``timeout_s`` seconds
    and ``memory_mb`` MB more than the worker starts with.

    A thread of its own, started here (before the loop runs: starting a thread from
    the loop made it wait milliseconds for the new thread to be scheduled), takes each
    :class:`Job` to the server and waits for the answer, blocked on the server's pipe
    with the interpreter lock released: a few hundred microseconds of Python a reload.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        interface: str | None = None,
        channel: str | int | None = None,
        mode: str | None = None,
        warned: set[str] | None = None,
        timeout_s: float = TIMEOUT_S,
        memory_mb: int = MEMORY_MB,
        server: Server | None = None,
    ) -> None:
        self.path = str(path)
        self.overrides = (interface, channel, mode)
        self.warned = warned if warned is not None else set()
        self.timeout_s = timeout_s
        self.memory_mb = memory_mb
        self._server = server or _SERVER
        self._jobs: queue.SimpleQueue[Job | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._serve, name="quadvote-reload", daemon=True)
        self._thread.start()

    def bounds(self, timeout_s: float, memory_mb: int) -> None:
        """The bounds of the next reloads (a reloaded config's ``reload`` section)."""
        self.timeout_s, self.memory_mb = timeout_s, memory_mb

    def server_busy(self) -> bool:
        """A worker of the reload server at work (for tests and the bench)."""
        return self._server.busy()

    def start(self) -> Job:
        """A reload, handed to the reloader's thread (no wait, no I/O here)."""
        interface, channel, mode = self.overrides
        request = Request(
            self.path,
            interface,
            channel,
            mode,
            frozenset(self.warned),
            self.memory_mb,
            self.timeout_s,
        )
        job = Job(request, self._server)
        self._jobs.put(job)
        return job

    def close(self) -> None:
        """End the reloader's thread (after the job it has, if any)."""
        self._jobs.put(None)

    def _serve(self) -> None:
        rt.normal_scheduling()
        while (job := self._jobs.get()) is not None:
            job.run()


class Handover:
    """A built gateway coming over piece by piece, on the loop's thread, in the time the
    slots leave after their steps: a piece is unpickled only while the time left in the
    slot is :data:`SLACK_FACTOR` times what it took in the child, and more. When no
    piece has fit for :data:`HOLD_MAX_S` (a rate too high for them), the rest goes in
    at once, and the slots that costs are counted as overruns like any others."""

    def __init__(self, outcome: Outcome, since: float) -> None:
        assert outcome.payload is not None
        self.outcome = outcome
        self._reader = pickle.Unpickler(io.BytesIO(outcome.payload))
        self._next = 0
        self._progress_at = since  # on the loop's clock
        self.forced = False  # the rest went in without the time for it
        self.spent_s = 0.0  # on the loop's thread, all pieces (real seconds)
        self.gateway: Gateway | None = None

    @property
    def left(self) -> int:
        """Pieces still to unpickle."""
        return len(self.outcome.costs) - self._next

    def stalled(self, now: float) -> bool:
        """Nothing has fit for :data:`HOLD_MAX_S` (clock seconds, as ``now``)."""
        return now - self._progress_at >= HOLD_MAX_S

    def advance(self, left_s: Callable[[], float], now: float) -> Gateway | None:
        """Unpickle the pieces that fit; ``left_s()``: real seconds left in the slot.
        Returns the gateway once its last piece is in."""
        costs = self.outcome.costs
        if self.left and not self.forced and self.stalled(now):
            self.forced = True
        while self._next < len(costs):
            if not self.forced and left_s() < SLACK_FACTOR * costs[self._next] + SLACK_MARGIN_S:
                return None
            mark = time.perf_counter()
            obj = self._reader.load()
            self.spent_s += time.perf_counter() - mark
            self._next += 1
            self._progress_at = now
            if self._next == len(costs):
                if not isinstance(obj, Gateway):
                    raise TypeError(f"the reload handed over a {type(obj).__name__}")
                self.gateway = obj
        return self.gateway
