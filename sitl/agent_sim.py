"""The full agent (`agent.runtime.Agent`) flying a scenario against the simulated vehicle
and camera: in lockstep (one process, simulated clock, `InProcessVehicle`) or in real time
(the simulated PX4 as its own process on UDP, the agent through real MAVSDK).

This is what `safenav sim` runs; the flight record it writes is the T&E input.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.config import AgentConfig
from agent.evaluation.perception import SegmentationScore, map_accuracy
from agent.logs import get_logger
from agent.mapping.camera_model import Pose
from agent.perception.segmenter import Segmenter
from agent.rules import RuleSet
from agent.runtime import Agent, Outcome, RuntimeOptions
from agent.service import make_segmenter

from .camera_stream import SimCamera
from .inproc import InProcessVehicle
from .lockstep import run_lockstep
from .lockstep_flight import vehicle_params
from .px4 import SimPX4
from .raycast import RAY_LABELS
from .scenario import LABELS, Scenario
from .world import Scene, TruthView

log = get_logger("sim")


class SimFrameFeed:
    """Frames rendered from the simulated vehicle's true pose, one per period."""

    def __init__(self, camera: SimCamera) -> None:
        self.camera = camera

    async def next(
        self, timeout_s: float, wanted: Callable[[], bool] = lambda: True
    ) -> tuple[float, np.ndarray] | None:
        await asyncio.sleep(timeout_s)
        img = self.camera.next_frame(wanted())
        if img is None:
            return None
        return asyncio.get_running_loop().time(), img


class ScoredSegmenter:
    """The agent's segmenter, scored on every frame the ray-cast camera rendered against
    that frame's truth labels (per-label IoU over the flight).

    The score is T&E, not the agent: each frame's counts are added on a worker thread (a
    compiled pass without the GIL) while the flight goes on, in frame order; the sums are
    integers, so the score is the same as inline. A scoring error surfaces when the score
    is read, not as a perception failure of the flight. `close()` when the flight ends."""

    def __init__(self, inner: Segmenter, camera: SimCamera) -> None:
        self.inner = inner
        self.name = inner.name
        self.camera = camera
        self._score: SegmentationScore | None = None
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="score")
        self._pending: list[concurrent.futures.Future[None]] = []

    def segment(self, image: np.ndarray, labels: tuple[str, ...]) -> np.ndarray:
        probs = self.inner.segment(image, labels)
        truth = self.camera.truth_of(image)
        if truth is not None:
            if self._score is None or self._score.labels != tuple(labels):
                self._wait()
                self._score = SegmentationScore(tuple(labels))
            probs.flags.writeable = False  # read on the worker: the agent must not write it
            self._pending.append(self._pool.submit(self._score.add, probs, truth, RAY_LABELS))
            if len(self._pending) > 64:  # finished ones: dropped, a failure kept to report
                self._pending = [f for f in self._pending if not f.done() or f.exception()]
        return probs

    def warm_up(self) -> None:
        """Compile the scorer's kernel now (on the read-only frames it is handed in flight),
        and the camera's renderer: the harness's compilation must not stall the agent's
        loop aloft either (`agent.warmup`)."""
        self.camera.warm_up()
        labels = tuple(RAY_LABELS)
        probs = np.zeros((4, 4, len(labels)), np.float32)
        probs.flags.writeable = False
        SegmentationScore(labels).add(probs, np.zeros((4, 4), np.uint8), labels)

    def _wait(self) -> None:
        pending, self._pending = self._pending, []
        for f in pending:
            f.result()  # re-raises a scoring error

    @property
    def score(self) -> SegmentationScore | None:
        """The flight's score so far, once every frame handed in is counted."""
        self._wait()
        return self._score

    def close(self) -> None:
        self._pool.shutdown(wait=True)


def perception_accuracy(
    agent: Agent, scene: Scene, seg: ScoredSegmenter, rules: RuleSet
) -> dict[str, Any]:
    """What `perception.json` holds: the segmenter, its per-label IoU against the rendered
    truth, and the final fused map against the scene's true map."""
    world = agent.world
    grid = world.sgrid
    belief = np.where(grid.known, grid.probs.argmax(axis=2), -1)
    truth, dist = scene.truth_on(world.grid)
    res = world.grid.resolution_m
    trees = [
        (
            (t.north_m - world.grid.origin_n_m) / res - 0.5,
            (t.east_m - world.grid.origin_e_m) / res - 0.5,
            t.radius_m / res,
        )
        for t in scene.trees
    ]
    clearance = world.mode.clearance_m  # the final mode's rule, as its cost map holds it
    score = seg.score
    return {
        "segmenter": seg.name,
        "renderer": scene.scenario.camera.renderer,
        "segmentation": None if score is None else {"frames": score.frames, "iou": score.iou()},
        "map": {
            "clearance_m": clearance,
            **map_accuracy(
                belief,
                grid.known,
                world.labels,
                truth,
                LABELS,
                tuple(rules.obstacle_labels),
                dist,
                clearance,
                res,
                world.cmap.lethal,
                trees,
            ),
        },
    }


def write_perception(
    record_dir: Path, agent: Agent, scene: Scene, seg: ScoredSegmenter, rules: RuleSet
) -> None:
    """`perception.json` in the record; a folder that cannot be written (the record sink
    already reported it) or a failing measurement is logged, never raised into the run."""
    try:
        acc = perception_accuracy(agent, scene, seg, rules)
        (record_dir / "perception.json").write_text(json.dumps(acc, indent=2))
    except (OSError, ValueError, RuntimeError) as e:
        log.warning("perception accuracy not written", error=f"{type(e).__name__}: {e}")


class CrashingSegmenter:
    """The harness's `perception_crash` fault: the segmenter raises in the scenario's windows
    (a model that fails on every frame), otherwise the real one segments."""

    def __init__(self, inner: Segmenter, windows: list[tuple[float, float]]) -> None:
        self.inner = inner
        self.name = f"{inner.name} (crashing)"
        self.windows = windows
        self.crashes = 0

    def segment(self, image: np.ndarray, labels: tuple[str, ...]) -> np.ndarray:
        t = asyncio.get_running_loop().time()
        if any(a <= t < b for a, b in self.windows):
            self.crashes += 1
            raise RuntimeError("injected perception crash")
        return self.inner.segment(image, labels)


@dataclass
class SimRun:
    outcome: Outcome
    sim_s: float
    wall_s: float
    compute_charged_s: float
    record_dir: Path | None
    agent: Agent | None = None


def _true_state(sim: SimPX4) -> Callable[[], tuple[float, float, float, float, float, float]]:
    def f() -> tuple[float, float, float, float, float, float]:
        n, e, d = sim.state.pos_ned_m
        vn, ve, vd = sim.state.ground_vel_ned_m_s
        return (n, e, d, vn, ve, vd)

    return f


def _sim_pose(sim: SimPX4) -> Callable[[], Pose]:
    def f() -> Pose:
        n, e, d = sim.state.pos_ned_m
        return Pose(n, e, d, sim.state.yaw_rad)

    return f


def fit_map(cfg: AgentConfig, sc: Scenario, margin_m: float = 10.0) -> AgentConfig:
    """The agent's map covering the scenario's world plus a margin (a sim run flies where
    the scenario is; on a real vehicle the operator sizes `map` for the mission)."""
    (hn, he), (on, oe) = sc.world.size_ne_m, sc.world.origin_ne_m
    size = max(hn, he) + 2 * margin_m
    m = cfg.map.model_copy(
        update={
            "size_m": size,
            "origin_north_m": on + hn / 2 - size / 2,
            "origin_east_m": oe + he / 2 - size / 2,
        }
    )
    return cfg.model_copy(update={"map": m})


_COLOUR_SEGMENTERS: dict[tuple[Path | None, int | None], Segmenter] = {}


def colour_segmenter(cfg: AgentConfig) -> Segmenter:
    """The configured segmenter; the colour one made once per process and palette file (by
    its modification time: `calibrate` rewrites it with its histogram), so a campaign worker
    reads the palette and builds its lookup table once, not for every flight (it keeps no
    state between frames). Others: made anew."""
    if cfg.segmenter.backend != "color":
        return make_segmenter(cfg)
    palette = cfg.segmenter.palette
    try:
        stamp = Path(palette).stat().st_mtime_ns if palette is not None else None
    except OSError:  # make_segmenter names the missing file
        return make_segmenter(cfg)
    key = (palette, stamp)
    if key not in _COLOUR_SEGMENTERS:
        _COLOUR_SEGMENTERS.clear()
        _COLOUR_SEGMENTERS[key] = make_segmenter(cfg)
    return _COLOUR_SEGMENTERS[key]


async def fly_agent(
    sc: Scenario,
    cfg: AgentConfig,
    rules: RuleSet,
    seed: int,
    record_dir: Path | None,
    segmenter: Segmenter | None = None,
    options: RuntimeOptions | None = None,
    setup: Callable[[Agent, InProcessVehicle], None] | None = None,
) -> tuple[Outcome, Agent]:
    """One flight in the running (lockstep) loop with the in-process vehicle."""
    scene = Scene(sc, seed=seed)
    cfg = fit_map(cfg, sc)
    if sc.vehicle == "px4_fit":  # the agent as configured for PX4
        from .px4_sih import px4_agent_config

        cfg = px4_agent_config(cfg)
    veh = InProcessVehicle(vehicle_params(sc, seed))
    await veh.connect()
    assert veh.sim is not None
    sim = veh.sim
    camera = SimCamera(scene, cfg.camera, _sim_pose(sim), lambda: sim.t_s, seed=seed)
    meta: dict[str, Any] = {
        "scenario": sc.name,
        "seed": seed,
        "simulated": True,
        "start_ne_m": sc.start_ne_m,
        "truth": {
            "trees": [(t.north_m, t.east_m, t.radius_m) for t in scene.trees],
            "stop_signs": [(s.ne_m[0], s.ne_m[1]) for s in sc.stop_signs],
        },
    }
    crashes = [
        (f.start_s, f.start_s + f.duration_s) for f in sc.faults if f.kind == "perception_crash"
    ]
    scored = ScoredSegmenter(segmenter or colour_segmenter(cfg), camera)
    scored.warm_up()
    seg: Segmenter = scored
    if crashes:
        seg = CrashingSegmenter(seg, crashes)
    agent = Agent(
        cfg,
        rules,
        veh,
        SimFrameFeed(camera),
        seg,
        sc.goal_ne_m,
        record_dir=record_dir,
        options=options or RuntimeOptions(offload=False),
        truth=TruthView(scene),
        true_state=_true_state(sim),
        meta=meta,
    )
    if setup is not None:
        setup(agent, veh)
    try:
        async with agent:
            outcome = await agent.run()  # the mission waits until PX4 has landed and disarmed
        if record_dir is not None:
            write_perception(record_dir, agent, scene, scored, rules)
    finally:
        scored.close()
    return outcome, agent


def fly_lockstep(
    sc: Scenario,
    cfg: AgentConfig,
    rules: RuleSet,
    seed: int | None = None,
    record_dir: Path | None = None,
    charge_compute: bool = False,
    segmenter: Segmenter | None = None,
    setup: Callable[[Agent, InProcessVehicle], None] | None = None,
) -> SimRun:
    """Fly the scenario in lockstep. Deterministic by default (the agent runs inline, so
    compute takes no simulated time and a seed gives the same record on any machine); with
    `charge_compute` the agent's measured compute time counts as simulated time (latencies
    as on this CPU, and the record then depends on how busy the machine is)."""
    seed = sc.seed if seed is None else seed
    wall0 = time.perf_counter()
    (outcome, agent), sim_s, _, charged = run_lockstep(
        fly_agent(sc, cfg, rules, seed, record_dir, segmenter, setup=setup), charge_compute
    )
    return SimRun(outcome, sim_s, time.perf_counter() - wall0, charged, record_dir, agent)
