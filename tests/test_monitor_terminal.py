"""``quadvote monitor`` on a real pseudo-terminal, against a live gateway (marker ``realtime``).

python-can's ``virtual`` bus is in-process only, so the gateway, its sensors and
the monitor run in one child process (``tests/kit/monitor_bench.py``) under
pexpect; pyte plays the terminal and the screen is read back as text. The
assertions wait (generously: a loaded machine) for what must come, and hold on
counts and words, not on timing.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest
from kit import ROOT, TOLERANT_TIMEOUT_S, bench_dict, write_config

pexpect = pytest.importorskip("pexpect")
pyte = pytest.importorskip("pyte")

BENCH = ROOT / "tests" / "kit" / "monitor_bench.py"

#: AOA sensor 2 biased from 1 s on: instantaneous, then persistent miscompare
SCENARIO = ROOT / "tests" / "fixtures" / "monitor_bias.yaml"


class Term:
    """A child on a pty of ``rows`` x ``cols``, its output kept on a pyte screen."""

    def __init__(self, args: list[str], rows: int = 24, cols: int = 80) -> None:
        self.screen = pyte.Screen(cols, rows)
        self.stream = pyte.ByteStream(self.screen)
        self.child = pexpect.spawn(
            sys.executable,
            args,
            dimensions=(rows, cols),
            env={"TERM": "xterm-256color", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)},
            cwd=str(ROOT),
        )

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                self.stream.feed(self.child.read_nonblocking(65536, timeout=0.05))
            except pexpect.TIMEOUT:
                pass
            except pexpect.EOF:
                return

    def text(self) -> str:
        return "\n".join(self.screen.display)

    def wait_for(self, words: str, timeout: float = 90.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.2)
            if words in self.text():
                return self.text()
            if not self.child.isalive():
                break
        raise AssertionError(f"{words!r} never showed; the screen:\n{self.text()}")

    def resize(self, rows: int, cols: int) -> None:
        self.screen.resize(rows, cols)
        self.child.setwinsize(rows, cols)


@pytest.mark.realtime
def test_the_monitor_on_a_terminal_shows_the_fault_survives_a_resize_resets_and_quits(
    tmp_path: Path,
) -> None:
    data = bench_dict()
    for var in data["variables"]:
        var["timeout_s"] = TOLERANT_TIMEOUT_S  # a stalled sensor thread is not a fault here
    data["reset_policy"] = {"local": {"socket": str(tmp_path / "reset.sock")}}
    config = write_config(tmp_path, data)
    term = Term([str(BENCH), str(config), str(SCENARIO)])
    try:
        term.wait_for("quadvote monitor")
        screen = term.wait_for("AOA S2 miscompare declared")
        rows = screen.splitlines()
        assert len(rows) == 24
        assert any(r.startswith("> AOA") and "S2 miscompare" in r for r in rows)
        assert any(r.startswith("  S2 ") and "OUT: persistent miscompare" in r for r in rows)
        assert "gateway alive" in screen
        # a resize: the next refresh is laid out for it, and nothing breaks
        term.resize(30, 120)
        term.pump(1.0)
        term.wait_for("§2.3.2")  # 120 columns: the reasons carry their sections
        assert term.child.isalive()
        term.resize(12, 50)
        term.pump(1.0)
        assert term.child.isalive() and "quadvote monitor" in term.text()
        term.resize(24, 80)
        # r: the Reset of the selected variable, confirmed, and the gateway's answer
        term.pump(0.5)
        term.child.send("r")
        term.wait_for("y: yes")
        term.child.send("y")
        term.wait_for("Reset AOA: applied")
        term.wait_for("AOA reset applied")
        # space pauses the display; q quits with status 0
        term.child.send(" ")
        term.wait_for("PAUSED")
        term.child.send("q")
        term.child.expect(pexpect.EOF, timeout=30)
    finally:
        term.child.close(force=True)
    assert term.child.exitstatus == 0, term.text()
