"""Bounded work on any file the gateway is given (issue 20): no YAML, DBC, CSV or log
named on the command line can make a command hang or swallow the memory. Each probe
that hung runs in a subprocess with a time limit, so a regression fails, not hangs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from kit import BENCH_YAML, ROOT

from gateway.cli import main
from gateway.errors import ConfigError
from gateway.files.bounded import YAML_MAX_BYTES
from gateway.files.schema import SHOWN_MAX, shown_value
from gateway.files.yamlfile import MAX_ALIASES, MAX_DEPTH, parse_yaml

#: seconds a probe may take; each took under 2 s once fixed, and never ended before
LIMIT_S = 60


def _quadvote(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gateway", *args],
        capture_output=True,
        text=True,
        timeout=LIMIT_S,
        cwd=cwd,
    )


def _bomb(levels: int) -> str:
    """A "billion laughs": ``levels`` levels of nine aliases each (9**levels strings)."""
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]")
    return "\n".join(lines) + "\n"


def _bench_copy(tmp_path: Path, edit: str = "", old: str = "") -> Path:
    text = BENCH_YAML.read_text().replace("../dbc/", f"{ROOT}/dbc/")
    text = text.replace("params/", f"{ROOT}/config/params/")
    if old:
        assert old in text
        text = text.replace(old, edit)
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


def _one_error(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


def test_an_alias_bomb_inside_a_value_is_refused_at_once(tmp_path: Path) -> None:
    """Probe: check-config gave no answer in 100 s at 1 GB (schema.py repr'd the whole value)."""
    config = _bench_copy(tmp_path, "rate_hz: *a9\n", "rate_hz: 100\n")
    config.write_text(config.read_text().replace("dbc:", _bomb(9) + "dbc:", 1))
    line = _one_error(_quadvote("check-config", str(config)))
    assert f"{config}: invalid YAML: more than 1,000,000 values" in line


def test_a_small_bomb_is_shown_cut_short_and_fast(tmp_path: Path) -> None:
    """Four levels (6,561 strings) pass the loader; the error shows 120 characters of it."""
    config = _bench_copy(tmp_path, "mode: *a4 ", "mode: timer ")
    config.write_text(config.read_text().replace("dbc:", _bomb(4) + "dbc:", 1))
    with pytest.raises(
        ConfigError, match=r"mode: must be a non-empty string \(got \[\[\[\[\['lol'"
    ):
        from gateway.files.config import load_config

        load_config(config)
    value: list[object] = ["lol"] * 9
    for _ in range(8):
        value = [value] * 9  # 387 million strings, shared: as YAML's aliases build it
    shown = shown_value(value)
    assert len(shown) == SHOWN_MAX and shown.endswith("...")
    assert shown_value(10**5000) == "<a whole number of 16,610 bits>"
    cyclic: list[object] = []
    cyclic.append(cyclic)
    assert shown_value(cyclic) == repr(cyclic)
    for v in (1, "a", [1, (2,)], {"k": [None, 1.5]}, (), ("x",)):
        assert shown_value(v) == repr(v)


def test_aliases_nesting_and_size_are_bounded(tmp_path: Path) -> None:
    many = "a: &a 1\nb: [" + ", ".join(["*a"] * (MAX_ALIASES + 1)) + "]\n"
    with pytest.raises(
        ConfigError, match=rf"^<m>:2: invalid YAML: more than {MAX_ALIASES} aliases"
    ):
        parse_yaml(many, "<m>")
    parse_yaml("a: &a 1\nb: [" + ", ".join(["*a"] * MAX_ALIASES) + "]\n", "<m>")
    deep = "x: " + "[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1) + "\n"
    with pytest.raises(ConfigError, match=rf"^<d>:1: invalid YAML: nested more than {MAX_DEPTH}"):
        parse_yaml(deep, "<d>")
    big = _bench_copy(tmp_path)
    with big.open("a") as f:
        f.write(("# " + "x" * 98 + "\n") * (YAML_MAX_BYTES // 100 + 1))
    assert main(["check-config", str(big)]) == 2
    recursive = parse_yaml("a: &a [1, *a]\n", "<r>")
    assert recursive["a"][1] is recursive["a"]


@pytest.mark.parametrize("kind", ["device", "fifo", "directory"])
def test_check_config_refuses_what_is_not_a_file(tmp_path: Path, kind: str) -> None:
    """Probe: `check-config /dev/zero` and `params: /dev/zero` never returned."""
    target = {"device": Path("/dev/zero"), "fifo": tmp_path / "f.yaml", "directory": tmp_path}[kind]
    if kind == "fifo":
        os.mkfifo(target)
    shown = {"device": "a device", "fifo": "a FIFO", "directory": "a directory"}[kind]
    line = _one_error(_quadvote("check-config", str(target)))
    assert line == f"error: {target}: is {shown}, expected a YAML file"
    config = _bench_copy(tmp_path, f"params: {target}", f"params: {ROOT}/config/params/aoa.yaml")
    line = _one_error(_quadvote("check-config", str(config)))
    assert line == f"error: {target}: is {shown}, expected a YAML file"
    dbc = _bench_copy(tmp_path, f"dbc: {target}", f"dbc: {ROOT}/dbc/quadvote.dbc")
    line = _one_error(_quadvote("check-config", str(dbc)))
    assert line == f"error: {target}: is {shown}, expected a DBC file"


def test_a_dbc_directory_is_not_a_missing_file(tmp_path: Path) -> None:
    """Probe: a directory given as the DBC reported "no such DBC file"."""
    config = _bench_copy(tmp_path, f"dbc: {ROOT}/dbc", f"dbc: {ROOT}/dbc/quadvote.dbc")
    line = _one_error(_quadvote("check-config", str(config)))
    assert line == f"error: {ROOT}/dbc: is a directory, expected a DBC file"


def test_dbc_to_dev_full_returns(tmp_path: Path) -> None:
    """Probe: `quadvote dbc -c C -o /dev/full` never returned (it read /dev/full to see
    whether quadvote wrote it) and ignored SIGINT and SIGTERM."""
    line = _one_error(_quadvote("dbc", "-c", str(BENCH_YAML), "-o", "/dev/full"))
    assert line == (
        "error: /dev/full: is not a regular file (a device, FIFO or socket): give a file name"
    )
    assert Path("/dev/full").is_char_device()


def test_vote_and_replay_refuse_devices_and_fifos(tmp_path: Path) -> None:
    fifo = tmp_path / "in.csv"
    os.mkfifo(fifo)
    params = str(ROOT / "config" / "params" / "aoa.yaml")
    for path in ("/dev/zero", str(fifo)):
        line = _one_error(_quadvote("vote", "-p", params, path))
        assert line.startswith(f"error: {path}: is a ") and line.endswith(", expected a CSV file")
    log = tmp_path / "in.log"
    os.mkfifo(log)
    line = _one_error(_quadvote("replay", str(log), "-c", str(BENCH_YAML), "-o", str(tmp_path)))
    assert line == f"error: {log}: is a FIFO, expected a log file"
