"""`safenav` command line (typer).

Exit codes: 0 success, 2 invalid input (a rules or config file, an argument), 1 other failure.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from . import __version__
from .config import ConfigError, load_config
from .rules import RulesError, RuleSet, load_rules

app = typer.Typer(
    name="safenav",
    help="Onboard agent that makes PX4 flight obey operator rules written in STL.",
    no_args_is_help=True,
    add_completion=False,
)
rules_app = typer.Typer(help="Check and show operator rules files.", no_args_is_help=True)
config_app = typer.Typer(help="Check agent config files.", no_args_is_help=True)
vehicle_app = typer.Typer(
    help="Flight-link bring-up against PX4 or the simulated vehicle.", no_args_is_help=True
)
bench_app = typer.Typer(help="Benchmarks (results go to docs/BENCHMARKS.md).", no_args_is_help=True)
app.add_typer(rules_app, name="rules")
app.add_typer(config_app, name="config")
app.add_typer(bench_app, name="bench")
app.add_typer(vehicle_app, name="vehicle")
URL_HELP = "MAVSDK connection URL (PX4 SITL's offboard link: udpin://0.0.0.0:14540)"

DEFAULT_RULES = Path("config/rules.yaml")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"safenav {__version__}")
        raise typer.Exit(0)


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    """safenav: STL-screened, monitored offboard flight for PX4."""
    from .logs import configure_logging

    configure_logging("info")  # to stderr: stdout stays for results (tables, JSON)


def _echo_result(res: dict[str, object], json_out: bool) -> None:
    """A benchmark's result as JSON, or one `key: value` line each."""
    if json_out:
        typer.echo(json.dumps(res, indent=2))
        return
    typer.echo(
        "\n".join(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: {v}" for k, v in res.items())
    )


def _fail(e: Exception) -> typer.Exit:
    typer.echo(f"error: {e}", err=True)
    return typer.Exit(2)


@rules_app.command("check")
def rules_check(file: Annotated[Path, typer.Argument(help="rules YAML file")]) -> None:
    """Validate a rules file and print each mode's rules."""
    try:
        rules = load_rules(file)
    except RulesError as e:
        raise _fail(e) from None
    typer.echo(summary(rules))


def summary(rules: RuleSet) -> str:
    lines = [f"{rules.path}: {len(rules.rules)} rules, {len(rules.modes)} modes, OK"]
    for mode in rules.modes.values():
        lines.append("")
        lines.append(
            f"mode {mode.name}: speed limit {mode.speed_limit_kph:g} km/h, clearance "
            f"{mode.clearance_m:g} m, label costs "
            + ", ".join(f"{k} {v:g}" for k, v in sorted(mode.label_costs.items()))
        )
        lines.append(f"  {'id':6} {'kind':5} {'prio':>4}  formula")
        for s in sorted((*mode.specs, *mode.soft), key=lambda s: (s.priority, s.rule_id)):
            lines.append(f"  {s.rule_id:6} {s.kind:5} {s.priority:>4}  {s.formula}")
        dropped = [r.id for r in rules.rules if mode.name not in r.params]
        if dropped:
            lines.append(f"  not in this mode: {', '.join(dropped)}")
    return "\n".join(lines)


@config_app.command("check")
def config_check(file: Annotated[Path, typer.Argument(help="agent YAML file")]) -> None:
    """Validate an agent config (with SAFENAV_* overrides) and its rules file."""
    try:
        cfg = load_config(file)
        rules = load_rules(cfg.rules_file)
    except (ConfigError, RulesError) as e:
        raise _fail(e) from None
    typer.echo(f"{file}: OK (vehicle {cfg.vehicle.connection_url}, rules {rules.path})")


@vehicle_app.command("check")
def vehicle_check(
    url: Annotated[str, typer.Option(help=URL_HELP)] = "udpin://0.0.0.0:14540",
    timeout_s: Annotated[float, typer.Option(help="seconds to wait for each step")] = 30.0,
) -> None:
    """Connect and wait until healthy; print one telemetry snapshot. Does not arm."""
    import asyncio

    from .flight_check import check
    from .link import VehicleError

    try:
        res = asyncio.run(check(url, timeout_s))
    except (VehicleError, TimeoutError) as e:
        typer.echo(f"error: {e or 'timed out'}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"{url}: healthy")
    for key in ("state", "battery", "status"):
        typer.echo(f"  {key}: {res[key]}")


@vehicle_app.command("square")
def vehicle_square(
    url: Annotated[str, typer.Option(help=URL_HELP)] = "udpin://0.0.0.0:14540",
    size_m: Annotated[float, typer.Option(help="side of the square")] = 5.0,
    altitude_m: Annotated[float, typer.Option(help="flight altitude above home")] = 4.0,
    speed_limit_kph: Annotated[float, typer.Option(help="shield speed limit")] = 5.0,
    timeout_s: Annotated[float, typer.Option(help="connect/health timeout")] = 30.0,
) -> None:
    """ARMS THE VEHICLE: take off, fly a square in offboard under the shield, land."""
    import asyncio

    from .flight_check import square
    from .link import VehicleError

    try:
        res = asyncio.run(square(url, size_m, altitude_m, speed_limit_kph, timeout_s))
    except (VehicleError, TimeoutError) as e:
        typer.echo(f"error: {e or 'timed out'}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"flew a {size_m:g} m square: {res}")


@bench_app.command("stl")
def bench_stl(
    rules: Annotated[Path, typer.Option(help="rules file with R1-R4.2")] = DEFAULT_RULES,
    json_out: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False,
    quick: Annotated[bool, typer.Option(help="small traces, for a smoke run")] = False,
    no_rtamt: Annotated[bool, typer.Option("--no-rtamt", help="skip the rtamt references")] = False,
) -> None:
    """Offline and online STL robustness of the paper's rules, against rtamt."""
    import importlib.util

    from bench import stl

    if not no_rtamt and importlib.util.find_spec("rtamt") is None:
        raise _fail(
            ModuleNotFoundError(
                "the rtamt reference is not installed (pip install -e '.[dev]'); "
                "or run without it: --no-rtamt"
            )
        )

    sizes = (2_000,) if quick else (10_000, 100_000)
    res = stl.run(
        rules,
        sizes=sizes,
        online_n=2_000 if quick else 20_000,
        rtamt_online_n=500 if quick else 5_000,
        with_rtamt=not no_rtamt,
    )
    typer.echo(json.dumps(res, indent=2) if json_out else stl.table(res))


@bench_app.command("segment")
def bench_segment(
    backend: Annotated[str, typer.Option(help="clipseg or color")] = "clipseg",
    random_weights: Annotated[
        bool,
        typer.Option(
            "--random-weights", help="build the real CLIPSeg architecture with random weights"
        ),
    ] = False,
    model: Annotated[str | None, typer.Option(help="CLIPSeg folder or hub id")] = None,
    size: Annotated[int, typer.Option(help="frame size (square)")] = 352,
    prompts: Annotated[int, typer.Option(help="number of label prompts")] = 5,
    threads: Annotated[int, typer.Option(help="torch threads")] = 2,
    dtype: Annotated[str, typer.Option(help="auto, fp32, bf16 or int8 (ONNX Runtime)")] = "auto",
    json_out: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Segmenter time per frame and peak memory (CLIPSeg: against the standard HF call)."""
    from bench import segment

    if backend == "color":
        res = segment.run_color(size, prompts)
    elif backend == "clipseg":
        if model is None and not random_weights:
            raise _fail(ValueError("clipseg needs --model FOLDER_OR_HUB_ID or --random-weights"))
        res = segment.run_clipseg(None if random_weights else model, size, prompts, threads, dtype)
    else:
        raise _fail(ValueError(f"unknown backend {backend!r}; expected clipseg or color"))
    _echo_result(res, json_out)


@bench_app.command("costmap")
def bench_costmap(
    json_out: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Map update per frame (projection, fusion, cost map, inflation) and mode-switch rebuild."""
    from bench import costmap

    res = costmap.run()
    _echo_result(res, json_out)


@bench_app.command("render")
def bench_render(
    json_out: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Simulated camera: render time per frame (ray-cast and warp, 352x352 and 640x480)."""
    from bench import render

    res = render.run()
    _echo_result(res, json_out)


@bench_app.command("replan")
def bench_replan(
    seeds: Annotated[str, typer.Option(help="seeds, e.g. 0-9 or 1,4,7")] = "0-9",
    scenarios: Annotated[str, typer.Option(help="comma-separated scenarios")] = "paper,stress",
    json_out: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Replan latency in lockstep flights (compute charged): RRT-X against the grid planner
    on the same scenarios and seeds."""
    from bench import replan

    try:
        if "-" in seeds:
            a, b = (int(x) for x in seeds.split("-", 1))
            seed_list = list(range(a, b + 1))
        else:
            seed_list = [int(x) for x in seeds.split(",")]
        if not seed_list or min(seed_list) < 0:
            raise ValueError("empty or negative")
    except ValueError as e:
        raise _fail(ValueError(f"--seeds: expected A-B or a list like 1,4,7 ({e})")) from None
    res = replan.run(seed_list, tuple(s.strip() for s in scenarios.split(",") if s.strip()))
    if not json_out:
        res = {k: v for k, v in res.items() if k != "flights"}
    _echo_result(res, json_out)


@bench_app.command("lockstep")
def bench_lockstep(
    scenario: Annotated[str, typer.Option(help="scenario name or file")] = "paper",
    json_out: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Lockstep simulation speed-up over real time (vehicle, camera, pilot, perception)."""
    from bench import lockstep

    res = lockstep.run(scenario)
    _echo_result(res, json_out)


@bench_app.command("plan")
def bench_plan(
    costmap: Annotated[Path | None, typer.Option(help="npz cost map (see bench/plan.py)")] = None,
    update: Annotated[Path | None, typer.Option(help="npz with the updated cost map")] = None,
    repair_from: Annotated[
        str | None, typer.Option(help="X,Y in m: the robot when the update comes")
    ] = None,
    budget_ms: Annotated[float, typer.Option(help="planning budget")] = 250.0,
    planner: Annotated[str, typer.Option(help="rrtx or grid")] = "rrtx",
    maps: Annotated[int, typer.Option(help="without --costmap: random maps to run")] = 20,
    json_out: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Plan on a cost-map file (the benchmark contract), or a random-map campaign with the
    16-connected optimum and scikit-image as references."""
    from bench import plan

    if planner not in ("rrtx", "grid"):
        raise _fail(ValueError(f"unknown planner {planner!r}; expected rrtx or grid"))
    if costmap is None:
        res = plan.campaign(maps, budget_ms / 1000)
        if not json_out:
            res = {
                "median": res["median"],
                "worst": res["worst"],
                "repairs_valid": res["repairs_valid"],
                "mode_repairs_valid": res["mode_repairs_valid"],
                "mode_repairs_faster_than_skimage": res["mode_repairs_faster_than_skimage"],
            }
    else:
        try:
            rf = tuple(float(v) for v in repair_from.split(",")) if repair_from else None
            if rf is not None and len(rf) != 2:
                raise ValueError(f"--repair-from: expected X,Y in m, got {repair_from!r}")
            res = plan.from_npz(costmap, planner, budget_ms / 1000, update, rf)
        except plan.PlanFileError as e:
            raise _fail(e) from None
        except ValueError as e:
            raise _fail(ValueError(f"--repair-from: expected X,Y in m ({e})")) from None
    _echo_result(res, json_out)


@bench_app.command("runtime")
def bench_runtime(
    seeds: Annotated[int, typer.Option(help="lockstep paper flights")] = 5,
    realtime: Annotated[bool, typer.Option(help="also one real-time flight via MAVSDK")] = True,
    json_out: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Mode-switch latency, recorder overhead, report time, campaign throughput."""
    from bench import runtime

    _echo_result(runtime.run(seeds, realtime), json_out)


@bench_app.command("flight")
def bench_flight(
    json_out: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False,
    hover_s: Annotated[float, typer.Option(help="seconds of 20 Hz hover per run")] = 20.0,
) -> None:
    """Setpoint interval under CPU load, estimator cost, connect time."""
    from bench import flight

    res = flight.run(hover_s)
    typer.echo(json.dumps(res, indent=2) if json_out else flight.table(res))


from .cli_cmd import cmd_app  # noqa: E402
from .cli_flight import register  # noqa: E402
from .cli_perception import perception_app  # noqa: E402

register(app)
app.add_typer(cmd_app, name="cmd")
app.add_typer(perception_app, name="perception")

if __name__ == "__main__":  # pragma: no cover
    app()
