"""Root causes of the hard violations the 200-seed paper campaign found on the truth (issue
13), each flown as the campaign flies that trial (`run_trial`: the randomised scenario, no
compute charged, so the flight is the campaign's) and judged on the simulator's truth; each
also flown with its fix removed, to show the check then finds the violation.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from agent.evaluation import load_record
from agent.evaluation.campaign import Trial, run_trial
from agent.mission import energy
from agent.pilot import Pilot

ROOT = Path(__file__).resolve().parents[2]


def _warp_world(tmp_path: Path) -> tuple[str, str]:
    """The `open` scenario in the world those trials were flown in: the flat `warp` renderer
    (flat stop signs, the built-in palette; before the independent renderer), so each trial
    is the campaign's trial that showed the cause. The causes are in control and energy
    logic, not in perception; the ray-cast world (or RRT-X) gives other trials."""
    import yaml

    sc = yaml.safe_load((ROOT / "config" / "scenarios" / "open.yaml").read_text())
    sc["camera"] = {**sc.get("camera", {}), "renderer": "warp"}
    scen = tmp_path / "open-warp.yaml"
    scen.write_text(yaml.safe_dump(sc))
    cfg = yaml.safe_load((ROOT / "config" / "agent.yaml").read_text())
    cfg["rules_file"] = str(ROOT / "config" / "rules.yaml")
    cfg["output_dir"] = str(tmp_path / "out")
    cfg["segmenter"].pop("palette", None)
    cfg["map"]["raised_labels_m"] = {}
    cfg["map"]["tall_obstacle_depth_m"] = {}  # the map as it was: every cell projected,
    cfg["map"]["max_range_m"] = 30.0  # out to 30 m
    # and the planner as it was: the grid planner from scratch each round (the trials were
    # flown before the persistent RRT-X became the default; another planner flies other
    # routes, and seeds 110 and the stop-sign trial then no longer meet their situation)
    cfg["planning"]["planner"] = "grid"
    conf = tmp_path / "agent-warp.yaml"
    conf.write_text(yaml.safe_dump(cfg))
    return str(scen), str(conf)


def _shipped_config(tmp_path: Path, planner: str | None = None) -> str:
    """The shipped agent config (paths made absolute), with `planner` when given: the grid
    planner from scratch each round is what the 200-seed campaign flew before RRT-X (with
    RRT-X seed 35 flies another route into the sign)."""
    import yaml

    cfg = yaml.safe_load((ROOT / "config" / "agent.yaml").read_text())
    cfg["rules_file"] = str(ROOT / "config" / "rules.yaml")
    cfg["output_dir"] = str(tmp_path / "out")
    palette = cfg["segmenter"].get("palette")
    if palette:
        cfg["segmenter"]["palette"] = str(ROOT / "config" / palette)
    if planner:
        cfg["planning"]["planner"] = planner
    conf = tmp_path / f"agent-{planner or 'shipped'}.yaml"
    conf.write_text(yaml.safe_dump(cfg))
    return str(conf)


def _grid_planner_config(tmp_path: Path) -> str:
    return _shipped_config(tmp_path, "grid")


def _trial(tmp_path: Path, seed: int) -> tuple[dict[str, Any], Any]:
    scen, conf = _warp_world(tmp_path)
    t = Trial(scen, conf, "agent", seed, str(tmp_path))
    summ = run_trial(t)
    return summ, load_record(t.dir)


def _violations(summ: dict[str, Any], rule: str, mode: str) -> int:
    return int(summ["rules"][rule][mode]["violations"])


def _no_landing_spot_check(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(energy, "landing_spot_problem", lambda *a, **k: None)


@pytest.mark.parametrize("fix", ["on", "removed"])
def test_energy_landing_waits_until_off_the_sidewalk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fix: str
) -> None:
    """Seed 173 of the 200-seed campaign (before the disturbance fix): the battery ran short
    while the vehicle crossed the sidewalk band, and landing there kept it on the sidewalk
    longer than R3's exit time. Here the battery is made to run short at the moment the
    vehicle is on the band of the short scenario (low battery mode, 3 s exit rule)."""
    import math

    from agent.config import load_config
    from agent.evaluation.report import write_report
    from agent.rules import load_rules
    from sitl.agent_sim import fly_lockstep
    from sitl.scenario import load_scenario, scenario_path

    if fix == "removed":
        _no_landing_spot_check(monkeypatch)
    held: dict[str, Any] = {}

    def short_on_the_band(percent: float, rate: float, critical: float) -> float:
        on_band = held["agent"].flight.signals.get("sidewalk", 0.0) > 0.5
        held["short"] = held.get("short", False) or on_band
        # short of the goal, but more than the descent: time to fly off the band first
        return 20.0 if held["short"] else math.inf

    monkeypatch.setattr(energy, "seconds_left", short_on_the_band)
    cfg = load_config("config/agent.yaml")
    rules = load_rules(cfg.rules_file)
    sc = load_scenario(scenario_path("short"))
    fly_lockstep(sc, cfg, rules, record_dir=tmp_path, charge_compute=False,
                 setup=lambda agent, veh: held.update(agent=agent))  # fmt: skip
    rec = load_record(tmp_path)
    summ = write_report(rec, rules)
    assert held.get("short"), "the vehicle never reached the band: the test tests nothing"
    if fix == "removed":
        assert _violations(summ, "R3", "low_battery") > 0
        return
    waits = rec.events_of("energy_wait")
    assert waits and waits[0]["reason"] == "on the sidewalk"
    assert _violations(summ, "R3", "low_battery") == 0
    assert summ["hard_violations"] == 0


@pytest.mark.parametrize("fix", ["on", "pause removed"])
def test_energy_landing_waits_for_the_stop_sign_pause(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fix: str
) -> None:
    """Seed 175: the battery ran short at the stop sign; landing at once (PX4's LAND drifts
    in the gusts) broke R4.1/R4.2's stop and pause."""
    if fix != "on":
        orig = energy.landing_spot_problem
        monkeypatch.setattr(energy, "landing_spot_problem", lambda sig, pause=0.0: orig(sig, 0.0))
    summ, rec = _trial(tmp_path, 175)
    waits = [e["reason"] for e in rec.events_of("energy_wait")]
    if fix != "on":
        assert _violations(summ, "R4.2", "low_battery") > 0
        return
    assert "in the pause at a stop sign" in waits, waits
    assert summ["hard_violations"] == 0


@pytest.mark.parametrize("fix", ["on", "removed"])
def test_disturbance_compensation_keeps_speed_and_stops_on_the_truth(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fix: str
) -> None:
    """The wind the velocity loop leaves adds to every command: without the compensation
    this trial's stop at the sign drifts above 0.2 km/h (R4.1/R4.2; 40 of 40 trials of seeds
    80-119 broke a stop-sign rule without it) and its true speed in low battery comes within
    0.24 km/h of 3 km/h (0.54 with it). Before routes screened without a lost obligation were
    re-screened the same way (2026-12-21), the route planned after its R4.1 break was
    re-screened against that break and re-planned once more; that flight then passed 3 km/h
    by 0.06 km/h."""
    if fix == "removed":
        orig_init = Pilot.__init__

        def no_observer(self: Pilot, *a: Any, **k: Any) -> None:
            orig_init(self, *a, **k)
            self.disturbance = None

        monkeypatch.setattr(Pilot, "__init__", no_observer)
    summ, _ = _trial(tmp_path, 110)
    if fix == "removed":
        assert _violations(summ, "R4.2", "normal") > 0
        assert summ["rules"]["R1"]["low_battery"]["robustness"] < 0.3  # measured 0.24
        return
    assert summ["rules"]["R1"]["low_battery"]["robustness"] > 0.4  # measured 0.54
    assert summ["hard_violations"] == 0, json.dumps(summ["rules"])


def _old_stop_control(monkeypatch: pytest.MonkeyPatch, lead: bool, damping: bool) -> None:
    """The pilot as the 200-seed campaign flew it, for the parts named False: no tracker lead,
    no velocity damping in the hold."""
    orig_init = Pilot.__init__

    def old(self: Pilot, *a: Any, **k: Any) -> None:
        orig_init(self, *a, **k)
        g = self.cfg.gains
        self.cfg.gains = replace(
            g, lead_s=g.lead_s if lead else 0.0, kd_hold=g.kd_hold if damping else 0.0
        )

    monkeypatch.setattr(Pilot, "__init__", old)


@pytest.mark.parametrize("seed, removed", [(165, ""), (165, "lead"), (86, ""), (86, "damping")])
def test_a_stop_sign_pause_stays_stopped_on_the_truth(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, seed: int, removed: str
) -> None:
    """Seeds 165 and 86 of the 200-seed ray-cast campaign (R4.2 -0.040 and -0.032 km/h, two
    of 7 flights that broke it by hundredths). Seed 165: braking into the stop the vehicle,
    a first-order lag, ran past its reference, the position feedback pulled it back and it
    rebounded over `stopped` (0.2 km/h); the tracker's lead holds it (without the lead this
    trial breaks R4.2 again, -0.039). Seed 86: in the pause a gust the disturbance observer
    had not caught moved it over 0.2 km/h; the hold's velocity damping holds it (without it,
    -0.030)."""
    if removed:
        _old_stop_control(monkeypatch, lead=removed != "lead", damping=removed != "damping")
    t = Trial("paper", _grid_planner_config(tmp_path), "agent", seed, str(tmp_path))
    summ = run_trial(t)
    assert summ["rules"]["R4.2"]["normal"]["triggered"]
    if removed:
        assert _violations(summ, "R4.2", "normal") > 0
        return
    assert summ["goal_reached"] and summ["hard_violations"] == 0, json.dumps(summ["rules"])


@pytest.mark.parametrize("fix", ["on", "removed"])
def test_the_new_rules_start_where_the_truth_is_out_of_the_new_buffer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fix: str
) -> None:
    """Seed 182 of the 200-seed ray-cast campaign: the switch came 1.6 m from a tree on the
    truth with the mapped edge 0.5 m off; with half the route's margin (the code that flew
    the campaign) the low-battery rules started 1.87 m from the tree on the truth (R2 in low
    battery, -0.13 m). They now start once the belief is the route's margin and one cell
    out of the new buffer."""
    import agent.flight as flight
    from agent.world_model import plan_margin_m

    if fix == "removed":
        monkeypatch.setattr(flight, "handover_margin_m", lambda res: plan_margin_m(res) / 2)
    summ = run_trial(Trial("paper", _shipped_config(tmp_path), "agent", 182, str(tmp_path)))
    assert summ["mode_switches"], "the trial switches to low battery"
    if fix == "removed":
        assert _violations(summ, "R2", "low_battery") > 0
        return
    assert _violations(summ, "R2", "low_battery") == 0, json.dumps(summ["rules"]["R2"])
    assert summ["hard_violations"] == 0, json.dumps(summ["rules"])
