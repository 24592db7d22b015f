"""The paper scenario on real PX4 SITL (SIH) beside lockstep, judged on the truth: the
figures of docs/BENCHMARKS.md "Real PX4 SITL beside lockstep".

    python -m bench.px4_paper --flights 4 --out DIR [--json FILE]   # fly, then summarise
    python -m bench.px4_paper --records DIR [DIR ...] [--json FILE]   # summarise records

Flights alternate normal and low battery (`safenav sim --px4 ... --px4-battery`), one at a
time (PX4 needs about a core); each record is summarised from its `true_*` columns.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agent.evaluation import load_record
from bench import emit
from sitl.px4_sih import default_launcher

AIRBORNE_M = 1.0  # true height above which a sample counts as in the air


def summarise(rec_dir: Path) -> dict[str, Any]:
    """One record's row: outcome, rules, truth extremes, estimate-vs-truth errors."""
    rec = load_record(rec_dir)
    s = rec.samples
    summ = json.loads((rec_dir / "summary.json").read_text())
    air = s["true_down_m"] < -AIRBORNE_M
    pos_err = np.hypot(s["north_m"] - s["true_north_m"], s["east_m"] - s["true_east_m"])[air]
    vel_err = np.hypot(s["north_m_s"] - s["true_north_m_s"], s["east_m_s"] - s["true_east_m_s"])
    max_speed = {  # the mode column reads as the modes' names
        str(m): float(np.max(s["true_speed_kph"][(s["mode"] == m) & air]))
        for m in np.unique(s["mode"][air])
    }
    after_stop = None
    k = np.flatnonzero(s["true_at_stop"] > 0.5)
    if len(k):  # the true speed in the 3 s after `at_stop`, its first sample left out
        after_stop = float(np.max(s["true_speed_kph"][k[0] + 1 : k[0] + 31]))
    rules = {
        rid: {m: (v["robustness"] if v["triggered"] else None) for m, v in by_mode.items()}
        for rid, by_mode in summ["rules"].items()
    }
    heights = [e["source"] for e in rec.events_of("camera_height")]
    return {
        "record": str(rec_dir),
        # `sim --px4` writes it into summary.json; a report rewritten later reads the meta
        "px4_battery": summ.get("px4_battery")
        or ("low" if rec.meta.get("px4", {}).get("low_battery_case") else "normal"),
        "goal_reached": summ["goal_reached"],
        "duration_s": summ["duration_s"],
        "hard_violations": summ["hard_violations"],
        "switch_latency_s": [w["latency_s"] for w in summ["mode_switches"]],
        "judged_by": summ.get("judged_by", {}).get("rules_file"),
        "rules": rules,
        "min_true_clearance_m": float(np.min(s["true_dist_o_m"][air])),
        "max_true_speed_kph": max_speed,
        "max_true_speed_after_at_stop_kph": after_stop,
        "altitude_error_m_mean": float(np.mean((s["down_m"] - s["true_down_m"])[air])),
        "position_error_m": {
            "p50": float(np.median(pos_err)),
            "p99": float(np.quantile(pos_err, 0.99)),
            "max": float(pos_err.max()),
        },
        "velocity_error_m_s_rms": float(np.sqrt(np.mean(vel_err[air] ** 2))),
        "camera_height_sources": heights,
    }


def fly(out: Path, flights: int, launcher: Path) -> list[Path]:
    """`flights` real-PX4 paper flights, normal and low battery in turn."""
    dirs = []
    for i in range(flights):
        battery = "normal" if i % 2 == 0 else "low"
        d = out / f"{i:02d}-{battery}"
        cmd = [sys.executable, "-m", "agent.cli", "sim", "--scenario", "paper", "--px4",
               str(launcher), "--px4-battery", battery, "--out", str(d), "--force"]  # fmt: skip
        subprocess.run(cmd, check=False, capture_output=True, timeout=900)
        if (d / "summary.json").is_file():
            dirs.append(d)
    return dirs


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--records", nargs="*", type=Path, default=[])
    ap.add_argument("--flights", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("out/px4-paper"))
    ap.add_argument("--launcher", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    dirs = list(a.records)
    if a.flights:
        dirs += fly(a.out, a.flights, a.launcher or default_launcher())
    rows = [summarise(d) for d in dirs]
    result = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}",
        "flights": rows,
    }
    emit(result, a.json)


if __name__ == "__main__":
    main()
