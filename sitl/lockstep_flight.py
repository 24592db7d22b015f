"""A scenario flown in lockstep: vehicle, camera and the agent's flight and perception code on
one simulated clock in one process.

The agent side is the production code: `Pilot` (estimator, tracker, shield, guards) on the
`Vehicle` protocol, and camera frames rendered from the vehicle's pose, segmented, projected
and fused into the semantic grid and the active mode's cost map. Until the planner and the
runtime land (issues "Planner" and "The agent"), the route is the straight line from start
to goal; this module is what `safenav sim --lockstep` will build on.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field

import numpy as np

from agent.clock import LoopClock
from agent.config import AgentConfig
from agent.control import Shield, ShieldLimits
from agent.mapping.camera_model import Pose
from agent.mapping.costmap import CostMap, CostParams, build_costmap, update_costmap
from agent.mapping.grid import GridSpec
from agent.mapping.projection import project_frame
from agent.mapping.semantic import SemanticGrid
from agent.perception.color import ColorSegmenter
from agent.pilot import Pilot, PilotConfig
from agent.planning.trajectory import parameterise
from agent.rules import RuleSet

from .battery import BatteryParams
from .camera_stream import SimCamera
from .dynamics import DynamicsParams
from .inproc import InProcessVehicle
from .lockstep import run_lockstep
from .px4 import Fault, SimParams
from .scenario import Scenario
from .world import Scene

LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign")


@dataclass
class LockstepResult:
    t_s: list[float] = field(default_factory=list)
    true_ne_m: list[tuple[float, float]] = field(default_factory=list)
    est_ne_m: list[tuple[float, float]] = field(default_factory=list)
    true_dist_o_m: list[float] = field(default_factory=list)
    frames: int = 0
    sim_s: float = 0.0
    wall_s: float = 0.0
    costmap: CostMap | None = None
    reached_goal: bool = False
    compute_charged_s: float = 0.0

    @property
    def speedup(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf


def vehicle_params(sc: Scenario, seed: int) -> SimParams:
    return SimParams(
        seed=seed,
        dynamics=DynamicsParams(
            wind_north_m_s=sc.wind.north_m_s,
            wind_east_m_s=sc.wind.east_m_s,
            gust_m_s=sc.wind.gust_m_s,
            gust_period_s=sc.wind.gust_period_s,
        ),
        battery=BatteryParams(
            start_percent=sc.battery.start_percent,
            drain_factor=sc.battery.drain_factor,
            noise_percent=sc.battery.noise_percent,
        ),
        faults=[
            Fault(f.kind, f.start_s, f.duration_s, f.magnitude)
            for f in sc.faults
            if f.kind != "camera_dropout"
        ],
    )


async def _fly(
    scene: Scene, cfg: AgentConfig, rules: RuleSet, seed: int, out: LockstepResult
) -> None:
    sc = scene.scenario
    veh = InProcessVehicle(vehicle_params(sc, seed))
    await veh.connect()
    assert veh.sim is not None
    sim = veh.sim

    def pose() -> Pose:
        n, e, d = sim.state.pos_ned_m
        return Pose(n, e, d, sim.state.yaw_rad)

    camera = SimCamera(scene, cfg.camera, pose, lambda: sim.t_s, seed=seed)
    grid = GridSpec.square(
        cfg.map.size_m, cfg.map.resolution_m, cfg.map.origin_north_m, cfg.map.origin_east_m
    )
    sgrid = SemanticGrid(grid, LABELS, cfg.map.decay_per_s)
    mode = rules.modes["normal"]
    params = CostParams.from_mode(mode, LABELS, rules.obstacle_labels, cfg.map.unknown_cost_per_m)
    cmap = build_costmap(grid, sgrid.probs, sgrid.known, params)
    seg = ColorSegmenter()
    clock = LoopClock()
    shield = Shield(ShieldLimits(mode.speed_limit_kph))
    pilot = Pilot(veh, clock, shield, PilotConfig())

    async def perceive() -> None:
        nonlocal cmap
        period = 1.0 / cfg.rates.perception_hz
        while True:
            await asyncio.sleep(period)
            frame = camera.next_frame()
            if frame is None or -sim.state.pos_ned_m[2] < 1.0:
                continue
            probs = seg.segment(frame, LABELS)
            win = sgrid.update(
                project_frame(probs, camera.intr, camera.mount, pose(), grid), clock.now()
            )
            cmap, _ = update_costmap(cmap, sgrid.probs, sgrid.known, win)
            out.frames += 1

    async def record() -> None:
        while True:
            await asyncio.sleep(cfg.rates.monitor_dt_s)
            n, e, _ = sim.state.pos_ned_m
            out.t_s.append(clock.now())
            out.true_ne_m.append((n, e))
            out.true_dist_o_m.append(scene.dist_o_m(n, e))
            if pilot.estimator.ready:
                est = pilot.estimate()
                out.est_ne_m.append(est.pos_ned_m[:2])

    tasks = [
        asyncio.create_task(perceive(), name="perception"),
        asyncio.create_task(record(), name="recorder"),
    ]
    try:
        async with pilot:
            await pilot.start(sc.altitude_m)
            path = np.array([sc.start_ne_m, sc.goal_ne_m], float)
            speed = shield.limits.max_horizontal_m_s * 0.8
            await pilot.fly(parameterise(path, speed, 0.5, -sc.altitude_m))
            end = pilot.estimate().pos_ned_m
            out.reached_goal = math.dist(end[:2], sc.goal_ne_m) < 1.0
            await pilot.land()
            while sim.armed:
                await asyncio.sleep(0.5)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await veh.close()
    out.costmap = cmap


def fly_scenario(
    sc: Scenario,
    cfg: AgentConfig,
    rules: RuleSet,
    seed: int | None = None,
    charge_compute: bool = False,
) -> LockstepResult:
    seed = sc.seed if seed is None else seed
    scene = Scene(sc, seed=seed)
    out = LockstepResult()
    wall0 = time.perf_counter()
    _, out.sim_s, _, out.compute_charged_s = run_lockstep(
        _fly(scene, cfg, rules, seed, out), charge_compute
    )
    out.wall_s = time.perf_counter() - wall0
    return out
