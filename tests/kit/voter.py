"""Small helpers for driving the voter in tests: parameters by dotted key, runs by rows."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import fields
from typing import Any

import numpy as np
import yaml

from gateway.files.paramfile import params_from_mapping
from gateway.voter import Params, VoterBank, VoterOutput
from kit.paths import ROOT

PAPER = yaml.safe_load((ROOT / "config" / "params" / "paper.yaml").read_text())


def mapping(**overrides: Any) -> dict[str, Any]:
    """The paper's parameter mapping with ``section__key=value`` overrides."""
    data = copy.deepcopy(PAPER)
    for dotted, value in overrides.items():
        parts = dotted.split("__")
        node = data
        for p in parts[:-1]:
            node = node[p]
        node[parts[-1]] = value
    return data


def params(**overrides: Any) -> Params:
    return params_from_mapping(mapping(**overrides))


class Trace:
    """One lane's outputs over a run, as arrays: trace.valid[k, i], trace.voted[k]."""

    def __init__(self, outputs: Sequence[VoterOutput], lane: int = 0) -> None:
        self.outputs = outputs
        for name in VoterOutput.__dataclass_fields__:
            setattr(self, name, np.array([getattr(o, name)[lane] for o in outputs]))

    def __len__(self) -> int:
        return len(self.outputs)


def drive(
    p: Params,
    values: Sequence[Sequence[float]] | np.ndarray,
    validities: Sequence[Sequence[bool]] | np.ndarray | None = None,
    reset: Sequence[bool] | np.ndarray | None = None,
    bank: VoterBank | None = None,
) -> Trace:
    """Run one lane over (n, 4) values; validities default to 1, reset to 0."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    v = np.ones((n, 4), bool) if validities is None else np.asarray(validities, bool)
    r = np.zeros(n, bool) if reset is None else np.asarray(reset, bool)
    bank = bank or VoterBank(p)
    return Trace(bank.run(x, v, r))


def constant(n: int, row: Sequence[float] = (3.4, 3.2, 3.0, 2.9)) -> np.ndarray:
    return np.tile(np.asarray(row, dtype=float), (n, 1))


def assert_same_fields(a: Any, b: Any, where: object = "") -> None:
    """Two VoterOutputs (or two BankStates) alike in every field: dtype, shape and values,
    NaN equal to NaN. What "goes on exactly as" means in R-D-19 and R-D-20."""
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        same = (
            x.dtype == y.dtype
            and x.shape == y.shape
            and np.array_equal(x, y, equal_nan=x.dtype.kind == "f")
        )
        assert same, (where, f.name, x, y)


def tile_lanes(
    x: np.ndarray, v: np.ndarray, r: np.ndarray, lanes: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One lane's (n, 4) values and validities and (n,) Reset, the same in every lane."""
    return (
        np.tile(x[:, None], (1, lanes, 1)),
        np.tile(v[:, None], (1, lanes, 1)),
        np.tile(r[:, None], (1, lanes)),
    )
