"""The vcan bench: tests marked ``vcan`` skip, saying why, where there is no vcan.

``tests/bench/run`` runs them where there is one (natively, or in a VM). In the VM
each test's start and outcome go to ``$QV_BENCH_PROGRESS`` (guest.sh's progress
file, which the host prints as it comes): a bench run takes minutes, and must say
what it is doing.
"""

from __future__ import annotations

import os
import time

import pytest
import vcankit

_T0 = time.monotonic()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    reason = vcankit.missing()
    if reason is None:
        return
    skip = pytest.mark.skip(reason=f"no vcan here: {reason}; tests/bench/run boots a VM with one")
    for item in items:
        if item.get_closest_marker("vcan") is not None:
            item.add_marker(skip)


def pytest_collection_finish(session: pytest.Session) -> None:
    _progress(f"{len(session.items)} tests to run")


def _progress(text: str) -> None:
    path = os.environ.get("QV_BENCH_PROGRESS")
    if path:
        with open(path, "a") as f:
            f.write(f"[pytest {time.monotonic() - _T0:4.0f} s] {text}\n")


def pytest_runtest_logstart(nodeid: str, location: tuple[str, int | None, str]) -> None:
    _progress(f"starting {nodeid.rsplit('::', 1)[-1]}")


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.when == "call" or report.outcome != "passed":
        name = report.nodeid.rsplit("::", 1)[-1]
        outcome = report.outcome.upper()
        if hasattr(report, "wasxfail"):  # an expected failure, or one that passed
            outcome = "XFAIL" if report.skipped else "XPASS"
        _progress(f"{outcome} {name} ({report.when}, {report.duration:.0f} s)")
        if report.failed:  # why, at once: the full report comes with pytest's summary
            why = [line for line in report.longreprtext.splitlines() if line.startswith("E ")]
            for line in why[:6]:
                _progress(f"    {line[:300]}")
