"""The paper scenario flown by the full agent on real PX4 SITL (SIH), judged on PX4's ground
truth (`safenav sim --px4`): normal battery, and a battery crossing the threshold midway.
One flight at a time (PX4 needs about a core); about a minute each in real time."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from agent.cli import app
from agent.evaluation import load_record
from sitl.px4_sih import _udp_free, default_launcher

LAUNCHER = default_launcher()
pytestmark = [
    pytest.mark.px4,
    pytest.mark.skipif(
        not LAUNCHER.exists(),
        reason=f"no PX4 SITL launcher at {LAUNCHER} (set SAFENAV_PX4_LAUNCHER)",
    ),
]


@pytest.mark.parametrize("battery", ["normal", "low"])
def test_paper_scenario_on_real_px4_judged_on_its_truth(tmp_path: Path, battery: str) -> None:
    out = tmp_path / "rec"
    args = ["sim", "--scenario", "paper", "--px4", str(LAUNCHER), "--px4-battery", battery]
    r = CliRunner().invoke(app, [*args, "--out", str(out)])
    summ = json.loads((out / "summary.json").read_text())
    rec = load_record(out)
    # judged on PX4's ground truth (SIH), recorded beside the agent's belief
    assert summ["signal_source"] == "truth"
    for col in ("true_north_m", "true_east_m", "true_speed_kph", "true_dist_o_m"):
        assert col in rec.samples, col
    assert rec.meta["px4"]["truth"] == "SIH HIL_STATE_QUATERNION"
    assert list((out / "px4").rglob("*.ulg")), "PX4's ULog is kept in the output folder"
    inst = rec.meta["px4"]["instance"]
    assert _udp_free(14540 + inst) and _udp_free(19410 + inst)  # PX4 and the tap stopped
    assert r.exit_code == 0, r.output
    assert summ["goal_reached"]
    assert not rec.events_of("px4_took_control")
    switches = summ["mode_switches"]
    if battery == "low":
        assert [(s["from"], s["to"]) for s in switches] == [("normal", "low_battery")]
        assert switches[0]["latency_s"] < 1.0
    else:
        assert switches == []
    rules = summ["rules"]
    if battery == "normal":
        assert summ["hard_violations"] == 0, rules  # R1-R4.2 held on PX4's truth
    else:
        # held on truth in this case: the normal-mode part, and the buffer in both modes.
        # Not yet: low-battery R1 (the true speed over 3 km/h after the switch) and R3/R4.1
        # (replans hovering over the sidewalk / at the sign): issue 14, docs/BENCHMARKS.md
        for rid in ("R1", "R2", "R3", "R4.1", "R4.2"):
            assert rules[rid]["normal"]["violations"] == 0, (rid, rules[rid])
        assert rules["R2"]["low_battery"]["violations"] == 0, rules["R2"]
