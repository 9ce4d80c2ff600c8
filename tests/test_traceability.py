"""Every requirement of docs/requirements.md is verified by a test, and every marker names one.

A static check of the tests' ``req`` markers, so that it fails in any run that
includes this file; the plugin (tests/kit/trace.py) does the same for a run of
the whole suite and writes docs/traceability.md with the results.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from kit.paths import ROOT
from kit.trace import REQUIREMENTS, load_requirements, render


def _markers_in(path: Path) -> dict[str, list[str]]:
    """requirement id -> ``file::function`` for every ``req(...)`` call in a test module."""
    found: dict[str, list[str]] = {}
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if not isinstance(node, ast.FunctionDef | ast.ClassDef):
            continue
        for deco in node.decorator_list:
            if not isinstance(deco, ast.Call):
                continue
            f = deco.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name != "req":
                continue
            for arg in deco.args:
                assert isinstance(arg, ast.Constant) and isinstance(arg.value, str), (
                    f"{path.name}:{deco.lineno}: req() takes requirement ids as strings"
                )
                found.setdefault(arg.value, []).append(f"{path.name}::{node.name}")
    return found


def _all_markers() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        for rid, where in _markers_in(path).items():
            out.setdefault(rid, []).extend(where)
    return out


def test_requirements_document_parses():
    reqs = load_requirements()
    assert len(reqs) >= 60
    ids = list(reqs)
    assert all(re.fullmatch(r"R-(\d+(\.\d+)*|D)-\d+", i) for i in ids)
    assert any(i.startswith("R-D-") for i in ids) and any(i.startswith("R-2.3.5-") for i in ids)
    text = REQUIREMENTS.read_text(encoding="utf-8")
    # the paper's requirements quote it; the decisions are the project's own words
    for rid, statement in reqs.items():
        if not rid.startswith("R-D-"):
            assert '"' in statement, f"{rid} must quote the paper's sentence"
    assert "NOTES" not in text and "shared/" not in text


def test_every_requirement_has_a_test():
    reqs = load_requirements()
    markers = _all_markers()
    missing = [rid for rid in reqs if rid not in markers]
    assert not missing, f"requirements without a test: {missing}"


def test_every_marker_names_a_listed_requirement():
    reqs = load_requirements()
    unknown = {rid: where for rid, where in _all_markers().items() if rid not in reqs}
    assert not unknown, f"req markers naming no requirement: {unknown}"


def test_table_lists_every_requirement_with_its_result():
    from kit.trace import _Trace

    reqs = load_requirements()
    trace = _Trace(reqs, tests={next(iter(reqs)): ["tests/test_x.py::test_a[1]"]})
    text = render(trace)
    assert text.count("\n| R-") == len(reqs)
    assert "no test" in text and "`test_x.py::test_a`" in text


def test_unknown_id_is_a_usage_error(tmp_path: Path):
    """A marker with a typo stops the run instead of tracing a test to nothing."""
    (tmp_path / "test_one.py").write_text(
        'import pytest\n\n\n@pytest.mark.req("R-9.9-9")\ndef test_one():\n    pass\n'
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests")}
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "kit.trace", "-p", "no:cacheprovider",
         f"--rootdir={tmp_path}", "-c", os.devnull, str(tmp_path)],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == pytest.ExitCode.USAGE_ERROR, proc.stdout + proc.stderr
    assert "R-9.9-9" in proc.stdout + proc.stderr
