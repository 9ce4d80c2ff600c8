"""Optional real-time settings of the gateway process: SCHED_FIFO, mlockall, affinity,
a CPU wake-up latency limit (PM QoS).

Each is asked for in the config and each may be refused by the system (no
CAP_SYS_NICE / RLIMIT_RTPRIO, no CAP_IPC_LOCK / RLIMIT_MEMLOCK, a CPU outside
the cgroup's set). A refused setting is not an error: the gateway still votes
correctly, only with more jitter, so it logs one clear warning naming the
setting and what would allow it, and goes on. ``mlockall`` is not in the
``os`` module, hence ctypes.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import logging
import os
import platform
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

#: <sys/mman.h> on Linux
MCL_CURRENT = 1
MCL_FUTURE = 2
#: <linux/prctl.h>
PR_SET_TIMERSLACK = 29
#: sched_setattr(2)'s number by machine (<asm/unistd.h>); struct sched_attr, version 1
SYS_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274, "i686": 351, "armv7l": 380}
SCHED_ATTR = struct.Struct("=IIQiIQQQII")
#: the PM QoS device: while a process holds it open with a value written, no CPU
#: enters an idle state whose exit latency exceeds that many microseconds
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"

#: the open PM QoS request; closing the file (or exiting) withdraws it
_dma_latency_fd: int | None = None


@dataclass
class RtResult:
    """What was applied and what was refused, for the log and the tests."""

    applied: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _warn(result: RtResult, text: str) -> None:
    result.warnings.append(text)
    log.warning("%s", text)


def set_fifo(priority: int, result: RtResult) -> None:
    """SCHED_FIFO at ``priority`` (1..99) for the whole process."""
    if not hasattr(os, "sched_setscheduler"):
        _warn(result, "realtime priority: SCHED_FIFO is not available on this system; ignored")
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        _warn(
            result,
            f"realtime priority: SCHED_FIFO {priority} not permitted ({exc.strerror}); "
            "running with normal scheduling (needs CAP_SYS_NICE or LimitRTPRIO)",
        )
    else:
        result.applied.append(f"SCHED_FIFO {priority}")


def lock_memory(result: RtResult) -> None:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page faults in the cycle."""
    name = ctypes.util.find_library("c") or "libc.so.6"
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        rc = libc.mlockall(MCL_CURRENT | MCL_FUTURE)
    except (OSError, AttributeError) as exc:
        _warn(result, f"lock memory: mlockall is not available ({exc}); ignored")
        return
    if rc != 0:
        err = ctypes.get_errno()
        _warn(
            result,
            f"lock memory: mlockall not permitted ({os.strerror(err)}); "
            "memory may be paged (needs CAP_IPC_LOCK or LimitMEMLOCK=infinity)",
        )
    else:
        result.applied.append("mlockall")


def set_timer_slack(ns: int = 1) -> bool:
    """Shrink this thread's timer slack (Linux default 50 us) so that waits end on time.

    The loop's waits (``select``, a lock with a timeout) would otherwise end up
    to 50 us late; SCHED_FIFO threads have no slack anyway. Unprivileged, per
    thread: the loop calls it from its own thread. False where not available.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return bool(libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False


def set_slice(ns: int = 100_000) -> bool:
    """Ask the scheduler for a short time slice for this thread (EEVDF, Linux 6.12+).

    ``sched_attr.sched_runtime`` of a normal (SCHED_OTHER) thread is the slice it asks
    for: a thread with a shorter slice than the one running gets a nearer virtual
    deadline and is run sooner when it wakes up, without more CPU than its fair share.
    Unprivileged, per thread (docs/benchmarks.md: the demo's figures). Older kernels
    ignore the field; False where the call is not available or is refused, or the
    thread is not a normal one (a SCHED_FIFO thread keeps its policy). The thread's
    nice value is kept.
    """
    number = SYS_SCHED_SETATTR.get(platform.machine())
    if number is None:
        return False
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            return False
        nice = os.getpriority(os.PRIO_PROCESS, 0)  # the calling thread's, on Linux
        attr = ctypes.create_string_buffer(
            SCHED_ATTR.pack(SCHED_ATTR.size, 0, 0, nice, 0, ns, 0, 0, 0, 0)
        )
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return bool(libc.syscall(number, 0, attr, 0) == 0)
    except (OSError, AttributeError):
        return False


def limit_cpu_latency(us: int, result: RtResult, path: str = CPU_DMA_LATENCY) -> None:
    """Hold a PM QoS request: CPUs idle in states that wake within ``us`` microseconds.

    Why: a CPU that halts between cycles pays for the wake-up on every cycle
    (docs/benchmarks.md has the figures). This is what cyclictest does by default;
    the price is a CPU that polls instead of sleeping while idle. The request lasts
    while the file is open, i.e. until the process exits.
    """
    global _dma_latency_fd
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        _warn(
            result,
            f"cpu_dma_latency_us: cannot open {path} ({exc.strerror}); CPUs may enter "
            "deep idle states between cycles (needs root or write access to the device)",
        )
        return
    try:
        os.write(fd, struct.pack("i", us))
    except OSError as exc:
        os.close(fd)
        _warn(result, f"cpu_dma_latency_us: {path} refused {us} ({exc.strerror}); ignored")
        return
    if _dma_latency_fd is not None:
        os.close(_dma_latency_fd)  # the newer request replaces the older one
    _dma_latency_fd = fd
    result.applied.append(f"cpu_dma_latency {us} us")


def release_cpu_latency() -> None:
    """Withdraw the PM QoS request of :func:`limit_cpu_latency` (before the process exits)."""
    global _dma_latency_fd
    if _dma_latency_fd is not None:
        os.close(_dma_latency_fd)
        _dma_latency_fd = None


def set_affinity(cpus: Iterable[int], result: RtResult) -> None:
    """Pin the process to ``cpus``."""
    wanted = sorted(set(cpus))
    if not hasattr(os, "sched_setaffinity"):
        _warn(result, "cpu affinity: not available on this system; ignored")
        return
    try:
        os.sched_setaffinity(0, wanted)
    except (PermissionError, OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        _warn(result, f"cpu affinity: cannot pin to CPUs {wanted} ({reason}); not pinned")
    else:
        result.applied.append(f"affinity {wanted}")


def apply(
    priority: int | None = None,
    lock: bool = False,
    cpus: Iterable[int] | None = None,
    cpu_latency_us: int | None = None,
) -> RtResult:
    """Apply each requested setting; refused ones become warnings, never errors."""
    result = RtResult()
    if cpus is not None:
        set_affinity(cpus, result)
    if cpu_latency_us is not None:
        limit_cpu_latency(cpu_latency_us, result)
    if lock:
        lock_memory(result)
    if priority is not None:
        set_fifo(priority, result)
    if result.applied:
        log.info("real-time settings: %s", ", ".join(result.applied))
    return result


def normal_scheduling() -> None:
    """Run the calling helper thread with normal scheduling, below a SCHED_FIFO loop.

    Threads inherit their creator's policy; a helper (reload, record writer) at the
    loop's real-time priority could keep the loop's CPU. Not permitted or not
    Linux: left as is.
    """
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # 0: this thread
