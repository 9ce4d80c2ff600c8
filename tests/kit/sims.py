"""Simulated logs with their ground truth, for the sweep's tests (through the bench config)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from gateway.daemon.builder import load
from gateway.tools.simulate import Simulation, parse_scenario, truth_paths, write_simulation
from kit.paths import BENCH_YAML, ROOT

#: a 12 s AOA scenario with a value fault (bias on 2) and a frame fault (dropout on 4)
BIAS_DROPOUT = """
duration_s: 12
variables:
  AOA:
    truth: {kind: constant, value: 3.0}
    sensors:
      - {offset: 0.1}
      - faults: [{kind: bias, start_s: 2, end_s: 6, value: 2.5}]
      - {offset: -0.1}
      - faults: [{kind: dropout, start_s: 8, end_s: 9}]
"""


def steady(duration_s: float) -> str:
    """A scenario of AOA's four sensors agreeing on a constant for ``duration_s``."""
    return (
        f"duration_s: {duration_s:g}\nvariables:\n  AOA:\n"
        "    truth: {kind: constant, value: 3.0}\n    sensors: [{}, {}, {}, {}]\n"
    )


def simulate(
    directory: Path,
    name: str,
    text: str,
    *,
    config: Path = BENCH_YAML,
    fmt: str = "blf",
    truth: bool = True,
) -> Path:
    """Write the scenario ``text`` as ``directory/name.fmt`` (and its ground truth)."""
    gw = load(config)
    spec = parse_scenario(yaml.safe_load(text), f"<{name}>", ROOT)
    out = directory / f"{name}.{fmt}"
    write_simulation(Simulation(spec, gw.config, gw.db), out, fmt, truth=truth)
    return out


def write_grid(directory: Path, data: dict[str, Any], name: str = "grid.yaml") -> Path:
    path = directory / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def drop_truth(log: Path) -> None:
    for p in truth_paths(log):
        p.unlink()
