"""Replan latency in flight (issue 15): the same scenarios and seeds flown in lockstep with
the agent's compute charged as simulated time, once with the persistent RRT-X
(`planning.planner: rrtx`, the default) and once with the grid planner. Latency is from a
plan request (the trigger: an unsafe route, a new stop sign, a mode switch) to its route
flying, the `route_flying` events; `plan_ms` is the planning round alone (plan + screening).
"""

from __future__ import annotations

import json
import platform
import statistics
import tempfile
from pathlib import Path
from typing import Any

PLANNERS = ("rrtx", "grid")


def _events(record_dir: Path) -> list[dict[str, Any]]:
    with open(record_dir / "events.jsonl") as f:
        return [json.loads(line) for line in f if line.strip()]


def fly(scenario: str, planner: str, seed: int) -> dict[str, Any]:
    """One lockstep flight with compute charged: its replan latencies and outcome."""
    from agent.config import load_config
    from agent.rules import load_rules
    from sitl.agent_sim import fly_lockstep
    from sitl.scenario import load_scenario, scenario_path

    cfg = load_config("config/agent.yaml")
    cfg = cfg.model_copy(update={"planning": cfg.planning.model_copy(update={"planner": planner})})
    rules = load_rules(cfg.rules_file)
    sc = load_scenario(scenario_path(scenario))
    with tempfile.TemporaryDirectory() as d:
        run = fly_lockstep(sc, cfg, rules, seed=seed, record_dir=Path(d), charge_compute=True)
        ev = _events(Path(d))
    flying = [e for e in ev if e["kind"] == "route_flying" and e["reason"] != "initial"]
    plans = [e for e in ev if e["kind"] == "replan"]
    return {
        "scenario": scenario,
        "planner": planner,
        "seed": seed,
        "goal_reached": run.outcome.goal_reached,
        "sim_s": run.sim_s,
        "latency_ms": [e["latency_s"] * 1000 for e in flying],
        "plan_ms": [e["plan_ms"] for e in plans],
        "how": [e.get("planner", "") for e in plans],
        "plan_failed": sum(1 for e in ev if e["kind"] == "plan_failed"),
    }


def _stats(v: list[float]) -> dict[str, float]:
    return {
        "median": statistics.median(v) if v else float("nan"),
        "max": max(v) if v else float("nan"),
        "n": len(v),
    }


def run(seeds: list[int], scenarios: tuple[str, ...] = ("paper", "stress")) -> dict[str, Any]:
    from agent.logs import configure_logging

    configure_logging("error")
    flights = [fly(sc, pl, s) for sc in scenarios for s in seeds for pl in PLANNERS]
    out: dict[str, Any] = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
        "seeds": seeds,
        "flights": flights,
    }
    for sc in scenarios:
        per: dict[str, Any] = {}
        for pl in PLANNERS:
            fs = [f for f in flights if f["scenario"] == sc and f["planner"] == pl]
            how: dict[str, int] = {}
            for f in fs:
                for h in f["how"]:
                    how[h] = how.get(h, 0) + 1
            per[pl] = {
                "latency_ms": _stats([x for f in fs for x in f["latency_ms"]]),
                "plan_ms": _stats([x for f in fs for x in f["plan_ms"]]),
                "goals": sum(f["goal_reached"] for f in fs),
                "plan_failed": sum(f["plan_failed"] for f in fs),
                "how": how,
            }
        per["latency_ratio_rrtx_over_grid"] = (
            per["rrtx"]["latency_ms"]["median"] / per["grid"]["latency_ms"]["median"]
        )
        out[sc] = per
    return out
