"""Compiled kernels (numba) under the planners: the exact line integral of the cost map, the
shortcut pass, Dijkstra and the RRT-X steps over a graph held in arrays.

The graph layout (one `Graph` tuple of arrays, owned by `rrtx.RRTX`):
- nodes: `pos` (n, 2) north/east, `g` cost-to-goal, `lmc` look-ahead, `parent` (next node
  towards the goal, -1 none), `head` the node's first half-edge, `inq` queue membership;
- edges: `eu`, `ev` the endpoints, `ew` the cost now (inf: crosses a lethal cell, so not in
  the graph), each edge's crossed cells in compressed rows (`ec_ptr` -> `ci`, `cj`, `cf` the
  length fraction per cell) and its cell bounding box `ebb`, so a cost-map window
  re-evaluates exactly the edges it touches;
- adjacency: forward star, with edge ids: half-edge 2e runs eu -> ev, 2e + 1 runs ev -> eu,
  `hnext` chains a node's half-edges (laid out in compressed-row order at seeding).
The priority queue is a binary heap over (min(g, lmc), g) with lazy deletion (`inq`).

Every kernel is a plain function of arrays (no Python objects), compiled once and cached on
disk (`cache=True`): the first call in a fresh checkout compiles for a few seconds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

INF = math.inf


class Graph(NamedTuple):
    pos: np.ndarray
    g: np.ndarray
    lmc: np.ndarray
    parent: np.ndarray
    head: np.ndarray
    inq: np.ndarray
    eu: np.ndarray
    ev: np.ndarray
    ew: np.ndarray
    elen: np.ndarray
    ec_ptr: np.ndarray
    ci: np.ndarray
    cj: np.ndarray
    cf: np.ndarray
    ebb: np.ndarray
    hnext: np.ndarray


# -- the exact line integral -------------------------------------------------------------------
@njit(cache=True)
def _axis_ts(u0: float, u1: float, out: np.ndarray) -> int:
    """Parameters t in (0, 1) where the segment u0 -> u1 crosses integer lines, ascending
    (`problem.crossings`' lines: the integers strictly between floor(lo) and ceil(hi))."""
    d = u1 - u0
    if abs(d) <= 1e-12:
        return 0
    lo, hi = min(u0, u1), max(u0, u1)
    a, b = math.floor(lo) + 1, math.ceil(hi)
    k = 0
    if d > 0:
        for line in range(a, b):
            out[k] = min(max((line - u0) / d, 0.0), 1.0)
            k += 1
    else:
        for line in range(b - 1, a - 1, -1):
            out[k] = min(max((line - u0) / d, 0.0), 1.0)
            k += 1
    return k


@njit(cache=True)
def _pieces(u0i: float, u0j: float, u1i: float, u1j: float, ts: np.ndarray) -> int:
    """The sorted, distinct cut parameters 0 .. 1 of a segment in cell units (into `ts`)."""
    na = _axis_ts(u0i, u1i, ts[2:])
    tmp = np.empty(int(abs(u1j - u0j)) + 3)
    nb = _axis_ts(u0j, u1j, tmp)
    merged = np.empty(na + nb)
    x, y, k = 0, 0, 0
    while x < na or y < nb:
        if y >= nb or (x < na and ts[2 + x] <= tmp[y]):
            merged[k] = ts[2 + x]
            x += 1
        else:
            merged[k] = tmp[y]
            y += 1
        k += 1
    ts[0] = 0.0
    n = 1
    for q in range(k):
        if merged[q] != ts[n - 1]:
            ts[n] = merged[q]
            n += 1
    if ts[n - 1] != 1.0:
        ts[n] = 1.0
        n += 1
    return n


@njit(cache=True)
def segment_cells(
    res: float,
    on: float,
    oe: float,
    an: float,
    ae: float,
    bn: float,
    be: float,
    out_i: np.ndarray,
    out_j: np.ndarray,
    out_f: np.ndarray,
) -> int:
    """The cells the segment a -> b crosses and the length fraction in each (as
    `problem.crossings`); returns how many were written."""
    u0i, u0j = (an - on) / res, (ae - oe) / res
    u1i, u1j = (bn - on) / res, (be - oe) / res
    ts = np.empty(int(abs(u1i - u0i)) + int(abs(u1j - u0j)) + 8)
    n = _pieces(u0i, u0j, u1i, u1j, ts)
    for q in range(n - 1):
        mid = (ts[q] + ts[q + 1]) / 2
        out_i[q] = math.floor(u0i + (u1i - u0i) * mid)
        out_j[q] = math.floor(u0j + (u1j - u0j) * mid)
        out_f[q] = ts[q + 1] - ts[q]
    return n - 1


@njit(cache=True)
def segment_cost(
    cost: np.ndarray, res: float, on: float, oe: float, an: float, ae: float, bn: float, be: float
) -> float:
    """`problem.motion_cost`, compiled: the exact line integral (inf through a lethal cell or
    off the map)."""
    length = math.hypot(bn - an, be - ae)
    if length == 0:
        return 0.0
    u0i, u0j = (an - on) / res, (ae - oe) / res
    u1i, u1j = (bn - on) / res, (be - oe) / res
    ts = np.empty(int(abs(u1i - u0i)) + int(abs(u1j - u0j)) + 8)
    n = _pieces(u0i, u0j, u1i, u1j, ts)
    rows, cols = cost.shape
    acc = 0.0
    for q in range(n - 1):
        mid = (ts[q] + ts[q + 1]) / 2
        i = math.floor(u0i + (u1i - u0i) * mid)
        j = math.floor(u0j + (u1j - u0j) * mid)
        if i < 0 or j < 0 or i >= rows or j >= cols:
            return INF
        c = cost[i, j]
        if not math.isfinite(c):
            return INF
        acc += c * (ts[q + 1] - ts[q])
    return length * acc


@njit(cache=True)
def path_cost(cost: np.ndarray, res: float, on: float, oe: float, path: np.ndarray) -> float:
    total = 0.0
    for k in range(len(path) - 1):
        total += segment_cost(
            cost, res, on, oe, path[k, 0], path[k, 1], path[k + 1, 0], path[k + 1, 1]
        )
    return total


@njit(cache=True)
def shortcut(
    cost: np.ndarray, res: float, on: float, oe: float, path: np.ndarray, window: int
) -> np.ndarray:
    """`grid_planner.shortcut`, compiled: replace runs of waypoints by one segment where that
    is no dearer (greedy, forward; never a lethal shortcut)."""
    n = len(path)
    keep = np.empty(n, np.int64)
    keep[0] = 0
    m, k = 1, 0
    while k < n - 1:
        best = k + 1
        run = segment_cost(
            cost, res, on, oe, path[k, 0], path[k, 1], path[k + 1, 0], path[k + 1, 1]
        )
        for j in range(k + 2, min(n, k + window + 1)):
            run += segment_cost(
                cost, res, on, oe, path[j - 1, 0], path[j - 1, 1], path[j, 0], path[j, 1]
            )
            direct = segment_cost(cost, res, on, oe, path[k, 0], path[k, 1], path[j, 0], path[j, 1])
            if math.isfinite(direct) and direct <= run + 1e-9:
                best = j
        keep[m] = best
        m += 1
        k = best
    return path[keep[:m]].copy()


# -- edges -----------------------------------------------------------------------------------
@njit(cache=True)
def edge_cost(cost: np.ndarray, e: int, G: Graph) -> float:
    """An edge's exact cost on `cost` from its stored cells."""
    acc = 0.0
    for q in range(G.ec_ptr[e], G.ec_ptr[e + 1]):
        c = cost[G.ci[q], G.cj[q]]
        if not math.isfinite(c):
            return INF
        acc += c * G.cf[q]
    return G.elen[e] * acc


@njit(cache=True)
def set_all_edge_costs(cost: np.ndarray, e0: int, e1: int, G: Graph) -> None:
    for e in range(e0, e1):
        G.ew[e] = edge_cost(cost, e, G)


@njit(cache=True)
def changed_edges(
    cost: np.ndarray, m: int, i0: int, i1: int, j0: int, j1: int, G: Graph
) -> tuple[np.ndarray, np.ndarray]:
    """The edges (of the first m) crossing the window [i0, i1) x [j0, j1) whose exact cost
    changed on `cost`: (edge ids, new costs)."""
    ids = np.empty(m, np.int64)
    ws = np.empty(m)
    k = 0
    bb = G.ebb
    for e in range(m):
        if bb[e, 1] < i0 or bb[e, 0] >= i1 or bb[e, 3] < j0 or bb[e, 2] >= j1:
            continue
        w = edge_cost(cost, e, G)
        if w != G.ew[e]:
            ids[k] = e
            ws[k] = w
            k += 1
    return ids[:k].copy(), ws[:k].copy()


@njit(cache=True)
def lattice_edges(
    R: int,
    C: int,
    k: int,
    n0: int,
    moves: np.ndarray,
    pat_i: np.ndarray,
    pat_j: np.ndarray,
    pat_f: np.ndarray,
    pat_ptr: np.ndarray,
    res: float,
    rows: int,
    cols: int,
    m0: int,
    c0: int,
    G: Graph,
) -> tuple[int, int]:
    """The 16-connected edges of an R x C lattice of nodes n0 + I C + J (every k cells),
    each with its crossed cells from the move's pattern; returns the new (edges, cells)."""
    m, c = m0, c0
    for q in range(len(moves)):
        a, b = moves[q, 0], moves[q, 1]
        length = res * k * math.hypot(a, b)
        p0, p1 = pat_ptr[q], pat_ptr[q + 1]
        for ii in range(R - a):
            for jj in range(max(0, -b), C - max(0, b)):
                ok = True
                for p in range(p0, p1):
                    ci, cj = k * ii + pat_i[p], k * jj + pat_j[p]
                    if ci < 0 or cj < 0 or ci >= rows or cj >= cols:
                        ok = False
                        break
                if not ok:
                    continue
                G.eu[m] = n0 + ii * C + jj
                G.ev[m] = n0 + (ii + a) * C + jj + b
                G.elen[m] = length
                for p in range(p0, p1):
                    G.ci[c] = k * ii + pat_i[p]
                    G.cj[c] = k * jj + pat_j[p]
                    G.cf[c] = pat_f[p]
                    c += 1
                G.ec_ptr[m + 1] = c
                m += 1
    return m, c


@njit(cache=True)
def edge_boxes(m0: int, m1: int, G: Graph) -> None:
    """Each edge's cell bounding box (rows min, max, columns min, max)."""
    for e in range(m0, m1):
        q0, q1 = G.ec_ptr[e], G.ec_ptr[e + 1]
        i0 = i1 = G.ci[q0]
        j0 = j1 = G.cj[q0]
        for q in range(q0 + 1, q1):
            i0, i1 = min(i0, G.ci[q]), max(i1, G.ci[q])
            j0, j1 = min(j0, G.cj[q]), max(j1, G.cj[q])
        G.ebb[e, 0], G.ebb[e, 1], G.ebb[e, 2], G.ebb[e, 3] = i0, i1, j0, j1


@njit(cache=True)
def bucket_insert(
    v0: int, v1: int, pos: np.ndarray, bucket_m: float, on: float, oe: float,
    bhead: np.ndarray, bnext: np.ndarray,
) -> None:  # fmt: skip
    for v in range(v0, v1):
        a = math.floor((pos[v, 0] - on) / bucket_m)
        b = math.floor((pos[v, 1] - oe) / bucket_m)
        bnext[v] = bhead[a, b]
        bhead[a, b] = v


@njit(cache=True)
def link_half_edges_from(
    src: np.ndarray, h0: int, n: int, head: np.ndarray, hnext: np.ndarray
) -> None:
    """Chain the half-edges h0 + q (source src[q]) into the forward star, ascending per
    node, in front of what each node already had."""
    last = np.full(n, -1, np.int64)
    first = np.full(n, -1, np.int64)
    for q in range(len(src)):
        v, h = src[q], h0 + q
        if first[v] < 0:
            first[v] = h
        else:
            hnext[last[v]] = h
        last[v] = h
    for v in range(n):
        if first[v] >= 0:
            hnext[last[v]] = head[v]
            head[v] = first[v]


@njit(cache=True)
def many_segment_cells(
    res: float,
    on: float,
    oe: float,
    a: np.ndarray,
    B: np.ndarray,
    out_i: np.ndarray,
    out_j: np.ndarray,
    out_f: np.ndarray,
) -> np.ndarray:
    """The cells of the segments a -> B[q], packed one after the other; the count each."""
    counts = np.empty(len(B), np.int64)
    at = 0
    for q in range(len(B)):
        c = segment_cells(
            res, on, oe, a[0], a[1], B[q, 0], B[q, 1], out_i[at:], out_j[at:], out_f[at:]
        )
        counts[q] = c
        at += c
    return counts


@njit(cache=True)
def parent_chain(v: int, goal: int, parent: np.ndarray, n: int) -> np.ndarray:
    """The nodes v, parent(v), ... goal; empty when the chain breaks or loops."""
    out = np.empty(n, np.int64)
    k = 0
    while v >= 0 and k < n:
        out[k] = v
        k += 1
        if v == goal:
            return out[:k].copy()
        v = parent[v]
    return out[:0].copy()


@njit(cache=True)
def _other(h: int, G: Graph) -> int:
    e = h >> 1
    return G.ev[e] if (h & 1) == 0 else G.eu[e]


# -- Dijkstra ---------------------------------------------------------------------------------
@njit(cache=True)
def _hpush(hk: np.ndarray, hv: np.ndarray, size: int, k: float, v: int) -> int:
    i = size
    hk[i] = k
    hv[i] = v
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= hk[i]:
            break
        hk[p], hk[i] = hk[i], hk[p]
        hv[p], hv[i] = hv[i], hv[p]
        i = p
    return size + 1


@njit(cache=True)
def _hpop(hk: np.ndarray, hv: np.ndarray, size: int) -> int:
    size -= 1
    hk[0], hv[0] = hk[size], hv[size]
    i = 0
    while True:
        a, b, s = 2 * i + 1, 2 * i + 2, i
        if a < size and hk[a] < hk[s]:
            s = a
        if b < size and hk[b] < hk[s]:
            s = b
        if s == i:
            return size
        hk[s], hk[i] = hk[i], hk[s]
        hv[s], hv[i] = hv[i], hv[s]
        i = s


@njit(cache=True)
def dijkstra_tree(n: int, root: int, G: Graph) -> None:
    """The root-rooted shortest-path tree over the whole graph, into g = lmc and parent."""
    g, parent = G.g, G.parent
    for v in range(n):
        g[v] = INF
        parent[v] = -1
    done = np.zeros(n, np.bool_)
    cap = 2 * len(G.eu) + n + 1
    hk = np.empty(cap)
    hv = np.empty(cap, np.int64)
    g[root] = 0.0
    size = _hpush(hk, hv, 0, 0.0, root)
    while size > 0:
        d, v = hk[0], hv[0]
        size = _hpop(hk, hv, size)
        if done[v]:
            continue
        done[v] = True
        h = G.head[v]
        while h >= 0:
            w = G.ew[h >> 1]
            if w < INF:
                u = _other(h, G)
                nd = d + w
                if nd < g[u]:
                    g[u] = nd
                    parent[u] = v
                    size = _hpush(hk, hv, size, nd, u)
            h = G.hnext[h]
    for v in range(n):
        G.lmc[v] = g[v]
        G.inq[v] = False


# -- the RRT-X queue ------------------------------------------------------------------------
class Queue(NamedTuple):
    k1: np.ndarray
    k2: np.ndarray
    v: np.ndarray
    size: np.ndarray  # one element: the heap's length


@njit(cache=True)
def _less(a1: float, a2: float, b1: float, b2: float) -> bool:
    return a1 < b1 or (a1 == b1 and a2 < b2)


@njit(cache=True)
def _sift_push(k1: float, k2: float, v: int, Q: Queue) -> None:
    i = Q.size[0]
    Q.k1[i], Q.k2[i], Q.v[i] = k1, k2, v
    Q.size[0] = i + 1
    while i > 0:
        p = (i - 1) >> 1
        if not _less(Q.k1[i], Q.k2[i], Q.k1[p], Q.k2[p]):
            break
        Q.k1[p], Q.k1[i] = Q.k1[i], Q.k1[p]
        Q.k2[p], Q.k2[i] = Q.k2[i], Q.k2[p]
        Q.v[p], Q.v[i] = Q.v[i], Q.v[p]
        i = p


@njit(cache=True)
def verify_queue(v: int, G: Graph, Q: Queue) -> None:
    """Push v with its key (min(g, lmc), g). A full heap holds stale entries (lazy
    deletion): it is rebuilt first from the queued nodes with their current keys (the
    owner keeps room for one entry per node and more)."""
    if Q.size[0] >= len(Q.v):
        Q.size[0] = 0
        for u in range(len(G.inq)):
            if G.inq[u] and u != v:
                _sift_push(min(G.g[u], G.lmc[u]), G.g[u], u, Q)
    G.inq[v] = True
    _sift_push(min(G.g[v], G.lmc[v]), G.g[v], v, Q)


@njit(cache=True)
def _drop_top(Q: Queue) -> None:
    size = Q.size[0] - 1
    Q.k1[0], Q.k2[0], Q.v[0] = Q.k1[size], Q.k2[size], Q.v[size]
    Q.size[0] = size
    i = 0
    while True:
        a, b, s = 2 * i + 1, 2 * i + 2, i
        if a < size and _less(Q.k1[a], Q.k2[a], Q.k1[s], Q.k2[s]):
            s = a
        if b < size and _less(Q.k1[b], Q.k2[b], Q.k1[s], Q.k2[s]):
            s = b
        if s == i:
            return
        Q.k1[s], Q.k1[i] = Q.k1[i], Q.k1[s]
        Q.k2[s], Q.k2[i] = Q.k2[i], Q.k2[s]
        Q.v[s], Q.v[i] = Q.v[i], Q.v[s]
        i = s


@njit(cache=True)
def _clean_top(G: Graph, Q: Queue) -> None:
    while Q.size[0] > 0 and not G.inq[Q.v[0]]:
        _drop_top(Q)


# -- the RRT-X steps (Otte & Frazzoli 2016) ----------------------------------------------
@njit(cache=True)
def find_parent(v: int, goal: int, G: Graph) -> None:
    """updateLMC: v's best parent among its neighbours (not its own children)."""
    if v == goal:
        return
    best, bp = INF, -1
    h = G.head[v]
    while h >= 0:
        w = G.ew[h >> 1]
        if w < INF:
            u = _other(h, G)
            if G.parent[u] != v and G.lmc[u] < INF and w + G.lmc[u] < best:
                best, bp = w + G.lmc[u], u
        h = G.hnext[h]
    G.lmc[v] = best
    G.parent[v] = bp


@njit(cache=True)
def rewire_neighbours(v: int, eps: float, G: Graph, Q: Queue) -> None:
    if G.g[v] - G.lmc[v] > eps:  # cullNeighbours' check: stale neighbours re-enter the queue
        h = G.head[v]
        while h >= 0:
            if G.ew[h >> 1] < INF:
                u = _other(h, G)
                if u != G.parent[v] and G.g[u] - G.lmc[u] > eps:
                    verify_queue(u, G, Q)
            h = G.hnext[h]
    h = G.head[v]
    while h >= 0:
        w = G.ew[h >> 1]
        if w < INF:
            u = _other(h, G)
            if u != G.parent[v] and G.lmc[u] > w + G.lmc[v] + eps:
                G.lmc[u] = w + G.lmc[v]
                G.parent[u] = v
                if G.g[u] - G.lmc[u] > eps:
                    verify_queue(u, G, Q)
        h = G.hnext[h]


@njit(cache=True)
def reduce_inconsistency(
    bot: int, goal: int, settle: bool, eps: float, max_pops: int, G: Graph, Q: Queue
) -> bool:
    """Process inconsistent nodes until the robot's node is consistent (or, with `settle`,
    until none is left). Stops after `max_pops` (the caller's deadline check): returns
    whether it finished."""
    pops = 0
    while True:
        _clean_top(G, Q)
        if Q.size[0] == 0:
            return True
        if bot >= 0 and not settle:
            gb, lb = G.g[bot], G.lmc[bot]
            if not (
                _less(Q.k1[0], Q.k2[0], min(gb, lb), gb) or lb != gb or gb == INF or G.inq[bot]
            ):
                return True
        v = Q.v[0]
        _drop_top(Q)
        G.inq[v] = False
        if G.g[v] - G.lmc[v] > eps:
            find_parent(v, goal, G)
            rewire_neighbours(v, eps, G, Q)
        G.g[v] = G.lmc[v]
        pops += 1
        if pops >= max_pops:
            return False


@njit(cache=True)
def propagate_descendants(n: int, orphan: np.ndarray, G: Graph, Q: Queue) -> None:
    """Orphaned subtrees lose their cost; their neighbours re-enter the queue."""
    # children as compressed rows from the parent array
    cnt = np.zeros(n + 1, np.int64)
    for v in range(n):
        if G.parent[v] >= 0:
            cnt[G.parent[v] + 1] += 1
    for v in range(n):
        cnt[v + 1] += cnt[v]
    kids = np.empty(max(cnt[n], 1), np.int64)
    fill = cnt[:-1].copy()
    for v in range(n):
        p = G.parent[v]
        if p >= 0:
            kids[fill[p]] = v
            fill[p] += 1
    seen = orphan.copy()
    stack = np.flatnonzero(orphan)
    top = len(stack)
    stack = np.concatenate((stack, np.empty(n, np.int64)))
    while top > 0:
        top -= 1
        v = stack[top]
        for q in range(cnt[v], cnt[v + 1]):
            c = kids[q]
            if not seen[c]:
                seen[c] = True
                stack[top] = c
                top += 1
    for v in range(n):
        if seen[v]:
            h = G.head[v]
            while h >= 0:
                if G.ew[h >> 1] < INF:
                    u = _other(h, G)
                    if not seen[u]:
                        G.g[u] = INF
                        verify_queue(u, G, Q)
                h = G.hnext[h]
    for v in range(n):
        if seen[v]:
            G.g[v] = INF
            G.lmc[v] = INF
            G.parent[v] = -1
            verify_queue(v, G, Q)


@njit(cache=True)
def apply_changes(
    n: int, ids: np.ndarray, ws: np.ndarray, goal: int, eps: float, G: Graph, Q: Queue
) -> None:
    """New edge costs, the incremental way: a lethal or dearer parent edge orphans the
    subtree behind it; a cheaper edge makes its endpoint inconsistent."""
    orphan = np.zeros(n, np.bool_)
    for k in range(len(ids)):
        e, c = ids[k], ws[k]
        old = G.ew[e]
        G.ew[e] = c
        u, v = G.eu[e], G.ev[e]
        for a, b in ((u, v), (v, u)):
            if G.parent[a] == b and c > old:
                orphan[a] = True
            elif c < INF and G.lmc[a] > c + G.lmc[b]:
                find_parent(a, goal, G)
                verify_queue(a, G, Q)
    if orphan.any():
        propagate_descendants(n, orphan, G, Q)
    for v in range(n):
        if G.inq[v] and not orphan[v] and G.g[v] - G.lmc[v] > eps:
            find_parent(v, goal, G)


# -- neighbour queries (a bucket grid of side r over the map) ---------------------------------
@njit(cache=True)
def near(
    pn: float,
    pe: float,
    radius: float,
    bucket_m: float,
    on: float,
    oe: float,
    bhead: np.ndarray,
    bnext: np.ndarray,
    pos: np.ndarray,
) -> np.ndarray:
    """Nodes within `radius` of p, from the buckets around it."""
    br, bc = bhead.shape
    k0 = math.floor((pn - on) / bucket_m)
    k1 = math.floor((pe - oe) / bucket_m)
    span = math.ceil(radius / bucket_m)
    out = np.empty(64, np.int64)
    m = 0
    r2 = radius * radius
    for a in range(max(0, k0 - span), min(br, k0 + span + 1)):
        for b in range(max(0, k1 - span), min(bc, k1 + span + 1)):
            v = bhead[a, b]
            while v >= 0:
                dn, de = pos[v, 0] - pn, pos[v, 1] - pe
                if dn * dn + de * de <= r2:
                    if m == len(out):
                        out = np.concatenate((out, np.empty(m, np.int64)))
                    out[m] = v
                    m += 1
                v = bnext[v]
    return out[:m].copy()


@njit(cache=True)
def nearest(
    pn: float,
    pe: float,
    bucket_m: float,
    on: float,
    oe: float,
    bhead: np.ndarray,
    bnext: np.ndarray,
    pos: np.ndarray,
) -> int:
    """The nearest node: rings of buckets outwards until no closer node can remain."""
    br, bc = bhead.shape
    k0 = math.floor((pn - on) / bucket_m)
    k1 = math.floor((pe - oe) / bucket_m)
    best, bd = -1, INF
    ring = 0
    while ring <= br + bc:
        for a in range(k0 - ring, k0 + ring + 1):
            if a < 0 or a >= br:
                continue
            for b in range(k1 - ring, k1 + ring + 1):
                if b < 0 or b >= bc or (abs(a - k0) != ring and abs(b - k1) != ring):
                    continue
                v = bhead[a, b]
                while v >= 0:
                    d = math.hypot(pos[v, 0] - pn, pos[v, 1] - pe)
                    if d < bd:
                        bd, best = d, v
                    v = bnext[v]
        # every node in a ring beyond this one is at least `ring * bucket_m` away
        if best >= 0 and bd <= ring * bucket_m:
            return best
        ring += 1
    return best
