"""A scenario flown in lockstep: vehicle, camera and the agent's flight and perception code on
one simulated clock in one process.

The agent side is the production code: `Pilot` (estimator, tracker, shield, guards) on the
`Vehicle` protocol, and camera frames rendered from the vehicle's pose, segmented, projected
and fused into the semantic grid and the active mode's cost map. The route is the
straight line from start to goal, or (`prior_map`) the agent's planning round on the true
map. This is the pilot-and-perception harness of `python -m sitl lockstep` and `safenav bench
lockstep`; the full agent in lockstep is `sitl.agent_sim`.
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
from agent.mapping.costmap import CostMap
from agent.pilot import Pilot, PilotConfig
from agent.planning.route import RouteSettings, plan_route
from agent.planning.screening import ScreeningResult
from agent.planning.trajectory import parameterise
from agent.rules import RuleSet
from agent.service import make_segmenter
from agent.signals import SignalDeriver, params_for
from agent.stl import robustness
from agent.world_model import WorldModel

from .battery import BatteryParams
from .camera_stream import SimCamera
from .dynamics import DynamicsParams
from .inproc import InProcessVehicle
from .lockstep import run_lockstep
from .px4 import Fault, SimParams
from .scenario import AGENT_SIDE_FAULTS, Scenario
from .scenario import LABELS as SCENE_LABELS
from .world import Scene, TruthView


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
    rules: dict[str, float] = field(default_factory=dict)  # robustness on the flown trace
    screening: ScreeningResult | None = None

    @property
    def speedup(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf


def vehicle_params(sc: Scenario, seed: int) -> SimParams:
    """The simulated vehicle for a scenario flight (`sc.vehicle`: `px4_fit` is fitted to PX4
    SITL SIH, sitl/vehicle_fit.py)."""
    from .vehicle_fit import fitted

    p = SimParams(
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
            if f.kind not in AGENT_SIDE_FAULTS
        ],
    )
    return fitted(p) if sc.vehicle == "px4_fit" else p


def prior_map_route(
    scene: Scene, cfg: AgentConfig, rules: RuleSet, mode_name: str = "normal"
) -> tuple[np.ndarray, tuple[tuple[int, float], ...], ScreeningResult]:
    """Plan and screen the route on the scene's true map, as with a map known in advance:
    the agent's own planning round (`plan_route`) on a world model filled with the truth."""
    world = WorldModel(cfg, rules, mode_name)
    grid = world.grid
    ii, jj = np.mgrid[0 : grid.rows, 0 : grid.cols]
    north = grid.origin_n_m + (ii + 0.5) * grid.resolution_m
    east = grid.origin_e_m + (jj + 0.5) * grid.resolution_m
    si = np.floor((north - scene.spec.origin_n_m) / scene.spec.resolution_m).astype(int)
    sj = np.floor((east - scene.spec.origin_e_m) / scene.spec.resolution_m).astype(int)
    inside = (si >= 0) & (si < scene.spec.rows) & (sj >= 0) & (sj < scene.spec.cols)
    to_world = np.array([world.labels.index(lab) for lab in SCENE_LABELS])
    labels = np.zeros(grid.shape, int)
    labels[inside] = to_world[scene.labels[si[inside], sj[inside]]]
    world.sgrid.set_truth(labels)
    world.set_mode(mode_name)
    cost = world.cmap.cost.copy()
    cost[~inside] = np.inf  # never leave the world
    sc = scene.scenario
    settings = RouteSettings(
        speed_m_s=ShieldLimits(world.mode.speed_limit_kph).max_horizontal_m_s * 0.8,
        down_m=-sc.altitude_m,
        dt_s=cfg.rates.monitor_dt_s,
    )
    route = plan_route(
        cost,
        grid.resolution_m,
        (grid.origin_n_m, grid.origin_e_m),
        world.view,
        world.mode,
        sc.start_ne_m,
        sc.goal_ne_m,
        settings,
    )
    return route.path, route.stops, route.screening


def executed_robustness(
    out: LockstepResult, scene: Scene, rules: RuleSet, dt_s: float, mode_name: str = "normal"
) -> dict[str, float]:
    """Robustness of the mode's specs on the flown trace, from the ground truth."""
    pos = np.asarray(out.true_ne_m, float)
    if len(pos) < 3:
        return {}
    vel = np.gradient(pos, dt_s, axis=0)
    deriver = SignalDeriver(TruthView(scene), params_for(rules.modes[mode_name].stopped_kph))
    rows = [
        deriver.step(float(p[0]), float(p[1]), float(v[0]), float(v[1]))
        for p, v in zip(pos, vel, strict=True)
    ]
    sig = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    mode = rules.modes[mode_name]
    return {
        s.rule_id: float(robustness(s.formula, sig, dt_s)[0]) for s in (*mode.specs, *mode.soft)
    }


async def _fly(
    scene: Scene,
    cfg: AgentConfig,
    rules: RuleSet,
    seed: int,
    out: LockstepResult,
    route: tuple[np.ndarray, tuple[tuple[int, float], ...]] | None = None,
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
    world = WorldModel(cfg, rules, "normal")
    seg = make_segmenter(cfg)
    clock = LoopClock()
    shield = Shield(ShieldLimits(world.mode.speed_limit_kph))
    pilot = Pilot(veh, clock, shield, PilotConfig())

    async def perceive() -> None:
        period = 1.0 / cfg.rates.perception_hz
        while True:
            await asyncio.sleep(period)
            frame = camera.next_frame()
            if frame is None or -sim.state.pos_ned_m[2] < 1.0:
                continue
            world.observe(seg.segment(frame, world.labels), pose(), clock.now())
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
            path, stops = route or (np.array([sc.start_ne_m, sc.goal_ne_m], float), ())
            speed = shield.limits.max_horizontal_m_s * 0.8
            await pilot.fly(parameterise(path, speed, 0.5, -sc.altitude_m, stops=stops))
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
    out.costmap = world.cmap


def fly_scenario(
    sc: Scenario,
    cfg: AgentConfig,
    rules: RuleSet,
    seed: int | None = None,
    charge_compute: bool = False,
    prior_map: bool = False,
) -> LockstepResult:
    """Fly the scenario in lockstep. With `prior_map`, the route is planned and screened on
    the scene's true map first; otherwise it is the straight line start -> goal."""
    seed = sc.seed if seed is None else seed
    scene = Scene(sc, seed=seed)
    out = LockstepResult()
    route = None
    if prior_map:
        path, stops, res = prior_map_route(scene, cfg, rules)
        route = (path, stops)
        out.screening = res
    wall0 = time.perf_counter()
    _, out.sim_s, _, out.compute_charged_s = run_lockstep(
        _fly(scene, cfg, rules, seed, out, route), charge_compute
    )
    out.wall_s = time.perf_counter() - wall0
    out.rules = executed_robustness(out, scene, rules, cfg.rates.monitor_dt_s)
    return out
