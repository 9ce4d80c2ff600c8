"""A SIGHUP reload read, checked and built in a child process, so that it can never take
a slot from the loop.

A reload parsed in a thread of the daemon shared the interpreter lock with the loop:
a valid config followed by 50 MB of comments made a gap of 448 ms between two steps,
a YAML alias bomb held the lock until the host ran out of memory (SIGTERM ignored,
no stop row), and on a CPU-starved guest a plain SIGHUP lost slots whenever the
parsing thread was preempted while it held the lock. So the whole reload runs in a
child process made by a fork server started with the daemon (before its real-time
settings: the child runs at normal priority, with none of the daemon's locked memory):

* the child reads the file, checks it against its DBC and builds the gateway
  (:func:`gateway.daemon.builder.load`, the same code as at start), with its
  address space bounded (``RLIMIT_AS``: what it has when it starts plus
  ``reload.memory_mb``), so that a config that would need more fails there with a
  ``MemoryError``, not in the host;
* it hands the built gateway back pickled, whole (config, DBC, pipeline: the
  codec's generated functions say how to make them again, see
  :mod:`gateway.canbus._fastpath`), with how long unpickling it took there; the
  parent only unpickles it and swaps it in, on the loop's thread, right after a
  step and only in a slot with time enough left for it (:class:`Handover`);
* a thread of the daemon waits for the answer (a blocking read, the interpreter
  lock released) up to ``reload.timeout_s``; past that the child is killed and
  the reload abandoned with one warning; the running config goes on either way;
* stopping (SIGTERM) kills a child still at work: the daemon stops promptly, with
  its stop row.
"""

from __future__ import annotations

import contextlib
import io
import logging
import multiprocessing
import os
import pickle
import resource
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from types import FunctionType, MappingProxyType
from typing import Any

import numpy as np

from gateway.daemon import rt
from gateway.daemon.builder import Gateway
from gateway.errors import QuadvoteError

log = logging.getLogger(__name__)

#: the reload's defaults (the config's ``reload`` section)
TIMEOUT_S = 10.0
MEMORY_MB = 512

#: the child's payload is applied in a slot only if the time left in it is at least this
#: many times what unpickling it took in the child (and this much more, for the swap)
SLACK_FACTOR = 3.0
SLACK_MARGIN_S = 0.001
#: ... but a reload is never held back longer than this (then it costs a slot, said)
HOLD_MAX_S = 2.0

_CONTEXT = multiprocessing.get_context("forkserver")
_PRELOAD = ["gateway.daemon.reload"]


def prepare() -> None:
    """Start the fork server the reloads are made by (at start-up, before the real-time
    settings: it and its children then run at normal priority). Called again later it
    does nothing; a fork server that died is started again by the next reload."""
    _CONTEXT.set_forkserver_preload(_PRELOAD)
    from multiprocessing import forkserver

    forkserver.ensure_running()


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


# -- the child --------------------------------------------------------------------------


@dataclass(frozen=True)
class Request:
    """What the child reads: the file and the command line's overrides, the warnings
    already logged (each is logged once, not again on every reload), its bounds."""

    path: str
    interface: str | None
    channel: str | int | None
    mode: str | None
    warned: frozenset[str]
    memory_mb: int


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


def _child(conn: Connection, request: Request) -> None:
    """The child's work: build, pickle, measure the unpickling, send; or send the error."""
    rt.normal_scheduling()
    logging.disable(logging.CRITICAL)  # warnings are sent back, the parent logs them
    from gateway.daemon import builder

    _limit_memory(request.memory_mb)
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
        conn.send(("ok", sorted(warned - request.warned), built_s, costs))
        conn.send_bytes(payload)
    except MemoryError:
        conn.send(
            (
                "error",
                f"{request.path}: needs more than reload.memory_mb = "
                f"{request.memory_mb} MB to read and build (a YAML alias bomb?)",
            )
        )
    except QuadvoteError as exc:
        conn.send(("error", str(exc)))
    except Exception as exc:  # a bug must not end the running gateway: said, not raised
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


# -- the parent -------------------------------------------------------------------------


@dataclass
class Outcome:
    """A reload's answer: a payload to apply, or why there is none."""

    payload: bytes | None = None
    warnings: list[str] = field(default_factory=list)
    built_s: float = 0.0  # the child's read, check, build and pickle
    costs: list[float] = field(default_factory=list)  # unpickling each piece, in the child
    error: str | None = None
    abandoned: bool = False  # past its time bound: the child was killed
    waited_s: float = 0.0  # from the SIGHUP to the answer


class Job:
    """One reload: its child process and the daemon thread that waits for it."""

    def __init__(self, request: Request, timeout_s: float) -> None:
        self.request = request
        self.timeout_s = timeout_s
        self.outcome: Outcome | None = None
        self._done = threading.Event()
        self._cancel = threading.Event()
        self._proc: Any = None
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="quadvote-reload", daemon=True)
        self._thread.start()

    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        return self._done.wait(timeout)

    def cancel(self) -> None:
        """Stop the child at once (the daemon is stopping); the job ends without a payload."""
        self._cancel.set()
        self._kill()

    def _kill(self) -> None:
        with self._lock:
            proc = self._proc
        if proc is not None:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                proc.kill()

    def _run(self) -> None:
        rt.normal_scheduling()
        started = time.monotonic()
        try:
            self.outcome = self._supervise(started)
        except Exception as exc:  # the fork server gone, no processes left: said, not raised
            self.outcome = Outcome(error=f"cannot start the reload: {type(exc).__name__}: {exc}")
        self.outcome.waited_s = time.monotonic() - started
        self._done.set()

    def _supervise(self, started: float) -> Outcome:
        if self._cancel.is_set():
            return Outcome(error="stopping")
        _CONTEXT.set_forkserver_preload(_PRELOAD)
        receive, send = _CONTEXT.Pipe(duplex=False)
        proc = _CONTEXT.Process(
            target=_child, args=(send, self.request), name="quadvote-reload", daemon=True
        )
        try:
            with self._lock:
                self._proc = proc
            proc.start()
            send.close()
            if self._cancel.is_set():
                self._kill()
            left = self.timeout_s - (time.monotonic() - started)
            if not receive.poll(max(0.0, left)):
                self._kill()
                return Outcome(
                    error=f"{self.request.path}: not read and built within reload.timeout_s "
                    f"= {self.timeout_s:g} s; the child was stopped",
                    abandoned=True,
                )
            try:
                head = receive.recv()
                if head[0] != "ok":
                    return Outcome(error=str(head[1]))
                _, warnings, built_s, costs = head
                payload = receive.recv_bytes()
            except (EOFError, OSError):
                proc.join(1.0)
                if self._cancel.is_set():
                    return Outcome(error="stopping")
                return Outcome(
                    error=f"{self.request.path}: the reload's child process ended without "
                    f"an answer (exit code {proc.exitcode})"
                )
            return Outcome(payload, list(warnings), float(built_s), list(costs))
        finally:
            receive.close()
            proc.join(5.0)
            if proc.is_alive():
                self._kill()
                proc.join(5.0)
            with contextlib.suppress(ValueError, AttributeError):
                proc.close()
            with self._lock:
                self._proc = None


class Reloader:
    """What SIGHUP starts: the same file with the same command-line overrides, read,
    checked and built in a child process (:class:`Job`), within ``timeout_s`` seconds
    and ``memory_mb`` MB more than the child starts with."""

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
    ) -> None:
        self.path = str(path)
        self.overrides = (interface, channel, mode)
        self.warned = warned if warned is not None else set()
        self.timeout_s = timeout_s
        self.memory_mb = memory_mb

    def bounds(self, timeout_s: float, memory_mb: int) -> None:
        """The bounds of the next reloads (a reloaded config's ``reload`` section)."""
        self.timeout_s, self.memory_mb = timeout_s, memory_mb

    def start(self) -> Job:
        interface, channel, mode = self.overrides
        request = Request(
            self.path, interface, channel, mode, frozenset(self.warned), self.memory_mb
        )
        return Job(request, self.timeout_s)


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
