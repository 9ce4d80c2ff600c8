"""Voter parameter file (docs/voter.md): frozen, every bad value refused with its key."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from kit.paths import ROOT
from kit.voter import constant, drive, mapping, params

from gateway.errors import ParamsError, QuadvoteError
from gateway.files.paramfile import load_params, params_from_mapping


@pytest.mark.req("R-2.2-1", "R-D-9", "R-D-1")
def test_paper_file_loads_and_derives_cycles():
    p = load_params(ROOT / "config" / "params" / "paper.yaml")
    assert p.rate_hz == 100
    assert p.miscompare.persistent_on == 1.5
    d = p.derived
    assert d.range_cycles == 20
    assert d.healing_cycles == 1000
    assert d.osc_window_cycles == 200
    assert d.osc_half_cycles == 2 * math.floor(2.0 * 4.0 / (2 * math.pi))
    assert d.miscompare_gain == 1 - math.exp(-0.01 / 2.0)


def test_frozen():
    p = params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.rate_hz = 50  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.range.lower = 0  # type: ignore[misc]


def test_round_trip():
    p = params()
    assert params_from_mapping(p.to_mapping()) == p


@pytest.mark.req("R-2.3.4-1", "R-D-14")
def test_bandpass_has_unit_gain_at_the_centre():
    p = params()
    d = p.derived
    w0 = math.sqrt(p.oscillation.band_low_rad_s * p.oscillation.band_high_rad_s)
    z = complex(math.cos(w0 * d.ts), math.sin(w0 * d.ts))
    h = (d.bp_b0 + d.bp_b2 / z**2) / (1 + d.bp_a1 / z + d.bp_a2 / z**2)
    assert abs(h) == pytest.approx(1.0, abs=1e-12)
    assert abs(h.imag) < 1e-12


BAD = [
    ({"rate_hz": 0}, "rate_hz", "greater than 0"),
    ({"rate_hz": "fast"}, "rate_hz", "must be a number"),
    ({"rate_hz": True}, "rate_hz", "must be a number"),
    ({"rate_hz": float("nan")}, "rate_hz", "finite"),
    ({"flagged__window_cycles": 0}, "flagged.window_cycles", "at least 1"),
    ({"flagged__window_cycles": 2.5}, "flagged.window_cycles", "whole number"),
    ({"flagged__min_valid_cycles": 11}, "flagged.min_valid_cycles", "must not exceed"),
    ({"range__lower": 10.0}, "range.lower", "less than upper"),
    ({"range__lower": 11.0}, "range.lower", "less than upper"),
    ({"range__persistence_s": -0.1}, "range.persistence_s", "at least 0"),
    ({"miscompare__instant_threshold": 0}, "miscompare.instant_threshold", "greater than 0"),
    ({"miscompare__persistent_off": 1.5}, "miscompare.persistent_off", "less than persistent_on"),
    ({"miscompare__persistent_off": 2.0}, "miscompare.persistent_off", "less than persistent_on"),
    ({"miscompare__filter_tau_s": 0}, "miscompare.filter_tau_s", "greater than 0"),
    ({"oscillation__band_low_rad_s": 49.0}, "oscillation.band_low_rad_s", "less than band_high"),
    ({"oscillation__band_high_rad_s": 400.0}, "oscillation.band_high_rad_s", "Nyquist"),
    ({"oscillation__amplitude_threshold": -1}, "oscillation.amplitude_threshold", "greater"),
    ({"oscillation__window_s": 0.5}, "oscillation.window_s", "one cycle"),
    ({"oscillation__confirm_s": -1}, "oscillation.confirm_s", "at least 0"),
    ({"split__small_threshold": 2.0}, "split.small_threshold", "less than large"),
    ({"split__large_threshold": 0}, "split.large_threshold", "greater than 0"),
    ({"consolidation__healing_s": -10}, "consolidation.healing_s", "at least 0"),
    ({"fading__transition_s": -0.5}, "fading.transition_s", "at least 0"),
    ({"reacquisition__time_s": -0.1}, "reacquisition.time_s", "at least 0"),
    ({"reacquisition__time_s": "1 s"}, "reacquisition.time_s", "must be a number"),
    ({"reacquisition__time_s": float("inf")}, "reacquisition.time_s", "finite"),
    ({"reacquisition__enabled": "yes"}, "reacquisition.enabled", "must be true or false"),
    ({"reacquisition__enabled": 1}, "reacquisition.enabled", "must be true or false"),
]


@pytest.mark.req("R-D-17")
@pytest.mark.parametrize(("overrides", "key", "reason"), BAD)
def test_bad_value_names_key_and_value(overrides, key, reason):
    with pytest.raises(ParamsError) as err:
        params_from_mapping(mapping(**overrides), source="p.yaml")
    msg = str(err.value)
    assert msg.startswith(f"p.yaml: {key}: "), msg
    assert reason in msg
    value = next(iter(overrides.values()))
    assert f"(got {value!r})" in msg or (
        isinstance(value, int) and f"(got {float(value)!r})" in msg
    )
    assert "\n" not in msg


@pytest.mark.req("R-D-17")
def test_missing_key():
    data = mapping()
    del data["miscompare"]["filter_tau_s"]
    with pytest.raises(ParamsError, match=r"^miscompare\.filter_tau_s: missing key$"):
        params_from_mapping(data)


@pytest.mark.req("R-D-17")
def test_missing_section():
    data = mapping()
    del data["split"]
    with pytest.raises(ParamsError, match=r"^split: missing key$"):
        params_from_mapping(data)


@pytest.mark.req("R-D-17")
def test_unknown_key():
    data = mapping()
    data["range"]["upper_limit"] = 3
    with pytest.raises(ParamsError, match=r"range\.upper_limit: unknown key \(got 3\)"):
        params_from_mapping(data)
    data = mapping()
    data["extra"] = {}
    with pytest.raises(ParamsError, match=r"^extra: unknown key"):
        params_from_mapping(data)


def test_section_not_a_mapping():
    with pytest.raises(ParamsError, match=r"^range: must be a mapping"):
        params_from_mapping(mapping(range=[1, 2]))
    with pytest.raises(ParamsError, match=r"^reacquisition: must be a mapping of keys \(got Tr"):
        params_from_mapping(mapping(reacquisition=True))


@pytest.mark.req("R-D-17", "R-D-21")
def test_reacquisition_keys_are_optional_but_not_unknown():
    """The section of R-D-21 may be left out, or any of its keys (defaults: on, 0.1 s);
    a key it does not have is refused like any other."""
    data = mapping()
    data["reacquisition"] = {"time": 1.0}
    with pytest.raises(ParamsError, match=r"^p\.yaml: reacquisition\.time: unknown key \(got 1\.0"):
        params_from_mapping(data, source="p.yaml")
    data["reacquisition"] = {"enabled": False}
    p = params_from_mapping(data)
    assert p.reacquisition.enabled is False and p.reacquisition.time_s == 0.1
    del data["reacquisition"]
    assert params_from_mapping(data) == params()


def test_file_errors(tmp_path):
    with pytest.raises(ParamsError, match="cannot read"):
        load_params(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("rate_hz: 100\nflagged: [\n")
    with pytest.raises(ParamsError, match=r"bad\.yaml:\d+: invalid YAML"):
        load_params(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ParamsError, match="must be a mapping"):
        load_params(empty)
    assert issubclass(ParamsError, QuadvoteError)


@pytest.mark.req("R-D-7", "R-D-9", "R-2.2-1")
@pytest.mark.parametrize(("window_s", "full_cycles"), [(2.0, 1), (4.0, 2), (5.0, 3), (9.5, 6)])
def test_oscillation_needs_two_half_cycles_per_full_cycle_the_window_holds(window_s, full_cycles):
    """R-D-7: a signal oscillates with ``2 * floor(window_s * band_low_rad_s / 2 pi)`` half
    cycles in its window, a whole even number; the window is ``round(window_s * rate_hz)``."""
    p = params(oscillation__window_s=window_s)
    assert math.floor(window_s * p.oscillation.band_low_rad_s / (2 * math.pi)) == full_cycles
    d = p.derived
    assert d.osc_half_cycles == 2 * full_cycles
    assert type(d.osc_half_cycles) is int
    assert d.osc_window_cycles == round(window_s * p.rate_hz)


@pytest.mark.req("R-D-16", "R-D-17")
def test_transition_time_zero_is_accepted_and_means_no_fading():
    """R-D-17 refuses only negative times: ``transition_s: 0`` is a valid file, and by R-D-16
    a transition time of 0 makes the faded output the voted value in every cycle, also in the
    cycles after a change of the signals used (where 0.5 s fades)."""
    values = constant(40)
    values[10:, 0] = np.nan  # signal 1 drops out: the set used changes, the vote moves
    values[25:, 0] = 3.4  # and comes back, healed or not: at least one change
    zero = drive(params(fading__transition_s=0.0), values)
    assert zero.quality.min() < 4  # the state did change
    assert (zero.faded == zero.voted).all()
    slow = drive(params(fading__transition_s=0.5), values)
    assert (slow.voted == zero.voted).all()
    assert (slow.faded != slow.voted).any()  # the same run with 0.5 s does fade
