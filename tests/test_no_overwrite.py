"""No command ever writes over a file it reads (issue 20): the recording, the config,
the DBC, the parameters, the scenario, the grid, the CSV; checked by device and inode,
so a symlink or a hard link to an input is that input. The refusal is one line naming
both paths, and nothing is written."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from kit import BENCH_YAML, ROOT
from kit.sims import simulate, steady, write_grid

from gateway.cli import main
from gateway.errors import InputError
from gateway.files.logs.write import refuse_inputs

SHORT = steady(1)


@pytest.fixture
def log(tmp_path: Path) -> Path:
    return simulate(tmp_path, "paper", SHORT)


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_replay_into_the_logs_own_directory_is_refused(
    log: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Probe: `quadvote replay paper.blf -c config/bench.yaml -o .` exited 0 and replaced
    paper.blf with the output log (16,000 -> 36,000 frames)."""
    before = log.read_bytes()
    monkeypatch.chdir(log.parent)
    assert main(["replay", "paper.blf", "-c", str(BENCH_YAML), "-o", "."]) == 2
    err = _err(capsys)
    assert err.startswith("error: output paper.blf is the input paper.blf") and err.count("\n") == 1
    assert log.read_bytes() == before
    assert sorted(p.name for p in log.parent.iterdir() if "paper." in p.name and p != log) == [
        "paper.faults.json",
        "paper.truth.csv",
    ]  # no CSV, events or summary written either
    # the same with -o the directory by its absolute path
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(log.parent)]) == 2
    assert "is the input" in _err(capsys)
    assert log.read_bytes() == before


def test_replay_through_a_symlink_or_a_hard_link(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    before = log.read_bytes()
    (out / "paper.blf").symlink_to(log)
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(out)]) == 2
    err = _err(capsys)
    assert f"output {out / 'paper.blf'} is the input {log} (the same file)" in err
    (out / "paper.blf").unlink()
    os.link(log, out / "paper.blf")
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(out)]) == 2
    assert "(the same file)" in _err(capsys)
    assert log.read_bytes() == before
    # a log of another name in that directory is no input: the replay runs
    (out / "paper.blf").unlink()
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(out)]) == 0
    assert log.read_bytes() == before and (out / "paper.blf").read_bytes() != before


def test_replay_never_writes_over_the_config_or_the_record(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    work = tmp_path / "cfg"
    shutil.copytree(ROOT / "config", work / "config")
    shutil.copytree(ROOT / "dbc", work / "dbc")
    config = work / "config" / "bench.yaml"
    # a log named like the config: its summary would be bench.summary.json; its CSVs
    # bench.AOA.csv; make the CSV the config by a hard link
    named = tmp_path / "bench.blf"
    shutil.copy(log, named)
    os.link(config, work / "config" / "bench.AOA.csv")
    text = config.read_text()
    assert main(["replay", str(named), "-c", str(config), "-o", str(work / "config")]) == 2
    assert "is the input" in _err(capsys)
    assert config.read_text() == text
    record = tmp_path / "out" / "paper.events.jsonl"
    record.parent.mkdir()
    assert (
        main(
            [
                "replay",
                str(log),
                "-c",
                str(BENCH_YAML),
                "-o",
                str(record.parent),
                "--record",
                str(record),
            ]
        )
        == 2
    )
    assert f"output {record} is the input {record}" in _err(capsys)


def test_simulate_vote_and_dbc_refuse_their_inputs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = tmp_path / "s.yaml"
    scenario.write_text(SHORT)
    text = scenario.read_text()
    (tmp_path / "s.truth.csv").symlink_to(scenario)
    assert (
        main(["simulate", str(scenario), "-c", str(BENCH_YAML), "-o", str(tmp_path / "s.log")]) == 2
    )
    assert f"output {tmp_path / 's.truth.csv'} is the input {scenario}" in _err(capsys)
    assert scenario.read_text() == text and not (tmp_path / "s.log").exists()
    # vote: -o the parameter file, or the input CSV
    params = tmp_path / "p.yaml"
    shutil.copy(ROOT / "config" / "params" / "aoa.yaml", params)
    csv = tmp_path / "in.csv"
    csv.write_text("t,s1,s2,s3,s4,v1,v2,v3,v4,reset\n0,1,1,1,1,1,1,1,1,0\n")
    for target in (params, csv):
        before = target.read_bytes()
        assert main(["vote", "-p", str(params), str(csv), "-o", str(target)]) == 2
        assert f"is the input {target}" in _err(capsys)
        assert target.read_bytes() == before
    # dbc: -o the config file itself (never a DBC quadvote wrote)
    work = tmp_path / "w"
    shutil.copytree(ROOT / "config", work / "config")
    shutil.copytree(ROOT / "dbc", work / "dbc")
    config = work / "config" / "bench.yaml"
    before = config.read_bytes()
    assert main(["dbc", "-c", str(config), "-o", str(config)]) == 2
    _err(capsys)
    assert config.read_bytes() == before


def test_sweep_refuses_an_output_over_its_log(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = write_grid(
        tmp_path, {"variable": "AOA", "product": {"miscompare.persistent_on": [1.2, 2.0]}}
    )
    out = tmp_path / "sw"
    out.mkdir()
    os.link(log, out / "sweep.csv")
    before = log.read_bytes()
    assert (
        main(["sweep", str(log), "-c", str(BENCH_YAML), "--grid", str(grid), "-o", str(out)]) == 2
    )
    assert f"output {out / 'sweep.csv'} is the input {log}" in _err(capsys)
    assert log.read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["sweep.csv"]


def test_refuse_inputs_compares_files_not_names(tmp_path: Path) -> None:
    a = tmp_path / "a"
    a.write_text("x")
    refuse_inputs([tmp_path / "new"], [a, None, tmp_path / "missing"])  # nothing there yet
    refuse_inputs([tmp_path / "b"], [a])
    (tmp_path / "sub").mkdir()
    with pytest.raises(InputError, match=r"^output .*/sub/\.\./a is the input .*/a: it would be"):
        refuse_inputs([f"{tmp_path}/sub/../a"], [a])
