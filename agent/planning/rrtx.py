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
from scipy.spatial import cKDTree

from .grid_planner import shortcut
from .problem import NoPath, Problem, motion_cost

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
    ) -> None:
        self.problem = problem
        s, g = problem.check()
        self.r = radius_m
        self.step = step_m
        self.eps = eps
        self.rng = np.random.default_rng(seed)
        self.pos: list[tuple[float, float]] = []
        self.g: list[float] = []
        self.lmc: list[float] = []
        self.parent: list[int] = []
        self.children: list[set[int]] = []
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

    # -- nodes and the grid hash -----------------------------------------------------------
    def _key(self, p: tuple[float, float]) -> tuple[int, int]:
        return (int(p[0] // self.r), int(p[1] // self.r))

    def _add_node(self, p: tuple[float, float]) -> int:
        v = len(self.pos)
        self.pos.append(p)
        self.g.append(INF)
        self.lmc.append(INF)
        self.parent.append(-1)
        self.children.append(set())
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
        n = max(2, int(math.ceil(math.dist(a, b) / (self.problem.resolution_m * 0.5))) + 1)
        t = np.linspace(0, 1, n)
        return {self.problem.cell((a[0] + (b[0] - a[0]) * x, a[1] + (b[1] - a[1]) * x)) for x in t}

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
        """Anytime: grow until the deadline, return the best path so far (no worse each call)."""
        t_end = time.perf_counter() + deadline_s
        while True:
            self.grow(batch)
            path = self.path()
            if path is not None:
                cost = self._cost(path)
                if cost < self.best_cost:
                    self.best_cost, self.best_path = cost, path
            if time.perf_counter() > t_end:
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

    def path(self) -> np.ndarray | None:
        if self.bot < 0 or not math.isfinite(self.g[self.bot]):
            return None
        pts = [self.robot_ne]
        v, guard = self.bot, 0
        while v >= 0 and guard < len(self.pos):
            pts.append(self.pos[v])
            if v == self.goal:
                return shortcut(self.problem, np.array(pts))
            v = self.parent[v]
            guard += 1
        return None

    def settle(self) -> None:
        """Propagate every pending cost change (for checks: the planner itself only needs
        the robot's node consistent)."""
        self.reduce_inconsistency(settle=True)

    def move_robot(self, ne_m: tuple[float, float]) -> None:
        self.robot_ne = ne_m
        self._connect_robot()

    def update_costs(self, problem: Problem, window: tuple[int, int, int, int]) -> float:
        """A new cost map; only edges crossing cells in the changed window are re-evaluated.
        Returns the repair time in seconds."""
        t0 = time.perf_counter()
        self.problem = problem
        i0, i1, j0, j1 = window
        edges: set[tuple[int, int]] = set()
        for i in range(i0, i1):
            for j in range(j0, j1):
                edges |= self.edge_cells.get((i, j), set())
        orphans: set[int] = set()
        for u, v in edges:
            c = motion_cost(problem, self.pos[u], self.pos[v])
            old = self.nbrs[u].get(v, INF)
            if c == old:
                continue
            if math.isinf(c):
                self.nbrs[u].pop(v, None)
                self.nbrs[v].pop(u, None)
                if self.parent[u] == v:
                    orphans.add(u)
                if self.parent[v] == u:
                    orphans.add(v)
            else:
                self.nbrs[u][v] = self.nbrs[v][u] = c
                for a, b in ((u, v), (v, u)):
                    if self.parent[a] == b and c > old:
                        orphans.add(a)  # dearer parent edge: its subtree's costs are stale
                    elif self.lmc[a] > c + self.lmc[b]:
                        self._update_lmc(a)
                        self._verify_queue(a)
        # nodes now inside lethal cells lose all their edges
        for v in range(len(self.pos)):
            i, j = problem.cell(self.pos[v])
            if i0 <= i < i1 and j0 <= j < j1 and not math.isfinite(problem.cost[i, j]):
                for u in list(self.nbrs[v]):
                    self.nbrs[u].pop(v, None)
                    if self.parent[u] == v:
                        orphans.add(u)
                self.nbrs[v].clear()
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
