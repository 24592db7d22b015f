"""Flight report: `summary.json` (the output contract), `report.md` and PNG figures.

Figures (matplotlib, headless Agg):
  trajectory.png  the route over the final cost map: every candidate path coloured by its
                  screening class (preferred / tolerated / violating), the flown track
                  (true and estimated), obstacles as the truth has them, the mode switch
  robustness.png  per rule, rho over time of the rule's body on the flown trace, the online
                  monitor's bounds, violations shaded, mode switches marked
  limits.png      speed and obstacle distance against each mode's limit
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..rules import RuleSet  # noqa: E402
from ..signals import SIGNAL_NAMES as SIGNALS  # noqa: E402
from .metrics import RunMetrics, body_series, flight_metrics, mode_segments  # noqa: E402
from .record import Record, jsonable  # noqa: E402

CLASS_COLOURS = {"preferred": "tab:green", "tolerated": "tab:orange", "violating": "tab:red"}


def summary(rec: Record, metrics: RunMetrics) -> dict[str, Any]:
    """The summary contract of `safenav sim` (README, "Outputs")."""
    rules: dict[str, dict[str, dict[str, Any]]] = {}
    for r in metrics.rules:
        rules.setdefault(r.rule_id, {})[r.mode] = {
            "robustness": r.robustness,
            "worst": r.worst,
            "violations": r.violations,
            "kind": r.kind,
            "priority": r.priority,
            "mean_margin": r.mean_margin,
            "mean_violation": r.mean_violation,
            "violation_s": r.violation_s,
            "first_violation_s": r.first_violation_s,
            "triggered": r.triggered,
        }
    return jsonable(
        {
            "goal_reached": metrics.goal_reached,
            "duration_s": metrics.duration_s,
            "mode_switches": metrics.mode_switches,
            "hard_violations": metrics.hard_violations,
            "rules": rules,
            "signal_source": metrics.signal_source,
            "path_length_m": metrics.path_length_m,
            "final_cost": metrics.final_cost,
            "in_buffer_m": metrics.in_buffer_m,
            "replans": metrics.replans,
            "belief_error": metrics.belief_error,
            "samples": len(rec),
            "record_truncated": rec.truncated,
            "meta": {k: rec.meta.get(k) for k in ("scenario", "seed", "vehicle_id")},
        }
    )


def _switch_times(metrics: RunMetrics, rec: Record) -> list[float]:
    """On the record's clock (the summary reports them from the agent's start)."""
    t0 = float(rec.meta.get("clock_t0_s") or 0.0)
    return [float(s["t_s"]) + t0 for s in metrics.mode_switches]


def plot_trajectory(rec: Record, metrics: RunMetrics, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 7))
    if rec.costmaps:
        cm = np.load(rec.costmaps[-1])
        cost = cm["cost"].astype(float)
        res = float(cm["resolution_m"])
        o_n, o_e = (float(v) for v in cm["origin_ne_m"])
        shown = np.where(np.isfinite(cost), cost, np.nan)
        extent = (o_e, o_e + cost.shape[1] * res, o_n, o_n + cost.shape[0] * res)
        im = ax.imshow(shown, origin="lower", extent=extent, cmap="Greys", alpha=0.6)
        lethal = np.where(np.isfinite(cost), np.nan, 1.0)
        ax.imshow(lethal, origin="lower", extent=extent, cmap="autumn", alpha=0.35)
        fig.colorbar(im, ax=ax, shrink=0.6, label="cost per metre (final map; red: buffer)")
    seen: set[str] = set()
    for plan in rec.plans:
        for c in plan["candidates"]:
            p = np.asarray(c["path"], float)
            cls = c["classification"]
            ax.plot(
                p[:, 1],
                p[:, 0],
                color=CLASS_COLOURS.get(cls, "grey"),
                lw=2.0 if c.get("chosen") else 0.8,
                alpha=0.9 if c.get("chosen") else 0.5,
                ls="-" if c.get("chosen") else "--",
                label=cls if cls not in seen else None,
            )
            seen.add(cls)
    s = rec.samples
    if "true_north_m" in s:
        ax.plot(s["true_east_m"], s["true_north_m"], "b-", lw=1.5, label="flown (truth)")
    ax.plot(s["east_m"], s["north_m"], "c:", lw=1.0, label="flown (estimate)")
    truth = rec.meta.get("truth") or {}
    for n, e, r in truth.get("trees", []):
        ax.add_patch(plt.Circle((e, n), r, color="darkgreen", alpha=0.8))
    for n, e in truth.get("stop_signs", []):
        ax.plot(e, n, "r8", ms=9, label="stop sign")
    for ts in _switch_times(metrics, rec):
        k = int(np.searchsorted(s["t_s"], ts))
        if k < len(s["t_s"]):
            ax.plot(s["east_m"][k], s["north_m"][k], "m*", ms=16, label="mode switch")
    goal = rec.meta.get("goal_ne_m")
    if goal:
        ax.plot(goal[1], goal[0], "kX", ms=12, label="goal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    if len(s["t_s"]):
        n_all = np.concatenate([s["north_m"], [goal[0]] if goal else []])
        e_all = np.concatenate([s["east_m"], [goal[1]] if goal else []])
        ax.set_xlim(e_all.min() - 8, e_all.max() + 8)
        ax.set_ylim(n_all.min() - 5, n_all.max() + 5)
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title("Candidate paths by screening class, and the flown track")
    png = out / "trajectory.png"
    fig.savefig(png, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return png


def _signals(rec: Record, source: str) -> dict[str, np.ndarray]:
    pre = "true_" if source == "truth" else ""
    return {k: np.asarray(rec.samples[pre + k], float) for k in SIGNALS if pre + k in rec.samples}


def plot_robustness(rec: Record, metrics: RunMetrics, rules: RuleSet, out: Path) -> Path:
    s = rec.samples
    t = s["t_s"]
    ids = sorted({r.rule_id for r in metrics.rules})
    fig, axes = plt.subplots(len(ids), 1, figsize=(9, 1.7 * len(ids) + 0.5), sharex=True)
    axes = np.atleast_1d(axes)
    sig = _signals(rec, metrics.signal_source)
    segs = mode_segments(np.asarray(s["mode"]))
    for ax, rid in zip(axes, ids, strict=True):
        for m, a, b in segs:
            spec = rules.modes[m].spec(rid) if _has(rules, m, rid) else None
            if spec is None:
                continue
            series = body_series(spec.formula, sig, rec.dt)[a:b]
            shown = np.clip(series, -3, 3)
            ax.plot(t[a:b], shown, "k-", lw=1)
            bad = series < 0
            ax.fill_between(t[a:b], -3, 3, where=bad, color="red", alpha=0.25, step="mid")
            lo, hi = s.get(f"rho_lo:{rid}"), s.get(f"rho_hi:{rid}")
            if lo is not None and hi is not None:
                lo_, hi_ = np.clip(lo[a:b], -3, 3), np.clip(hi[a:b], -3, 3)
                ax.fill_between(t[a:b], lo_, hi_, color="tab:blue", alpha=0.15, step="mid")
        ax.axhline(0, color="grey", lw=0.5)
        for ts in _switch_times(metrics, rec):
            ax.axvline(ts, color="m", ls="--", lw=1)
        ax.set_ylabel(rid, rotation=0, labelpad=18)
        ax.set_ylim(-3.2, 3.2)
    axes[0].set_title(
        f"rho over time ({metrics.signal_source} signals, clipped to +-3; red: violated; "
        "blue: online bounds; magenta: mode switch)",
        fontsize=8,
    )
    axes[-1].set_xlabel("time (s)")
    p = out / "robustness.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return p


def _has(rules: RuleSet, mode: str, rid: str) -> bool:
    try:
        rules.modes[mode].spec(rid)
    except KeyError:
        return False
    return True


def plot_limits(rec: Record, metrics: RunMetrics, rules: RuleSet, out: Path) -> Path:
    s = rec.samples
    t = s["t_s"]
    sig = _signals(rec, metrics.signal_source)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    a1.plot(t, sig.get("speed_kph", np.zeros_like(t)), "b-", lw=1, label="speed")
    a2.plot(t, np.minimum(sig.get("dist_o_m", np.zeros_like(t)), 20), "b-", lw=1, label="clearance")
    for m, a, b in mode_segments(np.asarray(s["mode"])):
        mode = rules.modes[m]
        a1.hlines(mode.speed_limit_kph, t[a], t[b - 1], colors="r", label=f"limit ({m})")
        a2.hlines(mode.clearance_m, t[a], t[b - 1], colors="r", label=f"buffer ({m})")
    for ax in (a1, a2):
        for ts in _switch_times(metrics, rec):
            ax.axvline(ts, color="m", ls="--", lw=1)
        ax.legend(fontsize=7, loc="upper right")
    a1.set_ylabel("km/h")
    a2.set_ylabel("m (to nearest obstacle)")
    a2.set_xlabel("time (s)")
    a1.set_title(f"Speed and clearance against the active mode's limits ({metrics.signal_source})")
    p = out / "limits.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return p


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3f}" if math.isfinite(v) else str(v)
    return str(v)


def markdown(rec: Record, metrics: RunMetrics, figures: list[Path]) -> str:
    m = metrics
    lines = [
        f"# Flight report: {rec.meta.get('scenario') or rec.meta.get('vehicle_id', '')}",
        "",
        f"- goal reached: **{m.goal_reached}**; duration {m.duration_s:.1f} s; "
        f"path {m.path_length_m:.1f} m; final cost {m.final_cost:.1f}; replans {m.replans}",
        f"- hard-rule violations in the flown trace: **{m.hard_violations}** "
        f"(signals from the {m.signal_source})",
    ]
    for sw in m.mode_switches:
        if sw["latency_s"] is not None:
            then = f"trigger -> flying the new plan {sw['latency_s']:.3f} s"
        elif sw.get("superseded"):
            then = "superseded by the next switch before a route of its mode flew"
        else:
            then = "no route of the new mode flew"
        lines.append(
            f"- mode switch {sw['from']} -> {sw['to']} at {sw['t_s']:.1f} s ({sw['reason']}); "
            + then
        )
    if m.belief_error:
        errs = ", ".join(f"{k} {v:.3f}" for k, v in m.belief_error.items())
        lines.append(f"- believed vs true: {errs}")
    lines += [
        "",
        "| rule | mode | kind | prio | robustness | worst | mean margin | mean violation "
        "| violations | violated s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(m.rules, key=lambda r: (r.kind == "soft", r.priority, r.rule_id, r.t0_s)):
        if not r.triggered:  # vacuous: nothing to judge, so no robustness to show
            lines.append(
                f"| {r.rule_id} | {r.mode} | {r.kind} | {r.priority} | **not triggered** | "
                f"n/a | n/a | n/a | 0 | 0.0 |"
            )
            continue
        lines.append(
            f"| {r.rule_id} | {r.mode} | {r.kind} | {r.priority} | {_fmt(r.robustness)} | "
            f"{_fmt(r.worst)} | {_fmt(r.mean_margin)} | {_fmt(r.mean_violation)} | "
            f"{r.violations} | {r.violation_s:.1f} |"
        )
    lines += [
        "",
        "Soft rules are preferences (costs), reported, never enforced. A rule `G(A -> B)` "
        "whose condition A never held in that mode (e.g. no stop sign in view) is **not "
        "triggered**: it was not tested, which is not a pass.",
        "",
    ]
    for f in figures:
        lines += [f"![{f.stem}]({f.name})", ""]
    kinds = ("mode_switched", "replan", "violation", "task_failed", "camera_lost", "plan_failed")
    lines += ["## Events", "", "| t (s) | kind | detail |", "|---|---|---|"]
    for e in rec.events:
        if e.get("kind") in kinds:
            detail = e.get("reason") or e.get("rule") or e.get("error") or ""
            lines.append(f"| {e['t_s']:.1f} | {e['kind']} | {detail} |")
    return "\n".join(lines) + "\n"


def write_report(rec: Record, rules: RuleSet, out: Path | None = None) -> dict[str, Any]:
    """Write summary.json, report.md and the figures next to the record (or into `out`)."""
    wall0 = time.perf_counter()
    out = out or rec.path
    out.mkdir(parents=True, exist_ok=True)
    t0 = float(rec.meta.get("clock_t0_s") or 0.0)
    cmap = None
    if rec.costmaps:
        z = np.load(rec.costmaps[-1])
        cmap = (z["cost"], float(z["resolution_m"]), tuple(float(v) for v in z["origin_ne_m"]))
    metrics = flight_metrics(rec.samples, rec.events, rec.dt, rules, SIGNALS, t0, cmap)  # type: ignore[arg-type]
    summ = summary(rec, metrics)
    figs: list[Path] = []
    if len(rec) > 2:
        figs = [
            plot_trajectory(rec, metrics, out),
            plot_robustness(rec, metrics, rules, out),
            plot_limits(rec, metrics, rules, out),
        ]
    (out / "report.md").write_text(markdown(rec, metrics, figs))
    summ["report_s"] = time.perf_counter() - wall0
    (out / "summary.json").write_text(json.dumps(summ, indent=2))
    return summ
