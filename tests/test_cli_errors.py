"""One-line errors where the probes of issue 20 found a traceback, a hang on resources,
or a silent acceptance: each test reproduces one finding."""

from __future__ import annotations

import importlib.util
import json
import os
import time
from pathlib import Path

import pytest
from kit import BENCH_YAML, ROOT, bench_dict, write_config

from gateway.cli import main
from gateway.errors import printable
from gateway.files.paramfile import load_params
from gateway.tools.replay import _utc
from gateway.tools.sweep.fleet import capped_workers, usable_cores
from gateway.voter import VoterBank

PARAMS = ROOT / "config" / "params" / "aoa.yaml"
#: a directory no process may create entries in, root included (sysfs)
READ_ONLY = Path("/sys")


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def _candump(path: Path, t0: float, n: int = 40, period: float = 0.01) -> Path:
    path.write_text(
        "".join(f"({t0 + k * period:.6f}) can0 101#00105401\n" for k in range(n)), encoding="utf-8"
    )
    return path


def test_replay_output_that_cannot_be_created(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Probes: `replay -o` under an unwritable parent gave a PermissionError traceback,
    `-o /dev/full/x` a NotADirectoryError one."""
    log = _candump(tmp_path / "in.log", 100.0)
    blocker = tmp_path / "file"
    blocker.write_text("")
    for out, reason in (
        ("/dev/full/x", "Not a directory"),
        (f"{blocker}/x", "Not a directory"),
        (f"{READ_ONLY}/qv-probe", "Operation not permitted"),
    ):
        assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", out]) == 2
        assert _one_error(capsys) == f"error: {out}: cannot create the output directory: {reason}"
    out = f"{READ_ONLY}/qv-probe.blf"
    assert main(["simulate", str(ROOT / "config/scenarios/paper.yaml"), "-c", str(BENCH_YAML),
                 "-o", out]) == 2  # fmt: skip
    assert _one_error(capsys).startswith(f"error: {out}: cannot write: ")


def test_timestamps_beyond_any_date(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Probe: timestamps near 1e15 s gave a traceback (replay._utc, year out of range)."""
    assert _utc(1e15) is None and _utc(1e300) is None and _utc(float("nan")) is None
    assert _utc(1.7e9) == "2023-11-14T22:13:20.000000Z"
    log = _candump(tmp_path / "far.log", 1e15, period=0.125)  # the float spacing at 1e15
    out = tmp_path / "out"
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(out)]) == 0
    summary = json.loads((out / "far.summary.json").read_text())
    assert summary["start_utc"] is None and summary["cycles"] > 0
    capsys.readouterr()
    for fmt in ("blf", "asc"):
        assert (
            main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(out), "--format", fmt]) == 2
        )
        line = _one_error(capsys)
        assert line.startswith(f"error: {out / f'far.{fmt}'}: {fmt.upper()} logs date their frames")
        assert line.endswith("write it with --format log")


@pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="needs the fleet extra")
def test_sweep_scheduler_that_is_no_address(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Probe: `sweep --scheduler foo` gave `ValueError: missing port number`."""
    from kit.sims import write_grid

    log = _candump(tmp_path / "in.log", 100.0)
    grid = write_grid(tmp_path, {"variable": "AOA", "product": {"miscompare.persistent_on": [1.2]}})
    argv = [
        "sweep",
        str(log),
        "-c",
        str(BENCH_YAML),
        "--grid",
        str(grid),
        "-o",
        str(tmp_path / "o"),
    ]
    assert main([*argv, "--scheduler", "foo"]) == 2
    line = _one_error(capsys)
    assert line.startswith("error: --scheduler 'foo': not a Dask scheduler address (missing port")
    assert line.endswith("give tcp://HOST:PORT (the address dask scheduler prints)")


def test_sweep_workers_are_capped_at_the_cores(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Probe: `sweep --workers 500` on 2 cores was accepted (load 30, no result in 180 s)."""
    cores = usable_cores()
    assert cores == len(os.sched_getaffinity(0))
    assert capped_workers(cores) == (cores, None)
    workers, warning = capped_workers(500)
    assert workers == cores
    assert warning == (
        f"--workers 500: this machine gives this process {cores} CPU{'s' * (cores != 1)}; "
        f"running {cores} worker{'s' * (cores != 1)}"
    )
    # the CLI says so before anything else (here the grid is missing: nothing runs)
    log = _candump(tmp_path / "in.log", 100.0)
    missing = tmp_path / "none.yaml"
    argv = ["sweep", str(log), "-c", str(BENCH_YAML), "--grid", str(missing), "-o", str(tmp_path)]
    assert main([*argv, "--workers", "500"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"warning: {warning}" and err[1].startswith(f"error: {missing}: cannot read")


def test_a_bank_larger_than_memory_fails_at_once() -> None:
    """Probe: VoterBank(lanes=10**9) was OOM-killed instead of failing."""
    params = load_params(PARAMS)
    t0 = time.process_time()
    pattern = (
        r"^VoterBank: 1,000,000,000 lanes need about 3,6\d\d\.\d GiB, more than this machine "
        r"can give$"
    )
    with pytest.raises(MemoryError, match=pattern):
        VoterBank(params, lanes=10**9)
    assert time.process_time() - t0 < 1.0  # nothing was allocated first
    assert VoterBank(params, lanes=1000).lanes == 1000
    assert VoterBank(params, lanes=20_000).lanes == 20_000  # 75 MiB: asked of the kernel


@pytest.mark.parametrize(
    ("bus", "message"),
    [
        ({"interface": "socketcann"}, "bus.interface: unknown python-can interface 'socketcann' "
                                      "(did you mean 'socketcan'?"),
        ({"options": {"local_loopbak": True}}, "bus.options.local_loopbak: not an option of "
                                               "python-can's socketcan interface (did you mean "
                                               "'local_loopback'?)"),
        ({"options": {"state": "bogus"}}, "bus.options: socketcan: State config not valid!"),
    ],
)  # fmt: skip
def test_check_config_refuses_the_bus_run_refuses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], bus: dict, message: str
) -> None:
    """Probe: check-config accepted an unknown interface and a bogus bus option, which
    only `run` rejected."""
    data = bench_dict()
    data["bus"].update(bus)
    path = write_config(tmp_path, data)
    assert main(["check-config", str(path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"error: {path}: {message}") and err[-1] == f"error: {path}: 1 error"
    # run refuses it the same way, before it opens anything
    assert main(["run", "-c", str(path), "--channel", "x", "--duration", "0.1"]) == 2
    assert message in capsys.readouterr().err


def test_check_config_refuses_a_record_run_cannot_write(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Probe: check-config accepted an unwritable record path that only `run` rejected."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    fifo = tmp_path / "fifo.db"
    os.mkfifo(fifo)
    for record, problem in (
        (f"{blocker}/sub/r.db", f"its directory {blocker}/sub cannot be: a file is in its path"),
        (str(tmp_path), "is a directory"),
        (str(fifo), "is not a regular file (a device, FIFO or socket)"),
    ):
        data = bench_dict()
        data["record"] = record
        path = write_config(tmp_path, data)
        assert main(["check-config", str(path)]) == 2
        err = capsys.readouterr().err.splitlines()
        assert err[0].startswith(
            f"error: {path}: record: {record}: cannot open the record for writing: "
        ), err
        assert problem in err[0]
        assert Path(record) in (tmp_path, fifo) or not Path(record).exists()  # none created


def test_underscores_in_csv_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Probe: `1_0` in a CSV read as 10 (Python's float() takes digit grouping)."""
    csv = tmp_path / "in.csv"
    csv.write_text("t,s1,s2,s3,s4,v1,v2,v3,v4,reset\n0,1_0,1,1,1,1,1,1,1,0\n")
    assert main(["vote", "-p", str(PARAMS), str(csv)]) == 2
    assert _one_error(capsys) == f"error: {csv}:2: column 's1': not a number: '1_0'"


def test_non_printable_characters_are_escaped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Probe: non-printable bytes were quoted raw in errors (a file name with ESC drove the
    terminal)."""
    name = tmp_path / "a\x1b[31mred\x07.csv"
    assert main(["vote", "-p", str(PARAMS), str(name)]) == 2
    line = _one_error(capsys)
    assert "\x1b" not in line and "\x07" not in line
    assert (
        line == f"error: {tmp_path}/a\\x1b[31mred\\x07.csv: cannot read: No such file or directory"
    )
    assert printable("tab\there\u200b") == "tab\\there\\u200b" and printable("é ok") == "é ok"


def test_a_nan_timestamp_is_counted_and_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Probe: a '(nan)' timestamp line in a log was dropped silently."""
    log = tmp_path / "nan.log"
    lines = [f"({100 + k * 0.01:.6f}) can0 101#00105401\n" for k in range(20)]
    lines.insert(5, "(nan) can0 101#00105401\n")
    lines.insert(9, "(inf) can0 101#00105401\n")
    log.write_text("".join(lines))
    out = tmp_path / "out"
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(out)]) == 0
    warning = (
        f"warning: {log}:6: 2 frames stamped nan or inf (not a time), the first here: left out"
    )
    assert warning in capsys.readouterr().err.splitlines()
    summary = json.loads((out / "nan.summary.json").read_text())
    assert summary["frames_in"] == 20 and summary["logs"][0]["no_time"] == 2
