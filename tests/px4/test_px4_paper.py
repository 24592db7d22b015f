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
    # held on truth in every PX4 flight so far (8, margins 0.54-1.10 km/h): the speed rule
    # of the normal mode. Measured but not asserted, since they vary from flight to flight
    # on real PX4 (docs/BENCHMARKS.md, issue 14): R2 (broken in 2 of the 4 flights with the
    # final margins, by 0.07 m and 1.29 m), low-battery R1, R3 and R4.1
    rules = summ["rules"]
    assert rules["R1"]["normal"]["violations"] == 0, rules["R1"]
