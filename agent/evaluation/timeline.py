"""What happened around each hard-rule violation of a flight (pure: arrays and events in,
dataclasses and text out): the truth beside the belief, the command the agent sent, its
phase and mode, and the events in that window. A violation found on a machine whose record
is gone (a CI run of real PX4) can then be read from its report or its test's failure."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..rules import RuleSet
from ..stl import Always
from ..stl.syntax import horizon_samples, signals_of
from .metrics import body_series, mode_segments, signal_source, true_runs

KPH = 3.6
# event kinds that say nothing about the moment (one per flight, or per sample)
QUIET_EVENTS = ("camera_height", "rules_active", "monitors_finished", "end")


@dataclass(frozen=True)
class ViolationWindow:
    """The first violation of one rule in one mode, and the samples and events around it.
    Times are seconds from the agent's start, as in `summary.json`."""

    rule_id: str
    mode: str
    first_s: float  # the first violating sample
    last_s: float  # the last sample of that violating run
    worst: float  # the body's worst value in the run
    rows: tuple[dict[str, Any], ...]
    events: tuple[dict[str, Any], ...]


def _body(phi: Any) -> Any:
    return phi.arg if isinstance(phi, Always) and phi.lo == 0 and math.isinf(phi.hi) else phi


def violation_windows(
    samples: Mapping[str, np.ndarray],
    events: Sequence[Mapping[str, Any]],
    dt: float,
    rules: RuleSet,
    signal_names: Sequence[str],
    t0_s: float = 0.0,
    step_s: float = 1.0,
    lead_s: float = 3.0,
    max_horizon_s: float = 10.0,
) -> list[ViolationWindow]:
    """One window per (hard or map rule, mode segment) with a violation: from `lead_s`
    before its first violating sample to the end of that run plus the rule's horizon (what
    the violated obligation looked ahead at, at most `max_horizon_s`), sampled every
    `step_s`. Judged on the same signals as `flight_metrics` (the truth where recorded)."""
    t = np.asarray(samples.get("t_s", np.zeros(0)), float)
    if len(t) == 0:
        return []
    source, raw = signal_source(samples, signal_names)
    sig = {k: np.asarray(v, float) for k, v in raw.items()}
    out: list[ViolationWindow] = []
    for m, a, b in mode_segments(np.asarray(samples["mode"])):
        for spec in rules.modes[m].specs:
            series = body_series(spec.formula, sig, dt)[a:b]
            runs = true_runs(series < 0)
            if not runs:
                continue
            i0, i1 = a + runs[0][0], a + runs[0][1]
            horizon_s = min(horizon_samples(_body(spec.formula), dt) * dt, max_horizon_s)
            lo, hi = t[i0] - lead_s, t[i1] + horizon_s + dt
            pick = np.flatnonzero((t >= lo) & (t <= hi))
            pick = pick[np.unique(np.floor((t[pick] - lo) / step_s + 1e-9), return_index=True)[1]]
            pick = np.union1d(pick, [i0, i1])  # the violation's first and last samples
            names = sorted(signals_of(spec.formula))
            rows = tuple(_row(samples, int(k), t0_s, names, source, series, a) for k in pick)
            evs = tuple(
                _event(e, t0_s)
                for e in events
                if lo <= float(e.get("t_s", -math.inf)) <= hi and e.get("kind") not in QUIET_EVENTS
            )
            worst = float(series[runs[0][0] : runs[0][1] + 1].min())
            out.append(
                ViolationWindow(spec.rule_id, m, t[i0] - t0_s, t[i1] - t0_s, worst, rows, evs)
            )
    return out


def _f(samples: Mapping[str, np.ndarray], name: str, k: int) -> float:
    col = samples.get(name)
    return float(col[k]) if col is not None else math.nan


def _row(
    samples: Mapping[str, np.ndarray],
    k: int,
    t0_s: float,
    names: list[str],
    source: str,
    series: np.ndarray,
    a: int,
) -> dict[str, Any]:
    sp = math.hypot(_f(samples, "setpoint_north_m_s", k), _f(samples, "setpoint_east_m_s", k))
    row: dict[str, Any] = {
        "t_s": float(samples["t_s"][k]) - t0_s,
        "phase": str(samples["phase"][k]) if "phase" in samples else "",
        "true_ne_m": (_f(samples, "true_north_m", k), _f(samples, "true_east_m", k)),
        "ne_m": (_f(samples, "north_m", k), _f(samples, "east_m", k)),
        "true_speed_kph": _f(samples, "true_speed_kph", k),
        "speed_kph": _f(samples, "speed_kph", k),
        "command_kph": sp * KPH,
        "body": float(series[k - a]) if 0 <= k - a < len(series) else math.nan,
    }
    for n in names:
        if n in ("speed_kph",):
            continue
        if source == "truth":
            row[f"true_{n}"] = _f(samples, f"true_{n}", k)
        row[n] = _f(samples, n, k)
    return row


def _event(e: Mapping[str, Any], t0_s: float) -> dict[str, Any]:
    detail = {k: v for k, v in e.items() if k not in ("t_s", "kind")}
    return {"t_s": float(e["t_s"]) - t0_s, "kind": str(e.get("kind")), "detail": detail}


def _num(v: Any) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(_num(x) for x in v) + ")"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.2f}"
    return str(v)


def _short(detail: Mapping[str, Any], width: int = 120) -> str:
    text = ", ".join(f"{k}={_num(v) if isinstance(v, float) else v}" for k, v in detail.items())
    return text if len(text) <= width else text[: width - 3] + "..."


def window_lines(w: ViolationWindow) -> list[str]:
    """Markdown: a heading, the samples as a table, the events as a list."""
    head = [
        f"### {w.rule_id} ({w.mode}): violated from {w.first_s:.1f} s to {w.last_s:.1f} s, "
        f"worst {w.worst:.2f}",
        "",
    ]
    if not w.rows:
        return head
    cols = list(w.rows[0])
    lines = head + ["| " + " | ".join(cols) + " |", "|---" * len(cols) + "|"]
    lines += ["| " + " | ".join(_num(r[c]) for c in cols) + " |" for r in w.rows]
    lines += ["", "Events:" if w.events else "No events in the window.", ""]
    lines += [f"- {e['t_s']:.1f} s {e['kind']}: {_short(e['detail'])}" for e in w.events]
    return lines + [""]


def markdown_lines(windows: Sequence[ViolationWindow]) -> list[str]:
    """The report's section on violations (empty when there were none)."""
    if not windows:
        return []
    lines = [
        "## Violations",
        "",
        "Around the first violation of each rule in each mode: the truth beside the agent's "
        "belief, the horizontal speed the agent commanded, its phase, the rule's signals and "
        "the value of its body (negative: violated), then the events of the window.",
        "",
    ]
    for w in windows:
        lines += window_lines(w)
    return lines
