"""Shared helpers of the gateway frame-side tests: real config and DBC files, no mocks."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
BENCH_YAML = ROOT / "config" / "bench.yaml"
BENCH_DBC = ROOT / "dbc" / "quadvote.dbc"
BENCH16_YAML = ROOT / "tests" / "fixtures" / "bench16.yaml"
BENCH16_DBC = ROOT / "tests" / "fixtures" / "bench16.dbc"


def bench_dict() -> dict[str, Any]:
    """config/bench.yaml as a mapping, with its relative paths made absolute."""
    data = yaml.safe_load(BENCH_YAML.read_text())
    data["dbc"] = str(BENCH_DBC)
    data["record"] = None
    for var in data["variables"]:
        if isinstance(var["params"], str):
            var["params"] = str((BENCH_YAML.parent / var["params"]).resolve())
    return copy.deepcopy(data)


def write_config(tmp_path: Path, data: dict[str, Any], name: str = "gw.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def bench_config(tmp_path: Path, **top: Any):
    """A GatewayConfig from bench.yaml with top-level keys replaced."""
    from gateway.config import load_config

    data = bench_dict()
    data.update(top)
    return load_config(write_config(tmp_path, data))
