"""The one table of output roles, and what the gateway derives from it."""

from __future__ import annotations

import ast
import dataclasses

from kit.paths import ROOT

from gateway.canbus import codec
from gateway.core.events import LANE_EVENTS, VARIABLE_EVENTS
from gateway.files.config import load_config
from gateway.files.csvio import OUTPUT_COLUMNS
from gateway.voter import VoterOutput
from gateway.voter.roles import (
    EVENT_ROLES,
    FAULT_ROLES,
    NOT_OUTPUTS,
    ROLES,
    VOTER_ROLES,
    columns,
    describe,
)


def test_voter_roles_are_the_voter_output_fields_in_order() -> None:
    fields = [f.name for f in dataclasses.fields(VoterOutput)]
    assert [r.name for r in VOTER_ROLES] == [f for f in fields if f not in NOT_OUTPUTS]
    assert set(NOT_OUTPUTS) <= set(fields)
    assert [r.name for r in ROLES if r.source == "gateway"] == ["reset", "counter"]
    assert len({r.name for r in ROLES}) == len(ROLES)
    assert len({r.suffix for r in ROLES}) == len(ROLES)


def test_roles_module_imports_only_the_standard_library() -> None:
    tree = ast.parse((ROOT / "gateway" / "voter" / "roles.py").read_text())
    imported = {
        n.module if isinstance(n, ast.ImportFrom) else a.name
        for n in ast.walk(tree)
        if isinstance(n, (ast.Import, ast.ImportFrom))
        for a in (n.names if isinstance(n, ast.Import) else [None])  # type: ignore[list-item]
    }
    assert imported <= {"__future__", "dataclasses"}, imported


def test_csv_columns_come_from_the_table() -> None:
    assert ("t", *(c for r in VOTER_ROLES for c in columns(r))) == OUTPUT_COLUMNS


def test_config_defaults_name_every_role() -> None:
    cfg = load_config(ROOT / "config" / "bench.yaml")
    got = {(s.role, s.lane): s.name for s in cfg.variables[0].output.signals}
    for role in ROLES:
        for lane in (0, 1, 2, 3) if role.lanes else (None,):
            want = f"AOA_{role.suffix}" + ("" if lane is None else str(lane + 1))
            assert got[role.name, lane] == want


def test_every_role_has_a_column_of_the_output_matrix() -> None:
    assert sum(4 if r.lanes else 1 for r in ROLES) == codec._NCOLS
    assert sorted(codec._COLUMNS.values()) == list(range(codec._NCOLS))


def test_events_and_faults_come_from_the_table() -> None:
    assert (*LANE_EVENTS, *VARIABLE_EVENTS) == EVENT_ROLES
    assert EVENT_ROLES[0].name == "valid"
    assert {r.name for r in FAULT_ROLES} == {
        "miscompare", "range", "flagged", "osc_possible", "osc",
        "split_suspected", "split_confirmed",
    }  # fmt: skip
    assert describe(ROLES[3], 1) == "Consolidated validity of lane 2 (paper 2.4)."
