"""Lockstep benchmark: `safenav bench lockstep`: the paper scenario flown by the full agent
(`sitl.agent_sim.fly_lockstep`, what `safenav sim` and `safenav eval` run: mission, planning,
screening, monitors, perception on the ray-cast camera, the recorder), and by the older
harness (`fly_scenario`: the pilot with rendering, colour segmentation and mapping only)."""

from __future__ import annotations

from typing import Any

from agent.config import load_config
from agent.logs import configure_logging
from agent.rules import load_rules
from sitl.agent_sim import fly_lockstep
from sitl.lockstep_flight import fly_scenario
from sitl.scenario import load_scenario, scenario_path


def run(
    scenario: str = "paper", config: str = "config/agent.yaml", runs: int = 3
) -> dict[str, Any]:
    configure_logging("warning")
    cfg = load_config(config)
    rules = load_rules(cfg.rules_file)
    sc = load_scenario(scenario_path(scenario))
    agent = [fly_lockstep(sc, cfg, rules) for _ in range(runs)]
    results = [fly_scenario(sc, cfg, rules) for _ in range(runs)]
    charged = fly_scenario(sc, cfg, rules, charge_compute=True)
    return {
        "scenario": scenario,
        "full_agent": {
            "simulated_s": agent[0].sim_s,
            "wall_s": [r.wall_s for r in agent],
            "speedup": [r.sim_s / r.wall_s for r in agent],
            "reached_goal": all(r.outcome.ok for r in agent),
        },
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
