"""`safenav run`, `safenav sim`, `safenav report` and `safenav eval` (registered on the main
typer app by `agent.cli`)."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from .config import AgentConfig, ConfigError, load_config
from .rules import RulesError, RuleSet, load_rules

DEFAULT_CONFIG = Path("config/agent.yaml")
T = TypeVar("T")


def _goal(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        n, e = (float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"--goal {text!r}: expected NORTH,EAST in metres") from None
    return (n, e)


def _load(config: Path, rules_file: Path | None = None) -> tuple[AgentConfig, RuleSet]:
    """The agent config and its rules (or the rules file `rules_file`); exit 2 if invalid."""
    cfg = _config(config)
    return cfg, _rules(rules_file or cfg.rules_file)


def _config(config: Path) -> AgentConfig:
    return _or_exit(load_config, config)


def _rules(path: Path) -> RuleSet:
    return _or_exit(load_rules, path)


def _or_exit(load: Callable[[Path], T], path: Path) -> T:
    """`load(path)`, or the file's error printed and exit 2."""
    try:
        return load(path)
    except (ConfigError, RulesError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None


def run(
    config: Annotated[Path, typer.Option(help="agent config")] = DEFAULT_CONFIG,
    goal: Annotated[str | None, typer.Option(help="NORTH,EAST in m from home")] = None,
    out: Annotated[Path | None, typer.Option(help="flight record folder")] = None,
    resume_airborne: Annotated[
        bool,
        typer.Option(
            "--resume-airborne",
            help="take over a vehicle already in the air (otherwise refused: exit 3)",
        ),
    ] = False,
    rules_file: Annotated[
        Path | None,
        typer.Option(
            "--rules",
            help="rules file (default: the config's), e.g. config/rules-px4-sih.yaml on PX4 SIH",
        ),
    ] = None,
) -> None:
    """Fly a real vehicle or PX4 SITL (MAVSDK on the config's connection URL).

    Exit status: 0 landed at the goal; 2 the mission ended with PX4 reporting the vehicle
    landed, short of the goal; 3 refused: the vehicle was armed or airborne (nothing was
    commanded); 1 anything else (an error, or PX4 never reported landed). The systemd unit
    restarts only on 1 (and on its watchdog), never on 2 or 3."""
    from .evaluation import load_record
    from .evaluation.report import write_report
    from .link import VehicleError
    from .logs import configure_logging
    from .service import record_dir_for, run_agent

    cfg, rules = _load(config, rules_file)
    configure_logging(cfg.logging.level, cfg.logging.json_output)
    target = _goal(goal) or cfg.goal_north_east_m
    rec = record_dir_for(cfg, out)
    try:
        outcome = asyncio.run(run_agent(cfg, rules, target, rec, resume_airborne=resume_airborne))
    except (VehicleError, OSError) as e:
        typer.echo(f"error: {type(e).__name__}: {e}", err=True)
        raise typer.Exit(1) from None
    summ = write_report(load_record(rec), rules)
    typer.echo(json.dumps({"record": str(rec), **_brief(summ), "reason": outcome.reason}))
    raise typer.Exit(exit_code(outcome))


def exit_code(outcome: Any) -> int:
    """0 landed at the goal, 2 landed short of it, 3 refused, 1 otherwise."""
    if outcome.ok:
        return 0
    if outcome.refused:
        return 3
    return 2 if outcome.phase == "landed" else 1


def _brief(summ: dict[str, object]) -> dict[str, object]:
    keys = ("goal_reached", "duration_s", "hard_violations", "mode_switches", "replans")
    return {k: summ.get(k) for k in keys}


def _check_vehicle(vehicle: str | None) -> None:
    if vehicle is not None and vehicle not in ("lag", "px4_fit"):
        typer.echo(f"error: --vehicle: 'lag' or 'px4_fit', not {vehicle!r}", err=True)
        raise typer.Exit(2)


def sim(
    scenario: Annotated[str, typer.Option(help="scenario name or file")] = "paper",
    lockstep: Annotated[
        bool, typer.Option("--lockstep/--realtime", help="simulated clock, or wall clock + MAVSDK")
    ] = True,
    out: Annotated[Path, typer.Option(help="output folder")] = Path("out/sim"),
    seed: Annotated[int | None, typer.Option(help="scenario seed", min=0)] = None,
    config: Annotated[Path, typer.Option(help="agent config")] = DEFAULT_CONFIG,
    px4: Annotated[
        Path | None,
        typer.Option(
            help="fly real PX4 SITL SIH through this launcher (run-px4-sih), in real time"
        ),
    ] = None,
    px4_battery: Annotated[
        str, typer.Option(help="with --px4: 'low' (crosses the threshold midway) or 'normal'")
    ] = "low",
    charge_compute: Annotated[
        bool,
        typer.Option(
            "--charge-compute",
            help="lockstep: count the agent's measured compute time as simulated time "
            "(latencies as on this CPU; the record then differs from run to run)",
        ),
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="write into a non-empty folder that is not a record")
    ] = False,
    vehicle: Annotated[
        str | None,
        typer.Option(
            help="simulated vehicle: 'lag' or 'px4_fit' (fitted to PX4 SITL SIH); default: "
            "the scenario's"
        ),
    ] = None,
    rules_file: Annotated[
        Path | None,
        typer.Option(
            "--rules",
            help="rules file; default: the config's, or with --px4 or the px4_fit vehicle "
            "its PX4 SIH variant beside it (rules-px4-sih.yaml) where one exists",
        ),
    ] = None,
) -> None:
    """Fly the full agent through a simulated scenario; write the record and the report.

    Lockstep is deterministic: the same scenario and seed give the same record, bit for bit.
    `--seed N` flies trial N of `safenav eval` on that scenario (the scenario randomised as
    the campaign does); without it the scenario file as written. With --px4 the vehicle is
    real PX4 SITL (SIH) and the report is judged on its truth."""
    from sitl.px4_sih import rules_file_for
    from sitl.scenario import ScenarioError, load_scenario, scenario_path

    from .evaluation import load_record
    from .evaluation.campaign import randomised
    from .evaluation.outdir import OutDirError, prepare_record_dir
    from .evaluation.report import write_report
    from .logs import configure_logging
    from .yamlio import write_yaml

    cfg = _config(config)
    configure_logging(cfg.logging.level, cfg.logging.json_output)
    try:
        sc = load_scenario(scenario_path(scenario))
    except ScenarioError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    if seed is not None:
        sc = randomised(sc, seed)
    _check_vehicle(vehicle)
    if vehicle is not None:
        sc = sc.model_copy(update={"vehicle": vehicle})
    rules = _rules(rules_file or rules_file_for(cfg.rules_file, sc.vehicle, px4 is not None))
    try:
        rec = prepare_record_dir(out, force)
    except OutDirError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    flown = rec / "scenario.yaml"  # the scenario as flown: `--scenario` of a replay
    write_yaml(flown, sc.model_dump(mode="json"))
    if px4 is not None:
        from sitl.px4_sih import fly_px4

        if px4_battery not in ("low", "normal"):
            typer.echo(f"error: --px4-battery: 'low' or 'normal', not {px4_battery!r}", err=True)
            raise typer.Exit(2)
        try:
            outcome = fly_px4(sc, cfg, rules, px4, rec, seed, low_battery=px4_battery == "low")
        except (FileNotFoundError, ValueError, RuntimeError) as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from None
        extra: dict[str, Any] = {}  # `px4`, `px4_battery`: from the record (`write_report`)
    elif lockstep:
        from sitl.agent_sim import fly_lockstep

        run_ = fly_lockstep(
            sc, cfg, rules, seed=seed, record_dir=rec, charge_compute=charge_compute
        )
        outcome = run_.outcome
        extra = {"simulated_s": run_.sim_s, "wall_s": run_.wall_s}
    else:
        from sitl.realtime import fly_realtime

        outcome = fly_realtime(sc, cfg, rules, rec, str(flown), seed, str(config))
        extra = {}
    summ = write_report(load_record(rec), rules)
    summ.update(extra)
    (rec / "summary.json").write_text(json.dumps(summ, indent=2))
    typer.echo(json.dumps({"out": str(rec), **_brief(summ), **extra}, indent=2))
    raise typer.Exit(0 if outcome.ok else 1)


def report(
    record: Annotated[Path, typer.Argument(help="flight record folder")],
    out: Annotated[Path | None, typer.Option(help="write here instead of the record")] = None,
    config: Annotated[Path, typer.Option(help="agent config (for the rules)")] = DEFAULT_CONFIG,
    rules_file: Annotated[
        Path | None,
        typer.Option(
            "--rules",
            help="judge by this rules file; default: the one the record was flown with, "
            "where it still exists, else the config's",
        ),
    ] = None,
) -> None:
    """Metrics, summary.json, report.md and figures for a flight record."""
    from .evaluation import RecordError, load_record
    from .evaluation.report import write_report

    try:
        rec = load_record(record)
    except RecordError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    flown_with = rec.meta.get("rules_file")
    if rules_file is None and isinstance(flown_with, str) and Path(flown_with).is_file():
        rules_file = Path(flown_with)
    _, rules = _load(config, rules_file)
    summ = write_report(rec, rules, out)
    typer.echo(json.dumps(_brief(summ), indent=2))


def evaluate(
    scenario: Annotated[str, typer.Option(help="scenario name or file")] = "paper",
    seeds: Annotated[str, typer.Option(help="e.g. 0-49 or 1,3,5-7")] = "0-9",
    config: Annotated[
        list[Path] | None, typer.Option(help="agent config per configuration (repeat)")
    ] = None,
    out: Annotated[Path, typer.Option(help="campaign folder")] = Path("out/eval"),
    workers: Annotated[
        int | None,
        typer.Option(help="local worker processes; default: one per CPU core", min=1),
    ] = None,
    dask: Annotated[str | None, typer.Option(help="Dask scheduler, e.g. tcp://host:8786")] = None,
    faults: Annotated[
        str | None,
        typer.Option(help="fault sets: a YAML file (name -> faults) or 'matrix' (built in)"),
    ] = None,
    trigger_s: Annotated[
        float, typer.Option(help="with --faults matrix: the scenario's nominal battery trigger")
    ] = 28.0,
    replay: Annotated[
        int | None,
        typer.Option(
            help="rerun trial SEED of this campaign (each configuration and fault set) into "
            "OUT/replay and compare it with the stored trial",
            min=0,
        ),
    ] = None,
    vehicle: Annotated[
        str | None,
        typer.Option(help="simulated vehicle: 'lag' or 'px4_fit'; default: the scenario's"),
    ] = None,
    figures: Annotated[
        bool,
        typer.Option(
            "--figures/--no-figures",
            help="each trial's report figures (--no-figures: summary and report.md only, "
            "about a fifth faster; --replay draws them)",
        ),
    ] = True,
) -> None:
    """Lockstep trials across seeds, configurations and fault sets; the comparison tables."""
    from .evaluation.campaign import (
        aggregate_results,
        parse_seeds,
        plan_trials,
        run_campaign,
        write_comparison,
        write_fault_table,
    )
    from .evaluation.faults import FaultSetError, load_fault_sets, matrix

    _check_vehicle(vehicle)
    configs = [str(c) for c in (config or [DEFAULT_CONFIG])]
    for c in configs:
        _load(Path(c))  # refuse to start on an invalid file
    try:
        seed_list = parse_seeds(seeds)
    except ValueError as e:
        typer.echo(f"error: --seeds: {e}", err=True)
        raise typer.Exit(2) from None
    sets = None
    if faults == "matrix":
        sets = matrix(trigger_s)
    elif faults is not None:
        try:
            sets = load_fault_sets(faults)
        except FaultSetError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from None
    out.mkdir(parents=True, exist_ok=True)
    if replay is not None:
        raise typer.Exit(_replay(plan_trials(scenario, [replay], configs, out, sets, vehicle), out))
    trials = plan_trials(scenario, seed_list, configs, out, sets, vehicle, figures)
    results = run_campaign(trials, workers=workers, dask_address=dask)
    agg = aggregate_results(results)
    if sets is not None:
        write_fault_table(agg, out)
    else:
        write_comparison(agg, out)
    typer.echo(
        json.dumps(
            {lab: {k: v for k, v in a.items() if k != "rules"} for lab, a in agg.items()},
            indent=2,
        )
    )


def _replay(trials: list[Any], out: Path) -> int:
    """Rerun each trial into OUT/replay; 0 when every stored one was reproduced exactly."""
    import dataclasses

    from .evaluation.campaign import run_trial

    code = 0
    for t in trials:
        again = dataclasses.replace(t, out=str(out / "replay"))
        summ = run_trial(again)
        stored = t.dir / "samples.f64"
        if not stored.is_file():
            verdict = "no stored trial to compare"
        elif stored.read_bytes() == (again.dir / "samples.f64").read_bytes():
            verdict = "identical to the stored trial"
        else:
            verdict, code = "DIFFERS from the stored trial", 1
        brief = _brief(summ)
        typer.echo(json.dumps({"trial": str(again.dir), "samples": verdict, **brief}))
    return code


def register(app: typer.Typer) -> None:
    app.command("run")(run)
    app.command("sim")(sim)
    app.command("report")(report)
    app.command("eval")(evaluate)
