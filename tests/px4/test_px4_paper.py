"""The paper scenario flown by the full agent on real PX4 SITL (SIH), judged on PX4's ground
truth (`safenav sim --px4`): normal battery, and a battery crossing the threshold midway.
One flight at a time (PX4 needs about a core); about a minute each in real time."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from agent.cli import app
from agent.evaluation import load_record
from sitl.px4_sih import SIH_EKF2_PARAMS, _udp_free, default_launcher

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
    assert summ["px4_battery"] == battery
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
    # PX4 flew with EKF2 set for SIH's IMU (sitl.px4_sih.SIH_EKF2_PARAMS): its estimate
    # is about 2x closer to the truth PX4 flies (bench/px4_legs.py, docs/BENCHMARKS.md)
    console = (out / "px4" / "px4-console.log").read_text()
    for name, value in SIH_EKF2_PARAMS.items():  # PX4 prints "  NAME: curr: X -> new: Y"
        assert re.search(rf"{name}: curr: \S+ -> new: {float(value):.4f}", console), name
    assert rec.meta["px4"]["params"]["EKF2_ACC_NOISE"] == SIH_EKF2_PARAMS["EKF2_ACC_NOISE"]
    # every hard rule held on truth in every mode flown. With EKF2's defaults R2 broke in 2 of
    # 4 flights (by 0.07 and 1.29 m) and low-battery R1 in 1; with it set for SIH, 0 of the
    # flights in docs/BENCHMARKS.md "Real PX4". The stop-sign rules are judged by the PX4 SIH
    # rules (config/rules-px4-sih.yaml, used by `--px4`): `stopped` at 1.5 km/h, above the
    # true hover speed PX4 keeps on SIH (0.2 km/h, our vehicle's, broke R4.1/R4.2 in every
    # real-PX4 flight that met the sign; bench/px4_hover.py, issue 14)
    # every frame projected from SIH's distance sensor (the true height), not from PX4's
    # altitude estimate, which was 0.6 m off the truth in 2 of 6 flights (issue 14)
    assert [e["source"] for e in rec.events_of("camera_height")] == ["rangefinder"]
    assert summ["judged_by"]["rules_file"].endswith("rules-px4-sih.yaml")
    assert summ["judged_by"]["definitions"]["stopped"] == "speed_kph < 1.5"
    broken = {  # named in the failure: which rule broke in which mode, by how much
        f"{rid}/{m}": {k: v[k] for k in ("worst", "first_violation_s", "violation_s")}
        for rid, by_mode in summ["rules"].items()
        for m, v in by_mode.items()
        if v["kind"] in ("hard", "map") and v["violations"]
    }
    report = (out / "report.md").read_text()  # what happened around each (the record is
    around = report[report.find("## Violations") : report.find("## Events")]  # gone on CI)
    assert summ["hard_violations"] == 0, f"{broken}\n{around if broken else ''}"
    rules = summ["rules"]
    modes = ["normal", "low_battery"] if battery == "low" else ["normal"]
    for rule in ("R1", "R2", "R3", "R4.1", "R4.2"):
        for mode in modes:
            assert rules[rule][mode]["violations"] == 0, (rule, mode, rules[rule][mode])
    # the paper scenario's stop sign is unavoidable: the approach rule was judged, not
    # vacuous. R4.2 ("stopped within 1 m of the sign", then 3 s) can be: in 2 of 12 flights
    # the vehicle paused 1.05 and 1.22 m from the true sign (at the mapped sign in its
    # belief), so on the truth it never arrived; it was never violated
    assert any(rules["R4.1"][mode]["triggered"] for mode in modes), rules["R4.1"]
