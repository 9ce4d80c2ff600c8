"""The sweep on Dask: a LocalCluster gives the single-process sweep's files byte for byte,
a failed log is reported the same way, and a worker killed mid-run is retried by Dask
with the same result. Loopback only; each cluster is a few seconds to start."""

from __future__ import annotations

import pytest
from kit import BENCH_YAML
from kit.dask import FAULTY_AOA, faulty_aoa, kill_a_busy_worker, local_cluster, returned
from kit.sims import BIAS_DROPOUT, simulate, write_grid

from gateway.cli import main
from gateway.tools.sweep import sweep

distributed = pytest.importorskip("distributed")

FILES = ("sweep.csv", "sweep.logs.csv", "sweep.detections.csv")
GRID = {
    "variable": "AOA",
    "product": {
        "miscompare.persistent_on": [1.2, 1.5, 2.0, 3.0],
        "miscompare.filter_tau_s": [0.5, 1.0, 2.0],
        "consolidation.healing_s": [2.0, 10.0],
    },
}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("fleet-logs")
    bad = d / "broken.blf"
    good = simulate(d, "bias", BIAS_DROPOUT)
    data = good.read_bytes()
    bad.write_bytes(data[:200] + b"\x00" * 64 + data[264:])  # a damaged object header
    return {
        "bias": good,
        "bad": bad,
        "long": simulate(d, "long", FAULTY_AOA),
        "longer": simulate(d, "longer", faulty_aoa(150)),
        "plain": simulate(d, "plain", BIAS_DROPOUT, fmt="asc", truth=False),
    }


def _same(a, b):
    for name in FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_a_local_cluster_gives_the_single_process_files_byte_for_byte(tmp_path, logs, capsys):
    grid = write_grid(tmp_path, GRID)
    args = [str(logs["bias"]), str(logs["bad"]), str(logs["long"]), str(logs["plain"]),
            "-c", str(BENCH_YAML), "--grid", str(grid)]  # fmt: skip
    assert main(["sweep", *args, "-o", str(tmp_path / "one")]) == 1
    one_err = capsys.readouterr().err
    assert main(["sweep", *args, "-o", str(tmp_path / "dask"), "--workers", "2"]) == 1
    dask_err = capsys.readouterr().err
    _same(tmp_path / "one", tmp_path / "dask")
    for err in (one_err, dask_err):
        assert f"error: {logs['bad']}:" in err
        assert "error: 1 of 4 logs failed; the results are those of the other 3" in err


@pytest.mark.realtime
def test_a_worker_killed_mid_run_is_retried_with_the_same_result(tmp_path, logs):
    """Kill the worker process running a unit; Dask runs the unit again elsewhere."""
    grid = write_grid(tmp_path, GRID)
    path = [str(logs["longer"])]
    sweep(BENCH_YAML, path, grid, tmp_path / "one")
    with local_cluster(distributed) as (cluster, client):
        kill_a_busy_worker(
            client,
            lambda: sweep(
                BENCH_YAML, path, grid, tmp_path / "dask", scheduler=cluster.scheduler_address
            ),
        )
        assert client.run_on_scheduler(returned("quadvote-sweep")), "no unit ran on the victim"
    _same(tmp_path / "one", tmp_path / "dask")
