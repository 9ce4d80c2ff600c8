"""Small helpers for driving the voter in tests: parameters by dotted key, runs by rows."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml

from gateway.paramfile import params_from_mapping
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
