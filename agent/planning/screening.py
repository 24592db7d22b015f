"""Screening: every candidate trajectory is checked against the mode's hard STL specs before
it is flown; a violating one has only its offending segment repaired (the paper): the cost
map is re-weighted around where the violation happened and the path is replanned between the
waypoints around it, keeping the rest; the segment grows on each round, then a full replan on
the re-weighted map, then a typed failure the runtime turns into a hold.

Candidates are classified as the paper's figure does: `preferred` (all specs satisfied with
margin, cost within `tolerated_cost_ratio` of the best), `tolerated` (satisfied, but dearer or
with a small margin), `violating`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..rules import Spec
from ..stl import Always, Formula, Violation, robustness, violations
from ..stl.syntax import horizon_samples
from .grid_planner import GridPlanner, shortcut
from .problem import Planner, PlanningError, Problem, crop, path_cost
from .trajectory import Trajectory


class ScreeningFailed(PlanningError):
    kind = "screening_failed"

    def __init__(self, message: str, inherited: bool = False) -> None:
        super().__init__(message)
        # every candidate failed only from the route's first sample: an obligation flown
        # before the route (`judge`'s history) that no route can meet any more
        self.inherited = inherited


@dataclass(frozen=True)
class SpecResult:
    rule_id: str
    robustness: float
    violations: tuple[Violation, ...]


@dataclass
class Candidate:
    path: np.ndarray
    trajectory: Trajectory
    cost: float
    results: tuple[SpecResult, ...]
    classification: str = "violating"
    note: str = ""

    @property
    def satisfied(self) -> bool:
        return all(r.robustness >= 0 for r in self.results)

    @property
    def margin(self) -> float:
        return min((r.robustness for r in self.results), default=math.inf)


@dataclass
class ScreeningResult:
    best: Candidate
    candidates: list[Candidate] = field(default_factory=list)
    rounds: int = 0


SignalFn = Callable[[Trajectory], dict[str, np.ndarray]]
# the pessimistic signals of a trajectory from its optimistic ones (`commit_problems`)
PessimisticFn = Callable[[Trajectory, dict[str, np.ndarray]], dict[str, np.ndarray]]
TrajectoryFn = Callable[[np.ndarray], Trajectory]


def judge(
    phi: Formula,
    sig: Mapping[str, np.ndarray],
    dt: float,
    history: Mapping[str, np.ndarray] | None = None,
) -> tuple[float, tuple[Violation, ...]]:
    """Robustness of a route's signals for `phi`, and its violations (seconds from the
    route's start).

    `history`: the signals flown just before the route starts. For a rule `G[0,inf] psi`
    the obligations still open now (psi at the last `horizon(psi)` samples flown, whose
    windows reach into the route) are judged with the route as their continuation: after 4 s
    on the sidewalk a route must leave it within 1 s under a 5 s exit rule, not 5 s (a route
    screened from its own start alone let a vehicle stay 9 s on a sidewalk ring). Older
    samples are not judged: what is over cannot be changed by a route."""
    keep = 0
    full = isinstance(phi, Always) and phi.lo == 0 and math.isinf(phi.hi)
    if history and full and all(k in history for k in sig):
        assert isinstance(phi, Always)
        h = horizon_samples(phi.arg, dt)
        lens = {len(history[k]) for k in sig}
        if math.isfinite(h) and h > 0 and len(lens) == 1:
            keep = int(min(h, lens.pop()))
    if keep and history is not None:
        past = {k: np.asarray(history[k], float)[-keep:] for k in sig}
        sig = {k: np.concatenate([past[k], v]) for k, v in sig.items()}
    rho = float(robustness(phi, sig, dt)[0])
    if rho >= 0:
        return rho, ()
    shift = keep * dt
    viol = tuple(
        v._replace(t_start=max(0.0, v.t_start - shift), t_end=max(0.0, v.t_end - shift))
        for v in violations(phi, sig, dt)
    )
    return rho, viol


def commit_problems(
    specs: Sequence[Spec],
    traj: Trajectory,
    sig: dict[str, np.ndarray],
    pessimistic: PessimisticFn | None,
    commit_m: float,
    dt: float,
    history: Mapping[str, np.ndarray] | None = None,
) -> list[SpecResult]:
    """What the route is about to commit to, judged pessimistically about unseen cells.

    Routes are screened optimistically (an unseen cell is nothing in particular); a rule
    broken under the pessimistic reading (an unseen cell is what was seen last along the
    route: a sidewalk goes on) must not start being broken within `commit_m` of the route's
    start (the stopping distance, with the reaction time). Farther on, the camera will have
    seen it before the vehicle has to decide. Screened optimistically only, a vehicle flew
    straight onto a sidewalk ring too wide to leave in time (`config/scenarios/
    infeasible.yaml`, which still shows a later way in); pessimistic everywhere, it took a
    26 m detour around a 1.5 m band whose far edge it had not seen yet."""
    n = len(next(iter(sig.values()))) if sig else 0
    if commit_m <= 0 or n == 0:
        return []
    # the signals may start later than the trajectory (judged from out of the buffer)
    pos, t = traj.pos_ne_m[len(traj.t_s) - n :], traj.t_s[len(traj.t_s) - n :]
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    k_commit = int(np.searchsorted(arc, commit_m, side="right"))
    t_commit = float(t[min(k_commit, n - 1)] - t[0])
    out: list[SpecResult] = []
    if pessimistic is not None:
        worst = pessimistic(traj, sig)
        for s in specs:
            rho, viol = judge(s.screened, worst, dt, history)
            soon = tuple(v for v in viol if v.t_start <= t_commit)
            if rho < 0 and soon:
                out.append(SpecResult(f"{s.rule_id} (unseen ahead)", rho, soon))
    return out


class Screener:
    def __init__(
        self,
        specs: Sequence[Spec],
        signals: SignalFn,
        make_trajectory: TrajectoryFn,
        dt_s: float,
        margin: float = 0.05,
        reweight: float = 4.0,
        reweight_radius_m: float = 3.0,
        max_rounds: int = 4,
        tolerated_cost_ratio: float = 1.1,
        history: Mapping[str, np.ndarray] | None = None,
        pessimistic: PessimisticFn | None = None,
        commit_m: float = 0.0,
    ) -> None:
        self.specs = [s for s in specs if s.kind in ("hard", "map")]
        self.history = history
        self.pessimistic = pessimistic
        self.commit_m = commit_m
        self.signals = signals
        self.make_trajectory = make_trajectory
        self.dt_s = dt_s
        self.margin = margin
        self.reweight = reweight
        self.radius = reweight_radius_m
        self.max_rounds = max_rounds
        self.tolerated_cost_ratio = tolerated_cost_ratio

    def evaluate(self, problem: Problem, path: np.ndarray, note: str = "") -> Candidate:
        traj = self.make_trajectory(path)
        sig = self.signals(traj)
        results = []
        for s in self.specs:
            rho, viol = judge(s.screened, sig, self.dt_s, self.history)
            results.append(SpecResult(s.rule_id, rho, viol))
        if self.specs:
            results += commit_problems(
                self.specs, traj, sig, self.pessimistic, self.commit_m, self.dt_s, self.history
            )
        return Candidate(path, traj, path_cost(problem, path), tuple(results), note=note)

    def screen(self, problem: Problem, planner: Planner | None = None) -> ScreeningResult:
        planner = planner or GridPlanner()
        first = self.evaluate(problem, planner.solve(problem), "initial")
        out = ScreeningResult(first, [first])
        cand, weighted = first, problem
        for rnd in range(1, self.max_rounds + 2):
            if cand.satisfied:
                break
            out.rounds = rnd
            spots = self._offending_positions(cand)
            weighted = self._reweighted(weighted, spots)
            if rnd <= self.max_rounds:
                path = self._repair_segment(weighted, cand.path, spots, grow=rnd, planner=planner)
                note = f"segment repair, round {rnd}"
            else:
                path = planner.solve(weighted)
                note = "full replan on the re-weighted map"
            cand = self.evaluate(problem, path, note)
            out.candidates.append(cand)
        self._classify(out.candidates)
        ok = [c for c in out.candidates if c.satisfied]
        if not ok:
            worst = min(cand.results, key=lambda r: r.robustness)
            failing = [r for c in out.candidates for r in c.results if r.robustness < 0]
            inherited = self.history is not None and all(
                r.violations and all(v.t_start <= 1e-9 for v in r.violations) for r in failing
            )
            raise ScreeningFailed(
                f"no candidate satisfies {worst.rule_id} "
                f"(robustness {worst.robustness:.3f}) after {out.rounds} rounds",
                inherited=inherited,
            )
        out.best = min(ok, key=lambda c: (c.classification != "preferred", c.cost))
        return out

    def _offending_positions(self, cand: Candidate) -> np.ndarray:
        traj = cand.trajectory
        pts = []
        for r in cand.results:
            for v in r.violations:
                sel = (traj.t_s >= v.t_start - 1e-9) & (traj.t_s <= v.t_end + 1e-9)
                pts.append(traj.pos_ne_m[sel])
        return np.concatenate(pts) if pts else np.zeros((0, 2))

    def _reweighted(self, problem: Problem, spots: np.ndarray) -> Problem:
        """Costs multiplied once around where the violation happened (lethal cells stay
        lethal). Overlapping discs used to compound the factor, 4^50 overflowed to inf and
        the goal became "lethal" (a failed plan on a free map)."""
        cost = problem.cost.copy()
        r = problem.resolution_m
        rows, cols = cost.shape
        rad = int(math.ceil(self.radius / r))
        near = np.zeros(cost.shape, dtype=bool)
        for n, e in spots[:: max(1, len(spots) // 50)]:
            i, j = problem.cell((float(n), float(e)))
            i0, i1 = max(0, i - rad), min(rows, i + rad + 1)
            j0, j1 = max(0, j - rad), min(cols, j + rad + 1)
            if i0 >= i1 or j0 >= j1:
                continue
            ii, jj = np.mgrid[i0:i1, j0:j1]
            near[i0:i1, j0:j1] |= np.hypot(ii - i, jj - j) <= rad
        cost[near] *= self.reweight  # inf stays inf
        return Problem(
            cost, r, problem.origin_n_m, problem.origin_e_m, problem.start_ne_m, problem.goal_ne_m
        )

    def _repair_segment(
        self, problem: Problem, path: np.ndarray, spots: np.ndarray, grow: int, planner: Planner
    ) -> np.ndarray:
        """Replan between the waypoints around the offending stretch; keep the rest."""
        seg = _segments_near(path, spots)
        a = max(0, int(seg.min()) - (grow - 1))
        b = min(len(path) - 1, int(seg.max()) + 1 + (grow - 1))
        sub = _cropped(problem, path[a], path[b], margin_m=self.radius * (1 + grow))
        middle = planner.solve(sub)
        # smoothed on the re-weighted map (keeps the repair); the rest is kept as it was: the
        # whole spliced path used to be shortcut, so waypoints far from the violation moved
        middle = shortcut(problem, np.asarray(middle, float))
        return np.concatenate([path[:a], middle, path[b + 1 :]])

    def _classify(self, cands: list[Candidate]) -> None:
        ok = [c for c in cands if c.satisfied]
        best = min((c.cost for c in ok), default=math.inf)
        for c in cands:
            if not c.satisfied:
                c.classification = "violating"
            elif c.margin >= self.margin and c.cost <= best * self.tolerated_cost_ratio:
                c.classification = "preferred"
            else:
                c.classification = "tolerated"


def _segments_near(path: np.ndarray, spots: np.ndarray) -> np.ndarray:
    """Index of the path segment nearest to each spot."""
    a, b = path[:-1], path[1:]
    d = b - a
    L2 = np.maximum((d**2).sum(axis=1), 1e-12)
    t = np.clip(((spots[:, None, :] - a[None]) * d[None]).sum(axis=2) / L2[None], 0, 1)
    proj = a[None] + t[..., None] * d[None]
    dist = np.linalg.norm(spots[:, None, :] - proj, axis=2)
    return np.asarray(dist.argmin(axis=1))


def _cropped(problem: Problem, a: np.ndarray, b: np.ndarray, margin_m: float) -> Problem:
    sub = crop(problem, np.array([a, b], float), margin_m)
    return Problem(
        sub.cost,
        sub.resolution_m,
        sub.origin_n_m,
        sub.origin_e_m,
        (float(a[0]), float(a[1])),
        (float(b[0]), float(b[1])),
    )
