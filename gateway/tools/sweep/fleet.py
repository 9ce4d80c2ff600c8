"""The sweep on Dask's distributed scheduler: a LocalCluster, or a cluster already running.

Dask (``dask[distributed]``) is the optional extra ``quadvote[fleet]``; nothing here
imports it until a cluster is asked for, so the single-process sweep never needs it.
Each unit (one log times one block of sets, :mod:`gateway.tools.sweep.engine`) is one task
running :func:`gateway.tools.sweep.engine.run_unit` on a worker; the worker reads the config
and the log from their paths, which every worker must see (a shared file system), and
sends back only the unit's small result table. Starting the cluster, checking its
workers and hearing back from the tasks is :mod:`gateway.tools.cluster`, which the fleet
replay shares; a worker lost mid-task is run again by Dask with the same result.
docs/fleet.md tells how to start a cluster.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

from gateway.tools.cluster import (
    CONNECT_TIMEOUT_S,
    EXTRA,
    capped_workers,
    check_workers,
    cluster,
    run_tasks,
    usable_cores,
    worker_memory,
    worker_threads,
)
from gateway.tools.sweep.engine import Outcome, SweepSpec, Unit, run_unit


def run_dask(
    client: Any,
    spec: SweepSpec,
    units: Sequence[Unit],
    progress: Callable[[int], None] | None = None,
) -> Iterator[Outcome]:
    """Every unit as a task; outcomes in the order they finish. A unit that raised a
    quadvote error, or whose workers kept dying under it (Dask's KilledWorker after
    its allowed failures), is an outcome with that exception."""

    def key(unit: Unit) -> str:
        return f"quadvote-sweep-{unit.log}-{unit.block}-{id(spec):x}"

    yield from run_tasks(client, run_unit, spec, units, key, progress)


__all__ = [
    "CONNECT_TIMEOUT_S",
    "EXTRA",
    "capped_workers",
    "check_workers",
    "cluster",
    "run_dask",
    "usable_cores",
    "worker_memory",
    "worker_threads",
]
