"""The vcan bench's 5 Hz config is config/bench.yaml but for what 5 Hz forces (host test)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).resolve().parent / "config"
BENCH = Path(__file__).resolve().parents[2] / "config"


def load(path: Path) -> Any:
    return yaml.safe_load(path.read_text())


def test_the_copy_differs_from_the_bench_config_only_where_10_hz_needs_it() -> None:
    copy, orig = load(HERE / "bench5.yaml"), load(BENCH / "bench.yaml")
    assert copy.pop("rate_hz") == 5 and orig.pop("rate_hz") == 100
    assert copy.pop("record") == "bench5.db" and orig.pop("record") == "bench.db"
    assert (
        copy.pop("dbc") == "../../../dbc/quadvote.dbc" and orig.pop("dbc") == "../dbc/quadvote.dbc"
    )
    for a, b in zip(copy["variables"], orig["variables"], strict=True):
        # three cycles of timeout at either rate
        assert a.pop("timeout_s") == 0.6 and b.pop("timeout_s") == 0.03
    assert copy == orig


def test_the_parameter_copies_are_the_bench_ones_at_10_hz() -> None:
    for name in ("aoa", "pitch_rate", "airspeed"):
        copy, orig = load(HERE / "params" / f"{name}.yaml"), load(BENCH / "params" / f"{name}.yaml")
        assert copy.pop("rate_hz") == 5 and orig.pop("rate_hz") == 100
        high = copy["oscillation"].pop("band_high_rad_s")
        orig["oscillation"].pop("band_high_rad_s")
        # the oscillation band must stay below the Nyquist limit of the voting rate
        assert copy["oscillation"]["band_low_rad_s"] < high < math.pi * 5
        assert copy == orig, name


def test_the_copy_is_a_valid_config() -> None:
    from gateway.canbus.check import load_checked
    from gateway.files.config import load_config

    config = load_config(HERE / "bench5.yaml")
    load_checked(config)
    assert config.rate_hz == 5 and [v.params.rate_hz for v in config.variables] == [5] * 3
