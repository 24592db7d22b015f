"""Campaigns: a small one aggregates correctly, resumes after an interruption, and runs on
a Dask LocalCluster."""

import json
import weakref
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from agent.evaluation import campaign as campaign_mod
from agent.evaluation.campaign import (
    aggregate_results,
    local_workers,
    parse_seeds,
    plan_trials,
    run_campaign,
    run_trial,
    write_comparison,
)

CONFIGS = ["config/agent.yaml", "config/campaign/normal_only.yaml"]


def test_parse_seeds() -> None:
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("5, 1,3-4") == [1, 3, 4, 5]
    for bad in ("", "4-2", "x"):
        with pytest.raises(ValueError):
            parse_seeds(bad)


def test_a_campaign_runs_on_every_core_by_default(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(campaign_mod.os, "sched_getaffinity", lambda pid: {0, 1, 2})
    assert local_workers(None, 10) == 3  # one per core this process may run on
    assert local_workers(None, 2) == 2  # never more than the trials
    assert local_workers(4, 1) == 1
    assert local_workers(1, 5) == 1
    pools: list[int] = []

    class Pool(ThreadPoolExecutor):  # the process pool's size, trials run on threads here
        def __init__(self, workers: int, **_: Any) -> None:
            pools.append(workers)
            super().__init__(workers)

    monkeypatch.setattr(campaign_mod, "ProcessPoolExecutor", Pool)
    monkeypatch.setattr(campaign_mod, "run_trial", lambda t: {"label": t.label, "seed": t.seed})
    trials = plan_trials("paper", [0, 1, 2, 3], ["config/agent.yaml"], tmp_path)
    done = run_campaign(trials, progress=lambda *a: None)
    assert pools == [3] and sorted(r["seed"] for r in done) == [0, 1, 2, 3]


def test_a_trial_frees_the_one_before(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A flight's agent (its maps and images) sits in reference cycles that CPython's full
    collection reaches rarely; a worker running trial after trial must not keep them."""
    import sitl.agent_sim

    fly, agents = sitl.agent_sim.fly_lockstep, []

    def flown(*args: Any, **kw: Any) -> Any:
        run = fly(*args, **kw)
        agents.append(weakref.ref(run.agent))
        return run

    monkeypatch.setattr(sitl.agent_sim, "fly_lockstep", flown)
    trials = plan_trials("short", [0, 1], ["config/agent.yaml"], tmp_path, figures=False)
    for t in trials:
        run_trial(t)
    assert agents[0]() is None  # collected when the second trial started


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    out = tmp_path_factory.mktemp("campaign")
    trials = plan_trials("short", [0, 1, 2, 3], CONFIGS, out)
    first = run_campaign(trials[:3], workers=2, progress=lambda *a: None)  # "interrupted"
    assert len(first) == 3
    done_before = {t.dir: (t.dir / "summary.json").stat().st_mtime_ns for t in trials[:3]}
    results = run_campaign(trials, workers=2, progress=lambda *a: None)
    for d, mtime in done_before.items():
        assert (d / "summary.json").stat().st_mtime_ns == mtime  # not run again
    return out, results


def test_small_campaign_aggregates(campaign: tuple[Path, list[dict]]) -> None:
    out, results = campaign
    assert len(results) == 8
    agg = aggregate_results(results)
    assert set(agg) == {"agent", "normal_only"}
    a, n = agg["agent"], agg["normal_only"]
    assert a["trials"] == n["trials"] == 4
    # mode switching is on in one configuration only
    assert all(len(r["mode_switches"]) == 1 for r in results if r["label"] == "agent")
    assert all(not r["mode_switches"] for r in results if r["label"] == "normal_only")
    assert "R1/low_battery" in a["rules"] and "R1/low_battery" not in n["rules"]
    # the aggregate matches the trials' own numbers
    r1 = [r["rules"]["R1"]["normal"]["robustness"] for r in results if r["label"] == "agent"]
    assert a["rules"]["R1/normal"]["worst"] == pytest.approx(min(r1))
    assert a["rules"]["R1/normal"]["mean_robustness"] == pytest.approx(sum(r1) / 4)
    freq = a["rules"]["R1/normal"]["violation_frequency"]
    assert freq == sum(v < 0 for v in r1) / 4
    figs = write_comparison(agg, out)
    assert all(f.stat().st_size > 1000 for f in figs)
    assert json.loads((out / "comparison.json").read_text())["agent"]["trials"] == 4
    assert "| R2/normal |" in (out / "comparison.md").read_text()


def _run(seed: int, r41: float, triggered: bool) -> dict:
    """A trial summary as `run_trial` returns it, with one rule's numbers."""
    rule = {"robustness": r41, "kind": "hard", "triggered": triggered}
    return {
        "label": "agent", "seed": seed, "goal_reached": True, "hard_violations": 0,
        "duration_s": 60.0, "mode_switches": [], "completed": True,
        "rules": {"R4.1": {"normal": rule}},
    }  # fmt: skip


def test_vacuous_runs_give_no_margin(tmp_path: Path) -> None:
    """A run whose rule condition never held (no stop sign met) passed vacuously: its +0.5 is
    no margin. Mean and worst robustness are over the triggered runs; a rule no run
    triggered reads "not triggered", in the table and under the box plot."""
    runs = [_run(0, 0.1, True), _run(1, 0.5, False), _run(2, 0.3, True)]
    r = aggregate_results(runs)["agent"]["rules"]["R4.1/normal"]
    assert r["triggered_runs"] == 2 and r["runs"] == 3
    assert r["mean_robustness"] == pytest.approx(0.2) and r["worst"] == pytest.approx(0.1)
    assert r["triggered"] == [True, False, True] and r["violation_frequency"] == 0.0
    none = aggregate_results([_run(0, 0.5, False), _run(1, 0.5, False)])
    n = none["agent"]["rules"]["R4.1/normal"]
    assert n["mean_robustness"] is None and n["worst"] is None
    assert none["agent"]["worst_hard_robustness"] is None
    write_comparison(none, tmp_path)
    assert (
        "| R4.1/normal | not triggered in any of 2 runs (untested) |"
        in (tmp_path / "comparison.md").read_text()
    )


def test_dask_local_cluster(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    trials = plan_trials("short", [5], CONFIGS[:1], tmp_path)
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        (res,) = run_campaign(trials, dask_client=client, progress=lambda *a: None)
    assert res["label"] == "agent" and res["seed"] == 5 and res["goal_reached"]
    assert (trials[0].dir / "summary.json").exists()


def test_fault_sets_run_and_tabulate(tmp_path: Path) -> None:
    from agent.evaluation.campaign import write_fault_table
    from agent.evaluation.faults import load_fault_sets, matrix

    f = tmp_path / "faults.yaml"
    f.write_text(
        "camera_at_trigger:\n"
        "  - {kind: camera_dropout, start_s: 8, duration_s: 3}\n"
        "telemetry_glitch:\n"
        "  - {kind: telemetry_dropout, start_s: 12, duration_s: 2}\n"
    )
    sets = load_fault_sets(f)
    assert set(sets) == {"camera_at_trigger", "telemetry_glitch"}
    trials = plan_trials("short", [0], ["config/agent.yaml"], tmp_path, sets)
    results = run_campaign(trials, workers=2, progress=lambda *a: None)
    agg = aggregate_results(results)
    assert set(agg) == {"agent/camera_at_trigger", "agent/telemetry_glitch"}
    by = {r["fault_set"]: r for r in results}
    assert by["telemetry_glitch"]["faults"][0]["kind"] == "telemetry_dropout"
    table = write_fault_table(agg, tmp_path).read_text()
    assert "| camera_at_trigger | 1 |" in table and "| telemetry_glitch | 1 |" in table
    assert len(matrix(28.0)) >= 40


def test_a_bad_fault_set_names_the_place(tmp_path: Path) -> None:
    from agent.evaluation.faults import FaultSetError, load_fault_sets

    f = tmp_path / "faults.yaml"
    f.write_text("one:\n  - {kind: camera_dropout, start_s: 8}\n  - {kind: meteor, start_s: 1}\n")
    with pytest.raises(FaultSetError) as e:
        load_fault_sets(f)
    assert e.value.line == 2 and e.value.field == "one[0].duration_s"
