"""Rules file: the paper's table loads; each kind of malformed file gives its own error."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.rules import RulesError, load_rules
from agent.stl import parse

ROOT = Path(__file__).resolve().parents[2]
RULES = ROOT / "config" / "rules.yaml"
TEXT = RULES.read_text()


def test_paper_table_both_modes():
    rs = load_rules(RULES)
    normal, low = rs.modes["normal"], rs.modes["low_battery"]
    assert (normal.speed_limit_kph, normal.clearance_m) == (5, 1)
    assert (low.speed_limit_kph, low.clearance_m) == (3, 2)
    assert normal.spec("R3").formula == parse("G[0,inf](sidewalk -> F[0,5](!sidewalk))")
    assert low.spec("R3").formula == parse("G[0,inf](sidewalk -> F[0,3](!sidewalk))")
    assert normal.spec("R2").kind == "map"
    # rule 5: grass cheaper than sidewalk in normal mode, removed on low battery
    assert normal.label_costs["sidewalk"] > normal.label_costs["grass"]
    assert low.label_costs["sidewalk"] == low.label_costs["grass"]
    assert [s.rule_id for s in low.soft] == []
    assert rs.signal_ranges["sidewalk"] == (0.0, 1.0)
    assert set(rs.obstacle_labels) == {"tree", "water"}


def line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


CASES = [
    # (id, old, new, field, message fragment, line anchor in the modified text)
    ("truncated", None, None, "", "invalid YAML", None),
    (
        "wrong_type",
        "priority: 2\n    formula: G[0,inf](sidewalk",
        "priority: high\n    formula: G[0,inf](sidewalk",
        "rules[2].priority",
        "integer",
        "priority: high",
    ),
    (
        "unknown_key",
        "    priority: 1\n    formula: G[0,inf](speed_kph",
        "    prioirty: 1\n    formula: G[0,inf](speed_kph",
        "rules[0].prioirty",
        "unknown key",
        "prioirty",
    ),
    (
        "unknown_signal",
        "G[0,inf](speed_kph < {speed_limit_kph})",
        "G[0,inf](sped_kph < {speed_limit_kph})",
        "rules[0].formula",
        "unknown signal 'sped_kph'",
        "sped_kph <",
    ),
    (
        "unknown_label",
        "costs:\n      normal: {sidewalk: 3.0, grass: 0.5}",
        "costs:\n      normal: {sidwalk: 3.0, grass: 0.5}",
        "rules[5].costs.normal.sidwalk",
        "unknown label 'sidwalk'",
        "sidwalk: 3.0",
    ),
    (
        "negative_cost",
        "normal: {sidewalk: 3.0, grass: 0.5}",
        "normal: {sidewalk: -3.0, grass: 0.5}",
        "rules[5].costs.normal.sidewalk",
        "greater than or equal to 0",
        "sidewalk: -3.0",
    ),
    (
        "missing_mode",
        "  low_battery:\n    description: battery below",
        "  lowbat:\n    description: battery below",
        "modes",
        "missing mode 'low_battery'",
        "modes:",
    ),
    (
        "bad_formula",
        "G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk))",
        "G[0,inf](sidewalk -> F[0,{exit_s}(!sidewalk))",
        "rules[2].formula",
        "does not parse",
        "formula: G[0,inf](sidewalk -> F[0,{exit_s}(!",
    ),
    (
        "duplicate_id",
        "  - id: R4.2",
        "  - id: R4.1",
        "rules[4].id",
        "duplicate rule id 'R4.1'",
        "id: R4.1\n    name: pause",
    ),
    (
        "bad_unit",
        "speed_kph: {unit: km/h",
        "speed_kph: {unit: m",
        "signals.speed_kph.unit",
        "promises km/h",
        "speed_kph: {unit: m",
    ),
    (
        "unknown_unit",
        "dist_o_m: {unit: m,",
        "dist_o_m: {unit: meters,",
        "signals.dist_o_m.unit",
        "unknown unit 'meters'",
        "dist_o_m: {unit: meters",
    ),
    (
        "undefined_mode_in_params",
        "      low_battery: {exit_s: 3}",
        "      low_batt: {exit_s: 3}",
        "rules[2].params.low_batt",
        "unknown mode 'low_batt'",
        "low_batt: {exit_s",
    ),
    (
        "missing_param",
        "      low_battery: {pause_s: 3}",
        "      low_battery: {pause: 3}",
        "rules[4].formula",
        "params.low_battery has no 'pause_s'",
        "formula: G[0,inf](at_stop",
    ),
    (
        "duplicate_key",
        "  grass: {prompt: grass}\n",
        "  grass: {prompt: grass}\n  grass: {prompt: lawn}\n",
        "labels.grass",
        "duplicate key",
        "grass: {prompt: lawn}",
    ),
    (
        "bad_definition",
        "  slow: speed_kph < 2",
        "  slow: speed_kph <=< 2",
        "definitions.slow",
        "does not parse",
        "slow: speed_kph <=<",
    ),
    (
        "no_speed_limit",
        "    params:\n      normal: {speed_limit_kph: 5}",
        "    params:\n      normal: {}",
        "rules[0].formula",
        "has no 'speed_limit_kph'",
        "formula: G[0,inf](speed_kph",
    ),
    (
        "mixed_units",
        "G[0,inf](speed_kph < {speed_limit_kph})",
        "G[0,inf](speed_kph - dist_o_m < {speed_limit_kph})",
        "rules[0].formula",
        "different units (dist_o_m in m, speed_kph in km/h)",
        "formula: G[0,inf](speed_kph - dist_o_m",
    ),
    (
        "did_you_mean_signal",
        "G[0,inf](speed_kph < {speed_limit_kph})",
        "G[0,inf](speed_kmh < {speed_limit_kph})",
        "rules[0].formula",
        "unknown signal 'speed_kmh'; did you mean 'speed_kph'? ",
        "formula: G[0,inf](speed_kmh",
    ),
    (
        "did_you_mean_definition",
        "G[0,inf](stop_obs -> (F[0,{within_s}] slow & F[0,{within_s}] stopped))",
        "G[0,inf](stop_obs -> (F[0,{within_s}] slow & F[0,{within_s}] stoped))",
        "rules[3].formula",
        "did you mean 'stopped'?",
        "formula: G[0,inf](stop_obs",
    ),
    (
        "unbounded_until",
        "G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk))",
        "G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk) & (sidewalk U[0,inf] grass))",
        "rules[2].formula",
        "cannot be monitored in bounded memory",
        "formula: G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk) & (sidewalk U",
    ),
    (
        "nested_unbounded",
        "G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk))",
        "G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk) & F[0,inf](!sidewalk))",
        "rules[2].formula",
        "'F[0,inf]!(sidewalk > 0.5)' cannot be monitored in bounded memory",
        "formula: G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk) & F[0,inf]",
    ),
    (
        "margin_unknown_mode",
        "      low_battery: {within_s: 5}\n",
        "      low_battery: {within_s: 5}\n    screen_margin_s: {normal: 1.0, low_batery: 0.5}\n",
        "rules[3].screen_margin_s.low_batery",
        "did you mean 'low_battery'?",
        "screen_margin_s: {normal: 1.0, low_batery",
    ),
    (
        "margin_negative",
        "      low_battery: {within_s: 5}\n",
        "      low_battery: {within_s: 5}\n    screen_margin_s: {normal: -1.0}\n",
        "rules[3].screen_margin_s.normal",
        "greater than or equal to 0",
        "screen_margin_s: {normal: -1.0",
    ),
    (
        "margin_soft_rule",
        "    costs:\n      normal: {sidewalk: 3.0",
        "    screen_margin_s: {normal: 1.0}\n    costs:\n      normal: {sidewalk: 3.0",
        "rules[5].screen_margin_s.normal",
        "a soft rule is not screened",
        "screen_margin_s: {normal: 1.0}\n    costs",
    ),
]


def test_screening_judges_the_tightened_rule_and_monitoring_the_rule(tmp_path):
    """A rule's screen_margin_s: screened as "stop within 4 s" in normal mode, 4.5 s in low
    battery, monitored as written; a rule without one is screened as written."""
    path = tmp_path / "rules.yaml"
    old = "      low_battery: {within_s: 5}\n"
    path.write_text(
        TEXT.replace(old, old + "    screen_margin_s: {normal: 1.0, low_battery: 0.5}\n")
    )
    rs = load_rules(path)
    normal, low = rs.modes["normal"].spec("R4.1"), rs.modes["low_battery"].spec("R4.1")
    assert str(normal.formula).count("F[0,5]") == 2 and str(normal.screened).count("F[0,4]") == 2
    assert str(low.screened).count("F[0,4.5]") == 2
    assert rs.modes["normal"].spec("R3").screened == rs.modes["normal"].spec("R3").formula
    assert load_rules(RULES).modes["normal"].spec("R4.1").screen_formula is None


@pytest.mark.parametrize(
    ("case", "old", "new", "field", "fragment", "anchor"), CASES, ids=[c[0] for c in CASES]
)
def test_malformed_rules_file(tmp_path, case, old, new, field, fragment, anchor):
    if case == "truncated":
        text = TEXT[: TEXT.index("speed_limit_kph: 5}") + 8]
    else:
        assert old in TEXT, old
        text = TEXT.replace(old, new, 1)
    path = tmp_path / "rules.yaml"
    path.write_text(text)
    with pytest.raises(RulesError) as e:
        load_rules(path)
    err = e.value
    assert err.path == str(path)
    assert err.line is not None and err.line >= 1
    assert err.field == field, str(err)
    assert fragment in err.message, str(err)
    if anchor is not None:
        assert err.line == line_of(text, anchor), str(err)
    assert str(err).startswith(f"{path}:{err.line}: ")


@pytest.mark.parametrize(
    ("new", "at"),
    [
        # the error's column is in the text as written, before {param} substitution
        ("G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk)) &", "end"),
        ("G[0,inf](sidewalk -> F[{exit_s},{exit_s}](!sidewalk)) | speed_kmh", "speed_kmh"),
        ("G[0,inf](sidewalk -> F[{exit_s},{exit_s}](!sidewalk)) | ) x", ")"),
    ],
)
def test_columns_refer_to_the_formula_as_written(tmp_path, new, at):
    column = len(new) + 1 if at == "end" else new.rindex(at) + 1
    old = "G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk))"
    path = tmp_path / "rules.yaml"
    path.write_text(TEXT.replace(old, new, 1))
    with pytest.raises(RulesError) as e:
        load_rules(path)
    assert f"column {column} of '{new}'" in e.value.message, str(e.value)


def test_definition_cycle_is_reported(tmp_path):
    text = TEXT.replace("  slow: speed_kph < 2", "  slow: stopped\n", 1).replace(
        "  stopped: speed_kph < 0.2", "  stopped: slow", 1
    )
    path = tmp_path / "rules.yaml"
    path.write_text(text)
    with pytest.raises(RulesError, match="cycle"):
        load_rules(path)


def test_not_a_mapping_and_missing_file(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_text("- just\n- a list\n")
    with pytest.raises(RulesError, match="must be a mapping"):
        load_rules(p)
    with pytest.raises(RulesError, match="file not found"):
        load_rules(tmp_path / "nope.yaml")
