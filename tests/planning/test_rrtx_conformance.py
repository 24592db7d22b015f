"""RRT-X conformance, every variant (lattice or sampled graph; cascade or batch repair):
after any sequence of cost-map updates and robot moves,
- the graph is the current map's: every stored edge costs its exact motion cost now, and an
  edge through a lethal cell is not stored;
- every node's cost-to-goal equals a fresh Dijkstra search on that graph (after `settle`),
  and the robot's node already does right after the repair (RRT-X's guarantee);
- a returned path starts at the robot, ends at the goal and touches no lethal cell, and
  there is one whenever the robot can reach a node that reaches the goal.
Hypothesis draws the maps and the update sequences."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from agent.planning.problem import Problem, motion_cost
from agent.planning.rrtx import RRTX

RES = 0.25
N = 32  # cells: an 8 m x 8 m map
START, GOAL = (1.0, 1.0), (7.0, 7.0)
VARIANTS = {
    "lattice+cascade": (2, 10**9),
    "lattice+batch": (2, 0),
    "sampled+cascade": (0, 10**9),
    "sampled+batch": (0, 0),
}


def _terrain(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.random((N, N)).astype(np.float32), (0, 0), 3)
    return (1.0 + 5.0 * (t - t.min()) / max(float(np.ptp(t)), 1e-6)).astype(np.float32)


def _keep_clear(cost: np.ndarray, terrain: np.ndarray) -> None:
    for p in (START, GOAL):
        i, j = int(p[0] / RES), int(p[1] / RES)
        sl = np.s_[max(0, i - 3) : i + 4, max(0, j - 3) : j + 4]
        cost[sl] = terrain[sl]


def _disc(shape: tuple[int, int], i: int, j: int, r: int) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    cv2.circle(m, (j, i), r, 1, -1)
    return m.astype(bool)


update = st.one_of(
    st.tuples(st.just("block"), st.integers(0, N - 1), st.integers(0, N - 1), st.integers(1, 6)),
    st.tuples(st.just("clear"), st.integers(0, N - 1), st.integers(0, N - 1), st.integers(1, 8)),
    st.tuples(st.just("inflate"), st.integers(1, 3), st.just(0), st.just(0)),
    st.tuples(st.just("scale"), st.integers(0, N - 8), st.integers(0, N - 8), st.integers(1, 4)),
    st.tuples(st.just("move"), st.integers(2, N - 3), st.integers(2, N - 3), st.just(0)),
)


def _apply(cost: np.ndarray, terrain: np.ndarray, op: tuple[str, int, int, int]) -> np.ndarray:
    kind, a, b, c = op
    new = cost.copy()
    if kind == "block":
        new[_disc(cost.shape, a, b, c)] = np.inf
    elif kind == "clear":
        m = _disc(cost.shape, a, b, c)
        new[m] = terrain[m]
    elif kind == "inflate":  # a mode switch: every buffer grows
        lethal = (~np.isfinite(cost)).astype(np.uint8)
        grown = cv2.dilate(lethal, np.ones((2 * a + 1, 2 * a + 1), np.uint8)).astype(bool)
        new[grown] = np.inf
    elif kind == "scale":  # a terrain preference changes over a patch
        sl = np.s_[a : a + 8, b : b + 8]
        new[sl] = np.where(np.isfinite(cost[sl]), cost[sl] * (0.5 + 0.5 * c), np.inf)
    _keep_clear(new, terrain)
    return new


def _stored(rr: RRTX) -> dict[tuple[int, int], float]:
    """The graph's edges now, (u, v) with u < v -> cost; each pair at most once."""
    u, v, w = rr.edges()
    out: dict[tuple[int, int], float] = {}
    for a, b, c in zip(u.tolist(), v.tolist(), w.tolist(), strict=True):
        key = (min(a, b), max(a, b))
        assert key not in out, f"a duplicate edge {key}"
        out[key] = c
    return out


def _fresh_dijkstra(rr: RRTX) -> np.ndarray:
    n = len(rr.pos)
    e = _stored(rr)
    src = [a for a, _ in e] + [b for _, b in e]
    dst = [b for _, b in e] + [a for a, _ in e]
    w = list(e.values()) * 2
    g = csr_matrix((w, (src, dst)), shape=(n, n))
    assert g.nnz == len(w), "a duplicate edge"
    return np.asarray(dijkstra(g, indices=rr.goal))


def _check_graph(rr: RRTX, pr: Problem, ever: set[tuple[int, int]]) -> None:
    stored = _stored(rr)
    for u, v in set(stored) | ever:
        exact = motion_cost(pr, tuple(rr.pos[u]), tuple(rr.pos[v]))
        c = stored.get((u, v))
        if not math.isfinite(exact):
            assert c is None, f"edge {u}-{v} crosses a lethal cell"
        else:  # an edge known once and free now is stored, at its cost now
            assert c is not None, f"edge {u}-{v} lost"
            assert c == pytest.approx(exact, rel=1e-9, abs=1e-9), f"edge {u}-{v} stale"


def _check_path(rr: RRTX, pr: Problem, dist: np.ndarray) -> None:
    path = rr.path()
    reachable = [
        v
        for v in rr.near(rr.robot_ne, rr.r * 2)
        if math.isfinite(dist[v]) and math.isfinite(motion_cost(pr, rr.robot_ne, tuple(rr.pos[v])))
    ]
    if not reachable:
        assert path is None
        return
    assert path is not None, "the robot reaches the tree, yet no path"
    assert tuple(path[0]) == tuple(rr.robot_ne) and tuple(path[-1]) == tuple(GOAL)
    raw = rr.tree_path()  # the tree's own path is valid too (path() also validates)
    assert raw is not None
    for p in (path, raw):
        for k in range(len(p) - 1):
            assert math.isfinite(motion_cost(pr, tuple(p[k]), tuple(p[k + 1])))
    # the robot's node is consistent right after the repair, before any settling
    assert rr.g[rr.bot] == pytest.approx(dist[rr.bot], rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("variant", list(VARIANTS))
@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    seed=st.integers(0, 10_000),
    blocks=st.lists(
        st.tuples(st.integers(0, N - 1), st.integers(0, N - 1), st.integers(1, 5)), max_size=6
    ),
    ops=st.lists(update, min_size=1, max_size=5),
)
def test_every_variant_matches_a_fresh_search_after_any_updates(
    variant: str,
    seed: int,
    blocks: list[tuple[int, int, int]],
    ops: list[tuple[str, int, int, int]],
) -> None:
    step, batch = VARIANTS[variant]
    terrain = _terrain(seed)
    cost = terrain.copy()
    for i, j, r in blocks:
        cost[_disc(cost.shape, i, j, r)] = np.inf
    _keep_clear(cost, terrain)
    pr = Problem(cost, RES, 0.0, 0.0, START, GOAL)
    rr = RRTX(pr, seed=seed, lattice_step=step)
    rr.batch_repair_edges = batch
    if step:
        rr.seed_lattice(step)
        rr._connect_robot()
    else:
        rr.grow(150)
    ever = set(_stored(rr))
    robot = START
    for op in ops:
        if op[0] == "move":
            p = ((op[1] + 0.5) * RES, (op[2] + 0.5) * RES)
            if math.isfinite(cost[op[1], op[2]]):
                robot = p
                rr.move_robot(robot)
        else:
            new = _apply(cost, terrain, op)
            changed = np.argwhere(new != cost)
            if len(changed) == 0:
                continue
            (i0, j0), (i1, j1) = changed.min(axis=0), changed.max(axis=0) + 1
            cost = new
            pr = Problem(cost, RES, 0.0, 0.0, robot, GOAL)
            rr.update_costs(pr, (int(i0), int(i1), int(j0), int(j1)))
        dist = _fresh_dijkstra(rr)
        _check_graph(rr, pr, ever)
        _check_path(rr, pr, dist)
    rr.settle()
    dist = _fresh_dijkstra(rr)
    g = np.asarray(rr.g)
    both_inf = np.isinf(g) & np.isinf(dist)
    assert np.allclose(g[~both_inf], dist[~both_inf], rtol=1e-9, atol=1e-9), (
        f"{int((~np.isclose(g, dist) & ~both_inf).sum())} of {len(g)} nodes inconsistent"
    )
