"""Scenes: the world-fixed semantic raster (ground truth), its appearance (textured colours
with lighting noise, tree crowns with shadows, red octagonal stop signs, water) and the exact
ground truth T&E compares the agent's beliefs with. Reproducible for a seed."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from agent.mapping.grid import GridSpec
from agent.perception.palette import DEFAULT_PALETTE

from .scenario import LABELS, Patch, Scenario


@dataclass(frozen=True)
class TreeDisc:
    north_m: float
    east_m: float
    radius_m: float


class Scene:
    def __init__(self, sc: Scenario, seed: int | None = None) -> None:
        self.scenario = sc
        self.seed = sc.seed if seed is None else seed
        w = sc.world
        self.spec = GridSpec(
            w.origin_ne_m[0],
            w.origin_ne_m[1],
            w.resolution_m,
            int(round(w.size_ne_m[0] / w.resolution_m)),
            int(round(w.size_ne_m[1] / w.resolution_m)),
        )
        rng = np.random.default_rng(self.seed)
        ii, jj = np.mgrid[0 : self.spec.rows, 0 : self.spec.cols]
        self._north = self.spec.origin_n_m + (ii + 0.5) * w.resolution_m
        self._east = self.spec.origin_e_m + (jj + 0.5) * w.resolution_m
        self.labels = np.full(self.spec.shape, LABELS.index(sc.terrain.base), np.uint8)
        for p in sc.terrain.patches:
            self.labels[self._patch_mask(p)] = LABELS.index(p.label)
        self.trees = [TreeDisc(t.ne_m[0], t.ne_m[1], t.radius_m) for t in sc.trees]
        self.trees += self._random_trees(rng)
        self.stop_signs = [(s.ne_m[0], s.ne_m[1]) for s in sc.stop_signs]
        ground = self.labels.copy()  # the ground under the crowns, for shadows
        self.ground_labels = ground  # the terrain alone (the ray-cast renderer's ground)
        for t in self.trees:
            win = self._window(t.north_m, t.east_m, t.radius_m)
            n, e = self._north[win], self._east[win]
            self.labels[win][np.hypot(n - t.north_m, e - t.east_m) < t.radius_m] = 2
        for n, e in self.stop_signs:
            win = self._window(n, e, 0.5)
            self.labels[win][self._octagon(self._north[win], self._east[win], n, e, 0.5)] = (
                LABELS.index("stop_sign")
            )
        self._paint_rng = rng  # the appearance is painted on first use, with what is left
        water = self.labels == LABELS.index("water")
        self._water_dist = (
            cv2.distanceTransform((~water).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            * w.resolution_m
            if water.any()
            else None
        )
        del self._north, self._east

    # -- construction ----------------------------------------------------------------------
    def _patch_mask(self, p: Patch) -> np.ndarray:
        n, e = self._north, self._east
        if p.kind == "rect":
            assert p.min_ne_m is not None and p.max_ne_m is not None
            (n0, e0), (n1, e1) = p.min_ne_m, p.max_ne_m
            return (n >= n0) & (n <= n1) & (e >= e0) & (e <= e1)
        if p.kind == "disc":
            assert p.centre_ne_m is not None and p.radius_m is not None
            (cn, ce), r = p.centre_ne_m, p.radius_m
            return np.hypot(n - cn, e - ce) <= r
        assert p.from_ne_m is not None and p.to_ne_m is not None and p.width_m is not None
        (an, ae), (bn, be), wd = p.from_ne_m, p.to_ne_m, p.width_m
        dn, de = bn - an, be - ae
        length2 = max(dn * dn + de * de, 1e-12)
        t = np.clip(((n - an) * dn + (e - ae) * de) / length2, 0, 1)
        return np.asarray(np.hypot(n - (an + t * dn), e - (ae + t * de)) <= wd / 2)

    @functools.cached_property
    def appearance(self) -> np.ndarray:
        """The top-down colour raster (the warp renderer's world): painted on first use, as
        only the warp renderer and the frames tool need it."""
        return self._paint(self.ground_labels, self._paint_rng)

    def _window(self, n: float, e: float, r: float) -> tuple[slice, slice]:
        """The grid cells whose centres can lie within `r` of (n, e) (a cell's margin
        round it): an object's mask is computed there, the same cells as on the grid."""
        sp = self.spec
        i0 = max(int(math.floor((n - r - sp.origin_n_m) / sp.resolution_m)) - 1, 0)
        i1 = min(int(math.ceil((n + r - sp.origin_n_m) / sp.resolution_m)) + 2, sp.rows)
        j0 = max(int(math.floor((e - r - sp.origin_e_m) / sp.resolution_m)) - 1, 0)
        j1 = min(int(math.ceil((e + r - sp.origin_e_m) / sp.resolution_m)) + 2, sp.cols)
        return slice(i0, max(i0, i1)), slice(j0, max(j0, j1))

    @staticmethod
    def _octagon(north: np.ndarray, east: np.ndarray, n: float, e: float, r: float) -> np.ndarray:
        ang = np.arctan2(east - e, north - n)
        dist = np.hypot(north - n, east - e)
        # distance to the edge of a regular octagon of circumradius r at each bearing
        sector = np.mod(ang, math.pi / 4) - math.pi / 8
        return dist <= r * math.cos(math.pi / 8) / np.cos(sector)

    def _random_trees(self, rng: np.random.Generator) -> list[TreeDisc]:
        rt = self.scenario.random_trees
        if rt is None:
            return []
        keep = [
            self.scenario.start_ne_m,
            self.scenario.goal_ne_m,
            *[s.ne_m for s in self.scenario.stop_signs],
        ]
        out: list[TreeDisc] = []
        tries = 0
        while len(out) < rt.count and tries < rt.count * 50:
            tries += 1
            n = rng.uniform(rt.min_ne_m[0], rt.max_ne_m[0])
            e = rng.uniform(rt.min_ne_m[1], rt.max_ne_m[1])
            r = rng.uniform(*rt.radius_m)
            if any(math.dist((n, e), k) < r + rt.keep_clear_m for k in keep):
                continue
            if any(math.hypot(n - t.north_m, e - t.east_m) < r + t.radius_m + 0.5 for t in out):
                continue
            out.append(TreeDisc(n, e, r))
        return out

    def _paint(self, ground: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        res = self.scenario.world.resolution_m
        img = np.zeros((*self.spec.shape, 3), np.float32)
        for k, lab in enumerate(LABELS):
            img[ground == k] = DEFAULT_PALETTE[lab].bgr
        # tree shadows (offset towards the south-east), then crowns, then signs on top
        shadow = np.zeros(self.spec.shape, np.uint8)
        off = int(round(0.4 / res))
        for t in self.trees:
            i, j = self.spec.cell_of(t.north_m, t.east_m)
            cv2.circle(shadow, (j + off, i - off), int(t.radius_m / res), 1, -1)
        img[shadow > 0] *= 0.6
        crown = self.labels == 2
        img[crown] = DEFAULT_PALETTE["tree"].bgr
        img[self.labels == 4] = DEFAULT_PALETTE["stop_sign"].bgr
        # texture and lighting: fine noise plus a slow brightness field
        img += rng.normal(0, 6.0, img.shape).astype(np.float32)
        noise = np.asarray(rng.normal(0, 1, self.spec.shape), np.float32)
        light = np.asarray(cv2.GaussianBlur(noise, (0, 0), max(1.0, 3.0 / res)), np.float32)
        light = light * np.float32(0.08 / max(float(np.abs(light).max()), 1e-6))
        img *= (1.0 + light)[:, :, None]
        return np.clip(img, 0, 255).astype(np.uint8)

    # -- ground truth ----------------------------------------------------------------------
    def label_at(self, north_m: float, east_m: float) -> str:
        i, j = self.spec.cell_of(north_m, east_m)
        if not (0 <= i < self.spec.rows and 0 <= j < self.spec.cols):
            return "outside"
        return LABELS[int(self.labels[i, j])]

    def dist_o_m(self, north_m: float, east_m: float) -> float:
        """Exact distance from the point to the nearest obstacle edge (trees are discs)."""
        d = min(
            (math.hypot(north_m - t.north_m, east_m - t.east_m) - t.radius_m for t in self.trees),
            default=math.inf,
        )
        if self._water_dist is not None:
            i, j = self.spec.cell_of(north_m, east_m)
            i = min(max(i, 0), self.spec.rows - 1)
            j = min(max(j, 0), self.spec.cols - 1)
            d = min(d, float(self._water_dist[i, j]))
        return max(0.0, d)

    def truth_on(self, spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
        """The true label index (into LABELS; -1 outside the world) and the true distance
        to the nearest obstacle edge at each cell centre of another grid (the agent's)."""
        ii, jj = np.mgrid[0 : spec.rows, 0 : spec.cols]
        north = spec.origin_n_m + (ii + 0.5) * spec.resolution_m
        east = spec.origin_e_m + (jj + 0.5) * spec.resolution_m
        r = self.spec.resolution_m
        si = np.floor((north - self.spec.origin_n_m) / r).astype(int)
        sj = np.floor((east - self.spec.origin_e_m) / r).astype(int)
        inside = (si >= 0) & (si < self.spec.rows) & (sj >= 0) & (sj < self.spec.cols)
        ci, cj = np.clip(si, 0, self.spec.rows - 1), np.clip(sj, 0, self.spec.cols - 1)
        labels = np.where(inside, self.labels[ci, cj].astype(int), -1)
        dist = np.full(spec.shape, np.inf)
        for t in self.trees:
            dist = np.minimum(dist, np.hypot(north - t.north_m, east - t.east_m) - t.radius_m)
        if self._water_dist is not None:
            dist = np.minimum(dist, np.where(inside, self._water_dist[ci, cj], np.inf))
        return labels, np.maximum(dist, 0.0)

    def stop_sign_distance_m(self, north_m: float, east_m: float) -> float:
        return min(
            (math.hypot(north_m - n, east_m - e) for n, e in self.stop_signs), default=math.inf
        )


class TruthView:
    """The scene's ground truth as the map view the agent's signals read (for T&E)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene

    def dist_o_m(self, north_m: float, east_m: float) -> float:
        return self.scene.dist_o_m(north_m, east_m)

    def label_probability(self, label: str, north_m: float, east_m: float) -> float:
        return 1.0 if self.scene.label_at(north_m, east_m) == label else 0.0

    @property
    def stop_signs(self) -> list[tuple[float, float]]:
        return self.scene.stop_signs
