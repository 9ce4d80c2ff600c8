"""The fleet replay: each log replayed on its own gives the files a single replay of it
gives, byte for byte, in this process and on a Dask LocalCluster; fleet.csv counts what
the replays wrote; a bad log is a row with its reason; a worker killed mid-log loses
nothing. Loopback only; each cluster is a few seconds to start."""

from __future__ import annotations

import csv
import filecmp
import json
from pathlib import Path

import pytest
from kit import BENCH_YAML
from kit.dask import faulty_aoa, kill_a_busy_worker, local_cluster, returned
from kit.sims import BIAS_DROPOUT, simulate

from gateway.cli import main
from gateway.tools.replay_fleet import FLEET_CSV, fleet, out_names


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("fleet-replay-logs")
    bias = simulate(d, "bias", BIAS_DROPOUT)
    (d / "again").mkdir()
    same_stem = simulate(d / "again", "bias", BIAS_DROPOUT.replace("value: 2.5", "value: 4.0"))
    bad = d / "broken.blf"
    data = bias.read_bytes()
    bad.write_bytes(data[:200] + b"\x00" * 64 + data[264:])  # a damaged container
    return {
        "bias": bias,
        "same_stem": same_stem,
        "bad": bad,
        "plain": simulate(d, "plain", BIAS_DROPOUT, fmt="asc", truth=False),
    }


def _single(log: Path, outdir: Path) -> None:
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(outdir)]) == 0


def _same_tree(a: Path, b: Path) -> None:
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    assert any(n.endswith(".summary.json") for n in names)
    for n in names:
        assert filecmp.cmp(a / n, b / n, shallow=False), n


def _rows(path: Path) -> dict[str, dict[str, str]]:
    with open(path, newline="") as f:
        return {r["dir"]: r for r in csv.DictReader(f)}


def test_each_log_alone_equals_its_single_replay_here_and_on_a_local_cluster(
    tmp_path, logs, capsys
):
    """The summaries name their files by path: every run writes to OUT, which is moved
    aside before the next run."""
    order = [logs["bias"], logs["bad"], logs["same_stem"], logs["plain"]]
    out = tmp_path / "out"
    kept = [(logs["bias"], "bias"), (logs["same_stem"], "bias.2"), (logs["plain"], "plain")]
    for log, name in kept:
        _single(log, out / name)
    out.rename(tmp_path / "single")
    args = [str(p) for p in order] + ["-c", str(BENCH_YAML), "-o", str(out)]
    assert main(["replay", *args, "--each"]) == 1
    here_out, here_err = capsys.readouterr()
    out.rename(tmp_path / "here")
    assert main(["replay", *args, "--workers", "2"]) == 1
    _, dask_err = capsys.readouterr()
    out.rename(tmp_path / "dask")
    for err in (here_err, dask_err):
        assert f"error: {logs['bad']}: byte 144: corrupt BLF container" in err
        assert "error: 1 of 4 logs failed; fleet.csv gives the reasons" in err
    assert "replayed 3 of 4 logs" in here_out
    # the same stem twice: the second log gets bias.2, its files keep the stem
    assert sorted(p.name for p in (tmp_path / "here").iterdir()) == [
        "bias", "bias.2", FLEET_CSV, "plain",
    ]  # fmt: skip
    for _, name in kept:
        _same_tree(tmp_path / "single" / name, tmp_path / "here" / name)
        _same_tree(tmp_path / "single" / name, tmp_path / "dask" / name)
    here = (tmp_path / "here" / FLEET_CSV).read_bytes()
    assert here == (tmp_path / "dask" / FLEET_CSV).read_bytes()
    rows = _rows(tmp_path / "here" / FLEET_CSV)
    assert [r["status"] for r in rows.values()] == ["ok", "failed", "ok", "ok"]
    assert rows["broken"]["error"].startswith(f"{logs['bad']}: byte 144: corrupt BLF")
    assert rows["broken"]["cycles"] == ""
    assert rows["bias.2"]["log"] == str(logs["same_stem"])


def test_the_row_counts_what_the_replay_wrote(tmp_path, logs):
    """BIAS_DROPOUT: a bias on sensor 2 (a miscompare, sensor 2 out of the vote) and a
    dropout on sensor 4 (its frames stop: lost); sensors 1 and 3 stay clean."""
    result = fleet(BENCH_YAML, [logs["bias"]], tmp_path)
    row = _rows(tmp_path / FLEET_CSV)["bias"]
    summary = json.loads((tmp_path / "bias" / "bias.summary.json").read_text())
    assert result.outcomes[0].summary == summary
    assert row["cycles"] == str(summary["cycles"]) == "1200"
    assert row["frames"] == "4700" and row["format"] == "blf"
    assert row["AOA.s2.miscompare"] == "1"
    assert row["AOA.s2.valid"] == "1"
    assert row["AOA.s4.valid"] == "1"
    for s in (1, 3):
        assert all(row[f"AOA.s{s}.{k}"] == "0" for k in ("valid", "miscompare", "range", "osc"))
    assert row["resets_applied"] == row["resets_refused"] == row["e2e_failures"] == "0"
    assert int(row["AOA.faults"]) >= 3
    # time at quality: every cycle but the last at one quality; below 4 as the stepper counts
    q = [float(row[f"AOA.q{k}_s"]) for k in range(5)]
    assert sum(q) == pytest.approx((1200 - 1) / 100, abs=0.002)
    assert sum(q[:4]) == pytest.approx(float(row["AOA.below4_s"]), abs=0.002)
    assert float(row["AOA.below4_s"]) == pytest.approx(
        summary["quality_below_4_s"]["AOA"], abs=5e-4
    )
    assert q[4] > 0 and sum(q[:4]) > 0
    # a variable none of whose sensors is in the log: below 4 the whole time, no fault declared
    assert float(row["PITCH_RATE.q0_s"]) == pytest.approx(11.99, abs=0.002)


def test_output_directory_names_keep_the_stem_and_number_the_repeats():
    assert out_names(["a/x.blf", "b/x.asc", "x.2.log", "c/x.blf.gz", "y.blf"]) == [
        "x", "x.2", "x.2.2", "x.3", "y",
    ]  # fmt: skip


def test_plot_ranks_the_logs(tmp_path, logs):
    pytest.importorskip("matplotlib")
    result = fleet(BENCH_YAML, [logs["bias"], logs["plain"]], tmp_path, plot=True)
    assert Path(result.outputs["plot"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "bias" / "bias.AOA.png").exists()  # each log's own figures


def test_bad_cluster_options_are_one_line_errors(tmp_path, logs, capsys):
    base = ["replay", str(logs["bias"]), "-c", str(BENCH_YAML), "-o", str(tmp_path)]
    assert main([*base, "--scheduler", "nowhere"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "error: --scheduler 'nowhere': not a Dask scheduler address (missing port number in "
        "address 'nowhere'); give tcp://HOST:PORT (the address dask scheduler prints)"
    ]
    assert main([*base, "--scheduler", "http://head:8786"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --scheduler 'http://head:8786': not a")
    assert main([*base, "--workers", "2", "--record", str(tmp_path / "r.db")]) == 2
    assert capsys.readouterr().err.startswith("error: --record: a fleet's logs are replayed")
    with pytest.raises(SystemExit):
        main([*base, "--workers", "0"])
    assert "argument --workers: must be 1 or more (got '0')" in capsys.readouterr().err
    assert not (tmp_path / FLEET_CSV).exists()


def test_a_fleets_replay_options_apply_to_each_log_as_to_a_single_replay(tmp_path, logs, capsys):
    """--max-gap, --carry-state, --reset-at (each log's own time), --reset-variable and
    --keep-own-frames reach every log of a fleet, here and on a LocalCluster: each log's
    files are those of a single replay with the same options, byte for byte."""
    options = ["--max-gap", "0.5", "--carry-state", "--reset-at", "1.5",
               "--reset-variable", "AOA", "--keep-own-frames"]  # fmt: skip
    out = tmp_path / "out"
    for log, name in ((logs["bias"], "bias"), (logs["plain"], "plain")):
        argv = ["replay", str(log), "-c", str(BENCH_YAML), "-o", str(out / name), *options]
        assert main(argv) == 0
        assert "reset at t = 1.5 s:" in capsys.readouterr().out  # the cue was decided
    out.rename(tmp_path / "single")
    args = [str(logs["bias"]), str(logs["plain"]), "-c", str(BENCH_YAML), "-o", str(out)]
    assert main(["replay", *args, *options, "--each"]) == 0
    out.rename(tmp_path / "here")
    assert main(["replay", *args, *options, "--workers", "2"]) == 0
    out.rename(tmp_path / "dask")
    for run in ("here", "dask"):
        for name in ("bias", "plain"):
            _same_tree(tmp_path / "single" / name, tmp_path / run / name)
        rows = _rows(tmp_path / run / FLEET_CSV)
        for name in ("bias", "plain"):  # the Reset on cue, decided once in each log
            assert int(rows[name]["resets_applied"]) + int(rows[name]["resets_refused"]) == 1
    # and without the options, the files differ: the options were not lost on the way
    assert main(["replay", *args, "--each"]) == 0
    summary = json.loads((out / "bias" / "bias.summary.json").read_text())
    single = json.loads((tmp_path / "single" / "bias" / "bias.summary.json").read_text())
    assert summary["resets"] == [] and single["resets"], (summary["resets"], single["resets"])


def test_a_fleet_is_held_to_the_usable_cores_as_the_sweep_is(tmp_path, logs, capsys):
    """`--workers 500` on a fleet replay: capped at the cores with the sweep's warning,
    printed before anything runs (here the config is missing: nothing runs)."""
    from gateway.tools.cluster import capped_workers

    _, warning = capped_workers(500)
    missing = tmp_path / "none.yaml"
    argv = ["replay", str(logs["bias"]), "-c", str(missing), "-o", str(tmp_path / "out")]
    assert main([*argv, "--workers", "500"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"warning: {warning}" and err[1].startswith(f"error: {missing}"), err


def test_one_log_without_a_fleet_option_keeps_the_single_replay_layout(tmp_path, logs):
    _single(logs["bias"], tmp_path)
    assert (tmp_path / "bias.summary.json").exists()
    assert not (tmp_path / FLEET_CSV).exists() and not (tmp_path / "bias").exists()


@pytest.mark.realtime
def test_a_worker_killed_mid_log_is_retried_with_the_same_files(tmp_path):
    distributed = pytest.importorskip("distributed")
    long = simulate(tmp_path, "long", faulty_aoa(150), truth=False)
    _single(long, tmp_path / "dask" / "long")
    (tmp_path / "dask").rename(tmp_path / "single")
    with local_cluster(distributed) as (cluster, client):
        result = kill_a_busy_worker(
            client,
            lambda: fleet(
                BENCH_YAML, [long], tmp_path / "dask", scheduler=cluster.scheduler_address
            ),
            settle_s=0.5,  # well into the log: its output files are open
        )
        assert client.run_on_scheduler(returned("quadvote-replay")), "no log ran on the victim"
    assert not result.failed
    _same_tree(tmp_path / "single" / "long", tmp_path / "dask" / "long")
