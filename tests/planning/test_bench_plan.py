"""`safenav bench plan --costmap FILE.npz [--update FILE2.npz --repair-from X,Y]` contract."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from agent.cli import app


def test_bench_plan_contract(tmp_path):
    cost = np.ones((80, 120), np.float32)  # rows = y (north), columns = x (east)
    cost[20:60, 50:54] = np.inf
    f1 = tmp_path / "map.npz"
    np.savez(
        f1,
        cost=cost,
        resolution=0.25,
        origin=np.array([0.0, 0.0]),
        start=np.array([2.0, 10.0]),
        goal=np.array([28.0, 10.0]),
    )
    c2 = cost.copy()
    c2[0:20, 50:54] = np.inf  # the northern gap closes
    f2 = tmp_path / "update.npz"
    np.savez(f2, cost=c2)
    runner = CliRunner()
    for planner in ("grid", "rrtx"):
        r = runner.invoke(
            app,
            [
                "bench",
                "plan",
                "--costmap",
                str(f1),
                "--update",
                str(f2),
                "--repair-from",
                "4,10",
                "--budget-ms",
                "400",
                "--planner",
                planner,
                "--json",
            ],
        )
        assert r.exit_code == 0, r.output
        res = json.loads(r.output)
        assert res["path"][0] == [2.0, 10.0] and res["path"][-1] == [28.0, 10.0]
        assert np.isfinite(res["cost"]) and res["planning_ms"] > 0
        assert res["repaired_path"] is not None and np.isfinite(res["repaired_cost"])
        assert res["repaired_path"][0] == [4.0, 10.0]
