"""RRT-X (Otte & Frazzoli 2016) over the cost map: a goal-rooted graph whose nodes keep a
cost-to-goal `g` and a look-ahead `lmc`, a priority queue of inconsistent nodes, rewiring
cascades, and orphaning when edges become lethal or dearer. A cost-map update arrives as a
dirty window; only the edges whose cells it touches are re-evaluated.

The world is seen through the `Problem` (validity: lethal cells; objective: the exact line
integral of the cost per metre). The graph lives in arrays end to end (`kernels.Graph`:
forward-star adjacency with edge ids, every edge's crossed cells); the algorithm's steps are
small compiled kernels (`kernels`), and this class owns the arrays, their capacity and the
order of the steps. An edge is never deleted: one through a lethal cell costs inf and is
not in the graph until its cells clear again.
"""

from __future__ import annotations

import math
import time

import numpy as np

from . import kernels as K
from .problem import NoPath, Problem, crossings

# the undirected moves of a 16-connected lattice, in lattice steps
LATTICE_MOVES = ((0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))
INF = math.inf
POPS_PER_CHECK = 20_000  # queue pops between deadline checks in a repair


class RRTX:
    name = "rrtx"
    batch_repair_edges = 400  # more changed edges than this: one Dijkstra rebuild instead

    def __init__(
        self,
        problem: Problem,
        radius_m: float = 2.0,
        step_m: float = 1.5,
        seed: int = 0,
        eps: float = 1e-9,
        lattice_step: int = 2,
    ) -> None:
        self._t_created = time.perf_counter()
        problem.check()
        self.lattice_step = lattice_step  # 0: no batch seeding (pure incremental RRT-X)
        if lattice_step:
            # neighbours within the lattice's 16-connected reach (and a little more)
            radius_m = min(radius_m, 1.2 * lattice_step * problem.resolution_m * math.sqrt(5))
        self.r = radius_m
        self.step = step_m
        self.eps = eps
        self.rng = np.random.default_rng(seed)
        self._set_problem(problem)
        rows, cols = problem.cost.shape
        self._bhead = np.full(
            (
                int(rows * problem.resolution_m / self.r) + 2,
                int(cols * problem.resolution_m / self.r) + 2,
            ),
            -1,
            np.int64,
        )
        self.n = self.m = self.nc = 0
        self._bnext = np.zeros(0, np.int64)  # the bucket lists' links, one per node
        self._Q = K.Queue(np.empty(0), np.empty(0), np.empty(0, np.int64), np.zeros(1, np.int64))
        self._alloc(nodes=1024, edges=4096, cells=4096 * 8)
        self.goal = self._add_nodes(np.array([problem.goal_ne_m], float))[0]
        self._G.g[self.goal] = self._G.lmc[self.goal] = 0.0
        self.robot_ne = problem.start_ne_m
        self.bot = -1
        self.best_cost = INF
        self.best_path: np.ndarray | None = None
        self.first_path_s: float | None = None  # seconds from construction to a first path
        self.seeded = False

    # -- arrays and their capacity ---------------------------------------------------------------
    def _set_problem(self, problem: Problem) -> None:
        self.problem = problem
        self._cost = np.ascontiguousarray(problem.cost, dtype=np.float64)
        self._frame = (
            float(problem.resolution_m),
            float(problem.origin_n_m),
            float(problem.origin_e_m),
        )

    def _alloc(self, nodes: int, edges: int, cells: int) -> None:
        """(Re)allocate every array with room for this many, keeping what is there."""
        old = getattr(self, "_G", None)

        def grow(
            name: str, cap: int, shape: tuple[int, ...], dtype: type, fill: float | None
        ) -> np.ndarray:
            # edge and cell arrays are read only below their counts: no fill needed
            a: np.ndarray = (
                np.empty((cap, *shape), dtype)
                if fill is None
                else np.full((cap, *shape), fill, dtype)
            )
            if old is not None:
                prev = getattr(old, name)
                a[: min(len(prev), cap)] = prev[:cap]  # grown or shrunk, the live part kept
            return a

        self._G = K.Graph(
            pos=grow("pos", nodes, (2,), np.float64, 0.0),
            g=grow("g", nodes, (), np.float64, INF),
            lmc=grow("lmc", nodes, (), np.float64, INF),
            parent=grow("parent", nodes, (), np.int64, -1),
            head=grow("head", nodes, (), np.int64, -1),
            inq=grow("inq", nodes, (), np.bool_, False),
            eu=grow("eu", edges, (), np.int64, None),
            ev=grow("ev", edges, (), np.int64, None),
            ew=grow("ew", edges, (), np.float64, None),
            elen=grow("elen", edges, (), np.float64, None),
            ec_ptr=grow("ec_ptr", edges + 1, (), np.int64, 0),
            ci=grow("ci", cells, (), np.int32, None),
            cj=grow("cj", cells, (), np.int32, None),
            cf=grow("cf", cells, (), np.float64, None),
            ebb=grow("ebb", edges, (4,), np.int32, None),
            hnext=grow("hnext", 2 * edges, (), np.int64, None),
        )
        bn = np.full(nodes, -1, np.int64)
        bn[: len(self._bnext)] = self._bnext
        self._bnext = bn
        qcap = 4 * nodes + 64  # room for every node and the stale entries of lazy deletion
        q = K.Queue(np.empty(qcap), np.empty(qcap), np.empty(qcap, np.int64), np.zeros(1, np.int64))
        s = int(self._Q.size[0])
        q.k1[:s], q.k2[:s], q.v[:s] = self._Q.k1[:s], self._Q.k2[:s], self._Q.v[:s]
        q.size[0] = s
        self._Q = q

    def _reserve(self, nodes: int = 0, edges: int = 0, cells: int = 0) -> None:
        G = self._G
        need = (self.n + nodes, self.m + edges, self.nc + cells)
        have = (len(G.pos), len(G.eu), len(G.ci))
        if any(a > b for a, b in zip(need, have, strict=True)):
            self._alloc(*(max(a, 2 * b) if a > b else b for a, b in zip(need, have, strict=True)))

    # -- views for readers (tests, benchmarks) ---------------------------------------------------
    @property
    def pos(self) -> np.ndarray:
        return self._G.pos[: self.n]

    @property
    def g(self) -> np.ndarray:
        return self._G.g[: self.n]

    @property
    def lmc(self) -> np.ndarray:
        return self._G.lmc[: self.n]

    @property
    def parent(self) -> np.ndarray:
        return self._G.parent[: self.n]

    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The graph's edges now (u, v, cost), those through a lethal cell left out."""
        G, m = self._G, self.m
        keep = np.isfinite(G.ew[:m])
        return G.eu[:m][keep], G.ev[:m][keep], G.ew[:m][keep]

    # -- nodes, edges, neighbours ------------------------------------------------------------
    def _add_nodes(self, P: np.ndarray) -> np.ndarray:
        """New nodes at the points P (k, 2), unconnected; their ids."""
        k = len(P)
        self._reserve(nodes=k)
        ids = np.arange(self.n, self.n + k)
        G = self._G
        G.pos[ids] = P
        _, on, oe = self._frame
        K.bucket_insert(self.n, self.n + k, G.pos, self.r, on, oe, self._bhead, self._bnext)
        self.n += k
        return ids

    def _add_edges(
        self,
        u: np.ndarray,
        v: np.ndarray,
        length: np.ndarray,
        ci: np.ndarray,
        cj: np.ndarray,
        cf: np.ndarray,
        counts: np.ndarray,
    ) -> None:
        """Edges u-v with their crossed cells (flat, `counts` per edge, each >= 1)."""
        k, total = len(u), int(counts.sum())
        self._reserve(edges=k, cells=total)
        G, m0, c0 = self._G, self.m, self.nc
        G.eu[m0 : m0 + k], G.ev[m0 : m0 + k], G.elen[m0 : m0 + k] = u, v, length
        G.ci[c0 : c0 + total], G.cj[c0 : c0 + total], G.cf[c0 : c0 + total] = ci, cj, cf
        G.ec_ptr[m0 + 1 : m0 + k + 1] = c0 + np.cumsum(counts)
        self.m, self.nc = m0 + k, c0 + total
        self._edges_added(m0)

    def _edges_added(self, m0: int) -> None:
        """Edges m0 .. m are stored with their cells: their boxes, costs on the current map,
        and their half-edges linked into the forward star."""
        G, m = self._G, self.m
        K.edge_boxes(m0, m, G)
        K.set_all_edge_costs(self._cost, m0, m, G)
        src = np.empty(2 * (m - m0), np.int64)
        src[0::2], src[1::2] = G.eu[m0:m], G.ev[m0:m]
        K.link_half_edges_from(src, 2 * m0, self.n, G.head, G.hnext)

    def _connect(self, v: int, others: np.ndarray) -> None:
        """Edges from node v to each of `others` along straight segments."""
        P = self._G.pos
        others = others[np.any(P[others] != P[v], axis=1)]  # a node on the same point: none
        if len(others) == 0:
            return
        res, on, oe = self._frame
        span = np.abs(P[others] - P[v]).sum(axis=1) / res
        ci = np.empty(int(span.sum()) + 8 * len(others), np.int32)  # cells per segment bound
        cj = np.empty_like(ci)
        cf = np.empty(len(ci))
        counts = K.many_segment_cells(res, on, oe, P[v], P[others], ci, cj, cf)
        t = int(counts.sum())
        length = np.hypot(*(P[others] - P[v]).T)
        self._add_edges(
            np.full(len(others), v, np.int64), others, length, ci[:t], cj[:t], cf[:t], counts
        )

    def near(self, p: tuple[float, float] | np.ndarray, radius: float) -> np.ndarray:
        res, on, oe = self._frame
        return K.near(
            float(p[0]), float(p[1]), radius, self.r, on, oe, self._bhead, self._bnext, self._G.pos
        )

    def nearest(self, p: tuple[float, float]) -> int:
        res, on, oe = self._frame
        return int(
            K.nearest(
                float(p[0]), float(p[1]), self.r, on, oe, self._bhead, self._bnext, self._G.pos
            )
        )

    def motion_cost(self, a: tuple[float, float], b: tuple[float, float]) -> float:
        return float(K.segment_cost(self._cost, *self._frame, a[0], a[1], b[0], b[1]))

    # -- the algorithm's steps ----------------------------------------------------------------
    def extend(self, p: tuple[float, float]) -> int | None:
        """Add a node at p, connect it to its neighbours, choose its best parent."""
        i, j = self.problem.cell(p)
        if not self.problem.inside(i, j) or not math.isfinite(self.problem.cost[i, j]):
            return None
        nbrs = self.near(p, self.r)
        v = int(self._add_nodes(np.array([p], float))[0])
        self._connect(v, nbrs)
        K.find_parent(v, self.goal, self._G)
        self._G.g[v] = self._G.lmc[v]
        return v

    def reduce_inconsistency(self, settle: bool = False, deadline_s: float | None = None) -> bool:
        """Process inconsistent nodes until the robot's node is consistent (RRT-X), or, with
        `settle`, until none is left; returns False when the deadline came first."""
        t_end = None if deadline_s is None else time.perf_counter() + deadline_s
        while not K.reduce_inconsistency(
            self.bot, self.goal, settle, self.eps, POPS_PER_CHECK, self._G, self._Q
        ):
            if t_end is not None and time.perf_counter() > t_end:
                return False
        return True

    def _connect_robot(self) -> None:
        """The robot's node: the near node with the least cost via it, a finite cost-to-goal
        and a clear segment to it."""
        cands = self.near(self.robot_ne, self.r * 2)
        G = self._G
        d = np.hypot(*(G.pos[cands] - np.asarray(self.robot_ne)).T)
        order = np.argsort(G.g[cands] + d, kind="stable")
        self.bot = -1
        for v in cands[order].tolist():
            if not math.isfinite(G.g[v]):
                break  # sorted: the rest are unreachable too
            if math.isfinite(self.motion_cost(self.robot_ne, tuple(G.pos[v]))):
                self.bot = v
                return

    # -- batch seeding -----------------------------------------------------------------------
    def seed_lattice(self, step_cells: int = 2) -> None:
        """Add a batch of deterministic samples (Janson et al. 2018: lattice samples keep
        sampling-based planners' guarantees) in one vectorised pass: the centres of a
        lattice every `step_cells` cells, joined 16-connected (edges through lethal cells
        kept at inf, so a cleared area regains them), and the goal-rooted tree over them
        from one Dijkstra search. The incremental machinery (queue, rewiring, orphaning,
        growth) then works on this graph as on any other; only the initial build is
        batched."""
        if self.seeded:
            return
        self.seeded = True
        pr = self.problem
        res, k = pr.resolution_m, step_cells
        rows, cols = pr.cost.shape
        R, C = rows // k, cols // k
        off = k // 2 + 0.5  # lattice nodes at the centres of cells (k I + k // 2, k J + k // 2)
        II, JJ = np.mgrid[0:R, 0:C]
        P = np.stack(
            [pr.origin_n_m + (k * II + off) * res, pr.origin_e_m + (k * JJ + off) * res], -1
        )
        pats = [crossings((off, off), (off + k * a, off + k * b)) for a, b in LATTICE_MOVES]
        sizes = [max(R - a, 0) * max(C - abs(b), 0) for a, b in LATTICE_MOVES]
        n_cells = sum(n * len(p[2]) for n, p in zip(sizes, pats, strict=True))
        # room for the lattice and for growth after it, in one allocation
        self._reserve(nodes=R * C + 4096, edges=sum(sizes) + 16384, cells=n_cells + 131072)
        n0 = self.n
        self._add_nodes(P.reshape(-1, 2))
        m0 = self.m
        self.m, self.nc = K.lattice_edges(
            R, C, k, n0, np.array(LATTICE_MOVES, np.int64),
            np.concatenate([p[0] for p in pats]).astype(np.int64),
            np.concatenate([p[1] for p in pats]).astype(np.int64),
            np.concatenate([p[2] for p in pats]),
            np.r_[0, np.cumsum([len(p[2]) for p in pats])].astype(np.int64),
            res, rows, cols, self.m, self.nc, self._G,
        )  # fmt: skip
        self._edges_added(m0)
        # the goal (and any node added before) joins the lattice with exact costs
        for v in range(n0):
            nb = self.near(tuple(self._G.pos[v]), self.r)
            self._connect(v, nb[nb >= n0])
        self._rebuild_tree()

    def _rebuild_tree(self) -> None:
        """The goal-rooted tree over the whole graph in one Dijkstra search (queue emptied)."""
        K.dijkstra_tree(self.n, self.goal, self._G)
        self._Q.size[0] = 0

    # -- public ----------------------------------------------------------------------------
    def grow(self, n_samples: int, start_bias: float = 0.1) -> None:
        rows, cols = self.problem.cost.shape
        r = self.problem.resolution_m
        G = self._G
        for _ in range(n_samples):
            if self.rng.random() < start_bias:
                target = self.robot_ne
            else:
                target = (
                    self.problem.origin_n_m + self.rng.random() * rows * r,
                    self.problem.origin_e_m + self.rng.random() * cols * r,
                )
            q = self._G.pos[self.nearest(target)]
            d = math.dist(q, target)
            if d < 1e-9:
                continue
            t = min(1.0, self.step / d)
            p = (q[0] + (target[0] - q[0]) * t, q[1] + (target[1] - q[1]) * t)
            v = self.extend(p)
            G = self._G
            if v is not None and math.isfinite(G.lmc[v]):
                K.rewire_neighbours(v, self.eps, G, self._Q)
                self.reduce_inconsistency()
        self._connect_robot()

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
                cost = K.path_cost(self._cost, *self._frame, path)
                if cost < self.best_cost:
                    self.best_cost, self.best_path = cost, path
                    if self.first_path_s is None:
                        self.first_path_s = time.perf_counter() - self._t_created
            if (self.seeded and path is not None) or time.perf_counter() > t_end:
                break
        if self.best_path is None:
            raise NoPath(f"no path within {deadline_s * 1000:.0f} ms")
        return self.best_path

    def tree_path(self) -> np.ndarray | None:
        """Robot -> its node -> parents -> goal, as the tree holds it (no smoothing)."""
        G = self._G
        if self.bot < 0 or not math.isfinite(G.g[self.bot]):
            return None
        chain = K.parent_chain(self.bot, self.goal, G.parent, self.n)
        if len(chain) == 0:
            return None
        return np.vstack([np.asarray(self.robot_ne, float)[None], G.pos[chain]])

    def path(self) -> np.ndarray | None:
        """The usable path: the tree's, shortcut, and validated on the current map (None
        rather than a path through a lethal cell, which would be a bug in the repair)."""
        raw = self.tree_path()
        if raw is None:
            return None
        # drop the nodes inside straight runs first (the same path: a line's cost is the sum
        # of its pieces'), so the shortcut pass looks at the turns only
        d = np.diff(raw, axis=0)
        u = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
        turn = np.abs(u[1:] - u[:-1]).sum(axis=1) > 1e-9
        out = K.shortcut(self._cost, *self._frame, raw[np.r_[True, turn, True]], 64)
        if not math.isfinite(K.path_cost(self._cost, *self._frame, out)):
            return None
        return out

    def settle(self) -> None:
        """Propagate every pending cost change (for checks: the planner itself only needs
        the robot's node consistent)."""
        self.reduce_inconsistency(settle=True)

    def move_robot(self, ne_m: tuple[float, float]) -> None:
        """The robot moved: its node is the best near one, made consistent."""
        self.robot_ne = ne_m
        self._connect_robot()
        self.reduce_inconsistency()
        self._connect_robot()

    def update_costs(
        self, problem: Problem, window: tuple[int, int, int, int], deadline_s: float | None = None
    ) -> float:
        """A new cost map (same frame); only edges crossing cells in the changed window are
        re-evaluated. Few changes are repaired incrementally (RRT-X: orphan the subtrees
        behind a lethal or dearer edge, rewire through the queue until the robot's node is
        consistent); many (a mode switch re-inflating the whole map) by one Dijkstra
        rebuild of the goal-rooted tree, cheaper than a cascade over most of the graph.
        Returns the repair time in seconds."""
        t0 = time.perf_counter()
        if (
            problem.cost.shape != self.problem.cost.shape
            or (
                problem.resolution_m,
                problem.origin_n_m,
                problem.origin_e_m,
            )
            != self._frame
        ):
            raise ValueError("update_costs: the new map must keep the graph's frame and shape")
        self._set_problem(problem)
        i0, i1, j0, j1 = window
        ids, ws = K.changed_edges(self._cost, self.m, i0, i1, j0, j1, self._G)
        if len(ids) > self.batch_repair_edges:
            self._G.ew[ids] = ws
            self._rebuild_tree()
        else:
            K.apply_changes(self.n, ids, ws, self.goal, self.eps, self._G, self._Q)
            self._connect_robot()
            left = None if deadline_s is None else deadline_s - (time.perf_counter() - t0)
            self.reduce_inconsistency(deadline_s=left)
        self._connect_robot()
        self.best_cost, self.best_path = INF, None
        return time.perf_counter() - t0


_warmed = False  # this process's kernels are compiled or loaded: they stay so


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel on a tiny map, so the first real
    plan pays no compilation: the agent calls it before take-off, benchmarks before timing.
    Once per process: a campaign worker's later flights skip it (55 ms each)."""
    global _warmed
    if _warmed:
        return
    cost = np.ones((24, 24), np.float32)
    cost[8:16, 11:13] = np.inf
    pr = Problem(cost, 0.25, 0.0, 0.0, (1.0, 1.0), (5.0, 5.0))
    for step, batch in ((2, 10**9), (0, 0)):
        rr = RRTX(pr, seed=0, lattice_step=step)
        rr.batch_repair_edges = batch
        rr.solve(0.0)  # one pass: without a lattice `solve` grows until its deadline
        c2 = cost.copy()
        c2[2:6, 2:6] = np.inf
        c2[1:3, 1:3] = 1.0
        rr.update_costs(Problem(c2, 0.25, 0.0, 0.0, (1.0, 1.0), (5.0, 5.0)), (2, 6, 2, 6))
        rr.move_robot((1.2, 1.1))
        rr.path()
        rr.settle()
    _warmed = True
