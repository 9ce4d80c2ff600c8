"""The repository's configs as mappings and files, with the changes a test needs."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from gateway.files.config import GatewayConfig, load_config, parse_config
from kit.paths import BENCH_DBC, BENCH_YAML, DATA

#: input timeout of free-running sensor threads in wall-clock tests: a sensor thread
#: stalled by a loaded machine for a few cycles must not look like a failed sensor
TOLERANT_TIMEOUT_S = 0.25


def bench_dict() -> dict[str, Any]:
    """config/bench.yaml as a mapping, with its relative paths made absolute, no record."""
    data = yaml.safe_load(BENCH_YAML.read_text())
    data["dbc"] = str(BENCH_DBC)
    data["record"] = None
    for var in data["variables"]:
        if isinstance(var["params"], str):
            var["params"] = str((BENCH_YAML.parent / var["params"]).resolve())
    return copy.deepcopy(data)


def demo_dict(timeout_s: float | None = None) -> dict[str, Any]:
    """The embedded demo config as a mapping with absolute paths; ``timeout_s`` replaces
    every sensor's input timeout (None: the demo's own, 3 cycles)."""
    data = yaml.safe_load((DATA / "demo.yaml").read_text())
    data["dbc"] = str(DATA / "quadvote.dbc")
    for var in data["variables"]:
        if timeout_s is not None:
            var["timeout_s"] = timeout_s
        if isinstance(var.get("params"), str):
            var["params"] = str(DATA / var["params"])
    return data


def demo_config(timeout_s: float | None = None, **top: Any) -> GatewayConfig:
    """The embedded demo config (``timeout_s`` as in :func:`demo_dict`, top-level keys
    replaced by ``top``)."""
    data = demo_dict(timeout_s)
    data.update(top)
    return parse_config(data, "<test demo.yaml>", DATA)


def rate_dict(rate_hz: float, timeout_cycles: float = 3.0) -> dict[str, Any]:
    """The demo config as a mapping at another rate: the paper's parameters inline at
    that rate (the oscillation band kept below the rate's Nyquist frequency), and input
    timeouts of ``timeout_cycles`` cycles."""
    data = demo_dict(timeout_cycles / rate_hz)
    for var in data["variables"]:
        params = yaml.safe_load(Path(var["params"]).read_text())
        params["rate_hz"] = rate_hz
        osc = params["oscillation"]
        osc["band_high_rad_s"] = min(osc["band_high_rad_s"], 2.5 * rate_hz)
        osc["band_low_rad_s"] = min(osc["band_low_rad_s"], osc["band_high_rad_s"] / 2)
        var["params"] = params
    data["rate_hz"] = rate_hz
    return data


def config_at_rate(rate_hz: float, timeout_cycles: float = 3.0, **top: Any) -> GatewayConfig:
    """:func:`rate_dict` as a config (top-level keys replaced by ``top``)."""
    data = rate_dict(rate_hz, timeout_cycles)
    data.update(top)
    return parse_config(data, f"<test demo.yaml at {rate_hz:g} Hz>", DATA)


def write_config(
    tmp_path: Path, data: dict[str, Any] | None = None, name: str = "gw.yaml", **top: Any
) -> Path:
    """``data`` (default: the demo config with :data:`TOLERANT_TIMEOUT_S`) as a file in
    ``tmp_path``, with top-level keys replaced by ``top``."""
    data = copy.deepcopy(data) if data is not None else demo_dict(TOLERANT_TIMEOUT_S)
    data.update(top)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def bench_config(tmp_path: Path, **top: Any) -> GatewayConfig:
    """A GatewayConfig from bench.yaml with top-level keys replaced."""
    data = bench_dict()
    data.update(top)
    return load_config(write_config(tmp_path, data))
