"""Flight report: `summary.json` (the output contract), `report.md` and PNG figures.

Figures (matplotlib, headless Agg):
  trajectory.png  one panel per mode flown: that mode's track (truth and estimate) over
                  that mode's map (believed terrain labels, unknown cells, its buffer), the
                  routes planned under it, the scene's trees and stop signs, the goal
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
from .timeline import markdown_lines, violation_windows  # noqa: E402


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
    return rounded(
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
            "perception": rec.perception,
            "meta": {k: rec.meta.get(k) for k in ("scenario", "seed", "vehicle_id")},
        }
    )


def rounded(v: Any, places: int = 4) -> Any:
    """`jsonable(v)` with floats rounded to `places` decimals: a summary is read by people
    (0.749999999999984 is 0.75) and compared by tools (differences under 1e-4 are noise)."""
    v = jsonable(v)
    if isinstance(v, float):
        return round(v, places)
    if isinstance(v, dict):
        return {k: rounded(x, places) for k, x in v.items()}
    if isinstance(v, list):
        return [rounded(x, places) for x in v]
    return v


def _switch_times(metrics: RunMetrics, rec: Record) -> list[float]:
    """From the agent's start, as every time in the report."""
    return [float(s["t_s"]) for s in metrics.mode_switches]


def _t0(rec: Record) -> float:
    """The agent's clock at its start: every time shown is seconds from it."""
    return float(rec.meta.get("clock_t0_s") or 0.0)


def save_png(fig: Any, path: Path, dpi: int) -> None:
    """Save a figure trimmed to its artists, with PNG's fastest compression (a sixth of a
    figure's time; files about 15 % larger), and close it."""
    fig.savefig(path, dpi=dpi, bbox_inches="tight", pil_kwargs={"compress_level": 1})
    plt.close(fig)


LABEL_COLOURS = {
    "grass": "#9ccc65",
    "sidewalk": "#bdbdbd",
    "water": "#4fc3f7",
    "tree": "#2e7d32",
    "stop_sign": "#e57373",
}
UNKNOWN_COLOUR = "#f5f5f5"
MODE_COLOURS = {"normal": "tab:blue", "low_battery": "tab:purple"}


def _mode_maps(rec: Record) -> dict[str, Any]:
    """The last cost-map snapshot of each mode (snapshots are taken before each switch and
    at the end, so each mode's is the map it planned on last)."""
    maps: dict[str, Any] = {}
    for path in rec.costmaps:
        z = np.load(path)
        maps[str(z["mode"])] = z
    return maps


def _draw_map(ax: Any, z: Any, mode: str, clearance_m: float | None) -> list[Any]:
    """Terrain labels as the agent believed them, unknown cells, the mode's buffer."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    res = float(z["resolution_m"])
    o_n, o_e = (float(v) for v in z["origin_ne_m"])
    label = np.asarray(z["label"], int)
    names = [str(n) for n in z["labels"]]
    extent = (o_e, o_e + label.shape[1] * res, o_n, o_n + label.shape[0] * res)
    colours = [UNKNOWN_COLOUR] + [LABEL_COLOURS.get(n, "#ffe082") for n in names]
    ax.imshow(
        label + 1, origin="lower", extent=extent, cmap=ListedColormap(colours),
        vmin=0, vmax=len(names), interpolation="nearest",
    )  # fmt: skip
    lethal = ~np.isfinite(np.asarray(z["cost"], float))
    ax.imshow(
        np.where(lethal, 1.0, np.nan), origin="lower", extent=extent, cmap="Reds",
        vmin=0, vmax=1.4, alpha=0.55, interpolation="nearest",
    )  # fmt: skip
    present = set(np.unique(label).tolist())
    handles = [
        Patch(color=LABEL_COLOURS.get(n, "#ffe082"), label=n)
        for k, n in enumerate(names)
        if k in present and n not in ("tree", "stop_sign")
    ]
    if -1 in present:
        handles.append(
            Patch(facecolor=UNKNOWN_COLOUR, edgecolor="grey", label="unknown (not seen)")
        )
    buf = f"buffer of {mode}" + (f" ({clearance_m:g} m)" if clearance_m is not None else "")
    handles.append(Patch(color="tab:red", alpha=0.5, label=buf))
    return handles


def plot_trajectory(
    rec: Record, metrics: RunMetrics, out: Path, rules: RuleSet | None = None
) -> Path:
    """One panel per mode flown: the track of that mode (truth solid, estimate dotted) over
    the map *of that mode* (its terrain labels and its buffer), the other modes' track in
    grey, the routes chosen under it, the scene's trees and stop signs, the goal."""
    s = rec.samples
    segs = mode_segments(np.asarray(s["mode"]))
    modes = list(dict.fromkeys(m for m, _, _ in segs)) or ["normal"]
    maps = _mode_maps(rec)
    fig, axes = plt.subplots(1, len(modes), figsize=(6.5 * len(modes), 7), squeeze=False)
    truth = rec.meta.get("truth") or {}
    goal = rec.meta.get("goal_ne_m")
    has_truth = "true_north_m" in s
    pre = "true_" if has_truth else ""
    for ax, mode in zip(axes[0], modes, strict=True):
        handles: list[Any] = []
        clearance = None
        if rules is not None and mode in rules.modes:
            clearance = rules.modes[mode].clearance_m
        if mode in maps:
            handles += _draw_map(ax, maps[mode], mode, clearance)
        for plan in rec.plans:
            if plan.get("mode") != mode:
                continue
            for c in plan["candidates"]:
                if c.get("chosen"):
                    p = np.asarray(c["path"], float)
                    ax.plot(p[:, 1], p[:, 0], color="k", lw=0.7, ls="--", alpha=0.5)
        ax.plot([], [], color="k", lw=0.7, ls="--", alpha=0.5, label=f"routes planned ({mode})")
        ax.plot(s[pre + "east_m"], s[pre + "north_m"], color="0.6", lw=1.0, label="other modes")
        for m, a, b in segs:
            if m != mode:
                continue
            col = MODE_COLOURS.get(m, "tab:blue")
            if has_truth:
                ax.plot(s["true_east_m"][a:b], s["true_north_m"][a:b], color=col, lw=2.2)
            ax.plot(s["east_m"][a:b], s["north_m"][a:b], color="k", ls=":", lw=1.0)
        col = MODE_COLOURS.get(mode, "tab:blue")
        ax.plot([], [], color=col, lw=2.2, label=f"flown in {mode} (truth)")
        ax.plot([], [], color="k", ls=":", lw=1.0, label="flown (estimate)")
        for n, e, r in truth.get("trees", []):
            ax.add_patch(plt.Circle((e, n), r, color="darkgreen", alpha=0.9))
        if truth.get("trees"):
            ax.plot([], [], "o", color="darkgreen", label="tree (true)")
        for k, (n, e) in enumerate(truth.get("stop_signs", [])):
            ax.plot(e, n, "8", color="red", mec="k", ms=11, label="stop sign" if k == 0 else None)
        for k, ts in enumerate(_switch_times(metrics, rec)):
            i = int(np.searchsorted(s["t_s"] - _t0(rec), ts))
            if i < len(s["t_s"]):
                ax.plot(
                    s[pre + "east_m"][i], s[pre + "north_m"][i], "m*", ms=16,
                    label="mode switch" if k == 0 else None,
                )  # fmt: skip
        if goal:
            ax.plot(goal[1], goal[0], "kX", ms=12, label="goal")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_aspect("equal")
        if len(s["t_s"]):
            n_all = np.concatenate([s[pre + "north_m"], [goal[0]] if goal else []])
            e_all = np.concatenate([s[pre + "east_m"], [goal[1]] if goal else []])
            ax.set_xlim(e_all.min() - 8, e_all.max() + 8)
            ax.set_ylim(n_all.min() - 5, n_all.max() + 5)
        lines, labels = ax.get_legend_handles_labels()
        ax.legend(handles=lines + handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
        ax.set_title(f"{mode}: its map (believed labels and buffer) and its track", fontsize=10)
    png = out / "trajectory.png"
    save_png(fig, png, 100)
    return png


def _signals(rec: Record, source: str) -> dict[str, np.ndarray]:
    pre = "true_" if source == "truth" else ""
    return {k: np.asarray(rec.samples[pre + k], float) for k in SIGNALS if pre + k in rec.samples}


FLAGS = ("sidewalk", "grass", "stop_obs", "at_stop")


def _unit(phi: Any) -> str:
    """The unit a rule's robustness reads in: that of its signal, or a yes/no flag's +-0.5."""
    from ..stl.syntax import signals_of

    names = signals_of(phi)
    units = {"m" for n in names if n.endswith("_m")} | {"km/h" for n in names if n.endswith("_kph")}
    if names & set(FLAGS):
        units.add("yes/no +-0.5")
    return " or ".join(sorted(units)) or "robustness"


def plot_robustness(rec: Record, metrics: RunMetrics, rules: RuleSet, out: Path) -> Path:
    s = rec.samples
    t = s["t_s"] - _t0(rec)
    ids = sorted({r.rule_id for r in metrics.rules})
    fig, axes = plt.subplots(len(ids), 1, figsize=(9, 1.7 * len(ids) + 0.5), sharex=True)
    axes = np.atleast_1d(axes)
    sig = _signals(rec, metrics.signal_source)
    segs = mode_segments(np.asarray(s["mode"]))
    for ax, rid in zip(axes, ids, strict=True):
        unit = "robustness"
        for m, a, b in segs:
            spec = rules.modes[m].spec(rid) if _has(rules, m, rid) else None
            if spec is None:
                continue
            unit = _unit(spec.formula)
            rm = metrics.rule(rid, m)
            if rm is not None and not rm.triggered:
                ax.axvspan(t[a], t[b - 1], color="0.85", alpha=0.6)
                ax.text(
                    (t[a] + t[b - 1]) / 2, 1.6, f"not triggered in {m}",
                    ha="center", fontsize=7, color="0.3",
                )  # fmt: skip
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
        ax.set_ylabel(f"{rid}\n({unit})", rotation=0, labelpad=34, fontsize=8)
        ax.set_ylim(-3.2, 3.2)
    axes[0].set_title(
        f"Each rule's robustness over time, judged on the {metrics.signal_source} "
        "(black; clipped to +-3)\nred: violated; blue: the online monitor's bounds; "
        "dashed magenta: mode switch; grey: rule not triggered",
        fontsize=9,
    )
    axes[-1].set_xlabel("time (s)")
    p = out / "robustness.png"
    save_png(fig, p, 110)
    return p


def _has(rules: RuleSet, mode: str, rid: str) -> bool:
    try:
        rules.modes[mode].spec(rid)
    except KeyError:
        return False
    return True


def plot_limits(rec: Record, metrics: RunMetrics, rules: RuleSet, out: Path) -> Path:
    s = rec.samples
    t = s["t_s"] - _t0(rec)
    sig = _signals(rec, metrics.signal_source)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    a1.plot(t, sig.get("speed_kph", np.zeros_like(t)), "b-", lw=1, label="speed")
    a2.plot(
        t, np.minimum(sig.get("dist_o_m", np.zeros_like(t)), 20), "b-", lw=1,
        label="distance to the nearest obstacle (shown up to 20 m)",
    )  # fmt: skip
    styles = {"normal": ("tab:orange", "-"), "low_battery": ("tab:red", "--")}
    shown: set[str] = set()
    for m, a, b in mode_segments(np.asarray(s["mode"])):
        mode = rules.modes[m]
        col, ls = styles.get(m, ("tab:brown", "-."))
        first = m not in shown
        shown.add(m)
        a1.hlines(
            mode.speed_limit_kph, t[a], t[b - 1], colors=col, linestyles=ls, lw=2,
            label=f"limit in {m} ({mode.speed_limit_kph:g} km/h)" if first else None,
        )  # fmt: skip
        a2.hlines(
            mode.clearance_m, t[a], t[b - 1], colors=col, linestyles=ls, lw=2,
            label=f"clearance in {m} ({mode.clearance_m:g} m)" if first else None,
        )  # fmt: skip
    for ax in (a1, a2):
        for ts in _switch_times(metrics, rec):
            ax.axvline(ts, color="m", ls="--", lw=1)
        ax.legend(fontsize=7, loc="upper right")
    a1.set_ylabel("km/h")
    a2.set_ylabel("m (to nearest obstacle)")
    a2.set_xlabel("time (s)")
    a1.set_title(
        f"Speed and obstacle distance ({metrics.signal_source}) against the limits of the "
        "mode in force (dashed magenta: mode switch)",
        fontsize=10,
    )
    p = out / "limits.png"
    save_png(fig, p, 110)
    return p


def _fmt(v: Any) -> str:
    """A number as a reader wants it: 3 decimals; n/a for none (NaN, None)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.3f}" if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    return str(v)


def _ious(iou: dict[str, Any]) -> str:
    return ", ".join(f"{k} {'n/a' if v is None else f'{v:.2f}'}" for k, v in iou.items())


def perception_lines(p: dict[str, Any] | None) -> list[str]:
    """Segmentation and map accuracy against the simulator's truth, when measured."""
    if not p:
        return []
    out = []
    seg = p.get("segmentation")
    if seg:
        out.append(
            f"- segmentation ({p.get('segmenter')}, {seg['frames']} frames of the "
            f"{p.get('renderer')} renderer), IoU: {_ious(seg['iou'])}"
        )
    mp = p.get("map")
    if mp:
        err = mp.get("obstacle_error_m_mean")
        share = mp.get("false_free_in_buffer_share")
        out.append(
            f"- fused map vs the true map, IoU over seen cells: {_ious(mp['iou'])}; trees "
            f"seen {mp['trees_seen']}, missed {mp['trees_missed']}, position error mean "
            f"{'n/a' if err is None else f'{err:.2f} m'}; cells within the final mode's "
            f"{mp['clearance_m']:g} m of a true obstacle that its cost map lets a route "
            f"cross: {mp['false_free_in_buffer']}"
            f" ({'n/a' if share is None else f'{100 * share:.1f} %'})"
        )
    return out


def markdown(rec: Record, metrics: RunMetrics, figures: list[Path], rules: RuleSet) -> str:
    m = metrics
    defs = "; ".join(f"{k}: `{v}`" for k, v in rules.definitions.items())
    lines = [
        f"# Flight report: {rec.meta.get('scenario') or rec.meta.get('vehicle_id', '')}",
        "",
        f"- goal reached: **{m.goal_reached}**; duration {m.duration_s:.1f} s; "
        f"path {m.path_length_m:.1f} m; final cost {m.final_cost:.1f}; replans {m.replans}",
        f"- hard-rule violations in the flown trace: **{m.hard_violations}** "
        f"(signals from the {m.signal_source})",
        f"- judged by the rules of {Path(rules.path).name}" + (f" ({defs})" if defs else ""),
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
    lines += perception_lines(rec.perception)
    # `worst` (the worst moment) equals the robustness of a G[0,inf] rule: shown once
    worst_col = any(
        not (r.worst == r.robustness or (math.isnan(r.worst) and math.isnan(r.robustness)))
        for r in m.rules
    )
    head = "| rule | mode | kind | prio | from (s) | robustness |" + (
        " worst |" if worst_col else ""
    )
    lines += [
        "",
        head + " mean margin | mean violation | violations | violated s | first violated (s) |",
        "|---" * (11 + worst_col) + "|",
    ]
    for r in sorted(m.rules, key=lambda r: (r.kind == "soft", r.priority, r.rule_id, r.t0_s)):
        row = f"| {r.rule_id} | {r.mode} | {r.kind} | {r.priority} | {r.t0_s:.1f} |"
        if not r.triggered:  # vacuous: nothing to judge, so no robustness to show
            na = " n/a |" * (2 + worst_col)
            lines.append(row + f" **not triggered** |{na} 0 | 0.0 | n/a |")
            continue
        row += f" {_fmt(r.robustness)} |" + (f" {_fmt(r.worst)} |" if worst_col else "")
        lines.append(
            row + f" {_fmt(r.mean_margin)} | {_fmt(r.mean_violation)} | {r.violations} | "
            f"{r.violation_s:.1f} | {_fmt(r.first_violation_s)} |"
        )
    lines += [
        "",
        "Times are seconds from the agent's start. Robustness is the rule's margin at its "
        "worst moment in that mode (km/h for speed rules, m for clearance rules, +-0.5 for "
        "yes/no rules such as the sidewalk and stop-sign rules, which have no mean margin). "
        "n/a: nothing to measure (no obstacle was within range). Soft rules are preferences "
        "(costs), reported, never enforced. A rule `G(A -> B)` whose condition A never held "
        "in that mode (e.g. no stop sign in view) is **not triggered**: it was not tested, "
        "which is not a pass.",
        "",
    ]
    for f in figures:
        lines += [f"![{f.stem}]({f.name})", ""]
    if m.hard_violations:  # what happened around each: readable where the record is gone
        windows = violation_windows(rec.samples, rec.events, rec.dt, rules, SIGNALS, _t0(rec))
        lines += markdown_lines(windows)
    kinds = ("mode_switched", "replan", "violation", "task_failed", "camera_lost", "plan_failed")
    lines += ["## Events", "", "| t (s) | kind | detail |", "|---|---|---|"]
    for e in rec.events:
        if e.get("kind") in kinds:
            detail = e.get("reason") or e.get("rule") or e.get("error") or ""
            lines.append(f"| {e['t_s'] - _t0(rec):.1f} | {e['kind']} | {detail} |")
    return "\n".join(lines) + "\n"


def write_report(
    rec: Record, rules: RuleSet, out: Path | None = None, figures: bool = True
) -> dict[str, Any]:
    """Write summary.json, report.md and (unless `figures` is False: campaigns may skip them)
    the figures next to the record (or into `out`)."""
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
    summ["judged_by"] = {"rules_file": rules.path, "definitions": dict(rules.definitions)}
    px4 = rec.meta.get("px4")
    if isinstance(px4, dict) and "launcher" in px4:  # a real-PX4 flight (`sim --px4`)
        summ["px4"] = px4["launcher"]
        summ["px4_battery"] = "low" if px4.get("low_battery_case") else "normal"
    figs: list[Path] = []
    if figures and len(rec) > 2:
        figs = [
            plot_trajectory(rec, metrics, out, rules),
            plot_robustness(rec, metrics, rules, out),
            plot_limits(rec, metrics, rules, out),
        ]
    (out / "report.md").write_text(markdown(rec, metrics, figs, rules))
    summ["report_s"] = round(time.perf_counter() - wall0, 3)
    (out / "summary.json").write_text(json.dumps(summ, indent=2))
    return summ
