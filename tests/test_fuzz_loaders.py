"""Fuzzing the config and parameter loaders (Hypothesis).

Whatever the file holds, loading it either succeeds or raises one of the
package's own errors (gateway/errors.py) with a one-line message that names
the file. Three kinds of input: random YAML documents (random nested data,
dumped), the bench config and a parameter file with random parts replaced,
removed or added (so that the search reaches the deep checks), and random
text and bytes. The probe files under tests/corpus/loaders/ replay the cases
found by hand and by these tests.
"""

from __future__ import annotations

import copy
import math
import os
import re
import shutil
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from kit import BENCH_YAML, ROOT, bench_dict

from gateway.errors import ConfigError, ParamsError, QuadvoteError
from gateway.files.config import STATUS_ROLES, load_config
from gateway.files.paramfile import load_params
from gateway.voter.roles import ROLES

CORPUS = ROOT / "tests" / "corpus" / "loaders"
PARAMS_YAML = ROOT / "config" / "params" / "aoa.yaml"
#: QUADVOTE_FUZZ_EXAMPLES=5000 for a deeper search than the suite's
FUZZ = settings(
    max_examples=int(os.environ.get("QUADVOTE_FUZZ_EXAMPLES", "150")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _keys_of(node: Any) -> set[str]:
    if isinstance(node, dict):
        return {str(k) for k in node} | {k for v in node.values() for k in _keys_of(v)}
    if isinstance(node, list):
        return {k for v in node for k in _keys_of(v)}
    return set()


#: keys that exist somewhere in a config or parameter file, so that random
#: documents hit the readers and not only the "unknown key" check
KEYS = sorted(
    _keys_of(yaml.safe_load(BENCH_YAML.read_text()))
    | _keys_of(yaml.safe_load(PARAMS_YAML.read_text()))
    | {role.name for role in ROLES}
    | {role.name for role in STATUS_ROLES}
    | {"bitrate", "options", "cpus", "prefix", "signals", "valid_values", "timeout_s"}
    | {"dbc_strict", "frame_id", "shared", "message", "signal"}
)

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=10**300, max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.5, 1e308, -1e308, 5e-324, 100, 4, 10000]),
    st.text(max_size=12),
    st.sampled_from(KEYS),
)
keys = st.one_of(st.sampled_from(KEYS), st.text(max_size=8), st.integers(), st.booleans())
documents = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(keys, inner, max_size=6)),
    max_leaves=30,
)


def _check_error(exc: BaseException, path: Path) -> None:
    assert isinstance(exc, QuadvoteError), f"{type(exc).__name__} escaped: {exc!r}"
    msg = str(exc)
    assert msg and "\n" not in msg, repr(msg)
    assert str(path) in msg or path.name in msg or "params" in msg, msg


def _load_config(path: Path) -> None:
    try:
        load_config(path)
    except ConfigError as exc:
        _check_error(exc, path)
    except BaseException as exc:
        _check_error(exc, path)


def _load_params(path: Path) -> None:
    try:
        load_params(path)
    except ParamsError as exc:
        _check_error(exc, path)
    except BaseException as exc:
        _check_error(exc, path)


def _dump(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)


@FUZZ
@given(doc=documents)
def test_random_documents(tmp_path: Path, doc: Any) -> None:
    p = tmp_path / "random.yaml"
    p.write_text(_dump(doc), encoding="utf-8")
    _load_config(p)
    _load_params(p)


# -- mutations of real files ---------------------------------------------------------


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a value in nested dicts and lists."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


mutation = st.tuples(
    st.sampled_from(["replace", "delete", "add", "wrap"]),
    st.integers(min_value=0, max_value=10**6),
    documents,
    keys,
)


def _mutate(data: Any, ops: list[tuple[str, int, Any, Any]]) -> Any:
    data = copy.deepcopy(data)
    for op, index, drawn, key in ops:
        value = copy.deepcopy(drawn)  # drawn values may share parts: no cycles
        paths = _paths(data)
        if not paths:
            return value
        path = paths[index % len(paths)]
        parent = data
        for step in path[:-1]:
            parent = parent[step]
        last = path[-1]
        if op == "replace":
            parent[last] = value
        elif op == "delete":
            del parent[last]
        elif op == "wrap":
            parent[last] = [parent[last]]
        elif isinstance(parent, dict):
            parent[key] = value
        else:
            parent.insert(last, value)
    return data


@FUZZ
@given(ops=st.lists(mutation, min_size=1, max_size=3))
def test_mutated_bench_config(tmp_path: Path, ops: list[tuple[str, int, Any, Any]]) -> None:
    p = tmp_path / "gw.yaml"
    p.write_text(_dump(_mutate(bench_dict(), ops)), encoding="utf-8")
    _load_config(p)


@FUZZ
@given(ops=st.lists(mutation, min_size=1, max_size=3))
def test_mutated_params(tmp_path: Path, ops: list[tuple[str, int, Any, Any]]) -> None:
    base = yaml.safe_load(PARAMS_YAML.read_text())
    p = tmp_path / "params.yaml"
    p.write_text(_dump(_mutate(base, ops)), encoding="utf-8")
    _load_params(p)
    # the same mapping given inline in a config
    data = bench_dict()
    data["variables"][0]["params"] = _mutate(base, ops)
    c = tmp_path / "gw.yaml"
    c.write_text(_dump(data), encoding="utf-8")
    _load_config(c)


# -- raw text and bytes ---------------------------------------------------------------

_YAMLISH = st.sampled_from(
    [":", " ", "\n", "-", "[", "]", "{", "}", ",", "&a", "*a", "!!", "<<", "#", "'", '"', "|", ">"]
)


@FUZZ
@given(text=st.lists(st.one_of(_YAMLISH, st.sampled_from(KEYS), st.text(max_size=4)), max_size=40))
@example(text=["variables: []\n", "variables: []\n"])
@example(text=["&a [*a, *a]"])
def test_random_text(tmp_path: Path, text: list[str]) -> None:
    p = tmp_path / "text.yaml"
    p.write_text("".join(text), encoding="utf-8")
    _load_config(p)
    _load_params(p)


@FUZZ
@given(head=st.binary(max_size=64), cut=st.integers(min_value=0, max_value=4000))
def test_random_bytes_in_a_real_config(tmp_path: Path, head: bytes, cut: int) -> None:
    """Random bytes spliced into the real bench config (a torn or mis-encoded file)."""
    real = BENCH_YAML.read_bytes()
    cut %= len(real) + 1
    config = tmp_path / "config"
    if not config.exists():  # the config directory, so that its relative paths work
        shutil.copytree(BENCH_YAML.parent, config)
    p = config / "torn.yaml"
    p.write_bytes(real[:cut] + head + real[cut:])
    _load_config(p)


# -- the regression corpus ---------------------------------------------------------------


def _corpus() -> list[tuple[str, str, str | None]]:
    table = yaml.safe_load((CORPUS / "expected.yaml").read_text())
    return [(name, item["loader"], item["error"]) for name, item in table.items()]


@pytest.mark.parametrize(("name", "loader", "error"), _corpus())
def test_corpus(name: str, loader: str, error: str | None) -> None:
    path = CORPUS / name
    load = load_config if loader == "config" else load_params
    if error is None:
        load(path)
        return
    with pytest.raises(QuadvoteError) as info:
        load(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert re.search(error, msg), msg


def test_corpus_lists_every_file() -> None:
    listed = {name for name, _, _ in _corpus()}
    present = {p.name for p in CORPUS.iterdir() if p.name != "expected.yaml"}
    assert listed == present


def test_numbers_too_large_for_a_float() -> None:
    """Found by the fuzzer: an integer beyond float range was an OverflowError."""
    from gateway.files.schema import Section

    s = Section({"x": 10**400}, source="f.yaml")
    with pytest.raises(ConfigError, match=r"f\.yaml: x: must be finite \(got 1000"):
        s.number("x")
    assert math.isinf(float("1e400"))
