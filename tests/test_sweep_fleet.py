"""The sweep on Dask: a LocalCluster gives the single-process sweep's files byte for byte,
a failed log is reported the same way, and a worker killed mid-run is retried by Dask
with the same result. Loopback only; each cluster is a few seconds to start."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from kit import BENCH_YAML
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
LONG = """
duration_s: 40
variables:
  AOA:
    truth: {kind: sine, mean: 3.0, amplitude: 0.5, frequency_hz: 0.1}
    sensors:
      - faults: [{kind: oscillation, start_s: 20, end_s: 26, amplitude: 1.5, rad_s: 15.0}]
      - faults: [{kind: bias, start_s: 5, end_s: 15, value: 2.5}]
      - faults: [{kind: invalid, start_s: 30, end_s: 31}]
      - faults: [{kind: stuck, start_s: 33}]
"""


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
        "long": simulate(d, "long", LONG),
        "longer": simulate(d, "longer", LONG.replace("duration_s: 40", "duration_s: 150")),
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


def _returned(dask_scheduler):  # runs on the scheduler
    """Tasks of a sweep that went back from processing (their worker was lost under them)."""
    return [
        (str(key), start, finish)
        for key, start, finish, *_ in dask_scheduler.transition_log
        if str(key).startswith("quadvote-sweep") and start == "processing"
        and finish in ("released", "waiting", "no-worker")
    ]  # fmt: skip


@pytest.mark.realtime
def test_a_worker_killed_mid_run_is_retried_with_the_same_result(tmp_path, logs):
    """Kill the worker process running a unit; Dask runs the unit again elsewhere."""
    grid = write_grid(tmp_path, GRID)
    path = [str(logs["longer"])]
    sweep(BENCH_YAML, path, grid, tmp_path / "one")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, silence_logs=50,
    )  # fmt: skip
    try:
        with distributed.Client(cluster.scheduler_address) as client:
            client.wait_for_workers(2, timeout=60)
            pids = client.run(os.getpid)
            outcome: dict[str, object] = {}

            def run() -> None:
                try:
                    outcome["result"] = sweep(
                        BENCH_YAML, path, grid, tmp_path / "dask",
                        scheduler=cluster.scheduler_address,
                    )  # fmt: skip
                except BaseException as exc:  # reported below
                    outcome["error"] = exc

            thread = threading.Thread(target=run)
            thread.start()
            victim = None
            deadline = time.monotonic() + 120
            while victim is None and time.monotonic() < deadline and thread.is_alive():
                busy = sorted(w for w, keys in client.processing().items() if keys)
                if busy:  # a worker's first unit: it decodes the log, for a second or more
                    victim = busy[0]
                    os.kill(pids[victim], signal.SIGKILL)
                else:
                    time.sleep(0.01)
            thread.join(timeout=300)
            assert not thread.is_alive()
            assert "error" not in outcome, outcome.get("error")
            assert victim is not None, "no unit was ever seen running"
            assert client.run_on_scheduler(_returned), "no unit was running on the victim"
            client.wait_for_workers(2, timeout=60)
            assert pids[victim] not in client.run(os.getpid).values()  # it was restarted
    finally:
        cluster.close()
    _same(tmp_path / "one", tmp_path / "dask")
