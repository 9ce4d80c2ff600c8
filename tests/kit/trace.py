"""Requirement tracing: the ``req`` marker, ``docs/traceability.md``, no requirement untested.

A pytest plugin (loaded by ``tests/conftest.py``). ``@pytest.mark.req("R-2.3.2-1", ...)``
names the requirements of ``docs/requirements.md`` a test verifies. Then:

* a marker naming a requirement that is not listed is a usage error (a typo must
  not trace a test to nothing);
* a run of the whole suite writes ``docs/traceability.md``: each requirement,
  the tests that verify it and whether they passed;
* a run of the whole suite fails when a requirement has no test.

"The whole suite" means the default test paths with no ``-k``, ``-m``,
``--deselect``, ``--lf`` or ``--sw``: a partial run neither rewrites the table
nor fails for the tests it left out (``tests/test_traceability.py`` checks
the coverage statically in every run that includes it).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from kit.paths import ROOT

REQUIREMENTS = ROOT / "docs" / "requirements.md"
TRACEABILITY = ROOT / "docs" / "traceability.md"

#: one requirement per line: ``- **R-2.3.2-1** text`` or ``- **R-D-4** text``
REQ_LINE = re.compile(r"^- \*\*(R-(?:[0-9]+(?:\.[0-9]+)*|D)-[0-9]+)\*\* (.+)$")


def load_requirements(path: Path = REQUIREMENTS) -> dict[str, str]:
    """Requirement id -> its statement, in the order of the document."""
    out: dict[str, str] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        m = REQ_LINE.match(line)
        if m:
            if m.group(1) in out:
                raise ValueError(f"{path.name}: requirement {m.group(1)} is listed twice")
            out[m.group(1)] = m.group(2)
    return out


def marker_ids(markers: Iterable[pytest.Mark]) -> list[str]:
    ids: list[str] = []
    for mark in markers:
        for arg in mark.args:
            if not isinstance(arg, str):
                raise pytest.UsageError(f"req marker arguments are requirement ids, got {arg!r}")
            ids.append(arg)
    return ids


def _base(nodeid: str) -> str:
    """A test's node id without its parametrisation."""
    return nodeid.split("[", 1)[0]


@dataclass
class _Trace:
    requirements: dict[str, str]
    tests: dict[str, list[str]] = field(default_factory=dict)  # req -> node ids
    outcome: dict[str, str] = field(default_factory=dict)  # node id -> passed/failed/skipped
    complete: bool = False


_KEY = pytest.StashKey[_Trace]()


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "req(*ids): the requirements of docs/requirements.md this test verifies",
    )
    config.stash[_KEY] = _Trace(load_requirements())


def _whole_suite(config: pytest.Config) -> bool:
    opt = config.option
    if getattr(opt, "keyword", "") or getattr(opt, "markexpr", ""):
        return False
    if getattr(opt, "deselect", None) or getattr(opt, "lf", False):
        return False
    if getattr(opt, "stepwise", False) or getattr(opt, "stepwise_skip", False):
        return False
    roots = {ROOT.resolve(), (ROOT / "tests").resolve()}
    args = [a for a in config.args if not a.startswith("-")]
    return all(Path(config.invocation_params.dir, a).resolve() in roots for a in args)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Map requirements to tests before ``-k``/``-m`` deselect any (tryfirst)."""
    trace = config.stash[_KEY]
    trace.complete = _whole_suite(config)
    unknown: list[str] = []
    for item in items:
        for rid in marker_ids(item.iter_markers("req")):
            if rid not in trace.requirements:
                unknown.append(f"{item.nodeid}: {rid}")
            else:
                trace.tests.setdefault(rid, []).append(item.nodeid)
    if unknown:
        raise pytest.UsageError(
            "req markers name requirements that docs/requirements.md does not list: "
            + "; ".join(unknown)
        )


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    # recorded per node id; the plugin manager passes no config here, so a module global
    _OUTCOMES.setdefault(report.nodeid, "passed")
    if report.failed:
        _OUTCOMES[report.nodeid] = "failed"
    elif report.skipped and _OUTCOMES[report.nodeid] != "failed":
        _OUTCOMES[report.nodeid] = "skipped"


_OUTCOMES: dict[str, str] = {}


def untested(trace: _Trace) -> list[str]:
    return [rid for rid in trace.requirements if not trace.tests.get(rid)]


def _status(nodeids: list[str]) -> str:
    seen = [_OUTCOMES.get(n) for n in nodeids]
    if "failed" in seen:
        return "FAIL"
    if "passed" in seen:
        return "pass"
    if "skipped" in seen:
        return "skipped"
    return "not run"


def render(trace: _Trace) -> str:
    """The traceability table as Markdown (deterministic: no times, no counts of runs)."""
    rows = []
    counts = {"pass": 0, "FAIL": 0, "skipped": 0, "not run": 0, "no test": 0}
    for rid, text in trace.requirements.items():
        nodeids = trace.tests.get(rid, [])
        status = _status(nodeids) if nodeids else "no test"
        counts[status] += 1
        per_test: dict[str, list[str]] = {}
        for n in nodeids:
            per_test.setdefault(_base(n), []).append(n)
        cells = []
        for base, ns in sorted(per_test.items()):
            name = base.removeprefix("tests/")
            mark = _status(ns)
            cases = f" ({len(ns)} cases)" if len(ns) > 1 else ""
            cells.append(f"`{name}`{cases}" + ("" if mark == "pass" else f" **{mark}**"))
        summary = text if len(text) <= 90 else text[:87].rstrip() + "..."
        summary = summary.replace("|", "\\|")
        rows.append(f"| {rid} | {summary} | {'<br>'.join(cells) or '-'} | {status} |")
    total = len(trace.requirements)
    head = [
        "# Traceability",
        "",
        "Written by the test run (`tests/kit/trace.py`) from the `req` markers of the",
        "tests and the requirements of `docs/requirements.md`; do not edit by hand.",
        "",
        f"{total} requirements: {counts['pass']} pass, {counts['FAIL']} fail, "
        f"{counts['skipped']} skipped, {counts['not run']} not run, "
        f"{counts['no test']} without a test.",
        "",
        "| requirement | statement | tests | result |",
        "| --- | --- | --- | --- |",
    ]
    return "\n".join(head + rows) + "\n"


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    trace = session.config.stash[_KEY]
    if not trace.complete or getattr(session.config.option, "collectonly", False):
        return
    text = render(trace)
    if not TRACEABILITY.exists() or TRACEABILITY.read_text(encoding="utf-8") != text:
        TRACEABILITY.write_text(text, encoding="utf-8")
    if untested(trace) and session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    trace = terminalreporter.config.stash[_KEY]
    if not trace.complete:
        return
    missing = untested(trace)
    if missing:
        terminalreporter.write_sep("=", "requirements without a test", red=True)
        for rid in missing:
            terminalreporter.write_line(f"{rid}: {trace.requirements[rid][:100]}")
    else:
        n = len(trace.requirements)
        terminalreporter.write_line(f"traceability: all {n} requirements have tests")
