"""Compile (or load from numba's cache) every kernel the agent runs in flight, before it
takes off, by running its per-frame, monitoring and planning pipeline once on a throwaway
map.

Why. The kernels are compiled on their first call (`cache=True` keeps them on disk next to
the source, or under `NUMBA_CACHE_DIR`). In a fresh checkout, or an install the service
cannot write to, the first camera frame in the air compiled the perception and mapping
kernels: a real-PX4 flight's control loop stalled 5.8 s just after its first plan, the
adapter's watchdog put PX4 in HOLD, and the agent stopped there (a ninth-stop bench flight,
2026-12-22). Paid here, the same compilation delays the start, never a flight.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .assurance import MonitorParams, RuleMonitors
from .config import AgentConfig
from .control import ShieldLimits
from .flight import ROUTE_SPEED_OF_CAP
from .logs import get_logger
from .mapping.camera_model import Pose
from .perception.segmenter import Segmenter
from .planning.problem import Planner, PlanningError
from .planning.route import RouteSettings, plan_route
from .planning.trajectory import parameterise
from .rules import RuleSet
from .signals import SignalDeriver, params_for, signals_along
from .world_model import WorldModel

log = get_logger("warmup")

_done: set[tuple[type, str]] = set()  # (segmenter type, planner) warmed in this process


def _frame(cfg: AgentConfig) -> np.ndarray:
    """A camera frame of the configured size with some texture (noise and bands)."""
    h, w = cfg.camera.height_px, cfg.camera.width_px
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    img[: h // 3] = (40, 150, 60)  # grass-ish rows, BGR
    img[h // 3 : h // 2] = (150, 153, 149)  # pavement-ish rows
    return img


def _painted(probs: np.ndarray) -> np.ndarray:
    """The segmenter's output with a confident blob of every label in it, so the mapping's
    branches for each (obstacles, raised objects such as stop signs) run too."""
    p = probs.copy()
    h, w, k = p.shape
    for c in range(k):
        r0, c0 = h // 2 + (c % 2) * h // 8, (c * w) // max(k, 1)
        blob = (slice(r0, r0 + max(2, h // 10)), slice(c0, c0 + max(2, w // (2 * k))))
        p[blob] = 0.02
        p[blob + (c,)] = 0.95
    return p


def warm_up(
    cfg: AgentConfig,
    rules: RuleSet,
    segmenter: Segmenter | None,
    make_planner: Callable[[WorldModel], Planner],
) -> float:
    """Run the flight's pipeline once on a throwaway map (and a throwaway planner: the
    flight's own keeps its tree between plans); returns the seconds it took. Once per kind
    of segmenter and planner in a process: a campaign worker's later flights skip it."""
    while hasattr(segmenter, "inner"):  # a harness's wrapper (scoring, fault injection)
        segmenter = getattr(segmenter, "inner")  # noqa: B009
    key = (type(segmenter), cfg.planning.planner)
    if key in _done:
        return 0.0
    t0 = time.perf_counter()
    for name, mode in rules.modes.items():
        world = WorldModel(cfg, rules, name)
        planner = make_planner(world)  # the tree planner's warms its own kernels
        g = world.grid
        n0 = g.origin_n_m + g.rows * g.resolution_m / 2
        e0 = g.origin_e_m + g.cols * g.resolution_m / 2
        alt = cfg.vehicle.takeoff_altitude_m
        if segmenter is not None:
            probs = segmenter.segment(_frame(cfg), world.labels)
            for k, (dn, yaw) in enumerate(((0.0, 0.0), (0.6, 0.3))):
                painted = _painted(probs)
                painted.setflags(write=k == 0)  # both: frames arrive writable or read-only
                world.observe(painted, Pose(n0 + dn, e0, -alt, yaw), float(k))
        view = world.view
        # point and batch queries over the seen footprint (ahead of the camera) and beyond
        qn, qe = (a.ravel() for a in np.meshgrid(n0 + np.arange(-2.0, 14.0, 0.7),
                                                   e0 + np.arange(-7.0, 7.0, 0.7)))  # fmt: skip
        for lab in world.labels:
            for n, e in zip(qn, qe, strict=True):
                view.label_probability(lab, float(n), float(e))
            view.label_probability_many(lab, qn, qe)
        for n, e in zip(qn, qe, strict=True):
            view.dist_o_m(float(n), float(e))
            view.seen(float(n), float(e))
        view.dist_o_m_many(qn, qe)
        view.seen_many(qn, qe)
        sp = params_for(mode.stopped_kph)
        deriver = SignalDeriver(view, sp)
        monitors = RuleMonitors(
            mode, MonitorParams(cfg.rates.monitor_dt_s, 0.0, rules.signal_ranges)
        )
        for k in range(3):
            monitors.update(deriver.step(n0 + 0.1 * k, e0, 0.5, 0.0))
        monitors.finish()
        limits = ShieldLimits.for_vehicle(mode.speed_limit_kph, cfg.vehicle.speed_error_fraction)
        speed = limits.max_horizontal_m_s * ROUTE_SPEED_OF_CAP
        settings = RouteSettings(speed, -alt, dt_s=cfg.rates.monitor_dt_s)
        cm = world.cmap
        origin = (cm.spec.origin_n_m, cm.spec.origin_e_m)
        goal = (n0 + 12.0, e0 + 3.0)
        try:
            plan_route(cm.cost, cm.spec.resolution_m, origin, view, mode, (n0, e0), goal,
                       settings, planner=planner)  # fmt: skip
        except PlanningError as e:  # a throwaway map may have no route: the kernels ran
            log.debug("warm-up plan failed", error=str(e))
        traj = parameterise(np.array([(n0, e0), goal]), settings.speed_m_s, 0.5, -alt)
        signals_along(traj, view, params_for(mode.stopped_kph, optimistic=True))
    _done.add(key)
    took = time.perf_counter() - t0
    log.info("kernels warmed up", seconds=round(took, 2))
    return took
