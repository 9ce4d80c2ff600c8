"""bench/voter.py runs on a short recording and measures the tests' own oracle.

No figure is checked (timing belongs to the benchmark, not to a unit test):
only that it runs, names the voter tree it measured and the oracle's hash.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys

from kit.paths import ROOT


def test_bench_voter_runs_and_names_what_it_measured():
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "voter.py"), "--duration", "1", "--lanes", "1", "8",
         "--block", "20", "--oracle-cycles", "50"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode in (0, 1), proc.stderr  # 1: a target missed on a loaded machine
    digest = hashlib.sha256((ROOT / "tests" / "oracle.py").read_bytes()).hexdigest()[:12]
    assert f"oracle: tests/oracle.py sha256 {digest}" in proc.stdout
    assert "voter: " in proc.stdout and "gateway" in proc.stdout
    lines = [ln.split() for ln in proc.stdout.splitlines()]
    assert any(ln[:1] == ["1"] for ln in lines) and any(ln[:1] == ["8"] for ln in lines)
