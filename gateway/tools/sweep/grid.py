"""The sweep grid: which parameter sets to try, read from YAML and validated.

A grid names one variable of the gateway config and gives values for some keys
of the voter parameter file (dotted: ``miscompare.persistent_on``); every key it
does not name keeps the variable's own value from the config. docs/sweep.md has
the format; in short::

    variable: AOA
    product:                          # the Cartesian product (last key varies fastest)
      miscompare.persistent_on: [1.0, 1.5, 2.0]
      miscompare.filter_tau_s: {from: 0.5, to: 4.0, num: 8}
    sets:                             # and/or sets listed one by one
      - {name: tight, miscompare.persistent_on: 1.0, miscompare.persistent_off: 0.5}
    baseline: tight                   # a set's name or number, or a mapping of keys

Sets are numbered from 0: the listed ones first, then the product's. The grid is
lazy: set ``i`` is computed from ``i``, so a grid of millions of sets costs no
memory until a block of it is stepped. Every set is validated as a parameter file
is (:func:`Grid.validate`), with an error naming the grid file, the set and the key.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gateway.errors import ParamsError
from gateway.files.paramfile import params_from_mapping
from gateway.files.schema import Section, shown_value
from gateway.files.yamlfile import read_yaml
from gateway.voter.params import Params

#: the sections of the parameter file (the fields of :class:`Params` that are sections)
_SECTIONS = tuple(
    f.name for f in dataclasses.fields(Params) if f.name not in ("rate_hz", "derived")
)


def _param_keys() -> dict[str, bool]:
    """Every sweepable key, dotted, -> whether it is a whole number (a cycle count)."""
    types = {f.name: f.type for f in dataclasses.fields(Params)}
    out: dict[str, bool] = {}
    from gateway.voter import params as params_module

    for section in _SECTIONS:
        cls = getattr(params_module, str(types[section]))
        for f in dataclasses.fields(cls):
            out[f"{section}.{f.name}"] = f.type in ("int", int)
    return out


#: dotted parameter key -> True for whole numbers (``flagged.window_cycles``), False for reals
PARAM_KEYS: dict[str, bool] = _param_keys()

#: how many parameter sets a grid may hold (a product that big is a typo, not a sweep)
MAX_SETS = 10**9


@dataclass(frozen=True)
class Checked:
    """What validating every set of a grid found."""

    baseline: int | None  # the set that is the baseline; None: stepped as one lane more
    window_cycles: int  # the longest flagged + oscillation windows of any set (memory)


@dataclass(frozen=True)
class Grid:
    """A validated grid: the listed sets, the product and the baseline, for one variable."""

    source: str
    variable: str | None  # None: the config's only variable
    listed: tuple[tuple[str, tuple[tuple[str, float], ...]], ...]  # (name or "", overrides)
    product: tuple[tuple[str, tuple[float, ...]], ...]  # (key, values), in the file's order
    baseline: int | tuple[tuple[str, float], ...] | None  # a set, overrides, None: config's

    # -- the sets ---------------------------------------------------------------------
    @property
    def product_size(self) -> int:
        if not self.product:
            return 0
        return math.prod(len(values) for _, values in self.product)

    def __len__(self) -> int:
        return len(self.listed) + self.product_size

    @property
    def keys(self) -> tuple[str, ...]:
        """Every key the grid sets, in the order of the file (product keys first)."""
        seen = dict.fromkeys(k for k, _ in self.product)
        for _, overrides in self.listed:
            seen.update(dict.fromkeys(k for k, _ in overrides))
        return tuple(seen)

    def overrides(self, i: int) -> tuple[tuple[str, float], ...]:
        """The keys set by set ``i`` (listed sets first, then the product's)."""
        n = len(self)
        if not 0 <= i < n:
            raise IndexError(f"set {i} of a grid of {n}")
        if i < len(self.listed):
            return self.listed[i][1]
        j = i - len(self.listed)
        digits = []
        for key, values in reversed(self.product):  # the last key varies fastest
            j, d = divmod(j, len(values))
            digits.append((key, values[d]))
        return tuple(reversed(digits))

    def name(self, i: int) -> str:
        """The set's name in the grid file, or "" (product sets have none)."""
        return self.listed[i][0] if i < len(self.listed) else ""

    def where(self, i: int) -> str:
        """How an error names set ``i``: its place in the file and what it sets."""
        if i < len(self.listed):
            name = self.listed[i][0]
            place = f"sets[{i}]" + (f" ({name})" if name else "")
        else:
            place = f"product set {i - len(self.listed)}"
        shown = ", ".join(f"{k}={v:g}" for k, v in self.overrides(i))
        return f"set {i} = {place}" + (f": {shown}" if shown else "")

    # -- parameter sets ----------------------------------------------------------------
    def params(self, base: Params, i: int) -> Params:
        """Set ``i`` as a parameter set: ``base`` with the set's keys replaced."""
        return apply(base, self.overrides(i), f"{self.source}: {self.where(i)}")

    def baseline_params(self, base: Params) -> Params:
        if self.baseline is None:
            return base
        if isinstance(self.baseline, int):
            return self.params(base, self.baseline)
        return apply(base, self.baseline, f"{self.source}: baseline")

    def validate(self, base: Params) -> Checked:
        """Check every set against ``base`` (the variable's parameters in the config); the
        first invalid one is a ParamsError naming it and the key."""
        baseline = self.baseline_params(base)
        found = self.baseline if isinstance(self.baseline, int) else None
        window = baseline.flagged.window_cycles + baseline.derived.osc_window_cycles
        for i in range(len(self)):
            p = self.params(base, i)
            if found is None and p == baseline:
                found = i
            window = max(window, p.flagged.window_cycles + p.derived.osc_window_cycles)
        return Checked(found, window)

    def sets(self, base: Params, start: int, stop: int) -> Iterator[Params]:
        for i in range(start, stop):
            yield self.params(base, i)


def apply(base: Params, overrides: Sequence[tuple[str, float]], where: str) -> Params:
    """``base`` with dotted keys replaced, validated as a parameter file."""
    data = base.to_mapping()
    for key, value in overrides:
        section, leaf = key.split(".", 1)
        data[section][leaf] = value
    return params_from_mapping(data, source=where)


# ---------------------------------------------------------------------------------- reading


def load_grid(path: str | Path) -> Grid:
    """Read and validate a grid file (the keys and values; the sets need the config's
    parameters: :meth:`Grid.validate`)."""
    p = Path(path)
    return parse_grid(read_yaml(p, ParamsError), str(p))


def parse_grid(data: Any, source: str) -> Grid:
    top = Section(data, source=source, error=ParamsError)
    variable = None if top.raw("variable", None) is None else top.string("variable")
    product: list[tuple[str, tuple[float, ...]]] = []
    if top.raw("product", None) is not None:
        s = top.section("product")
        if not s.data:
            raise top.fail("product", "must give at least one key with its values", s.data)
        for key in list(s.data):
            path = _path(s, key)
            name = _key(key, path, source)
            product.append((name, _values(s.raw(key), path, source, PARAM_KEYS[name])))
        s.done()
    listed: list[tuple[str, tuple[tuple[str, float], ...]]] = []
    names: dict[str, int] = {}
    if top.raw("sets", None) is not None:
        items = top.listing("sets")
        if not items:
            raise top.fail("sets", "must list at least one set (or be left out)", items)
        for j, item in enumerate(items):
            listed.append(_listed(item, f"sets[{j}]", source))
            name = listed[-1][0]
            if name:
                if name in names:
                    raise ParamsError(
                        f"{source}: sets[{j}].name: also the name of sets[{names[name]}] "
                        f"(got {name!r})"
                    )
                names[name] = j
    if not product and not listed:
        raise ParamsError(f"{source}: the grid has no sets: give a product, sets, or both")
    grid = Grid(source, variable, tuple(listed), tuple(product), None)
    if len(grid) > MAX_SETS:
        raise top.fail("product", f"holds {len(grid):,} sets, more than {MAX_SETS:,}")
    baseline = _baseline(top, grid, names)
    top.done()
    return dataclasses.replace(grid, baseline=baseline)


def _path(s: Section, key: Any) -> str:
    """A key's path as written: dotted parameter keys are not quoted."""
    if isinstance(key, str) and key and not any(c in key for c in " '\"[]\n\t"):
        return f"{s.path}.{key}" if s.path else key
    return s.key_path(key)


def _key(key: Any, path: str, source: str) -> str:
    """A dotted parameter key; a section (``miscompare:``) or an unknown key is an error."""
    if not isinstance(key, str) or key not in PARAM_KEYS:
        if key == "rate_hz":
            raise ParamsError(
                f"{source}: {path}: the sweep steps at the config's rate_hz; it cannot be swept"
            )
        if isinstance(key, str) and key in _SECTIONS:
            raise ParamsError(
                f"{source}: {path}: give the keys dotted ({key}.{_first_leaf(key)}: ...), "
                "not as a section"
            )
        close = difflib.get_close_matches(str(key), PARAM_KEYS, n=1)
        hint = (
            f"did you mean {close[0]}?"
            if close
            else f"the parameter file's keys, dotted: section.key; sections {', '.join(_SECTIONS)}"
        )
        raise ParamsError(f"{source}: {path}: unknown parameter ({hint})")
    return key


def _first_leaf(section: str) -> str:
    return next(k for k in PARAM_KEYS if k.startswith(section + ".")).split(".", 1)[1]


def _number(value: Any, path: str, source: str, whole: bool) -> float:
    """One value of a key: a finite number, a whole one for the cycle counts."""
    if isinstance(value, float) and whole and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        what = "a whole number" if whole else "a number"
        raise ParamsError(f"{source}: {path}: must be {what} (got {shown_value(value)})")
    if whole and not isinstance(value, int):
        raise ParamsError(f"{source}: {path}: must be a whole number (got {shown_value(value)})")
    if not math.isfinite(float(value)):
        raise ParamsError(f"{source}: {path}: must be finite (got {shown_value(value)})")
    return int(value) if whole else float(value)


def _values(raw: Any, path: str, source: str, whole: bool) -> tuple[float, ...]:
    """A key's values: a list, one number, or a range {from, to, num | step}."""
    if isinstance(raw, Mapping):
        values = _range(Section(raw, path, source, ParamsError), whole)
    elif isinstance(raw, list):
        if not raw:
            raise ParamsError(f"{source}: {path}: must list at least one value")
        values = tuple(_number(v, f"{path}[{j}]", source, whole) for j, v in enumerate(raw))
    else:
        values = (_number(raw, path, source, whole),)
    seen: set[float] = set()
    for j, v in enumerate(values):
        if v in seen:
            raise ParamsError(f"{source}: {path}[{j}]: lists {v:g} twice")
        seen.add(v)
    return values


def _range(s: Section, whole: bool) -> tuple[float, ...]:
    where = s.path
    start = _number(s.raw("from"), s.key_path("from"), str(s.source), whole)
    stop = _number(s.raw("to"), s.key_path("to"), str(s.source), whole)
    if not stop > start:
        raise s.fail("to", f"must be greater than from ({start:g})", s.raw("to"))
    has_num, has_step = s.has("num"), s.has("step")
    if has_num == has_step:
        raise ParamsError(f"{s.source}: {where}: give num (how many values) or step, not both")
    if has_num:
        num = s.integer("num", ge=2, le=1_000_000)
        if whole:
            raise s.fail("num", "a whole-number key takes a step, not num")
        values = tuple(start + (stop - start) * j / (num - 1) for j in range(num))
    else:
        step = _number(s.raw("step"), s.key_path("step"), str(s.source), whole)
        if not step > 0:
            raise s.fail("step", "must be greater than 0", step)
        count = math.floor((stop - start) / step * (1 + 1e-12)) + 1
        if count > 1_000_000:
            raise s.fail("step", f"makes {count:,} values, more than 1,000,000", step)
        values = tuple(start + j * step for j in range(count))
        if whole:
            values = tuple(int(v) for v in values)
    s.done()
    return values


def _listed(item: Any, path: str, source: str) -> tuple[str, tuple[tuple[str, float], ...]]:
    s = Section(item, path, source, ParamsError)
    name = "" if s.raw("name", None) is None else s.string("name")
    overrides = []
    for key in list(s.data):
        if key == "name":
            continue
        kpath = _path(s, key)
        dotted = _key(key, kpath, source)
        s.raw(key)
        overrides.append((dotted, _number(s.data[key], kpath, source, PARAM_KEYS[dotted])))
    s.done()
    return name, tuple(overrides)


def _baseline(
    top: Section, grid: Grid, names: Mapping[str, int]
) -> int | tuple[tuple[str, float], ...] | None:
    raw = top.raw("baseline", None)
    if raw is None:
        return None
    if isinstance(raw, bool):
        raise top.fail("baseline", "must name a set, give its number, or map keys", raw)
    if isinstance(raw, int):
        if not 0 <= raw < len(grid):
            raise top.fail("baseline", f"must be a set number 0..{len(grid) - 1}", raw)
        return raw
    if isinstance(raw, str):
        if raw not in names:
            known = ", ".join(names) or "none: the listed sets have no name"
            raise top.fail("baseline", f"names no set (names: {known})", raw)
        return names[raw]
    if isinstance(raw, Mapping):
        return _listed(raw, "baseline", str(top.source))[1]
    raise top.fail("baseline", "must name a set, give its number, or map keys", raw)


__all__ = ["MAX_SETS", "PARAM_KEYS", "Checked", "Grid", "apply", "load_grid", "parse_grid"]
