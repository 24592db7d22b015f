"""Robustness metrics of a flight (pure: numpy arrays and dataclasses in and out).

Per rule and mode segment (the stretch of the flight flown under one mode's rules):
  robustness      rho(phi, 0) on the segment, offline (`agent.stl.robustness`)
  series          rho over time of the rule's body: for `G[0,inf] psi` the values
                  rho(psi, t), whose minimum is `robustness`; otherwise rho(phi, t)
  worst           min of the series (the worst moment)
  mean_margin     mean of the series (the average robustness margin)
  mean_violation  mean of -series over the violating samples (0 when none)
  violations      number of maximal intervals where the series is negative
  violation_s, violation_fraction, first_violation_s (from the agent's start)
Samples without an obstacle in range (`dist_o_m` at its "none seen" value, `MAX_DIST_O_M`)
carry no clearance margin: they are left out of the series' statistics, and a segment with
none left reports NaN ("n/a"), never the sentinel's 9999 m. A yes/no rule (its series takes
at most two values, e.g. +-0.5 for the sidewalk and stop-sign rules) has no mean margin
(NaN): its margin is the flag's, not a distance.
Across runs (`aggregate`): the mean robustness, the mean violation magnitude over runs that
violated, the worst case, and the frequency of violating runs with a Wilson 95 % interval.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..rules import RuleSet
from ..signals import MAX_DIST_O_M
from ..stl import Always, Formula, robustness
from ..stl.offline import as_trace, evaluate_all
from ..stl.syntax import Implies, signals_of

NO_OBSTACLE_M = MAX_DIST_O_M * 0.5  # dist_o_m this large: no obstacle was in range


@dataclass(frozen=True)
class RuleMetrics:
    rule_id: str
    mode: str
    kind: str
    priority: int
    robustness: float
    worst: float
    mean_margin: float
    mean_violation: float
    violations: int
    violation_s: float
    violation_fraction: float
    first_violation_s: float | None  # from the agent's start, as every time in a summary
    t0_s: float  # the segment's start, from the agent's start
    samples: int
    # an implication rule G(A -> B) whose A never held in the segment is vacuously true:
    # "not triggered", never a pass with a margin (rules without an antecedent: True)
    triggered: bool = True


@dataclass
class RunMetrics:
    rules: list[RuleMetrics] = field(default_factory=list)
    goal_reached: bool = False
    duration_s: float = 0.0
    path_length_m: float = 0.0
    final_cost: float = math.nan
    in_buffer_m: float = math.nan
    replans: int = 0
    mode_switches: list[dict[str, Any]] = field(default_factory=list)
    hard_violations: int = 0
    signal_source: str = "estimate"  # "truth" in simulation
    belief_error: dict[str, float] = field(default_factory=dict)

    def rule(self, rule_id: str, mode: str) -> RuleMetrics | None:
        for r in self.rules:
            if r.rule_id == rule_id and r.mode == mode:
                return r
        return None

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["rules"] = [asdict(r) for r in self.rules]
        return d


def body_series(phi: Formula, signals: Mapping[str, np.ndarray], dt: float) -> np.ndarray:
    """rho over time of the rule's body (see the module docstring)."""
    if isinstance(phi, Always) and phi.lo == 0 and math.isinf(phi.hi):
        phi = phi.arg
    arrays, n = as_trace(phi, signals)
    return np.asarray(evaluate_all(phi, arrays, n, dt)[phi], float)


def antecedent(phi: Formula) -> Formula | None:
    """A of a rule G[0,inf](A -> B), else None."""
    full = isinstance(phi, Always) and phi.lo == 0 and math.isinf(phi.hi)
    if full and isinstance(phi, Always) and isinstance(phi.arg, Implies):
        return phi.arg.left
    return None


def triggered(
    phi: Formula, signals: Mapping[str, np.ndarray], dt: float, segment: tuple[int, int]
) -> bool:
    """Whether the rule's antecedent held (robustness > 0) at some sample of `segment`."""
    ante = antecedent(phi)
    if ante is None:
        return True
    arrays, n = as_trace(ante, signals)
    rho = np.asarray(evaluate_all(ante, arrays, n, dt)[ante], float)
    a, b = segment
    return bool((rho[a:b] > 0).any())


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices, inclusive, of each run of True in `mask`."""
    if not mask.any():
        return []
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def rule_metrics(
    rule_id: str,
    mode: str,
    kind: str,
    priority: int,
    phi: Formula,
    signals: Mapping[str, np.ndarray],
    dt: float,
    segment: tuple[int, int] | None = None,
    t0_s: float = 0.0,
) -> RuleMetrics:
    """Metrics of one rule over `segment` (indices [a, b)) of the trace. Temporal operators
    see the whole trace, also past the segment's end: an obligation that starts under a
    mode (leave the sidewalk within 5 s) is judged on what really followed, not cut off
    by the next mode switch."""
    n = len(next(iter(signals.values()))) if signals else 0
    a, b = segment if segment is not None else (0, n)
    if b <= a:
        nan = math.nan
        return RuleMetrics(
            rule_id, mode, kind, priority, nan, nan, nan, 0.0, 0, 0.0, 0.0, None, t0_s, 0
        )
    body = isinstance(phi, Always) and phi.lo == 0 and math.isinf(phi.hi)
    full = body_series(phi, signals, dt)
    s = full[a:b]
    if "dist_o_m" in signals_of(phi):
        none_seen = np.asarray(signals["dist_o_m"], float)[a:b] >= NO_OBSTACLE_M
        s = np.where(none_seen, np.nan, s)
    known = s[~np.isnan(s)]
    if body:
        rho0 = float(known.min()) if len(known) else math.nan
    else:
        rho0 = float(robustness(phi, signals, dt)[a])
    finite = known[np.isfinite(known)]
    yes_no = len(np.unique(finite)) <= 2
    bad = s < 0
    runs = true_runs(bad)
    first = float(t0_s + np.flatnonzero(bad)[0] * dt) if bad.any() else None
    return RuleMetrics(
        rule_id,
        mode,
        kind,
        priority,
        rho0,
        float(known.min()) if len(known) else math.nan,
        float(finite.mean()) if len(finite) and not yes_no else math.nan,
        float(-s[bad].mean()) if bad.any() else 0.0,
        len(runs),
        float(bad.sum() * dt),
        float(bad.mean()),
        first,
        t0_s,
        b - a,
        triggered(phi, signals, dt, (a, b)),
    )


def mode_segments(mode: np.ndarray) -> list[tuple[str, int, int]]:
    """(mode, first index, end index exclusive) of each contiguous stretch."""
    out: list[tuple[str, int, int]] = []
    if len(mode) == 0:
        return out
    cuts = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    bounds = [0, *cuts.tolist(), len(mode)]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        out.append((str(mode[a]), a, b))
    return out


def signal_source(samples: Mapping[str, np.ndarray], names: Sequence[str]) -> tuple[str, dict]:
    """The true signals where the record has them (simulation), else the believed ones."""
    if all(f"true_{n}" in samples and np.isfinite(samples[f"true_{n}"]).all() for n in names):
        return "truth", {n: samples[f"true_{n}"] for n in names}
    return "estimate", {n: samples[n] for n in names if n in samples}


def flight_metrics(
    samples: Mapping[str, np.ndarray],
    events: Sequence[Mapping[str, Any]],
    dt: float,
    rules: RuleSet,
    signal_names: Sequence[str],
    t0_s: float = 0.0,
    cost_map: tuple[np.ndarray, float, tuple[float, float]] | None = None,
) -> RunMetrics:
    """`t0_s`: the agent clock at start; mode-switch times are reported from it.
    `cost_map` (cost per metre, resolution, origin north/east): the final cost is the line
    integral of it along the flown track over the cells outside the buffer, and
    `in_buffer_m` the length flown inside the final map's (planning) buffer."""
    out = RunMetrics()
    t = samples.get("t_s", np.zeros(0))
    if len(t) == 0:
        return out
    source, raw = signal_source(samples, signal_names)
    sig = {k: np.asarray(v, float) for k, v in raw.items()}
    out.signal_source = source
    out.duration_s = float(t[-1] - t[0])
    prefix = "true_" if source == "truth" else ""
    ne = np.stack([samples[f"{prefix}north_m"], samples[f"{prefix}east_m"]], axis=1)
    seg_len = np.linalg.norm(np.diff(ne, axis=0), axis=1)
    out.path_length_m = float(seg_len.sum())
    if cost_map is not None and len(ne) > 1:
        cost, res, (o_n, o_e) = cost_map
        mid = (ne[1:] + ne[:-1]) / 2
        i = np.clip(((mid[:, 0] - o_n) / res).astype(int), 0, cost.shape[0] - 1)
        j = np.clip(((mid[:, 1] - o_e) / res).astype(int), 0, cost.shape[1] - 1)
        c = cost[i, j].astype(float)
        lethal = ~np.isfinite(c)
        out.final_cost = float((np.where(lethal, 0.0, c) * seg_len).sum())
        out.in_buffer_m = float(seg_len[lethal].sum())
    for m, a, b in mode_segments(np.asarray(samples["mode"])):
        mode = rules.modes[m]
        for s in (*mode.specs, *mode.soft):
            rm = rule_metrics(
                s.rule_id, m, s.kind, s.priority, s.formula, sig, dt, (a, b), float(t[a]) - t0_s
            )
            out.rules.append(rm)
            if s.kind in ("hard", "map"):
                out.hard_violations += rm.violations
    out.replans = sum(1 for e in events if e.get("kind") == "replan")
    out.goal_reached = any(
        e.get("kind") == "phase" and e.get("to_phase") == "land" and e.get("reason") == "at goal"
        for e in events
    )
    out.mode_switches = [
        {
            "t_s": e["trigger_t_s"] - t0_s,
            "from": e["from"],
            "to": e["to"],
            "reason": e["reason"],
            "latency_s": e["latency_s"],  # trigger -> the new mode's route flies
            # trigger -> the switch applied (cost map rebuilt, shield tightened, old route
            # dropped): the mission's guarantee, in every phase
            "applied_s": e["applied_t_s"] - e["trigger_t_s"] if "applied_t_s" in e else None,
            "since_crossing_s": e.get("since_crossing_s"),
            "superseded": bool(e.get("superseded", False)),
        }
        for e in events
        if e.get("kind") == "mode_switched"
    ]
    if source == "truth":
        for n in ("dist_o_m", *[x for x in signal_names if x in ("sidewalk", "grass")]):
            if n in samples:
                a_, b_ = np.asarray(samples[n], float), np.asarray(samples[f"true_{n}"], float)
                ok = np.isfinite(a_) & np.isfinite(b_) & (a_ < 1e3) & (b_ < 1e3)
                if ok.any():
                    out.belief_error[f"{n}_mae"] = float(np.abs(a_[ok] - b_[ok]).mean())
        pos_err = np.hypot(
            samples["north_m"] - samples["true_north_m"], samples["east_m"] - samples["true_east_m"]
        )
        out.belief_error["position_mae_m"] = float(np.nanmean(pos_err))
    return out


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a proportion k/n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the interval holds p itself (at k = n rounding put c + h a hair under 1)
    return (min(p, max(0.0, c - h)), max(p, min(1.0, c + h)))


@dataclass(frozen=True)
class AggregateRule:
    rule_id: str
    mode: str
    runs: int
    mean_robustness: float
    worst: float
    mean_violation: float  # over runs that violated; 0 when none did
    violation_frequency: float
    ci95: tuple[float, float]


def aggregate(runs: Sequence[RunMetrics]) -> list[AggregateRule]:
    """The paper's cross-run metrics per (rule, mode)."""
    by: dict[tuple[str, str], list[float]] = {}
    for r in runs:
        for m in r.rules:
            if math.isfinite(m.robustness):
                by.setdefault((m.rule_id, m.mode), []).append(m.robustness)
    out = []
    for (rid, mode), vals in sorted(by.items()):
        v = np.array(vals)
        bad = v < 0
        k = int(bad.sum())
        out.append(
            AggregateRule(
                rid,
                mode,
                len(v),
                float(v.mean()),
                float(v.min()),
                float(-v[bad].mean()) if k else 0.0,
                k / len(v),
                wilson(k, len(v)),
            )
        )
    return out
