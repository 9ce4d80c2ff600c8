"""gateway.daemon.rt: each setting is applied or refused with one warning, never an error."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from gateway.daemon import rt


def test_affinity_to_current_cpus_applies() -> None:
    cpus = sorted(os.sched_getaffinity(0))
    result = rt.apply(cpus=cpus)
    assert result.applied == [f"affinity {cpus}"] and result.warnings == []


def test_affinity_to_missing_cpu_warns() -> None:
    before = os.sched_getaffinity(0)
    result = rt.apply(cpus=[4095])
    assert result.applied == []
    assert len(result.warnings) == 1 and "cpu affinity" in result.warnings[0]
    assert os.sched_getaffinity(0) == before


def test_fifo_and_mlockall_in_a_child_process() -> None:
    """In a child so the test process keeps its scheduling; applied or one warning each."""
    code = (
        "from gateway.daemon import rt; r = rt.apply(priority=10, lock=True); "
        "print(len(r.applied) + len(r.warnings)); "
        "import os; print(os.sched_getscheduler(0) == os.SCHED_FIFO, 'SCHED_FIFO 10' in r.applied)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=30, check=True
    )
    lines = out.stdout.split()
    assert lines[0] == "2"
    assert lines[1] == lines[2]  # FIFO reported applied exactly when it is in force


def test_fifo_refused_without_privilege_is_a_warning() -> None:
    """Drop RLIMIT_RTPRIO to 0 in a non-root child: SCHED_FIFO must be refused cleanly."""
    code = (
        "import os, resource; from gateway.daemon import rt; "
        "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0)); "
        "os.setuid(65534) if os.getuid() == 0 else None; "
        "r = rt.apply(priority=10); "
        "print(r.applied, len(r.warnings)); print(r.warnings[0] if r.warnings else '')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    if out.returncode != 0:
        import pytest

        pytest.skip(f"cannot drop privileges here: {out.stderr.strip().splitlines()[-1]}")
    first, warning = out.stdout.splitlines()[:2]
    assert first == "[] 1"
    assert "SCHED_FIFO 10 not permitted" in warning and "\n" not in warning


def test_cpu_latency_request_is_held_until_released(tmp_path) -> None:
    """A stand-in device file: the value is written as a native int32 and the file held."""
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    result = rt.RtResult()
    try:
        rt.limit_cpu_latency(7, result, path=str(dev))
        assert result.applied == ["cpu_dma_latency 7 us"] and result.warnings == []
        assert dev.read_bytes() == (7).to_bytes(4, sys.byteorder, signed=True)
        assert rt._dma_latency_fd is not None
    finally:
        rt.release_cpu_latency()
    assert rt._dma_latency_fd is None


def test_cpu_latency_without_the_device_is_a_warning(tmp_path) -> None:
    result = rt.RtResult()
    rt.limit_cpu_latency(0, result, path=str(tmp_path / "missing"))
    assert result.applied == [] and len(result.warnings) == 1
    assert result.warnings[0].startswith("cpu_dma_latency_us: cannot open")
    assert "\n" not in result.warnings[0]


def test_a_short_slice_is_asked_for_this_thread_only() -> None:
    """set_slice() sets this thread's sched_attr.sched_runtime (read back with
    sched_getattr) and leaves its policy, nice value and the other threads alone."""
    import ctypes
    import ctypes.util
    import platform
    import threading

    getattr_nr = {"x86_64": 315, "aarch64": 275}.get(platform.machine())
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)

    def runtime() -> tuple[int, int, int]:
        buf = ctypes.create_string_buffer(rt.SCHED_ATTR.size)
        assert libc.syscall(getattr_nr, 0, buf, rt.SCHED_ATTR.size, 0) == 0
        _size, policy, _flags, nice, _prio, ns, *_ = rt.SCHED_ATTR.unpack(buf.raw)
        return policy, nice, ns

    seen: dict[str, object] = {}

    def thread() -> None:
        os.setpriority(os.PRIO_PROCESS, 0, os.getpriority(os.PRIO_PROCESS, 0) + 1)
        before = runtime()
        seen["ok"] = rt.set_slice(200_000)
        seen["before"], seen["after"] = before, runtime()

    if getattr_nr is None:
        pytest.skip(f"sched_getattr's number on {platform.machine()} not known to this test")
    main_before = runtime()
    t = threading.Thread(target=thread)
    t.start()
    t.join()
    if not seen["ok"]:
        pytest.skip("sched_setattr refused here")
    before, after = seen["before"], seen["after"]
    assert isinstance(before, tuple) and isinstance(after, tuple)
    assert after == (before[0], before[1], 200_000)  # policy and nice kept
    assert runtime() == main_before  # another thread's untouched
