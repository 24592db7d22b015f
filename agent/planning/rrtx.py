"""RRT-X (Otte & Frazzoli 2016) over the cost map: a goal-rooted graph whose nodes keep a
cost-to-goal `g` and a look-ahead `lmc`, a priority queue of inconsistent nodes, rewiring
cascades, and orphaning when edges become lethal. A cost-map update arrives as a dirty window;
only edges crossing changed cells are re-evaluated (a spatial index from cells to edges).

The world is seen through the `Problem` (validity: lethal cells; objective: the exact line
integral of the cost per metre). Neighbour queries use a grid hash. Each step of the paper's
algorithm is a small named method.
"""

from __future__ import annotations

import heapq
import math
import time
from collections import defaultdict

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from .grid_planner import shortcut
from .problem import NoPath, Problem, crossings, motion_cost

BLOCKED = 1e18  # a lethal lattice edge's weight in the compressed layout (beyond the search limit)
# the undirected moves of a 16-connected lattice, in lattice steps
LATTICE_MOVES = ((0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))

INF = math.inf


class RRTX:
    name = "rrtx"

    def __init__(
        self,
        problem: Problem,
        radius_m: float = 2.0,
        step_m: float = 1.5,
        seed: int = 0,
        eps: float = 1e-9,
        lattice_step: int = 2,
    ) -> None:
        self.problem = problem
        s, g = problem.check()
        self.lattice_step = lattice_step  # 0: no batch seeding (pure incremental RRT-X)
        if lattice_step:
            # neighbours within the lattice's 16-connected reach (and a little more)
            radius_m = min(radius_m, 1.2 * lattice_step * problem.resolution_m * math.sqrt(5))
        self.r = radius_m
        self.step = step_m
        self.eps = eps
        self.rng = np.random.default_rng(seed)
        self.pos: list[tuple[float, float]] = []
        self.g: list[float] = []
        self.lmc: list[float] = []
        self.parent: list[int] = []
        self._children: list[set[int]] | None = []
        self.nbrs: list[dict[int, float]] = []  # symmetric edge costs
        self.hash: dict[tuple[int, int], list[int]] = defaultdict(list)
        self.edge_cells: dict[tuple[int, int], set[tuple[int, int]]] = defaultdict(set)
        self.queue: list[tuple[float, float, int]] = []
        self._kd: cKDTree | None = None
        self._kd_n = 0
        self.in_queue: set[int] = set()
        self.goal = self._add_node(problem.goal_ne_m)
        self.g[self.goal] = self.lmc[self.goal] = 0.0
        self.robot_ne = problem.start_ne_m
        self.bot = -1
        self.best_cost = INF
        self.best_path: np.ndarray | None = None
        self.first_path_s: float | None = None  # seconds from construction to a first path
        self._t_created = time.perf_counter()
        self.seeded = False
        # lattice edges (seeded in a batch): endpoints, current cost, crossed cells and the
        # length fraction in each, for the vectorised cost-map update
        self._lat_u = self._lat_v = np.zeros(0, int)
        self._lat_w = self._lat_len = np.zeros(0)
        self._lat_cells = np.zeros((0, 0, 2), int)
        self._lat_frac = np.zeros((0, 0))
        self._lat_index_cache: dict[tuple[int, int], int] | None = None
        self._lat_range = (0, 0)
        self._lat_order = self._lat_indices = np.zeros(0, int)
        self._pos_arr = np.zeros((0, 2))
        self._lat_indptr = np.zeros(1, int)

    # -- nodes and the grid hash -----------------------------------------------------------
    def _key(self, p: tuple[float, float]) -> tuple[int, int]:
        return (int(p[0] // self.r), int(p[1] // self.r))

    def _add_node(self, p: tuple[float, float]) -> int:
        v = len(self.pos)
        self.pos.append(p)
        self.g.append(INF)
        self.lmc.append(INF)
        self.parent.append(-1)
        if self._children is not None:
            self._children.append(set())
        self.nbrs.append({})
        self.hash[self._key(p)].append(v)
        return v

    def near(self, p: tuple[float, float], radius: float) -> list[int]:
        k0, k1 = self._key(p)
        span = int(math.ceil(radius / self.r))
        out = []
        for a in range(k0 - span, k0 + span + 1):
            for b in range(k1 - span, k1 + span + 1):
                for v in self.hash.get((a, b), ()):
                    q = self.pos[v]
                    if (q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 <= radius * radius:
                        out.append(v)
        return out

    def nearest(self, p: tuple[float, float]) -> int:
        """Nearest node: a k-d tree over the nodes so far, rebuilt as the graph doubles,
        plus a scan of the nodes added since (a far sample would otherwise scan the hash)."""
        n = len(self.pos)
        if self._kd is None or n > 2 * self._kd_n + 64:
            self._kd = cKDTree(np.asarray(self.pos))
            self._kd_n = n
        d, best = self._kd.query(p)
        for v in range(self._kd_n, n):
            dv = math.dist(self.pos[v], p)
            if dv < d:
                d, best = dv, v
        return int(best)

    # -- edges -----------------------------------------------------------------------------
    def _cells_of(self, a: tuple[float, float], b: tuple[float, float]) -> set[tuple[int, int]]:
        """Every cell the segment crosses (exactly, as `motion_cost` integrates it), so a
        change in any of them re-evaluates the edge."""
        pr = self.problem
        r = pr.resolution_m
        u0 = ((a[0] - pr.origin_n_m) / r, (a[1] - pr.origin_e_m) / r)
        u1 = ((b[0] - pr.origin_n_m) / r, (b[1] - pr.origin_e_m) / r)
        i, j, _ = crossings(u0, u1)
        return set(zip(i.tolist(), j.tolist(), strict=True)) | {pr.cell(a), pr.cell(b)}

    def _connect(self, u: int, v: int, cost: float) -> None:
        self.nbrs[u][v] = cost
        self.nbrs[v][u] = cost
        key = (min(u, v), max(u, v))
        for c in self._cells_of(self.pos[u], self.pos[v]):
            self.edge_cells[c].add(key)

    def _kappa(self, u: int, v: int) -> float:
        return self.nbrs[u].get(v, INF)

    # -- the priority queue (key = (min(g, lmc), g)) -----------------------------------------
    def _verify_queue(self, v: int) -> None:
        heapq.heappush(self.queue, (min(self.g[v], self.lmc[v]), self.g[v], v))
        self.in_queue.add(v)

    def _pop(self) -> int:
        while self.queue:
            _, _, v = heapq.heappop(self.queue)
            if v in self.in_queue:
                self.in_queue.discard(v)
                return v
        return -1

    def _top_key(self) -> tuple[float, float]:
        while self.queue and self.queue[0][2] not in self.in_queue:
            heapq.heappop(self.queue)
        return (self.queue[0][0], self.queue[0][1]) if self.queue else (INF, INF)

    # -- the algorithm's steps ----------------------------------------------------------------
    def _make_parent(self, child: int, parent: int) -> None:
        old = self.parent[child]
        if old >= 0:
            self.children[old].discard(child)
        self.parent[child] = parent
        if parent >= 0:
            self.children[parent].add(child)

    def _find_parent(self, v: int, candidates: list[int]) -> None:
        best, bp = INF, -1
        for u in candidates:
            k = self._kappa(v, u)
            if k + self.lmc[u] < best and self.parent[u] != v:
                best, bp = k + self.lmc[u], u
        self.lmc[v] = best
        self._make_parent(v, bp)

    def extend(self, p: tuple[float, float]) -> int | None:
        """Add a node at p, connect it to its neighbours, choose its best parent."""
        i, j = self.problem.cell(p)
        if not self.problem.inside(i, j) or not math.isfinite(self.problem.cost[i, j]):
            return None
        near = self.near(p, self.r)
        v = self._add_node(p)
        for u in near:
            c = motion_cost(self.problem, p, self.pos[u])
            if math.isfinite(c):
                self._connect(u, v, c)
        if not self.nbrs[v]:
            return v
        self._find_parent(v, list(self.nbrs[v]))
        self.g[v] = self.lmc[v]
        return v

    def _rewire_neighbours(self, v: int) -> None:
        if self.g[v] - self.lmc[v] > self.eps:
            self._cull_check(v)
        for u, k in self.nbrs[v].items():
            if u == self.parent[v]:
                continue
            if self.lmc[u] > k + self.lmc[v] + self.eps:
                self.lmc[u] = k + self.lmc[v]
                self._make_parent(u, v)
                if self.g[u] - self.lmc[u] > self.eps:
                    self._verify_queue(u)

    def _cull_check(self, v: int) -> None:
        for u in self.nbrs[v]:
            if u != self.parent[v] and self.g[u] - self.lmc[u] > self.eps:
                self._verify_queue(u)

    def _update_lmc(self, v: int) -> None:
        cands = [u for u in self.nbrs[v] if self.parent[u] != v and math.isfinite(self.lmc[u])]
        if v == self.goal:
            return
        self._find_parent(v, cands)

    def reduce_inconsistency(self, budget_s: float | None = None, settle: bool = False) -> None:
        """Process inconsistent nodes until the robot's node is consistent (RRT-X), or,
        with `settle`, until none is left."""
        t_end = None if budget_s is None else time.perf_counter() + budget_s
        while True:
            top = self._top_key()
            if top == (INF, INF):
                return
            bot = self.bot
            if bot >= 0 and not settle:
                kb = (min(self.g[bot], self.lmc[bot]), self.g[bot])
                if not (
                    top < kb
                    or self.lmc[bot] != self.g[bot]
                    or math.isinf(self.g[bot])
                    or bot in self.in_queue
                ):
                    return
            v = self._pop()
            if v < 0:
                return
            if self.g[v] - self.lmc[v] > self.eps:
                self._update_lmc(v)
                self._rewire_neighbours(v)
            self.g[v] = self.lmc[v]
            if t_end is not None and time.perf_counter() > t_end:
                return

    def _propagate_descendants(self, orphans: set[int]) -> None:
        """Orphaned subtrees lose their cost; their neighbours re-enter the queue."""
        stack = list(orphans)
        seen = set(orphans)
        while stack:
            v = stack.pop()
            for c in self.children[v]:
                if c not in seen:
                    seen.add(c)
                    stack.append(c)
        for v in seen:
            for u in self.nbrs[v]:
                if u not in seen:
                    self.g[u] = INF
                    self._verify_queue(u)
        for v in seen:
            self.g[v] = self.lmc[v] = INF
            if self.parent[v] >= 0:
                self._make_parent(v, -1)
            self._verify_queue(v)

    # -- batch seeding -----------------------------------------------------------------------
    def seed_lattice(self, step_cells: int = 2) -> None:
        """Add a batch of deterministic samples (Janson et al. 2018: lattice samples keep
        sampling-based planners' guarantees) in one vectorised pass: the centres of a
        lattice every `step_cells` cells, joined 16-connected with their exact motion
        costs, and the goal-rooted tree over them from one Dijkstra search. The incremental
        machinery (queue, rewiring, orphaning, growth) then works on this graph as on any
        other; only the initial build is batched."""
        if self.seeded:
            return
        self.seeded = True
        pr = self.problem
        res, k = pr.resolution_m, step_cells
        rows, cols = pr.cost.shape
        R, C = rows // k, cols // k
        # lattice nodes at the centres of cells (k*I + k//2, k*J + k//2), in cell units
        off = k // 2 + 0.5
        c = pr.cost.astype(np.float64)
        node_cell = c[k // 2 : k // 2 + k * R : k, k // 2 : k // 2 + k * C : k][:R, :C]
        free = np.isfinite(node_cell)
        ids = np.full((R, C), -1, np.int64)
        n0 = len(self.pos)
        ids[free] = np.arange(n0, n0 + int(free.sum()))
        us, vs, ws, cells, fracs, lens = [], [], [], [], [], []
        for a, b in LATTICE_MOVES:
            i_idx, j_idx, frac = crossings((off, off), (off + k * a, off + k * b))
            length = res * k * math.hypot(a, b)
            I0, I1 = 0, R - a
            J0, J1 = max(0, -b), C - max(0, b)
            if I1 <= I0 or J1 <= J0:
                continue
            II, JJ = np.mgrid[I0:I1, J0:J1]
            total = np.zeros(II.shape)
            ok = free[II, JJ] & free[II + a, JJ + b]
            for di, dj, f in zip(i_idx, j_idx, frac, strict=True):
                ci, cj = k * II + di, k * JJ + dj
                inside = (ci >= 0) & (ci < rows) & (cj >= 0) & (cj < cols)
                val = np.where(inside, c[np.clip(ci, 0, rows - 1), np.clip(cj, 0, cols - 1)], INF)
                ok &= np.isfinite(val)
                total = total + f * np.where(np.isfinite(val), val, 0.0)
            sel = ok
            us.append(ids[II, JJ][sel])
            vs.append(ids[II + a, JJ + b][sel])
            ws.append((length * total)[sel])
            cell_ij = np.stack(
                [k * II[sel][:, None] + i_idx[None], k * JJ[sel][:, None] + j_idx[None]], axis=2
            )
            cells.append(cell_ij)
            fracs.append(np.repeat(frac[None], int(sel.sum()), axis=0))
            lens.append(np.full(int(sel.sum()), length))
        u = np.concatenate(us) if us else np.zeros(0, int)
        v = np.concatenate(vs) if vs else np.zeros(0, int)
        w = np.concatenate(ws) if ws else np.zeros(0)
        II, JJ = np.nonzero(free)
        nn = (pr.origin_n_m + (k * II + off) * res).tolist()
        ee = (pr.origin_e_m + (k * JJ + off) * res).tolist()
        m = len(nn)
        self.pos.extend(zip(nn, ee, strict=True))
        self.g.extend([INF] * m)
        self.lmc.extend([INF] * m)
        self.parent.extend([-1] * m)
        if self._children is not None:
            self._children.extend(set() for _ in range(m))
        self.nbrs.extend({} for _ in range(m))
        keys_n = np.floor(np.array(nn) / self.r).astype(int).tolist()
        keys_e = np.floor(np.array(ee) / self.r).astype(int).tolist()
        for q, key in enumerate(zip(keys_n, keys_e, strict=True), start=n0):
            self.hash[key].append(q)
        for a_, b_, w_ in zip(u.tolist(), v.tolist(), w.tolist(), strict=True):
            self.nbrs[a_][b_] = w_
            self.nbrs[b_][a_] = w_
        self._lat_u, self._lat_v = u, v
        self._lat_w = w.copy()
        n_all = len(self.pos)  # the lattice nodes are in already
        src2, dst2 = np.concatenate([u, v]), np.concatenate([v, u])
        order = np.lexsort((dst2, src2))
        self._lat_order = order
        self._lat_indices = dst2[order]
        self._lat_indptr = np.searchsorted(src2[order], np.arange(n_all + 1))
        self._lat_len = np.concatenate(lens) if lens else np.zeros(0)
        self._lat_range = (n0, n0 + int(free.sum()))
        self._lat_index_cache = None  # built on the first incremental repair
        width = max((x.shape[1] for x in cells), default=0)
        self._lat_cells = (
            np.concatenate(
                [np.pad(x, ((0, 0), (0, width - x.shape[1]), (0, 0)), mode="edge") for x in cells]
            )
            if cells
            else np.zeros((0, 0, 2), int)
        )
        self._lat_frac = (
            np.concatenate([np.pad(f, ((0, 0), (0, width - f.shape[1]))) for f in fracs])
            if fracs
            else np.zeros((0, 0))
        )
        # the goal (and any node added before) joins the lattice with exact costs
        for g in range(n0):
            for q in self.near(self.pos[g], self.r):
                if q >= n0 and q not in self.nbrs[g]:
                    cst = motion_cost(pr, self.pos[g], self.pos[q])
                    if math.isfinite(cst):
                        self._connect(g, q, cst)
        self._recompute_tree()
        self._kd = None
        self.queue.clear()
        self.in_queue.clear()

    # -- public ----------------------------------------------------------------------------
    def grow(self, n_samples: int, start_bias: float = 0.1) -> None:
        rows, cols = self.problem.cost.shape
        r = self.problem.resolution_m
        for _ in range(n_samples):
            if self.rng.random() < start_bias:
                target = self.robot_ne
            else:
                target = (
                    self.problem.origin_n_m + self.rng.random() * rows * r,
                    self.problem.origin_e_m + self.rng.random() * cols * r,
                )
            vn = self.nearest(target)
            q = self.pos[vn]
            d = math.dist(q, target)
            if d < 1e-9:
                continue
            t = min(1.0, self.step / d)
            p = (q[0] + (target[0] - q[0]) * t, q[1] + (target[1] - q[1]) * t)
            v = self.extend(p)
            if v is not None and math.isfinite(self.lmc[v]):
                self._rewire_neighbours(v)
                self.reduce_inconsistency()
        self._connect_robot()

    def _connect_robot(self) -> None:
        """The robot's node: nearest node with a finite cost and a clear segment to it."""
        cands = sorted(
            self.near(self.robot_ne, self.r * 2),
            key=lambda v: self.g[v] + math.dist(self.pos[v], self.robot_ne),
        )
        self.bot = -1
        for v in cands:
            if math.isfinite(self.g[v]) and math.isfinite(
                motion_cost(self.problem, self.robot_ne, self.pos[v])
            ):
                self.bot = v
                break

    def solve(self, deadline_s: float = 0.25, batch: int = 200) -> np.ndarray:
        """Anytime: the best path so far (no worse each call). Seeds the lattice on the
        first call; grows random samples until the deadline only while no path exists
        (a passage narrower than the lattice spacing), or always without a lattice. A
        seeded path is within about 1 % of the 16-connected optimum (docs/BENCHMARKS.md),
        and growth around it would mostly add repair work."""
        t_end = time.perf_counter() + deadline_s
        while True:
            if not self.seeded and self.lattice_step:
                self.seed_lattice(self.lattice_step)
                self._connect_robot()
            elif not (self.seeded and self.path() is not None):
                self.grow(batch)
            path = self.path()
            if path is not None:
                cost = self._cost(path)
                if cost < self.best_cost:
                    self.best_cost, self.best_path = cost, path
                    if self.first_path_s is None:
                        self.first_path_s = time.perf_counter() - self._t_created
            if (self.seeded and path is not None) or time.perf_counter() > t_end:
                break
        if self.best_path is None:
            raise NoPath(f"no path within {deadline_s * 1000:.0f} ms")
        return self.best_path

    def _cost(self, path: np.ndarray) -> float:
        return float(
            sum(
                motion_cost(self.problem, tuple(path[k]), tuple(path[k + 1]))
                for k in range(len(path) - 1)
            )
        )

    def tree_path(self) -> np.ndarray | None:
        """Robot -> its node -> parents -> goal, as the tree holds it (no smoothing)."""
        if self.bot < 0 or not math.isfinite(self.g[self.bot]):
            return None
        pts = [self.robot_ne]
        v, guard = self.bot, 0
        while v >= 0 and guard < len(self.pos):
            pts.append(self.pos[v])
            if v == self.goal:
                return np.array(pts)
            v = self.parent[v]
            guard += 1
        return None

    def path(self) -> np.ndarray | None:
        """The usable path: the tree's, shortcut, and validated on the current map (None
        rather than a path through a lethal cell, which would be a bug in the repair)."""
        raw = self.tree_path()
        if raw is None:
            return None
        # drop the nodes inside straight runs first (the same path: a line's cost is the sum
        # of its pieces'), so the shortcut pass looks at the turns only (4x faster)
        d = np.diff(raw, axis=0)
        u = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
        turn = np.abs(u[1:] - u[:-1]).sum(axis=1) > 1e-9
        out = shortcut(self.problem, raw[np.r_[True, turn, True]])
        if not math.isfinite(self._cost(out)):
            return None
        return out

    def settle(self) -> None:
        """Propagate every pending cost change (for checks: the planner itself only needs
        the robot's node consistent)."""
        self.reduce_inconsistency(settle=True)

    def move_robot(self, ne_m: tuple[float, float]) -> None:
        self.robot_ne = ne_m
        self._connect_robot()

    def update_costs(self, problem: Problem, window: tuple[int, int, int, int]) -> float:
        """A new cost map; only edges crossing cells in the changed window are re-evaluated
        (the seeded lattice's edges vectorised, the grown ones one by one). Few changes are
        repaired incrementally (RRT-X: orphan the subtrees behind a lethal or dearer edge,
        rewire through the queue until the robot's node is consistent); many (a mode switch
        re-inflating the whole map) by one batch recomputation of the goal-rooted tree,
        which in Python is far faster than a cascade over most of the graph.
        Returns the repair time in seconds."""
        t0 = time.perf_counter()
        self.problem = problem
        i0, i1, j0, j1 = window
        lat_k, lat_w = self._lattice_changes(window)
        changes = list(
            zip(
                self._lat_u[lat_k].tolist(),
                self._lat_v[lat_k].tolist(),
                lat_w.tolist(),
                strict=True,
            )
        )
        others: set[tuple[int, int]] = set()
        if (i1 - i0) * (j1 - j0) > len(self.edge_cells):
            for (i, j), es in self.edge_cells.items():
                if i0 <= i < i1 and j0 <= j < j1:
                    others |= es
        else:
            for i in range(i0, i1):
                for j in range(j0, j1):
                    others |= self.edge_cells.get((i, j), set())
        for u, v in others:
            c = motion_cost(problem, self.pos[u], self.pos[v])
            if c != self.nbrs[u].get(v, INF):
                changes.append((u, v, c))
        dead = self._nodes_in_lethal(problem, window)
        if len(changes) + 16 * len(dead) > self.batch_repair_edges:
            self._lat_w[lat_k] = lat_w
            nb = self.nbrs
            for u, v, c in changes:  # lattice ones first, then grown ones
                if c == INF:
                    nb[u].pop(v, None)
                    nb[v].pop(u, None)
                else:
                    nb[u][v] = nb[v][u] = c
            if dead:
                gone = np.isin(self._lat_u, dead) | np.isin(self._lat_v, dead)
                self._lat_w[gone] = INF
            for v in dead:
                for u in list(nb[v]):
                    nb[u].pop(v, None)
                nb[v].clear()
            self._recompute_tree()
        else:
            orphans: set[int] = set()
            for u, v, c in changes:
                self._apply_edge(u, v, c, orphans)
            for v in dead:
                for u in list(self.nbrs[v]):
                    self._set_edge(u, v, INF)
                    if self.parent[u] == v:
                        orphans.add(u)
                orphans.add(v)
            if orphans:
                self._propagate_descendants(orphans)
            for v in list(self.in_queue):
                if v not in orphans and self.g[v] - self.lmc[v] > self.eps:
                    self._update_lmc(v)
            self._connect_robot()
            self.reduce_inconsistency()
        self._connect_robot()
        self.best_cost, self.best_path = INF, None
        return time.perf_counter() - t0

    batch_repair_edges = 400

    @property
    def _lat_index(self) -> dict[tuple[int, int], int]:
        """(u, v) -> lattice edge number (u < v by construction: ids grow row-major)."""
        if self._lat_index_cache is None:
            keys = zip(self._lat_u.tolist(), self._lat_v.tolist(), strict=True)
            self._lat_index_cache = dict(zip(keys, range(len(self._lat_u)), strict=True))
        return self._lat_index_cache

    def _set_edge(self, u: int, v: int, c: float) -> None:
        if math.isinf(c):
            self.nbrs[u].pop(v, None)
            self.nbrs[v].pop(u, None)
        else:
            self.nbrs[u][v] = self.nbrs[v][u] = c
        k = self._lat_index.get((min(u, v), max(u, v)))
        if k is not None:
            self._lat_w[k] = c

    def _apply_edge(self, u: int, v: int, c: float, orphans: set[int]) -> None:
        """One edge's new cost, the incremental way."""
        old = self.nbrs[u].get(v, INF)
        self._set_edge(u, v, c)
        if math.isinf(c):
            if self.parent[u] == v:
                orphans.add(u)
            if self.parent[v] == u:
                orphans.add(v)
            return
        for a, b in ((u, v), (v, u)):
            if self.parent[a] == b and c > old:
                orphans.add(a)  # dearer parent edge: its subtree's costs are stale
            elif self.lmc[a] > c + self.lmc[b]:
                self._update_lmc(a)
                self._verify_queue(a)

    def _nodes_in_lethal(self, problem: Problem, window: tuple[int, int, int, int]) -> list[int]:
        i0, i1, j0, j1 = window
        if len(self._pos_arr) != len(self.pos):
            self._pos_arr = np.asarray(self.pos)
        P = self._pos_arr
        ci = np.floor((P[:, 0] - problem.origin_n_m) / problem.resolution_m).astype(int)
        cj = np.floor((P[:, 1] - problem.origin_e_m) / problem.resolution_m).astype(int)
        inw = (ci >= i0) & (ci < i1) & (cj >= j0) & (cj < j1)
        rows, cols = problem.cost.shape
        cin = np.clip(ci, 0, rows - 1), np.clip(cj, 0, cols - 1)
        out: list[int] = np.flatnonzero(inw & ~np.isfinite(problem.cost[cin])).tolist()
        return out

    def _lattice_changes(self, window: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """The seeded lattice edges crossing `window` whose exact cost changed, vectorised:
        (edge numbers, new costs)."""
        if len(self._lat_u) == 0:
            return np.zeros(0, int), np.zeros(0)
        i0, i1, j0, j1 = window
        ci, cj = self._lat_cells[:, :, 0], self._lat_cells[:, :, 1]
        rows, cols = self.problem.cost.shape
        if (i0, j0) == (0, 0) and i1 >= rows and j1 >= cols:
            hit = np.arange(len(self._lat_u))
        else:
            # edges reach at most 2 lattice steps from their first cell: prefilter on it
            reach = 2 * self.lattice_step + 1
            f0, f1 = ci[:, 0], cj[:, 0]
            near = np.flatnonzero(
                (f0 >= i0 - reach) & (f0 < i1 + reach) & (f1 >= j0 - reach) & (f1 < j1 + reach)
            )
            si, sj = ci[near], cj[near]
            inside = ((si >= i0) & (si < i1) & (sj >= j0) & (sj < j1)).any(axis=1)
            hit = near[inside]
        if len(hit) == 0:
            return np.zeros(0, int), np.zeros(0)
        hi, hj = ci[hit], cj[hit]  # lattice cells lie inside the map by construction
        val = self.problem.cost[hi, hj].astype(np.float64)
        frac = self._lat_frac[hit]
        used = frac > 0
        fin = np.isfinite(val)
        bad = (used & ~fin).any(axis=1)
        w = self._lat_len[hit] * (frac * np.where(fin, val, 0.0)).sum(axis=1)
        w[bad] = INF
        moved = np.flatnonzero(w != self._lat_w[hit])
        return hit[moved], w[moved]

    def _recompute_tree(self) -> None:
        """The goal-rooted tree over the whole current graph in one Dijkstra search: the
        lattice's edges from a compressed-row layout built once at seeding (only the
        weights are refreshed), the other nodes' edges added from their neighbour sets."""
        n = len(self.pos)
        w2 = np.concatenate([self._lat_w, self._lat_w])[self._lat_order]
        data = np.where(np.isfinite(w2), w2, BLOCKED)
        indptr = self._lat_indptr
        if len(indptr) - 1 < n:
            indptr = np.concatenate([indptr, np.full(n + 1 - len(indptr), indptr[-1])])
        graph = csr_matrix((data, self._lat_indices, indptr), shape=(n, n))
        src: list[int] = []
        dst: list[int] = []
        wt: list[float] = []
        lo, hi = self._lat_range
        for a in range(n):
            if lo <= a < hi:
                continue  # lattice nodes: their lattice edges are in the layout
            for b, c in self.nbrs[a].items():
                if b < a and not lo <= b < hi:
                    continue  # added from b already (the matrix would sum the two)
                src += [a, b]
                dst += [b, a]
                wt += [c, c]
        if src:
            graph = graph + csr_matrix((wt, (src, dst)), shape=(n, n))
        dist, pred = dijkstra(graph, indices=self.goal, return_predecessors=True, limit=BLOCKED / 2)
        self.g = dist.tolist()
        self.lmc = list(self.g)
        self.parent = [int(x) if x >= 0 else -1 for x in pred.tolist()]
        self._children = None  # rebuilt from the parents when next needed
        self.queue.clear()
        self.in_queue.clear()

    @property
    def children(self) -> list[set[int]]:
        if self._children is None:
            kids: list[set[int]] = [set() for _ in range(len(self.parent))]
            for ch, par in enumerate(self.parent):
                if par >= 0:
                    kids[par].add(ch)
            self._children = kids
        return self._children

    @children.setter
    def children(self, value: list[set[int]]) -> None:
        self._children = value
