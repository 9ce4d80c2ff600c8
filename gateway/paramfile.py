"""The voter parameter file (NOTES.md schema) read from YAML into :class:`Params`."""

from __future__ import annotations

from pathlib import Path

from gateway.errors import ParamsError
from gateway.voter.params import Params
from gateway.yamlfile import read_yaml


def load_params(path: str | Path) -> Params:
    """Read and validate one parameter file; nothing runs on a bad one."""
    return Params.from_mapping(read_yaml(path, ParamsError), source=str(path))
