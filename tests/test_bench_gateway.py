"""bench/gateway.py's own logic: which incidents the host explains, and the cached bank.

The benchmark's verdicts rest on these (docs/benchmarks.md quotes them), so they
are tested like the package: a wrong overlap rule would blame or clear the host
for the wrong overruns.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from kit import ROOT

from gateway.daemon.loop import Incident, LoopStats
from gateway.files.paramfile import load_params
from gateway.voter import VoterBank


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    path = ROOT / "bench" / "gateway.py"
    spec = importlib.util.spec_from_file_location("bench_gateway", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_gateway"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def watch_with(bench: ModuleType, rises: list, gaps: list) -> object:
    watch = bench.HostWatch.__new__(bench.HostWatch)  # no child process
    watch.rises, watch.gaps, watch.hz = rises, gaps, 100
    return watch


def test_incidents_are_matched_with_steal_and_stalls(bench: ModuleType) -> None:
    period = 0.01
    # steal rose between the samples at 10.000 and 10.030 s; the watcher stalled 20.0-20.02
    watch = watch_with(bench, [(10.000, 10.030, 3)], [(20.000, 20.020)])
    stats = LoopStats()
    stats.incidents.extend(
        [
            Incident("overrun", 10.02, 10.035),  # slot 10.01..10.035 overlaps the rise
            Incident("overrun", 15.00, 15.004),  # nothing near
            Incident("late", 20.01, 20.015),  # inside the stall
            Incident("late", 20.03, 20.031),  # 10 ms after the stall ended: not it
        ]
    )
    got = bench.attribute(stats, watch, period)
    assert got == {"overruns_host": 1.0, "late_host": 1.0, "steal_s": 0.03}
    nothing = bench.attribute(stats, None, period)
    assert all(v != v for v in nothing.values())  # NaN: no watcher, no claim


def test_watcher_reports_steal_and_gaps_as_json(bench: ModuleType, capsys) -> None:
    if not Path("/proc/stat").is_file():
        pytest.skip("no /proc/stat")
    assert bench.watch_process(0.05) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert d["hz"] > 0 and isinstance(d["rises"], list) and isinstance(d["gaps"], list)
    for a, b, ticks in d["rises"]:
        assert a < b and ticks > 0


def test_cached_bank_steps_for_real_then_repeats(bench: ModuleType) -> None:
    params = load_params(ROOT / "gateway" / "data" / "paper.yaml")
    real = VoterBank([params])
    cached = bench.CachedBank(real, real_steps=3)
    x = np.array([[3.0, 3.1, 3.2, 3.1]])
    ok = np.ones((1, 4), dtype=bool)
    no = np.zeros(1, dtype=bool)
    outs = [cached.step(x + k, ok, no) for k in range(5)]
    assert cached.lanes == 1
    assert outs[3] is outs[2] and outs[4] is outs[2]  # cached after three real steps
    assert outs[1].voted[0] != outs[0].voted[0]  # the first ones were real steps


def test_bench_stepper_measures_both_ways() -> None:
    spec = importlib.util.spec_from_file_location("bench_stepper", ROOT / "bench" / "stepper.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    hand, core, frames = module.measure(1, 20)
    assert hand > 0 and core > 0 and frames == 4
