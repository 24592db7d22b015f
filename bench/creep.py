"""The stop-sign departure's creep on PX4's rules: how much longer it creeps where the truth
may first reach rule 4.2's ring after the stop, and what that costs `parameterise`.

    python -m bench.creep [--repeats N]

The path is the real-PX4 flight's that broke R4.2 (tenth stop, docs/BENCHMARKS.md "Real
PX4"), with the mapped sign at four positions around the true one. Each row is planned with
the creep as flown (`Creep.error_m` from the zone) and with `error_m` 0 (the ninth stop's
fixed 3 s departure creep), side by side in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

import numpy as np

from agent.planning.route import RouteSettings, creep_for
from agent.planning.trajectory import Creep, parameterise, stops_at_signs
from agent.rules import load_rules

PATH = np.array([[11.88, -2.88], [18.88, 0.62], [40.0, 0.0]])  # the flight's route near the sign
SIGNS = [(17.68, 0.30), (17.375, 0.75), (17.2, 1.0), (17.2, -2.0)]  # mapped positions tried
SPEED_M_S = 0.81  # the agent's normal-mode route speed on PX4


def _plan(sign: tuple[float, float], creep: Creep, repeats: int) -> tuple[float, float]:
    """(the departure's creep after the pause's end in s, median ms of `parameterise`)."""
    path, stops = stops_at_signs(PATH, [sign], 3.5, 4.0)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tr = parameterise(path, SPEED_M_S, 0.5, -5.0, 0.1, stops, creep=creep)
        times.append((time.perf_counter() - t0) * 1e3)
    return tr.creep[0][1] - tr.stops[0][1], statistics.median(times)


def run(repeats: int = 20) -> dict[str, object]:
    mode = load_rules(Path("config/rules-px4-sih.yaml")).modes["normal"]
    rows = []
    for sign in SIGNS:
        creep = creep_for(mode, [sign], RouteSettings(SPEED_M_S, -5.0).creep_zone_m)
        assert creep is not None
        fixed = dataclasses.replace(creep, error_m=0.0)
        after, ms = _plan(sign, creep, repeats)
        before, ms_fixed = _plan(sign, fixed, repeats)
        rows.append({
            "mapped_sign_ne_m": sign,
            "creep_after_pause_s": round(after, 2),
            "fixed_3s_creep_after_pause_s": round(before, 2),
            "parameterise_ms": round(ms, 2),
            "fixed_parameterise_ms": round(ms_fixed, 2),
        })  # fmt: skip
    return {"date": time.strftime("%Y-%m-%d"), "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=20)
    print(json.dumps(run(ap.parse_args().repeats), indent=1))


if __name__ == "__main__":
    main()
