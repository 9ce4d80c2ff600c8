"""Dask for the tests of the sweep and the fleet replay: a LocalCluster on loopback, and a
worker process killed with SIGKILL while it runs a unit (Dask must run the unit again)."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

#: a 40 s AOA scenario with a fault on every sensor (``duration_s: 40`` replaced for longer)
FAULTY_AOA = """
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


def faulty_aoa(seconds: float) -> str:
    return FAULTY_AOA.replace("duration_s: 40", f"duration_s: {seconds:g}")


@contextlib.contextmanager
def local_cluster(distributed: Any, workers: int = 2) -> Iterator[tuple[Any, Any]]:
    """(cluster, client) of ``workers`` one-thread processes on loopback, closed after."""
    cluster = distributed.LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, silence_logs=50,
    )  # fmt: skip
    try:
        with distributed.Client(cluster.scheduler_address) as client:
            client.wait_for_workers(workers, timeout=60)
            yield cluster, client
    finally:
        cluster.close()


def kill_a_busy_worker(client: Any, target: Callable[[], Any], settle_s: float = 0.0) -> Any:
    """Run ``target`` in a thread, SIGKILL the first worker seen running a task of it
    (``settle_s`` after it is seen), and return what ``target`` returned; asserts that
    a worker was killed and that ``target`` ended without an error."""
    pids = client.run(os.getpid)
    outcome: dict[str, Any] = {}

    def run() -> None:
        try:
            outcome["result"] = target()
        except BaseException as exc:  # reported below
            outcome["error"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    victim = None
    deadline = time.monotonic() + 120
    while victim is None and time.monotonic() < deadline and thread.is_alive():
        busy = sorted(w for w, keys in client.processing().items() if keys)
        if busy:  # a worker's first unit: it reads the log, for a second or more
            time.sleep(settle_s)
            victim = busy[0]
            os.kill(pids[victim], signal.SIGKILL)
        else:
            time.sleep(0.01)
    thread.join(timeout=300)
    assert not thread.is_alive()
    assert "error" not in outcome, outcome.get("error")
    assert victim is not None, "no unit was ever seen running"
    client.wait_for_workers(len(pids), timeout=60)
    assert pids[victim] not in client.run(os.getpid).values()  # it was restarted
    return outcome["result"]


def returned(prefix: str) -> Callable[[Any], list[str]]:
    """For ``client.run_on_scheduler``: the keys of the tasks named ``prefix...`` that went
    back from processing (their worker was lost under them)."""

    def keys(dask_scheduler: Any) -> list[str]:
        return [
            str(key)
            for key, start, finish, *_ in dask_scheduler.transition_log
            if str(key).startswith(prefix) and start == "processing"
            and finish in ("released", "waiting", "no-worker")
        ]  # fmt: skip

    return keys
