"""The `safenav` command: version, rules check (exit 0 / exit 2 without a traceback)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from agent import __version__
from agent.cli import app

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()


def test_version():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and __version__ in r.output


def test_rules_check_prints_both_modes():
    r = runner.invoke(app, ["rules", "check", str(ROOT / "config" / "rules.yaml")])
    assert r.exit_code == 0, r.output
    assert "mode normal: speed limit 5 km/h, clearance 1 m" in r.output
    assert "mode low_battery: speed limit 3 km/h, clearance 2 m" in r.output
    assert "F[0,3]" in r.output and "not in this mode: R5" in r.output


def test_rules_check_bad_file_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "rules.yaml"
    bad.write_text(
        (ROOT / "config" / "rules.yaml").read_text().replace("kind: hard", "kind: firm", 1)
    )
    proc = subprocess.run(
        [sys.executable, "-m", "agent.cli", "rules", "check", str(bad)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert f"{bad}:" in proc.stderr and "rules[0].kind" in proc.stderr


def test_config_check():
    r = runner.invoke(app, ["config", "check", str(ROOT / "config" / "agent.yaml")])
    assert r.exit_code == 0, r.output
    assert "udpin://0.0.0.0:14540" in r.output


def test_bench_stl_quick_json():
    import json

    r = runner.invoke(
        app,
        [
            "bench",
            "stl",
            "--quick",
            "--no-rtamt",
            "--json",
            "--rules",
            str(ROOT / "config" / "rules.yaml"),
        ],
    )
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert {x["rule"] for x in res["rules"]} == {"R1", "R2", "R3", "R4.1", "R4.2"}
    assert all(x["online_p50_us"] > 0 for x in res["rules"])


def test_commands_that_printed_tracebacks_give_clear_errors(tmp_path, monkeypatch) -> None:
    """Issue 17's list: each ends with `error: ...` and exit 2, never a traceback."""
    import importlib.util

    import numpy as np
    from typer.testing import CliRunner

    from agent.cli import app

    runner = CliRunner()
    rec_map = tmp_path / "001_end.npz"  # a flight record's cost map, not a benchmark map
    np.savez(rec_map, cost=np.ones((4, 4)), origin_north_m=0.0)
    r = runner.invoke(app, ["bench", "plan", "--costmap", str(rec_map)])
    assert r.exit_code == 2 and "missing resolution, origin, start, goal" in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    r = runner.invoke(app, ["sim", "--seed", "-1"])
    assert r.exit_code == 2 and "Traceback" not in r.output
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n == "rtamt" else real(n, *a)
    )
    r = runner.invoke(app, ["bench", "stl", "--quick"])
    assert r.exit_code == 2 and "--no-rtamt" in r.output


def test_wilson_interval_holds_the_frequency() -> None:
    from agent.evaluation.metrics import wilson

    for n in (1, 6, 7, 200, 10_000):
        for k in (0, 1, n - 1, n):
            lo, hi = wilson(k, n)
            assert lo <= k / n <= hi  # the plot's error bars are never negative


def test_the_lockstep_benchmark_times_the_kernel_load_and_the_machine_beside_the_flights() -> None:
    """`safenav bench lockstep`'s result: the process's kernel load on its own, the fixed
    workload's time before and after, and full-agent flights that reach the goal."""
    from bench import lockstep

    res = lockstep.run(runs=1)
    assert res["kernel_load_s"] >= 0
    assert res["machine_ms"]["before"] > 0 and res["machine_ms"]["after"] > 0
    full = res["full_agent"]
    assert full["reached_goal"] and len(full["wall_s"]) == 1
    assert full["speedup"][0] == full["simulated_s"] / full["wall_s"][0]
