"""Runtime and T&E benchmarks: mode-switch latency (lockstep with compute charged, and real
time through MAVSDK), recorder overhead per sample, report time, campaign throughput."""

from __future__ import annotations

import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def recorder_overhead(samples: int = 100_000, columns: int = 45) -> dict[str, float]:
    from agent.evaluation import Recorder

    cols = ["t_s", "mode", "phase"] + [f"c{k}" for k in range(columns - 3)]
    row = list(np.random.default_rng(0).normal(size=columns))
    with tempfile.TemporaryDirectory() as d:
        rec = Recorder(d, cols, {"mode": ("a", "b"), "phase": ("x",)}, 0.1)
        t0 = time.perf_counter()
        for k in range(samples):
            row[0] = k * 0.1
            rec.sample(row[0], row)
        dt = time.perf_counter() - t0
        rec.close()
        # reference: one flushed JSON line per sample (what a logging-based recorder does)
        import json

        with open(Path(d) / "ref.jsonl", "w") as f:
            t1 = time.perf_counter()
            for k in range(samples):
                row[0] = k * 0.1
                f.write(json.dumps(dict(zip(cols, row, strict=True))) + "\n")
                f.flush()
            ref = time.perf_counter() - t1
    return {
        "recorder_us_per_sample": dt / samples * 1e6,
        "jsonl_us_per_sample": ref / samples * 1e6,
        "recorder_speedup_vs_jsonl": ref / dt,
        "recorder_columns": columns,
    }


def switch_latency_lockstep(seeds: list[int], scenario: str = "paper") -> dict[str, Any]:
    from agent.config import load_config
    from agent.evaluation import load_record
    from agent.evaluation.report import write_report
    from agent.logs import configure_logging
    from agent.rules import load_rules
    from sitl.agent_sim import fly_lockstep
    from sitl.scenario import load_scenario, scenario_path

    configure_logging("error")
    cfg = load_config("config/agent.yaml")
    rules = load_rules(cfg.rules_file)
    sc = load_scenario(scenario_path(scenario))
    lat, wall, sim = [], [], []
    report_s = []
    for s in seeds:
        with tempfile.TemporaryDirectory() as d:
            run = fly_lockstep(sc, cfg, rules, seed=s, record_dir=Path(d), charge_compute=True)
            lat += [m["latency_s"] for m in run.outcome.mode_switches if m["latency_s"]]
            wall.append(run.wall_s)
            sim.append(run.sim_s)
            t0 = time.perf_counter()
            write_report(load_record(d), rules)
            report_s.append(time.perf_counter() - t0)
    return {
        "lockstep_switch_latency_s_median": statistics.median(lat),
        "lockstep_switch_latency_s_max": max(lat),
        "lockstep_flights": len(seeds),
        "lockstep_speedup": sum(sim) / sum(wall),
        "report_s_median": statistics.median(report_s),
    }


def switch_latency_realtime(scenario: str = "paper") -> dict[str, Any]:
    from agent.config import load_config
    from agent.logs import configure_logging
    from agent.rules import load_rules
    from sitl.realtime import fly_realtime
    from sitl.scenario import load_scenario, scenario_path

    configure_logging("error")
    cfg = load_config("config/agent.yaml")
    rules = load_rules(cfg.rules_file)
    with tempfile.TemporaryDirectory() as d:
        out = fly_realtime(load_scenario(scenario_path(scenario)), cfg, rules, Path(d), scenario)
    lat = [m["latency_s"] for m in out.mode_switches if m["latency_s"] is not None]
    iv = out.setpoint_interval_ms
    return {
        "realtime_switch_latency_s": lat[0] if lat else None,
        "realtime_goal": out.goal_reached,
        # the full agent flying the scenario: every setpoint interval in offboard
        "realtime_setpoint_interval_ms_p50": iv.get("p50"),
        "realtime_setpoint_interval_ms_p99": iv.get("p99"),
        "realtime_setpoint_interval_ms_max": iv.get("max"),
        "realtime_setpoints": iv.get("n"),
    }


def campaign_throughput(
    trials: int = 4, workers: int = 2, scenario: str = "paper"
) -> dict[str, Any]:
    from agent.evaluation.campaign import plan_trials, run_campaign

    with tempfile.TemporaryDirectory() as d:
        ts = plan_trials(scenario, list(range(trials)), ["config/agent.yaml"], Path(d))
        t0 = time.perf_counter()
        run_campaign(ts, workers=workers, progress=lambda *a: None)
        dt = time.perf_counter() - t0
    return {
        "campaign_trials_per_min": trials / dt * 60,
        "campaign_workers": workers,
        "campaign_scenario": scenario,
    }


def run(seeds: int = 5, realtime: bool = True) -> dict[str, Any]:
    res: dict[str, Any] = {
        "machine": f"{platform.machine()} {platform.processor()}".strip(),
        "date": time.strftime("%Y-%m-%d"),
    }
    res.update(recorder_overhead())
    res.update(switch_latency_lockstep(list(range(seeds))))
    res.update(campaign_throughput())
    if realtime:
        res.update(switch_latency_realtime())
    return res
