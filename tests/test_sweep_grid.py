"""The sweep grid: sets from a product and a list, lazily; every bad key or set a one-line error."""

from __future__ import annotations

import itertools

import pytest
import yaml
from kit import ROOT

from gateway.errors import ParamsError
from gateway.files.paramfile import load_params
from gateway.tools.simulate.spec import SENSOR_FAULTS, VARIABLE_FAULTS
from gateway.tools.sweep.grid import PARAM_KEYS, load_grid, parse_grid
from gateway.tools.sweep.score import DETECTED_BY, INDICATIONS

BASE = load_params(ROOT / "config" / "params" / "aoa.yaml")


def grid(text: str):
    return parse_grid(yaml.safe_load(text), "g.yaml")


def test_product_is_cartesian_last_key_fastest_and_listed_sets_come_first():
    g = grid(
        """
        product:
          miscompare.persistent_on: [1.5, 2.0, 2.5]
          consolidation.healing_s: [5, 10]
        sets:
          - {name: tight, miscompare.persistent_on: 1.2, miscompare.persistent_off: 0.6}
        """
    )
    assert len(g) == 7
    assert g.keys == ("miscompare.persistent_on", "consolidation.healing_s",
                      "miscompare.persistent_off")  # fmt: skip
    assert g.overrides(0) == (("miscompare.persistent_on", 1.2), ("miscompare.persistent_off", 0.6))
    want = list(itertools.product([1.5, 2.0, 2.5], [5.0, 10.0]))
    got = [tuple(v for _, v in g.overrides(i)) for i in range(1, 7)]
    assert got == want
    assert g.name(0) == "tight" and g.name(3) == ""
    p = g.params(BASE, 2)
    assert (p.miscompare.persistent_on, p.consolidation.healing_s) == (1.5, 10.0)
    assert p.miscompare.filter_tau_s == BASE.miscompare.filter_tau_s  # the rest: the config's


def test_ranges_and_single_values():
    g = grid(
        """
        product:
          miscompare.filter_tau_s: {from: 0.5, to: 2.0, num: 4}
          flagged.window_cycles: {from: 8, to: 12, step: 2}
          range.persistence_s: 0.3
        """
    )
    values = dict(g.product)
    assert values["miscompare.filter_tau_s"] == (0.5, 1.0, 1.5, 2.0)
    assert values["flagged.window_cycles"] == (8, 10, 12)
    assert all(isinstance(v, int) for v in values["flagged.window_cycles"])
    assert values["range.persistence_s"] == (0.3,)
    assert len(g) == 12


def test_a_huge_grid_costs_nothing_until_a_set_is_asked_for():
    g = grid("product: {" + ", ".join(f"{k}: {{from: 1, to: 1000, num: 1000}}" for k in
             ("miscompare.persistent_on", "miscompare.instant_threshold",
              "oscillation.amplitude_threshold")) + "}")  # fmt: skip
    assert len(g) == 10**9
    assert dict(g.overrides(10**9 - 1)) == {
        "miscompare.persistent_on": 1000.0,
        "miscompare.instant_threshold": 1000.0,
        "oscillation.amplitude_threshold": 1000.0,
    }


def test_baseline_by_name_number_or_mapping():
    text = (
        "sets: [{name: a, miscompare.persistent_on: 2.0}, "
        "{name: b, miscompare.persistent_on: 2.5}]\n"
    )
    assert grid(text + "baseline: b").baseline == 1
    assert grid(text + "baseline: 0").baseline == 0
    g = grid(text + "baseline: {miscompare.persistent_on: 2.5}")
    assert g.validate(BASE).baseline == 1  # the same parameters as set b
    g = grid(text + "baseline: {miscompare.persistent_on: 3.0}")
    assert g.validate(BASE).baseline is None  # stepped as one lane more
    assert g.baseline_params(BASE).miscompare.persistent_on == 3.0
    assert grid(text).validate(BASE).baseline is None  # default: the config's own set
    assert grid("sets: [{miscompare.persistent_on: 1.5}]").validate(BASE).baseline == 0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("product: {miscompare.persistant_on: [1]}",
         "g.yaml: product.miscompare.persistant_on: unknown parameter"),
        ("product: {miscompare: {persistent_on: [1]}}",
         "g.yaml: product.miscompare: give the keys dotted (miscompare.instant_threshold"),
        ("product: {rate_hz: [50, 100]}",
         "g.yaml: product.rate_hz: the sweep steps at the config's rate_hz"),
        ("product: {miscompare.persistent_on: [1.5, x]}",
         "g.yaml: product.miscompare.persistent_on[1]: must be a number (got 'x')"),
        ("product: {flagged.window_cycles: [10, 12.5]}",
         "g.yaml: product.flagged.window_cycles[1]: must be a whole number (got 12.5)"),
        ("product: {miscompare.persistent_on: [true]}",
         "g.yaml: product.miscompare.persistent_on[0]: must be a number (got True)"),
        ("product: {miscompare.persistent_on: [.nan]}",
         "g.yaml: product.miscompare.persistent_on[0]: must be finite"),
        ("product: {miscompare.persistent_on: []}",
         "g.yaml: product.miscompare.persistent_on: must list at least one value"),
        ("product: {miscompare.persistent_on: [1.5, 1.5]}",
         "g.yaml: product.miscompare.persistent_on[1]: lists 1.5 twice"),
        ("product: {miscompare.persistent_on: {from: 1, to: 2}}",
         "g.yaml: product.miscompare.persistent_on: give num (how many values) or step"),
        ("product: {miscompare.persistent_on: {from: 2, to: 1, num: 3}}",
         "g.yaml: product.miscompare.persistent_on.to: must be greater than from (2)"),
        ("product: {miscompare.persistent_on: {from: 1, to: 2, num: 3, by: 1}}",
         "g.yaml: product.miscompare.persistent_on.by: unknown key"),
        ("sets: [{name: a, miscompare.persistent_on: 2}, {name: a}]",
         "g.yaml: sets[1].name: also the name of sets[0] (got 'a')"),
        ("sets: [{name: a, healing_s: 2}]", "g.yaml: sets[0].healing_s: unknown parameter"),
        ("sets: []", "g.yaml: sets: must list at least one set"),
        ("{}", "g.yaml: the grid has no sets"),
        ("sets: [{name: a}]\nbaseline: z", "g.yaml: baseline: names no set (names: a)"),
        ("sets: [{name: a}]\nbaseline: 3", "g.yaml: baseline: must be a set number 0..0"),
        ("sets: [{name: a}]\nbaselin: a", "g.yaml: baselin: unknown key"),
    ],
)  # fmt: skip
def test_bad_keys_and_values_are_one_line_errors_naming_the_key(text, message):
    with pytest.raises(ParamsError) as err:
        grid(text)
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_an_invalid_set_names_the_set_and_the_key():
    g = grid("product: {miscompare.persistent_on: [1.5, 0.8], miscompare.filter_tau_s: [1, 2]}")
    with pytest.raises(ParamsError) as err:
        g.validate(BASE)  # persistent_off 1.0 of the config is not below ON 0.8
    assert str(err.value) == (
        "g.yaml: set 2 = product set 2: miscompare.persistent_on=0.8, "
        "miscompare.filter_tau_s=1: miscompare.persistent_off: must be less than "
        "persistent_on (0.8) (got 1.0)"
    )
    g = grid("sets: [{name: wide, split.small_threshold: 5.0}]")
    with pytest.raises(ParamsError) as err:
        g.validate(BASE)
    assert str(err.value).startswith(
        "g.yaml: set 0 = sets[0] (wide): split.small_threshold=5: split.small_threshold: "
        "must be less than large_threshold"
    )


def test_load_grid_reads_yaml_with_the_file_named(tmp_path):
    p = tmp_path / "grid.yaml"
    p.write_text("variable: AOA\nproduct:\n  miscompare.persistent_on: [1, 2]\n  x.y: [1]\n")
    with pytest.raises(ParamsError, match=rf"^{p}: product\.x\.y: unknown parameter"):
        load_grid(p)
    p.write_text("product: {a: 1}\nproduct: {b: 2}\n")
    with pytest.raises(ParamsError, match="duplicate key 'product'"):
        load_grid(p)


def test_every_parameter_key_is_sweepable():
    data = BASE.to_mapping()
    keys = {f"{s}.{k}" for s, v in data.items() if isinstance(v, dict) for k in v}
    assert set(PARAM_KEYS) == keys
    assert PARAM_KEYS["flagged.window_cycles"] and not PARAM_KEYS["range.lower"]


def test_every_simulated_fault_kind_has_its_detecting_indications():
    assert set(DETECTED_BY) == {*SENSOR_FAULTS, *VARIABLE_FAULTS}
    for kinds in DETECTED_BY.values():
        assert kinds and set(kinds) <= set(INDICATIONS)


def test_the_shipped_grids_are_valid_against_the_bench_config():
    from gateway.daemon.builder import load

    gw = load(ROOT / "config" / "bench.yaml")
    for path in sorted((ROOT / "config" / "sweeps").glob("*.yaml")):
        g = load_grid(path)
        base = gw.config.variable(g.variable).params
        assert g.validate(base).baseline is not None, path  # its baseline is one of its sets
        assert len(g) >= 2
