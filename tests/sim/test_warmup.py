"""Nothing is compiled in the air: after the agent's warm-up (and the harness's), a whole
flight adds no signature to any numba kernel of the agent or the simulator. A fresh process
is needed (an earlier test's calls would have compiled them already), so the flight runs in
a subprocess. On real PX4 the first frame aloft compiled the monitor, renderer, perception
and mapping kernels: the control loop stalled 5.8 s and the watchdog put PX4 in HOLD."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import json, sys
from pathlib import Path
from numba.core.dispatcher import Dispatcher

def signatures():
    out = set()
    for name, mod in list(sys.modules.items()):
        if mod is None or not name.startswith(("agent.", "sitl.")):
            continue
        for attr, obj in list(vars(mod).items()):
            if isinstance(obj, Dispatcher):
                out.update(f"{name}.{attr}{sig}" for sig in obj.signatures)
    return out

import agent.runtime as rt
real, seen = rt.warm_up, {}
def warm_up(*a, **k):  # the agent's own warm-up, then what is compiled by then
    took = real(*a, **k)
    seen["before"], seen["took_s"] = signatures(), took
    return took
rt.warm_up = warm_up

from agent.config import load_config
from agent.rules import load_rules
from sitl.agent_sim import fly_lockstep
from sitl.scenario import load_scenario, scenario_path

cfg = load_config("config/agent.yaml")
run = fly_lockstep(load_scenario(scenario_path(sys.argv[1])), cfg, load_rules(cfg.rules_file),
                   record_dir=Path(sys.argv[2]), charge_compute=False)
print("PROBE" + json.dumps({"before": len(seen["before"]), "took_s": seen["took_s"],
      "in_flight": sorted(signatures() - seen["before"]), "reason": run.outcome.reason}))
"""


def test_a_flight_compiles_no_kernel_after_the_warm_up(tmp_path: Path) -> None:
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    # the paper scenario: every rule, a mode switch, the stop sign, the raised-label mapping
    p = subprocess.run(
        [sys.executable, str(script), "paper", str(tmp_path / "rec")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    (line,) = [ln for ln in p.stdout.splitlines() if ln.startswith("PROBE")]
    got = json.loads(line[len("PROBE") :])
    assert got["reason"] == "at goal"
    assert got["before"] > 20  # the warm-up reached the kernels (about 40 signatures)
    assert got["in_flight"] == [], got["in_flight"]
