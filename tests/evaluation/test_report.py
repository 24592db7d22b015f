"""The report's figures and text on a real (short, lockstep) flight with a mode switch:
what a reader sees must be what happened (issue 17)."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import pytest

from agent.config import load_config
from agent.evaluation import load_record
from agent.evaluation.report import write_report
from agent.rules import load_rules
from sitl.agent_sim import fly_lockstep
from sitl.scenario import load_scenario, scenario_path

matplotlib.use("Agg")

CFG = load_config("config/agent.yaml")
RULES = load_rules(CFG.rules_file)


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec")
    fly_lockstep(load_scenario(scenario_path("short")), CFG, RULES, record_dir=out,
                 charge_compute=False)  # fmt: skip
    return out


def test_each_mode_is_drawn_over_its_own_map_with_its_buffer(
    flown: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The normal-mode track was drawn over the final low-battery map: through the 2 m disc
    of a tree, legal under the 1 m rule in force then."""
    import matplotlib.pyplot as plt

    figs = []
    monkeypatch.setattr(plt.Figure, "savefig", lambda self, *a, **k: figs.append(self))
    rec = load_record(flown)
    assert {"normal", "low_battery"} <= set(rec.samples["mode"].tolist())
    write_report(rec, RULES, flown)
    traj = figs[0]
    axes = [a for a in traj.axes if a.get_title()]
    assert [a.get_title().split(":")[0] for a in axes] == ["normal", "low_battery"]
    for ax, clearance in zip(axes, (1, 2), strict=True):
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        mode = ax.get_title().split(":")[0]
        assert f"buffer of {mode} ({clearance} m)" in labels
        assert f"flown in {mode} (truth)" in labels and "flown (estimate)" in labels
        assert "tree (true)" in labels and "goal" in labels
        assert ("stop sign" in labels) == bool(rec.meta["truth"]["stop_signs"])
        assert any(lab in labels for lab in ("grass", "sidewalk"))  # terrain visible
    rob = figs[1]
    ylabels = [a.get_ylabel() for a in rob.axes]
    assert any("km/h" in y for y in ylabels) and any("(m)" in y for y in ylabels)
    lim = figs[2]
    texts = [t.get_text() for a in lim.axes for t in a.get_legend().get_texts()]
    assert "limit in normal (5 km/h)" in texts and "limit in low_battery (3 km/h)" in texts


def test_summary_and_report_use_one_time_base_and_rounded_numbers(flown: Path) -> None:
    rec = load_record(flown)
    summ = write_report(rec, RULES, flown)
    t0 = float(rec.meta["clock_t0_s"])
    (sw,) = [e for e in rec.events if e["kind"] == "mode_switched"]
    assert summ["mode_switches"][0]["t_s"] == pytest.approx(sw["trigger_t_s"] - t0, abs=1e-3)
    md = (flown / "report.md").read_text()
    assert f"| {sw['t_s'] - t0:.1f} | mode_switched |" in md  # events: from the start too

    def floats(v: object) -> list[float]:
        if isinstance(v, float):
            return [v]
        if isinstance(v, dict):
            return [x for y in v.values() for x in floats(y)]
        if isinstance(v, list):
            return [x for y in v for x in floats(y)]
        return []

    text = json.dumps(summ)
    assert "9999" not in text
    assert all(round(x, 4) == x for x in floats(summ))


def test_a_campaign_may_skip_the_figures_and_keep_the_same_summary(
    flown: Path, tmp_path: Path
) -> None:
    """`safenav eval --no-figures`: the trial's summary and report text as with figures,
    no PNG files and no figure links in report.md."""
    rec = load_record(flown)
    with_figs, without = tmp_path / "with", tmp_path / "without"
    a = write_report(rec, RULES, with_figs)
    b = write_report(rec, RULES, without, figures=False)
    assert sorted(p.name for p in with_figs.glob("*.png")) == [
        "limits.png",
        "robustness.png",
        "trajectory.png",
    ]
    assert not list(without.glob("*.png")) and ".png" not in (without / "report.md").read_text()
    a.pop("report_s"), b.pop("report_s")
    assert a == b
