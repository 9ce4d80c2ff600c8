"""Dask's distributed scheduler for the tools that fan work out: a LocalCluster, or a
cluster already running (``--workers N`` / ``--scheduler ADDRESS``).

The sweep (:mod:`gateway.tools.sweep.fleet`) and the fleet replay
(:mod:`gateway.tools.replay_fleet`) share it: one way to start a cluster, to check that
its workers run this quadvote, and to run units of work as tasks and hear back how
each ended. Dask (``dask[distributed]``) is the optional extra ``quadvote[fleet]``;
nothing here imports it until a cluster is asked for. A worker lost mid-task (killed,
out of memory, its machine gone) is Dask's to handle: the scheduler runs the task
again on another worker, and since a unit is a pure function of its inputs the result
is the same. docs/fleet.md tells how to start a cluster.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from gateway import __version__
from gateway.errors import ConfigError, FleetError, InputError

EXTRA = "pip install 'quadvote[fleet]'"
#: seconds to wait for a scheduler, and for the workers of a LocalCluster
CONNECT_TIMEOUT_S = 30


def distributed_module(task: str = "sweep") -> Any:
    """``distributed``, or a one-line error naming the extra that brings it."""
    try:
        import distributed
    except ImportError:
        raise FleetError(
            f"--workers and --scheduler run the {task} on Dask, which is not installed ({EXTRA})"
        ) from None
    return distributed


def _worker_version() -> str:
    return __version__


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity), which a LocalCluster's workers share."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def capped_workers(workers: int) -> tuple[int, str | None]:
    """``--workers N`` held to the usable cores: (workers, the warning when capped).

    More processes than cores only share them: each step of each unit runs slower,
    every process holds its own copy of the config and the decoded log, and 500
    processes on 2 cores ran the load to 30 with no result in 180 s."""
    cores = usable_cores()
    if workers <= cores:
        return workers, None
    return cores, (
        f"--workers {workers}: this machine gives this process {cores} CPU"
        f"{'s' if cores != 1 else ''}; running {cores} worker{'s' if cores != 1 else ''}"
    )


@contextlib.contextmanager
def cluster(
    workers: int | None = None, scheduler: str | None = None, task: str = "sweep"
) -> Iterator[Any]:
    """A Dask client: on a LocalCluster of ``workers`` processes (one thread each, on
    loopback), or connected to the scheduler at ``scheduler``; closed at the end.
    ``task`` names what runs on it in the errors ("sweep", "replay")."""
    distributed = distributed_module(task)
    local = None
    if scheduler is None:
        if workers is None or workers < 1:
            raise FleetError(f"--workers must be 1 or more (got {workers})")
        local = distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        address = local.scheduler_address
    else:
        address = scheduler
    try:
        try:
            client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise FleetError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        except (ValueError, TypeError) as exc:  # no port, an unknown scheme: no address
            raise FleetError(
                f"--scheduler {address!r}: not a Dask scheduler address ({exc}); give "
                "tcp://HOST:PORT (the address dask scheduler prints)"
            ) from None
        with client:
            if local is not None:
                client.wait_for_workers(workers, timeout=CONNECT_TIMEOUT_S)
            check_workers(client, task)
            yield client
    finally:
        if local is not None:
            local.close()


def check_workers(client: Any, task: str = "sweep") -> None:
    """Every worker must run this quadvote: another version steps other voters."""
    try:
        versions = client.run(_worker_version)
    except Exception as exc:  # a worker without quadvote cannot unpickle the function
        raise FleetError(
            f"the Dask workers cannot run quadvote ({type(exc).__name__}: {exc}); install "
            f"quadvote {__version__} on every worker ({EXTRA})"
        ) from None
    if not versions:
        raise FleetError("the Dask cluster has no workers")
    for address, version in sorted(versions.items()):
        if version != __version__:
            raise FleetError(
                f"Dask worker {address} runs quadvote {version}, this {task} {__version__}"
            )


def worker_memory(client: Any) -> int | None:
    """The smallest memory limit of one worker thread (bytes), None if unknown."""
    info = client.scheduler_info()
    limits = []
    for w in info.get("workers", {}).values():
        limit = w.get("memory_limit") or 0
        threads = max(1, int(w.get("nthreads") or 1))
        if limit:
            limits.append(int(limit) // threads)
    return min(limits) if limits else None


def worker_threads(client: Any) -> int:
    info = client.scheduler_info()
    return sum(int(w.get("nthreads") or 1) for w in info.get("workers", {}).values()) or 1


def run_tasks(
    client: Any,
    fn: Callable[..., Any],
    common: Any,
    units: Sequence[Any],
    key: Callable[[Any], str],
    progress: Callable[[int], None] | None = None,
) -> Iterator[tuple[Any, Any]]:
    """``fn(common, unit)`` for every unit as a task keyed ``key(unit)``; (unit, result)
    in the order they finish. A unit that raised a quadvote error, or whose workers kept
    dying under it (Dask's KilledWorker after its allowed failures), is an outcome with
    that exception (its ``path`` names it). ``progress(1)`` after each unit that succeeded."""
    distributed = distributed_module()
    futures = {}
    for unit in units:
        future = client.submit(fn, common, unit, key=key(unit), pure=False, retries=0)
        futures[future] = unit
    for future in distributed.as_completed(futures):
        unit = futures[future]
        try:
            result = future.result()
        except (InputError, ConfigError, OSError) as exc:
            yield unit, exc
        except distributed.client.FutureCancelledError as exc:
            yield unit, FleetError(f"{unit.path}: the task was cancelled ({exc})")
        except distributed.KilledWorker as exc:
            yield unit, FleetError(f"{unit.path}: the workers running it kept dying ({exc})")
        else:
            if progress is not None:
                progress(1)
            yield unit, result
        future.release()


__all__ = [
    "CONNECT_TIMEOUT_S",
    "EXTRA",
    "check_workers",
    "cluster",
    "distributed_module",
    "run_tasks",
    "worker_memory",
    "worker_threads",
]
