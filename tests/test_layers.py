"""The tree shows the architecture: each layer of gateway/ imports only what it may.

The layers (docs/architecture.md, "Layers", and each package's ``__init__``): the voter,
the clock-free core, the CAN edge and the files edge, the daemon, the tools, the CLI.
Every import counts, a lazy one inside a function or one under ``TYPE_CHECKING`` too:
a rule that only holds at module level would let the arrows point both ways again.
"""

from __future__ import annotations

import ast
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from kit.paths import ROOT

GATEWAY = ROOT / "gateway"

#: what no module of a layer may import (prefixes of module names), and why
FORBIDDEN: dict[str, dict[str, str]] = {
    "gateway.core": {
        "gateway.canbus.bus": "the bus",
        "gateway.canbus.clock": "the clock",
        "gateway.files.logs": "a file",
        "gateway.files.record": "a file",
        "gateway.files.yamlfile": "a file",
        "gateway.files.paramfile": "a file",
        "gateway.files.csvio": "a file",
        "gateway.daemon": "the daemon",
        "gateway.tools": "a tool",
        "time": "the clock",
        "sqlite3": "a file",
        "socket": "the network",
        "select": "the bus",
        "yaml": "a file",
    },
    "gateway.canbus": {
        "gateway.core": "the core",
        "gateway.daemon": "the daemon",
        "gateway.tools": "a tool",
    },
    "gateway.files": {
        # the E2E profile's limits are values the config checks; the rest of the CAN
        # edge is not the files' business
        "gateway.canbus.bus": "the bus",
        "gateway.canbus.clock": "the clock",
        "gateway.canbus.codec": "the codec",
        "gateway.canbus.dbc": "the DBC",
        "gateway.core.pipeline": "the core's pipeline",
        "gateway.core.stepper": "the core's stepper",
        "gateway.daemon": "the daemon",
        "gateway.tools": "a tool",
    },
    "gateway.daemon": {"gateway.tools": "a tool"},
}
#: the CLI is the top: nothing outside it imports it, but the ``python -m gateway`` entry
CLI_IMPORTERS_ALLOWED = ("gateway.cli", "gateway.__main__")


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> list[tuple[str, Path]]:
    return sorted((module_name(p), p) for p in GATEWAY.rglob("*.py"))


def imports(path: Path) -> Iterator[tuple[int, str, bool]]:
    """(line, module, at module level) for every import in ``path``; ``from a import b``
    names ``a.b`` as well as ``a``, since ``b`` may be a module."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, id(node) in top
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: relative import"
            base = node.module or ""
            yield node.lineno, base, id(node) in top
            for alias in node.names:
                yield node.lineno, f"{base}.{alias.name}", id(node) in top


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def test_every_layer_is_a_package_that_says_what_it_may_import():
    for layer in ("core", "canbus", "files", "daemon", "tools"):
        init = GATEWAY / layer / "__init__.py"
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
        assert "May import" in doc and "tests/test_layers.py" in doc, init


def test_no_top_level_module_but_the_package_entry_and_the_errors():
    """Every module lives in its layer: at the top only the package's own files."""
    top = sorted(p.name for p in GATEWAY.glob("*.py"))
    assert top == ["__init__.py", "__main__.py", "errors.py"]


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_imports_only_what_it_may(layer: str):
    bad = []
    for name, path in modules():
        if not _under(name, layer):
            continue
        for line, imported, _ in imports(path):
            for prefix, what in FORBIDDEN[layer].items():
                if _under(imported, prefix):
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {imported} ({what})")
    assert not bad, "\n".join(sorted(set(bad)))


def test_nothing_imports_the_cli():
    bad = []
    for name, path in modules():
        if any(_under(name, p) for p in CLI_IMPORTERS_ALLOWED):
            continue
        for line, imported, _ in imports(path):
            if _under(imported, "gateway.cli"):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {imported}")
    assert not bad, "\n".join(bad)


def test_the_builder_builds_and_the_loop_runs_the_arrow_goes_one_way():
    builder = GATEWAY / "daemon" / "builder.py"
    assert not [m for _, m, _ in imports(builder) if _under(m, "gateway.daemon.loop")]
    loop = GATEWAY / "daemon" / "loop.py"
    assert any(_under(m, "gateway.daemon.builder") for _, m, _ in imports(loop))


def test_no_import_cycle_between_modules():
    """Module-level imports form no cycle (a cycle is two modules that cannot be read,
    or tested, one without the other)."""
    names = {name for name, _ in modules()}
    graph: dict[str, set[str]] = {}
    for name, path in modules():
        deps = set()
        for _, imported, at_top in imports(path):
            if not at_top:
                continue
            # the module itself, or the package whose __init__ it runs
            while imported and imported not in names:
                imported = imported.rpartition(".")[0]
            if imported and imported != name and not _under(name, imported):
                deps.add(imported)
        graph[name] = deps
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                cycle = [*stack[stack.index(dep) :], dep]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


#: paths the text names that are made at run time, or live in another project
_NOT_IN_THE_TREE = {
    "config/bench.db": "the bench's record, written by the daemon",
}
_PATH = re.compile(
    r"(?<![\w./@-])((?:gateway|tests|bench|docs|config|dbc|systemd|\.ci)/[\w./@-]*[\w@])"
)


def test_every_path_the_repository_mentions_exists():
    """The docs, the README and the code's docstrings name files by path: each must be
    there, so that a move cannot leave a reader at a dead end."""
    listed = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    missing = []
    for rel in listed:
        if not rel.endswith((".md", ".py", ".toml", ".sh", ".service")) and not rel.startswith(
            (".ci/", "tests/bench/")
        ):
            continue
        if rel.startswith("tests/fixtures/"):
            continue  # fixtures' provenance names paths in their upstream projects
        text = (ROOT / rel).read_text(encoding="utf-8", errors="replace")
        for n, line in enumerate(text.splitlines(), 1):
            for m in _PATH.finditer(line):
                path = m.group(1).rstrip(".")
                if "*" in path or path in _NOT_IN_THE_TREE or "/test_x" in path:
                    continue
                if not (ROOT / path).exists():
                    missing.append(f"{rel}:{n}: {path}")
    assert not missing, "\n".join(missing)
