"""Mutation testing of the voter: mutmut's score per module, and the twelve hand-made mutants.

    python bench/mutation.py                # mutmut run over gateway/voter/, then the score
    python bench/mutation.py --report       # the score of the last run (mutants/) only
    python bench/mutation.py --modules bank # go on with one module's unchecked mutants
    python bench/mutation.py --verify       # the last run's survivors against today's tests
    python bench/mutation.py --hand         # the twelve hand-made mutants of the paper

mutmut (pinned in the ``mutation`` extra: ``pip install -e '.[mutation]'``) is
configured in pyproject.toml's ``[tool.mutmut]``: it mutates gateway/voter/
and runs the voter's fast tests against every mutant. It is CPU-heavy, so this
script runs it at the lowest priority (nice 19) with at most ``--children``
workers. On a shared machine it checks about 10 mutants a minute (2 148
mutants: hours), so it is not part of the routine test run. The score counts
a mutant killed when a test fails; a survivor must be killed by a new test or
be listed, with the reason it is equivalent, under "Equivalent mutants" in
docs/voter.md: the script exits 1 when a survivor is neither.

``--hand`` applies, one at a time, twelve mutants that each break one rule of
the paper (no fading, no split logic, ...) to a copy of the tree and runs three
selections of tests against it: the section 4 test alone, the
requirement-traced tests of tests/test_requirements.py alone, and the voter's
tests; every mutant must be caught by the last.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - mutmut brings tomli there
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "mutants"
EQUIVALENTS_DOC = ROOT / "docs" / "voter.md"
VERIFIED = MUTANTS / "verified.json"

#: mutmut's exit codes, as ``mutmut.stats.status_by_exit_code`` names them
STATUS = {1: "killed", 3: "killed", -11: "killed", -9: "killed", 0: "survived",
          5: "no tests", 33: "no tests", 34: "skipped", 35: "suspicious", 36: "timeout",
          37: "caught by type check", 24: "timeout", None: "not checked"}  # fmt: skip


def _status_names() -> dict[int | None, str]:
    try:
        from mutmut.stats import status_by_exit_code
    except ImportError:
        return STATUS
    return {**STATUS, **dict(status_by_exit_code)}


# -- mutmut ------------------------------------------------------------------------------


def run_mutmut(children: int, modules: list[str] | None = None) -> int:
    """mutmut run, niced; with ``modules``, only their mutants not checked yet.

    mutmut keeps every verdict under mutants/ and a plain run goes on with the
    mutants not checked yet, fastest first, across all modules; on a busy machine
    ``--modules`` finishes the named modules first, one complete figure at a time.
    """
    exe = Path(sys.executable).with_name("mutmut")
    if not exe.exists():
        print("mutmut is not installed: pip install -e '.[mutation]'", file=sys.stderr)
        return 2
    names: list[str] = []
    if modules:
        res = results()
        unknown = [m for m in modules if m not in res]
        if unknown:
            print(f"no mutmut results for {unknown}: run without --modules first", file=sys.stderr)
            return 2
        names = [k for m in modules for k, st in res[m].items() if st == "not checked"]
        if not names:
            print(f"every mutant of {', '.join(modules)} is checked")
            return 0
    cmd = ["nice", "-n", "19", str(exe), "run", "--max-children", str(children), *names]
    print("$", " ".join(cmd[3:8]), f"... ({len(names)} mutants)" if names else "", "(nice 19)",
          flush=True)  # fmt: skip
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL)
    print(f"mutmut run: exit {proc.returncode} in {time.monotonic() - t0:.0f} s")
    return proc.returncode


def results() -> dict[str, dict[str, str]]:
    """module -> mutant name -> status, from mutmut's ``*.meta`` files."""
    names = _status_names()
    out: dict[str, dict[str, str]] = {}
    for meta in sorted((MUTANTS / "gateway" / "voter").glob("*.py.meta")):
        data = json.loads(meta.read_text())
        module = meta.name.removesuffix(".py.meta")
        codes = data.get("exit_code_by_key", {})
        out[module] = {k: names.get(c, f"exit {c}") for k, c in codes.items()}
    return out


def documented_equivalents() -> dict[str, str]:
    """Mutant name -> reason, from the "Equivalent mutants" list of docs/voter.md.

    Each item is ``- `name`, `name`: reason`` (one or more names, then the reason).
    """
    text = EQUIVALENTS_DOC.read_text(encoding="utf-8")
    part = text.split("## Equivalent mutants", 1)
    if len(part) < 2:
        return {}
    body = part[1].split("\n## ", 1)[0]
    found: dict[str, str] = {}
    for line in body.splitlines():
        if not line.startswith("- `") or "`: " not in line:
            continue
        names, reason = line[2:].split("`: ", 1)
        for name in re.findall(r"`([^`]+)`", names + "`"):
            found[name] = reason
    return found


def _mutmut_config() -> dict[str, list[str]]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        table: dict[str, list[str]] = tomllib.load(f)["tool"]["mutmut"]
    return table


def verify() -> int:
    """Run every unexplained survivor of the last run against the tests as they are now.

    A test added to kill a survivor changes a test file, and mutmut then forgets the
    verdicts of every function that file's tests cover (nearly all of the voter): the
    whole run again. Instead this copies the mutated tree of the last run with the
    current tests/ and runs mutmut's test selection once per survivor, the mutant
    switched on as mutmut switches it (``MUTANT_UNDER_TEST``); the verdicts go to
    ``mutants/verified.json`` and ``--report`` counts a mutant killed there as killed.
    """
    res = results()
    if not res:
        print("no mutmut results under mutants/: run without --verify first", file=sys.stderr)
        return 2
    equivalents = documented_equivalents()
    survivors = [
        k for s in res.values() for k, st in s.items() if st == "survived" and k not in equivalents
    ]
    cfg = _mutmut_config()
    # newest test files first: a mutant a new test kills fails fast (-x)
    selection = sorted(
        cfg["pytest_add_cli_args_test_selection"], key=lambda f: -(ROOT / f).stat().st_mtime
    )
    args = [*cfg.get("pytest_add_cli_args", []), *selection]
    ignore = shutil.ignore_patterns("__pycache__")
    verdicts: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="quadvote-verify-") as tmp:
        tree = Path(tmp)
        for name in ("gateway", "config", "docs", "dbc"):
            shutil.copytree(MUTANTS / name, tree / name, ignore=ignore)
        shutil.copytree(ROOT / "tests", tree / "tests", ignore=ignore)
        shutil.copy2(ROOT / "pyproject.toml", tree / "pyproject.toml")

        def run(mutant: str) -> int:
            env = {**os.environ, "PYTHONPATH": str(tree), "MUTANT_UNDER_TEST": mutant}
            cmd = ["nice", "-n", "19", sys.executable, "-m", "pytest", "-x", "-q", *args]
            return subprocess.run(cmd, cwd=tree, env=env, capture_output=True).returncode

        if run("") != 0:
            print("the test selection fails on the unmutated tree: no verdict", file=sys.stderr)
            return 2
        for k in survivors:
            rc = run(k)
            verdicts[k] = {0: "survived", 1: "killed"}.get(rc, f"exit {rc}")
            print(f"{verdicts[k]:<9} {k}", flush=True)
    VERIFIED.write_text(json.dumps(verdicts, indent=1, sort_keys=True) + "\n")
    left = [k for k, v in verdicts.items() if v != "killed"]
    print(
        f"{len(verdicts) - len(left)} of {len(verdicts)} survivors killed by the tests as they are"
    )
    return 1 if left else 0


def report() -> int:
    res = results()
    if not res:
        print("no mutmut results under mutants/: run without --report first", file=sys.stderr)
        return 2
    equivalents = documented_equivalents()
    verified = json.loads(VERIFIED.read_text()) if VERIFIED.exists() else {}
    cols = ("mutants", "checked", "killed", "later", "equivalent", "survived", "no tests", "other")
    print(f"{'module':<14} " + " ".join(f"{c:>10}" for c in cols) + f" {'score':>7}")
    totals: Counter[str] = Counter()
    unexplained: list[str] = []
    for module, statuses in res.items():
        if not statuses:
            continue
        c = Counter(statuses.values())
        survivors = [k for k, s in statuses.items() if s == "survived"]
        later = [k for k in survivors if verified.get(k) == "killed"]
        equiv = [k for k in survivors if k in equivalents and k not in later]
        left = [k for k in survivors if k not in equivalents and k not in later]
        unexplained += left
        row = Counter(
            mutants=len(statuses),
            checked=len(statuses) - c["not checked"],
            killed=c["killed"],
            later=len(later),
            equivalent=len(equiv),
            survived=len(left),
        )
        row["no tests"] = c["no tests"]
        row["other"] = row["checked"] - c["killed"] - c["survived"] - c["no tests"]
        totals.update(row)
        print(f"{module:<14} " + " ".join(f"{row[k]:>10}" for k in cols) + f" {_score(row):>7}")
    print(f"{'all':<14} " + " ".join(f"{totals[k]:>10}" for k in cols) + f" {_score(totals):>7}")
    print(
        "score = (killed + killed later) / (checked - equivalent);"
        f" not checked: {totals['mutants'] - totals['checked']}"
    )
    stale = sorted(set(equivalents) - {k for s in res.values() for k in s})
    if stale:
        print(f"docs/voter.md lists {len(stale)} mutant(s) mutmut no longer makes: {stale}")
    if unexplained:
        print(f"\n{len(unexplained)} surviving mutant(s) neither killed nor explained:")
        for k in unexplained:
            print("  ", k)
        return 1
    return 0


def _score(row: Counter[str]) -> str:
    killable = row["checked"] - row["equivalent"]
    return f"{(row['killed'] + row['later']) / killable:.1%}" if killable else "-"


# -- the twelve hand-made mutants ------------------------------------------------------------

#: (name, file, the code as it is, the code of the mutant)
HAND_MUTANTS = [
    ("no fading", "fading.py",
     "faded = np.where(active, voted * ratio + start * (1.0 - ratio), voted)",
     "faded = voted"),
    ("no split logic", "split.py",
     "cond: np.ndarray = all4 & (dmin >= large_half)"
     " & (np.maximum.reduce(d, axis=0) - dmin <= small)",
     "cond: np.ndarray = all4 & False"),
    ("no oscillation logic", "oscillation.py",
     "cond = osc_valid & (count4(osc_valid) == 1) & (count4(basis & ~oscillating) >= 2)",
     "cond = osc_valid & False"),
    ("no range check", "range.py",
     "oor: np.ndarray = ivf & ((x < lower) | (x > upper))",
     "oor: np.ndarray = ivf & False"),
    ("no Reset", "bank.py",
     "r = rst if np.count_nonzero(rst) else None",
     "r = None"),
    ("no filter retention", "miscompare.py",
     "filt = updated if hold is None else np.where(hold, filt, updated)",
     "filt = updated"),
    ("no hysteresis", "miscompare.py",
     "own = (filt > on) | (own & (filt >= off))",
     "own = filt > on"),
    ("no two-valid rule", "miscompare.py",
     "two = count4(valid_prev) == 2",
     "two = count4(valid_prev) == 99"),
    ("quality = number valid", "bank.py",
     "voted, quality = vote(vote_value, used, self._voted)",
     "voted, quality = vote(vote_value, used, self._voted)\n"
     "        quality = np.add.reduce(valid.view(np.int8), axis=0)"),
    ("healing counted from declaration", "consolidation.py",
     "heal_count = np.where(fault | ~latched, 0, heal_count + 1)",
     "heal_count = np.where(~latched, 0, heal_count + 1)"),
    ("no value hold for a possible oscillation", "bank.py",
     "vote_value = np.where(osc_poss, self._vote_value, sample) if osc_any else sample",
     "vote_value = sample"),
    ("no hold while a split is suspected", "bank.py",
     "            used = used & ~split_any\n",
     "            used = used & ~split_conf\n"),
]  # fmt: skip

SELECTIONS = {
    "section 4": ["tests/test_paper_section4.py"],
    "requirements": ["tests/test_requirements.py"],
    "voter tests": [
        "tests/test_paper_section4.py",
        "tests/test_requirements.py",
        "tests/test_modules.py",
        "tests/test_voter_api.py",
        "tests/test_properties.py",
    ],
}


def _copy_tree(dst: Path) -> None:
    for name in ("gateway", "tests", "config", "docs", "dbc"):
        shutil.copytree(ROOT / name, dst / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(ROOT / "pyproject.toml", dst / "pyproject.toml")


def _first_failure(output: str) -> str:
    m = re.search(r"^FAILED (\S+)", output, re.M)
    return m.group(1).split("::", 1)[-1] if m else "?"


def hand() -> int:
    missed = []
    print(f"{'mutant':<42} " + " ".join(f"{s:>13}" for s in SELECTIONS) + "  first test failing")
    for name, module, old, new in HAND_MUTANTS:
        with tempfile.TemporaryDirectory(prefix="quadvote-mutant-") as tmp:
            tree = Path(tmp)
            _copy_tree(tree)
            path = tree / "gateway" / "voter" / module
            text = path.read_text()
            if text.count(old) != 1:
                print(f"{name}: the code it mutates is not in {module} once; update HAND_MUTANTS")
                return 2
            path.write_text(text.replace(old, new))
            env = {**os.environ, "PYTHONPATH": str(tree)}
            cells, first = [], ""
            for tests in SELECTIONS.values():
                proc = subprocess.run(
                    [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                    cwd=tree, env=env, capture_output=True, text=True,
                )  # fmt: skip
                caught = proc.returncode != 0
                cells.append("caught" if caught else "-")
                if caught:
                    first = _first_failure(proc.stdout)
            if cells[-1] != "caught":
                missed.append(name)
            print(f"{name:<42} " + " ".join(f"{c:>13}" for c in cells) + f"  {first}", flush=True)
    print()
    print(f"{len(HAND_MUTANTS) - len(missed)} of {len(HAND_MUTANTS)} caught by the voter's tests")
    if missed:
        print("missed:", ", ".join(missed))
    return 1 if missed else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", action="store_true", help="only the score of the last run")
    ap.add_argument("--hand", action="store_true", help="the twelve hand-made mutants")
    ap.add_argument(
        "--verify", action="store_true", help="the last run's survivors against today's tests"
    )
    ap.add_argument("--children", type=int, default=2, help="mutmut workers (default 2)")
    ap.add_argument(
        "--modules", help="only these modules' mutants not checked yet (e.g. bank,params)"
    )
    args = ap.parse_args()
    if args.hand:
        return hand()
    if args.verify:
        rc = verify()
        return rc if rc == 2 else report()
    if not args.report:
        rc = run_mutmut(args.children, args.modules.split(",") if args.modules else None)
        if rc not in (0, 1):
            return rc
    return report()


if __name__ == "__main__":
    sys.exit(main())
