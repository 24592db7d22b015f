"""Rules files that change another (`extends:`): what merges, and errors that still name the
file and line the operator wrote."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.rules import DEFAULT_STOPPED_KPH, RulesError, load_rules
from agent.signals import SignalDeriver, params_for
from sitl.px4_sih import px4_rules_file, rules_file_for

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "config" / "rules.yaml"


def _overlay(tmp_path: Path, body: str, name: str = "over.yaml") -> Path:
    (tmp_path / "rules.yaml").write_text(BASE.read_text())
    p = tmp_path / name
    p.write_text("version: 1\nextends: rules.yaml\n" + body)
    return p


def test_the_px4_sih_rules_are_the_papers_with_a_measured_stopped() -> None:
    base, px4 = load_rules(BASE), load_rules(ROOT / "config" / "rules-px4-sih.yaml")
    assert px4.sources == (str(ROOT / "config" / "rules-px4-sih.yaml"), str(BASE))
    assert px4.definitions == {**base.definitions, "stopped": "speed_kph < 1.5"}
    for name, mode in base.modes.items():
        other = px4.modes[name]
        assert mode.stopped_kph == 0.2 and other.stopped_kph == 1.5
        assert [s.formula_text for s in other.specs] == [s.formula_text for s in mode.specs]
        assert (other.speed_limit_kph, other.clearance_m) == (
            mode.speed_limit_kph,
            mode.clearance_m,
        )
    # `stopped` is still a stop: under `slow`
    assert px4.modes["normal"].stopped_kph < 2
    assert px4_rules_file(BASE) == ROOT / "config" / "rules-px4-sih.yaml"
    assert px4_rules_file(ROOT / "config" / "agent.yaml") == ROOT / "config" / "agent.yaml"
    # which flights are judged so: real PX4 SIH and the vehicle fitted to it
    px4_file = ROOT / "config" / "rules-px4-sih.yaml"
    assert rules_file_for(BASE, "lag") == rules_file_for(BASE, None) == BASE
    assert rules_file_for(BASE, "px4_fit") == rules_file_for(BASE, "lag", px4=True) == px4_file


def test_an_overlay_replaces_a_rule_in_place_and_adds_new_ones(tmp_path: Path) -> None:
    p = _overlay(
        tmp_path,
        "rules:\n"
        "  - id: R1\n    name: speed_limit\n    text: Never faster than 4 km/h.\n"
        "    kind: hard\n    priority: 1\n    formula: G[0,inf](speed_kph < {speed_limit_kph})\n"
        "    params:\n      normal: {speed_limit_kph: 4}\n      low_battery: {speed_limit_kph: 2}\n"
        "  - id: R9\n    name: extra\n    text: Never over 3 km/h on grass.\n"
        "    kind: hard\n    priority: 3\n    formula: G[0,inf](grass -> speed_kph < 3)\n"
        "    params:\n      normal: {}\n",
    )
    rules = load_rules(p)
    ids = [r.id for r in rules.rules]
    assert ids[0] == "R1" and ids[-1] == "R9" and len(ids) == len(load_rules(BASE).rules) + 1
    assert rules.modes["normal"].speed_limit_kph == 4
    assert rules.modes["low_battery"].speed_limit_kph == 2
    assert rules.modes["normal"].spec("R9").kind == "hard"
    with pytest.raises(KeyError):
        rules.modes["low_battery"].spec("R9")


def test_errors_name_the_file_and_line_each_part_was_written_in(tmp_path: Path) -> None:
    # a bad definition in the overlay: the overlay's line 4
    p = _overlay(tmp_path, "definitions:\n  stopped: speed_kph <\n")
    with pytest.raises(RulesError) as e:
        load_rules(p)
    assert (e.value.path, e.value.line, e.value.field) == (str(p), 4, "definitions.stopped")
    # a structural error in an overlay's rule: its field as written there
    p = _overlay(
        tmp_path,
        "rules:\n  - id: R1\n    name: speed_limit\n    text: t\n    kind: hard\n"
        "    priority: 1\n    colour: red\n    params: {normal: {speed_limit_kph: 4}}\n",
    )
    with pytest.raises(RulesError) as e:
        load_rules(p)
    assert (e.value.path, e.value.line, e.value.field) == (str(p), 9, "rules[0].colour")
    # a bad rule in the base, the overlay fine: the base file's own line
    base_text = BASE.read_text().replace("(speed_kph < {", "(speedy_kph < {", 1)
    p = _overlay(tmp_path, "definitions:\n  stopped: speed_kph < 1\n")
    (tmp_path / "rules.yaml").write_text(base_text)
    line = next(i for i, t in enumerate(base_text.splitlines(), 1) if "(speedy_kph" in t)
    with pytest.raises(RulesError) as e:
        load_rules(p)
    assert e.value.path == str(tmp_path / "rules.yaml")
    assert (e.value.line, e.value.field) == (line, "rules[0].formula")
    # the same when the overlay has rules of its own (the merged list mixes both files)
    p = _overlay(
        tmp_path,
        "rules:\n  - id: R9\n    name: extra\n    text: t\n    kind: hard\n    priority: 3\n"
        "    formula: G[0,inf](speed_kph < 4)\n    params: {normal: {}}\n",
    )
    (tmp_path / "rules.yaml").write_text(base_text)
    with pytest.raises(RulesError) as e:
        load_rules(p)
    assert (e.value.path, e.value.line) == (str(tmp_path / "rules.yaml"), line)


def test_a_missing_base_a_cycle_and_a_bad_stopped_are_refused(tmp_path: Path) -> None:
    p = tmp_path / "a.yaml"
    p.write_text("version: 1\nextends: nowhere.yaml\n")
    with pytest.raises(RulesError, match="nowhere.yaml' is not a file") as e:
        load_rules(p)
    assert (e.value.line, e.value.field) == (2, "extends")
    (tmp_path / "b.yaml").write_text("version: 1\nextends: a.yaml\n")
    p.write_text("version: 1\nextends: b.yaml\n")
    with pytest.raises(RulesError, match="cycle"):
        load_rules(p)
    p = _overlay(tmp_path, "definitions:\n  stopped: speed_kph > 1\n")
    with pytest.raises(RulesError, match="must read `speed_kph < X`") as e:
        load_rules(p)
    assert e.value.field == "definitions.stopped"


def test_without_a_stopped_definition_the_signals_keep_their_default(tmp_path: Path) -> None:
    text = BASE.read_text().replace("  stopped: speed_kph < 0.2\n", "", 1)
    text = text.replace("G[0,{pause_s}] stopped", "G[0,{pause_s}] speed_kph < 0.1")
    text = text.replace("F[0,{within_s}] stopped", "F[0,{within_s}] speed_kph < 0.1")
    p = tmp_path / "rules.yaml"
    p.write_text(text)
    assert load_rules(p).modes["normal"].stopped_kph == DEFAULT_STOPPED_KPH


class _Sign:
    """A map with one stop sign at the origin and nothing else."""

    stop_signs = ((0.0, 0.0),)

    def dist_o_m(self, north_m: float, east_m: float) -> float:
        return 1e4

    def label_probability(self, label: str, north_m: float, east_m: float) -> float:
        return 0.0


@pytest.mark.parametrize(("stopped_kph", "at_stop"), [(0.2, 0.0), (1.5, 1.0)])
def test_at_stop_counts_a_stop_under_the_rules_stopped_speed(
    stopped_kph: float, at_stop: float
) -> None:
    # 0.5 m from the sign at 1.0 km/h: stopped under PX4's 1.5 km/h, not under 0.2 km/h
    d = SignalDeriver(_Sign(), params_for(stopped_kph))
    sig = d.step(-0.5, 0.0, 1.0 / 3.6, 0.0)
    assert sig["stop_obs"] == 1.0 and sig["at_stop"] == at_stop
