"""What the agent believes about the ground (pure): the semantic grid fused from camera
frames and the active mode's cost map derived from it, with the view the STL signals read.

A mode switch discards the cost map and rebuilds it for the new mode from the same
semantic grid (the paper's procedure); the grid itself is kept, it is what was seen.
`view` is an immutable snapshot (cost map and semantic grid of one moment): the planner and
the re-screening read it while perception fuses the next frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Container

import numpy as np

from .config import AgentConfig, CameraConfig
from .mapping.camera_model import Intrinsics, Mount, Pose
from .mapping.costmap import CostParams, build_costmap, stop_sign_cells, update_costmap
from .mapping.grid import GridSpec, Window
from .mapping.projection import project_frame
from .mapping.raised import find_raised, hidden_behind, raised_observation, seen_at_height
from .mapping.semantic import SemanticGrid
from .mapping.view import BeliefView
from .rules import ModeRules, RuleSet

RAISED_RADIUS_M = 0.4  # the disc a raised object is mapped as (a stop sign's plate)


def camera_model(cfg: CameraConfig) -> tuple[Intrinsics, Mount]:
    intr = Intrinsics(
        cfg.width_px,
        cfg.height_px,
        cfg.fx_px,
        cfg.fy_px,
        cfg.cx_px if cfg.cx_px is not None else cfg.width_px / 2,
        cfg.cy_px if cfg.cy_px is not None else cfg.height_px / 2,
    )
    return intr, Mount(cfg.pitch_deg, cfg.forward_m, cfg.right_m, cfg.down_m)


def plan_margin_m(resolution_m: float) -> float:
    """Buffer beyond the rule's clearance the planner keeps: obstacle cells are resolution
    sized and the vehicle tracks its path to a few decimetres."""
    return 0.75 * resolution_m + 0.25


class WorldModel:
    def __init__(self, cfg: AgentConfig, rules: RuleSet, mode: str) -> None:
        self.cfg = cfg
        self.rules = rules
        self.labels = tuple(rules.labels)
        self.grid = GridSpec.square(
            cfg.map.size_m, cfg.map.resolution_m, cfg.map.origin_north_m, cfg.map.origin_east_m
        )
        self.sgrid = SemanticGrid(self.grid, self.labels, cfg.map.decay_per_s)
        self.raised_grids = {
            k: SemanticGrid(self.grid, (self.labels[k],), cfg.map.decay_per_s)
            for k in self._raised_labels()
        }
        self.intr, self.mount = camera_model(cfg.camera)
        self.frames = 0
        self.set_mode(mode)

    def _hidden(
        self, probs: np.ndarray, pose: Pose, skip: Container[int] = ()
    ) -> np.ndarray | None:
        """Pixels behind the near edge of a tall obstacle (`map.tall_obstacle_depth_m`); the
        labels in `skip` (the raised ones, zero on the ground) hide nothing."""
        tall = {
            self.labels.index(lab): d
            for lab, d in self.cfg.map.tall_obstacle_depth_m.items()
            if lab in self.labels and self.labels.index(lab) not in skip
        }
        out = None
        for k, depth in tall.items():
            h = hidden_behind(probs[..., k], depth, self.intr, self.mount, pose)
            out = h if out is None else out | h
        return out

    def _raised_labels(self) -> dict[int, float]:
        """Label index -> height of the raised labels this agent maps."""
        return {
            self.labels.index(lab): h
            for lab, h in self.cfg.map.raised_labels_m.items()
            if lab in self.labels
        }

    def params_for(self, mode: ModeRules) -> CostParams:
        p = CostParams.from_mode(
            mode, self.labels, self.rules.obstacle_labels, self.cfg.map.unknown_cost_per_m
        )
        extra = plan_margin_m(self.grid.resolution_m) + self.cfg.vehicle.position_error_m
        return dataclasses.replace(p, clearance_m=p.clearance_m + extra)

    def set_mode(self, mode: str) -> None:
        """Discard the cost map and rebuild it for `mode` from the semantic grid."""
        self.mode = self.rules.modes[mode]
        self.cmap = build_costmap(
            self.grid, self.sgrid.probs, self.sgrid.known, self.params_for(self.mode)
        )
        self.view = BeliefView(self.cmap, self.sgrid.snapshot())

    def observe(self, probs: np.ndarray, pose: Pose, t_s: float) -> Window:
        """Fuse one segmented frame taken at `pose`; returns the cells whose cost changed."""
        raised = self._raised_labels()
        found = {
            k: find_raised(probs[..., k], h, self.intr, self.mount, pose) for k, h in raised.items()
        }
        obs = project_frame(
            probs,
            self.intr,
            self.mount,
            pose,
            self.grid,
            self.cfg.map.max_range_m,
            hidden=self._hidden(probs, pose, skip=raised),
            zero_labels=tuple(raised),  # the ground itself is none of them
        )
        before = self._stop_cells(obs.window)
        win = self.sgrid.update(obs, t_s)
        if win.empty:
            return win
        for k, objs in found.items():
            # the raised label's own fusion, then its belief into the main grid's channel
            seen = seen_at_height(self.intr, self.mount, pose, raised[k], self.grid, win)
            rgrid = self.raised_grids[k]
            rgrid.update(raised_observation(win, objs, self.grid, RAISED_RADIUS_M, seen), t_s)
            self.sgrid.probs[win.slices][..., k] = rgrid.probs[win.slices][..., 0]
        self.cmap, dirty = update_costmap(self.cmap, self.sgrid.probs, self.sgrid.known, win)
        # only `win` changed: the same stop-sign cells there mean the same stop signs
        same = np.array_equal(before, self._stop_cells(win))
        self.view = BeliefView(
            self.cmap, self.sgrid.snapshot(), self.view.stop_signs if same else None
        )
        self.frames += 1
        return dirty

    def _stop_cells(self, win: Window) -> np.ndarray:
        sl = win.slices
        known = self.sgrid.weight[sl] > 0  # `known` of the window only, not the whole grid
        return stop_sign_cells(self.sgrid.probs[sl], known, self.labels)

    def snapshot(self) -> dict[str, np.ndarray]:
        """Arrays for the flight record (cost map, labels, what was seen)."""
        return {
            "cost": self.cmap.cost,
            "dist_o_m": self.cmap.dist_o_m.astype(np.float32),
            "known": self.sgrid.known,
            "label": np.where(self.sgrid.known, self.sgrid.probs.argmax(axis=2), -1).astype(
                np.int8
            ),
            "labels": np.array(self.labels),
            "origin_ne_m": np.array([self.grid.origin_n_m, self.grid.origin_e_m]),
            "resolution_m": np.array(self.grid.resolution_m),
            "mode": np.array(self.mode.name),
        }
