"""Campaigns: lockstep trials over seeds x configurations, on local processes or a Dask
cluster, resumable, aggregated into the paper's cross-run metrics.

Layout of `out`:
  trials/<config>/seed-<n>/     the flight record, summary.json, report of one trial
  comparison.json / comparison.md / worst_robustness.png / violation_frequency.png

A trial whose summary.json exists is not run again (resume after an interruption). Each
seed randomises the scenario the same way for every configuration: tree positions
(+-0.4 m), wind (+-0.4 m/s each axis), battery start (+-3 %), camera noise.
"""

from __future__ import annotations

import gc
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Trial:
    scenario: str
    config: str  # agent config file
    label: str  # the configuration's name in the comparison
    seed: int
    out: str
    faults: tuple[tuple[tuple[str, Any], ...], ...] = ()  # added to the scenario's own
    fault_set: str = ""
    vehicle: str | None = None  # the simulated vehicle, when not the scenario's
    figures: bool = True  # each trial's three report figures (a third of a trial's time)

    @property
    def dir(self) -> Path:
        return Path(self.out) / "trials" / self.label / f"seed-{self.seed}"


def parse_seeds(text: str) -> list[int]:
    """`0-49`, `3`, `1,4,7-9`."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            a, b = part.split("-", 1)
            lo, hi = int(a), int(b)
            if hi < lo:
                raise ValueError(f"seed range {part!r} is empty")
            out.extend(range(lo, hi + 1))
        else:
            out.append(int(part))
    if not out:
        raise ValueError(f"no seeds in {text!r}")
    return sorted(set(out))


def randomised(sc: Any, seed: int) -> Any:
    """The scenario perturbed by `seed` (the same perturbation for every configuration)."""
    rng = np.random.default_rng(10_000 + seed)
    trees = [
        t.model_copy(
            update={"ne_m": tuple(float(v) for v in np.add(t.ne_m, rng.uniform(-0.4, 0.4, 2)))}
        )
        for t in sc.trees
    ]
    wind = sc.wind.model_copy(
        update={
            "north_m_s": sc.wind.north_m_s + float(rng.uniform(-0.4, 0.4)),
            "east_m_s": sc.wind.east_m_s + float(rng.uniform(-0.4, 0.4)),
        }
    )
    battery = sc.battery.model_copy(
        update={
            "start_percent": float(np.clip(sc.battery.start_percent + rng.uniform(-3, 3), 1, 100))
        }
    )
    camera = sc.camera.model_copy(
        update={"noise_std": float(max(0.0, sc.camera.noise_std + rng.uniform(-1, 3)))}
    )
    return sc.model_copy(
        update={"trees": trees, "wind": wind, "battery": battery, "camera": camera, "seed": seed}
    )


def run_trial(trial: Trial) -> dict[str, Any]:
    """One lockstep flight and its report (in a worker process or on a Dask worker)."""
    from agent.config import load_config
    from agent.evaluation import load_record
    from agent.evaluation.report import write_report
    from agent.logs import configure_logging
    from agent.rules import load_rules
    from sitl.agent_sim import fly_lockstep
    from sitl.px4_sih import rules_file_for
    from sitl.scenario import load_scenario, scenario_path

    # the trial before's agent, maps and images are held in reference cycles, which only
    # CPython's full collection frees, and it runs rarely: a worker kept every trial's ~40 MB
    # until then (1.1 GB after 40 trials). Collected here, a worker holds one trial's.
    gc.collect()
    configure_logging("error")
    cfg = load_config(trial.config)
    sc = randomised(load_scenario(scenario_path(trial.scenario)), trial.seed)
    if trial.faults:
        from sitl.scenario import FaultSpec

        extra = [FaultSpec(**dict(f)) for f in trial.faults]
        sc = sc.model_copy(update={"faults": [*sc.faults, *extra]})
    if trial.vehicle is not None:
        sc = sc.model_copy(update={"vehicle": trial.vehicle})
    rules = load_rules(rules_file_for(cfg.rules_file, sc.vehicle))  # px4_fit: as on PX4 SIH
    d = trial.dir
    d.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    run = fly_lockstep(sc, cfg, rules, seed=trial.seed, record_dir=d, charge_compute=False)
    summ = write_report(load_record(d), rules, figures=trial.figures)
    summ.update(
        label=trial.label,
        seed=trial.seed,
        fault_set=trial.fault_set,
        faults=[dict(f) for f in trial.faults],
        completed=run.outcome.phase == "landed",
        outcome_reason=run.outcome.reason,
        wall_s=time.perf_counter() - wall0,
    )
    tmp = d / "summary.json.tmp"
    tmp.write_text(json.dumps(summ, indent=2))
    tmp.replace(d / "summary.json")  # written last: its presence marks the trial done
    return summ


def plan_trials(
    scenario: str,
    seeds: Sequence[int],
    configs: Sequence[str],
    out: Path,
    fault_sets: dict[str, list[dict[str, Any]]] | None = None,
    vehicle: str | None = None,
    figures: bool = True,
) -> list[Trial]:
    """Trials over configurations x seeds (x fault sets: label `config/fault-set`)."""
    labels = [Path(c).stem for c in configs]
    if len(set(labels)) != len(labels):
        labels = [f"{k}-{lab}" for k, lab in enumerate(labels)]
    sets = fault_sets or {"": []}
    return [
        Trial(
            scenario,
            str(c),
            f"{lab}/{name}" if name else lab,
            s,
            str(out),
            tuple(tuple(sorted(f.items())) for f in faults),
            name,
            vehicle,
            figures,
        )
        for c, lab in zip(configs, labels, strict=True)
        for name, faults in sets.items()
        for s in seeds
    ]


def _progress(done: int, total: int, t0: float, resumed: int = 0) -> None:
    """`done` of `total` trials; the rate counts only those run now, not the `resumed`."""
    ran, dt = done - resumed, time.perf_counter() - t0
    rate = f", {ran / dt * 60:.1f} per minute" if ran > 0 and dt > 0 else ""
    again = f" ({resumed} done before)" if resumed else ""
    sys.stderr.write(f"\r{done}/{total} trials{again}{rate}")
    sys.stderr.flush()


def _worker_start() -> None:
    """A local worker's start: the flight's modules imported, then frozen out of the
    collector's passes (`gc.freeze`), so the one each trial starts with (`run_trial`) scans
    the objects made since: about 1 ms, not 90."""
    import agent.evaluation.report  # noqa: F401  (what every trial imports)
    import sitl.agent_sim  # noqa: F401

    gc.collect()
    gc.freeze()


def local_workers(requested: int | None, trials: int) -> int:
    """Local worker processes for `trials` trials to run: as many as requested, by default
    one per CPU core this process may run on; never more than the trials, at least one."""
    if requested is None:
        affinity = getattr(os, "sched_getaffinity", None)
        requested = len(affinity(0)) if affinity is not None else (os.cpu_count() or 1)
    return max(1, min(requested, trials))


def run_campaign(
    trials: Sequence[Trial],
    workers: int | None = None,
    dask_address: str | None = None,
    dask_client: Any = None,
    progress: Callable[[int, int, float, int], None] = _progress,
) -> list[dict[str, Any]]:
    """Run the trials not yet done; return every trial's summary (done before or now).
    `workers`: local processes (`local_workers`: by default one per core); a Dask scheduler
    or client, when given, runs them instead."""
    results: list[dict[str, Any]] = []
    todo = []
    for t in trials:
        p = t.dir / "summary.json"
        if p.exists():
            results.append(json.loads(p.read_text()))
        else:
            todo.append(t)
    t0 = time.perf_counter()
    total, resumed = len(trials), len(results)
    progress(len(results), total, t0, resumed)
    if not todo:
        return results
    if dask_address is not None or dask_client is not None:
        from distributed import Client
        from distributed import as_completed as dask_completed

        client = dask_client or Client(dask_address)
        try:
            futs = client.map(run_trial, todo, pure=False)
            for f in dask_completed(futs):
                results.append(f.result())
                progress(len(results), total, t0, resumed)
        finally:
            if dask_client is None:
                client.close()
    elif (workers := local_workers(workers, len(todo))) == 1:
        for t in todo:
            results.append(run_trial(t))
            progress(len(results), total, t0, resumed)
    else:
        with ProcessPoolExecutor(
            workers, mp_context=get_context("spawn"), initializer=_worker_start
        ) as pool:
            futures = [pool.submit(run_trial, t) for t in todo]
            for f in as_completed(futures):
                results.append(f.result())
                progress(len(results), total, t0, resumed)
    sys.stderr.write("\n")
    return results


def aggregate_results(results: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Per configuration: completion, goal rate, hard violations, and per (rule, mode) the
    mean robustness, worst case, mean violation magnitude and violation frequency (Wilson
    95 % interval), over the trials."""
    from .metrics import wilson

    by_label: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        by_label.setdefault(r["label"], []).append(r)
    out: dict[str, Any] = {}
    for label, unordered in sorted(by_label.items()):
        # trials finish in any order: values are listed by seed, with their seeds
        runs = sorted(unordered, key=lambda r: (str(r.get("fault_set", "")), r.get("seed", 0)))
        rules: dict[str, dict[str, Any]] = {}
        for run in runs:
            for rid, modes in run["rules"].items():
                for mode, m in modes.items():
                    rho = m["robustness"]
                    if isinstance(rho, str) or rho is None:
                        rho = math.inf if rho == "inf" else -math.inf if rho == "-inf" else None
                    if rho is None:
                        continue
                    d = rules.setdefault(
                        f"{rid}/{mode}",
                        {"values": [], "seeds": [], "kind": m["kind"], "triggered": []},
                    )
                    d["values"].append(float(rho))
                    d["seeds"].append(run.get("seed"))
                    d["triggered"].append(bool(m.get("triggered", True)))
        table = {}
        for key, d in sorted(rules.items()):
            v = np.array(d["values"])
            hit = np.array(d["triggered"], bool)
            tested = v[hit]  # a vacuous run's margin (its condition never held) is no margin
            bad = v < 0
            k = int(bad.sum())
            table[key] = {
                "kind": d["kind"],
                "runs": len(v),
                "triggered_runs": int(hit.sum()),  # the rest held vacuously (not tested)
                # over the triggered runs only; None where the rule was never triggered
                "mean_robustness": float(tested[np.isfinite(tested)].mean())
                if np.isfinite(tested).any()
                else None,
                "worst": float(tested.min()) if len(tested) else None,
                "mean_violation": float(-v[bad].mean()) if k else 0.0,
                "violation_frequency": k / len(v),
                "ci95": wilson(k, len(v)),
                "values": [round(x, 4) if math.isfinite(x) else x for x in v.tolist()],
                "triggered": d["triggered"],
                "seeds": d["seeds"],
            }
        lat = [
            sw["latency_s"]
            for r in runs
            for sw in r["mode_switches"]
            if sw.get("latency_s") is not None
        ]
        applied = [
            sw["applied_s"]
            for r in runs
            for sw in r["mode_switches"]
            if sw.get("applied_s") is not None
        ]
        hard = [v for v in table.values() if v["kind"] in ("hard", "map")]
        out[label] = {
            "fault_set": runs[0].get("fault_set", ""),
            "worst_hard_robustness": min(
                (v["worst"] for v in hard if v["worst"] is not None), default=None
            ),
            "trials": len(runs),
            "completed": sum(bool(r.get("completed")) for r in runs),
            "goal_rate": float(np.mean([bool(r["goal_reached"]) for r in runs])),
            "hard_violations_mean": float(np.mean([r["hard_violations"] for r in runs])),
            "runs_with_hard_violations": sum(r["hard_violations"] > 0 for r in runs),
            "mode_switch_latency_s_median": float(np.median(lat)) if lat else None,
            "mode_switch_applied_s_max": max(applied) if applied else None,
            "duration_s_mean": float(np.mean([r["duration_s"] for r in runs])),
            **perception_means(runs),
            "rules": table,
        }
    return out


def _mean(xs: list[float | None]) -> float | None:
    v = [x for x in xs if x is not None]
    return float(np.mean(v)) if v else None


def perception_means(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Segmentation and map accuracy over the trials that measured it (`perception` in
    their summaries): per-label IoU means, the map's tree position error and its false-free
    cells in the true buffer."""
    per = [r["perception"] for r in runs if r.get("perception")]
    if not per:
        return {"segmenter": None}
    seg = [p["segmentation"]["iou"] for p in per if p.get("segmentation")]
    maps = [p["map"] for p in per if p.get("map")]
    labels = sorted({k for d in seg for k in d} | {k for m in maps for k in m["iou"]})
    return {
        "segmenter": per[0].get("segmenter"),
        "segmentation_iou_mean": {k: _mean([d.get(k) for d in seg]) for k in labels},
        "map_iou_mean": {k: _mean([m["iou"].get(k) for m in maps]) for k in labels},
        "map_obstacle_error_m_mean": _mean([m.get("obstacle_error_m_mean") for m in maps]),
        "map_trees_missed": sum(int(m.get("trees_missed", 0)) for m in maps),
        "map_false_free_in_buffer_share_mean": _mean(
            [m.get("false_free_in_buffer_share") for m in maps]
        ),
    }


def write_comparison(agg: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "comparison.json").write_text(json.dumps(agg, indent=2))
    labels = list(agg)
    keys = sorted({k for a in agg.values() for k in a["rules"]})
    lines = [
        "# Campaign comparison",
        "",
        "| | " + " | ".join(labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for row in (
        "trials",
        "completed",
        "goal_rate",
        "hard_violations_mean",
        "runs_with_hard_violations",
        "mode_switch_latency_s_median",
        "duration_s_mean",
    ):
        vals = [agg[lab][row] for lab in labels]
        lines.append(f"| {row} | " + " | ".join(_cell(v) for v in vals) + " |")
    lines += perception_rows(agg, labels)
    lines += [
        "",
        "Per rule and mode: mean robustness / worst (both over the triggered runs) / "
        "violation frequency [95 % CI] / triggered in (runs where the rule's condition held "
        "at all; the others held it vacuously, untested)",
        "",
        "| rule/mode | " + " | ".join(labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for k in keys:
        cells = []
        for lab in labels:
            r = agg[lab]["rules"].get(k)
            if r is None:
                cells.append("-")
                continue
            lo, hi = r["ci95"]
            if r.get("triggered_runs", r["runs"]) == 0:
                cells.append(f"not triggered in any of {r['runs']} runs (untested)")
                continue
            cells.append(
                f"{_cell(r['mean_robustness'])} / {_cell(r['worst'])} / "
                f"{r['violation_frequency']:.2f} [{lo:.2f}, {hi:.2f}] / "
                f"triggered in {r.get('triggered_runs', r['runs'])} of {r['runs']}"
            )
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    figs = []
    fig, ax = plt.subplots(figsize=(max(6, len(keys) * 1.2), 4))
    width = 0.8 / max(1, len(labels))
    for i, lab in enumerate(labels):
        data = [_tested(agg[lab]["rules"].get(k)) for k in keys]
        pos = np.arange(len(keys)) + i * width
        ax.boxplot(
            data,
            positions=pos,
            widths=width * 0.9,
            patch_artist=True,
            boxprops={"facecolor": f"C{i}", "alpha": 0.5},
            label=lab,
        )
    ax.axhline(0, color="grey", lw=0.5)
    untested = {
        k
        for k in keys
        if all(agg[lab]["rules"].get(k, {}).get("triggered_runs", 1) == 0 for lab in labels)
    }
    ax.set_xticks(
        np.arange(len(keys)) + width * (len(labels) - 1) / 2,
        [f"{k}\n(not triggered)" if k in untested else k for k in keys],
        rotation=45,
        fontsize=7,
    )
    ax.set_ylabel("robustness per triggered trial (clipped +-3)")
    ax.legend(fontsize=7)
    p = out / "worst_robustness.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    figs.append(p)
    fig, ax = plt.subplots(figsize=(max(6, len(keys) * 1.2), 4))
    for i, lab in enumerate(labels):
        f = np.array(
            [
                agg[lab]["rules"].get(k, {"violation_frequency": np.nan})["violation_frequency"]
                for k in keys
            ]
        )
        ci = np.array([agg[lab]["rules"].get(k, {"ci95": (np.nan, np.nan)})["ci95"] for k in keys])
        pos = np.arange(len(keys)) + i * width
        ax.bar(pos, f, width * 0.9, color=f"C{i}", alpha=0.7, label=lab)
        ax.errorbar(pos, f, yerr=[f - ci[:, 0], ci[:, 1] - f], fmt="none", ecolor="k", lw=1)
    ax.set_xticks(
        np.arange(len(keys)) + width * (len(labels) - 1) / 2, keys, rotation=45, fontsize=7
    )
    ax.set_ylabel("fraction of trials violating (95 % CI)")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    p = out / "violation_frequency.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    figs.append(p)
    lines += [""] + [f"![{f.stem}]({f.name})" for f in figs]
    (out / "comparison.md").write_text("\n".join(lines) + "\n")
    return figs


def _tested(rule: dict[str, Any] | None) -> np.ndarray:
    """A rule's robustness in the runs that triggered it, clipped for the box plot (a NaN
    where none did: an empty box, labelled untested)."""
    if rule is None:
        return np.array([np.nan])
    v = np.asarray(rule["values"], float)
    hit = np.asarray(rule.get("triggered", [True] * len(v)), bool)
    return np.clip(v[hit], -3, 3) if hit.any() else np.array([np.nan])


def perception_rows(agg: dict[str, Any], labels: list[str]) -> list[str]:
    """The comparison table's perception rows (segmenter named), where measured."""
    if not any(agg[lab].get("segmenter") for lab in labels):
        return []

    def ious(d: dict[str, Any] | None) -> str:
        if not d:
            return "-"
        return ", ".join(f"{k} {_cell(v)}" for k, v in d.items() if v is not None)

    rows = [
        "| segmenter | " + " | ".join(str(agg[lab].get("segmenter")) for lab in labels) + " |",
        "| segmentation IoU (mean over trials) | "
        + " | ".join(ious(agg[lab].get("segmentation_iou_mean")) for lab in labels)
        + " |",
        "| fused map IoU (mean over trials) | "
        + " | ".join(ious(agg[lab].get("map_iou_mean")) for lab in labels)
        + " |",
    ]
    for key in (
        "map_obstacle_error_m_mean",
        "map_trees_missed",
        "map_false_free_in_buffer_share_mean",
    ):
        rows.append(f"| {key} | " + " | ".join(_cell(agg[lab].get(key)) for lab in labels) + " |")
    return rows


def write_fault_table(agg: dict[str, Any], out: Path) -> Path:
    """One row per fault set: goal rate, mode-switch latency, truth-judged hard violations."""
    lines = [
        "# Fault campaign",
        "",
        "| fault set | trials | goal rate | switch applied max s | new route flies median s "
        "| runs with a hard violation (truth) | worst hard robustness | mean duration s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, a in agg.items():
        lines.append(
            f"| {a.get('fault_set') or label} | {a['trials']} | {a['goal_rate']:.2f} | "
            f"{_cell(a['mode_switch_applied_s_max'])} | "
            f"{_cell(a['mode_switch_latency_s_median'])} | {a['runs_with_hard_violations']} | "
            f"{_cell(a['worst_hard_robustness'])} | {a['duration_s_mean']:.1f} |"
        )
    p = out / "faults.md"
    p.write_text("\n".join(lines) + "\n")
    return p


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)
