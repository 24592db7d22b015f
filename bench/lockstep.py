"""Lockstep benchmark: `safenav bench lockstep`: the paper scenario flown by the full agent
(`sitl.agent_sim.fly_lockstep`, what `safenav sim` and `safenav eval` run: mission, planning,
screening, monitors, perception on the ray-cast camera, the recorder), and by the older
harness (`fly_scenario`: the pilot with rendering, colour segmentation and mapping only).

A process pays once for numba's start-up and for loading the agent's compiled kernels from
their disk cache (`agent.warmup.warm_up`, what the agent does before take-off): timed on its
own as `kernel_load_s`, before the flights, so each flight's wall time is that of a flight in a
campaign worker. The same fixed workload is timed before and after the flights
(`machine_ms`): this machine runs it at two speeds, hours apart, and a speed-up only
compares with one measured at the same `machine_ms`."""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from agent.config import load_config
from agent.flight import make_planner
from agent.logs import configure_logging
from agent.rules import load_rules
from agent.warmup import warm_up
from sitl.agent_sim import colour_segmenter, fly_lockstep
from sitl.lockstep_flight import fly_scenario
from sitl.scenario import load_scenario, scenario_path

T = TypeVar("T")


def machine_ms(repeats: int = 5) -> float:
    """Median ms of a fixed workload (Python loops and a numpy matrix product), none of it
    our code: how fast this machine is running now."""
    a = np.random.default_rng(0).random((160, 160))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sum(i * i for i in range(100_000))
        for _ in range(20):
            a = np.tanh(a @ a / 160.0)
        times.append((time.perf_counter() - t0) * 1000)
    return round(statistics.median(times), 2)


def _after_collection(fly: Callable[..., T], *args: Any) -> T:
    """One flight, after the earlier flights' garbage is collected (as a campaign worker
    does before each trial): each flight is timed on its own."""
    gc.collect()
    return fly(*args)


def run(
    scenario: str = "paper", config: str = "config/agent.yaml", runs: int = 3
) -> dict[str, Any]:
    configure_logging("warning")
    cfg = load_config(config)
    rules = load_rules(cfg.rules_file)
    sc = load_scenario(scenario_path(scenario))
    before = machine_ms()
    t0 = time.perf_counter()
    seg = colour_segmenter(cfg)
    warm_up(cfg, rules, seg, lambda w: make_planner(cfg.planning.planner, w))
    kernel_load_s = time.perf_counter() - t0
    agent = [_after_collection(fly_lockstep, sc, cfg, rules) for _ in range(runs)]
    after = machine_ms()
    results = [_after_collection(fly_scenario, sc, cfg, rules) for _ in range(runs)]
    charged = fly_scenario(sc, cfg, rules, charge_compute=True)
    return {
        "scenario": scenario,
        "machine_ms": {"before": before, "after": after},
        "kernel_load_s": round(kernel_load_s, 3),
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
