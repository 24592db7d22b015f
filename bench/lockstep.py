"""Lockstep benchmark: `safenav bench lockstep` (the paper scenario flown by the pilot with
camera rendering, colour segmentation and mapping at the configured rates)."""

from __future__ import annotations

from typing import Any

from agent.config import load_config
from agent.logs import configure_logging
from agent.rules import load_rules
from sitl.lockstep_flight import fly_scenario
from sitl.scenario import load_scenario, scenario_path


def run(
    scenario: str = "paper", config: str = "config/agent.yaml", runs: int = 3
) -> dict[str, Any]:
    configure_logging("warning")
    cfg = load_config(config)
    rules = load_rules(cfg.rules_file)
    sc = load_scenario(scenario_path(scenario))
    results = [fly_scenario(sc, cfg, rules) for _ in range(runs)]
    charged = fly_scenario(sc, cfg, rules, charge_compute=True)
    return {
        "scenario": scenario,
        "simulated_s": results[0].sim_s,
        "wall_s": [r.wall_s for r in results],
        "speedup": [r.speedup for r in results],
        "frames": results[0].frames,
        "reached_goal": all(r.reached_goal for r in results),
        "charge_compute": {
            "simulated_s": charged.sim_s,
            "compute_charged_s": charged.compute_charged_s,
            "reached_goal": charged.reached_goal,
        },
    }
