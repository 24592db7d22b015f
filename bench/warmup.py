"""The agent's start-up warm-up (`agent.warmup.warm_up`): how long compiling or loading every
kernel of the flight takes before take-off, on a cold numba cache (a fresh checkout or a new
`NUMBA_CACHE_DIR`) and on the warm one a second start finds. Each start is a fresh process.

    python -m bench.warmup [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import emit

START = """
import json, time
t0 = time.perf_counter()
from agent.config import load_config
from agent.flight import make_planner
from agent.rules import load_rules
from agent.warmup import warm_up
from sitl.agent_sim import colour_segmenter
cfg = load_config("config/agent.yaml")
rules = load_rules(cfg.rules_file)
seg = colour_segmenter(cfg)
t1 = time.perf_counter()
took = warm_up(cfg, rules, seg, lambda w: make_planner(cfg.planning.planner, w))
print("RESULT" + json.dumps({"import_s": t1 - t0, "warm_up_s": took}))
"""


def start(cache_dir: Path) -> dict[str, float]:
    """One agent start-up in a fresh process with `cache_dir` as numba's cache."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    p = subprocess.run(
        [sys.executable, "-c", START], env=env, capture_output=True, text=True, timeout=900
    )
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-2000:])
    (line,) = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT")]
    return {k: round(v, 3) for k, v in json.loads(line[len("RESULT") :]).items()}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as d:
        cold = start(Path(d))
        warm = [start(Path(d)) for _ in range(3)]
    result = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "cold": cold,
        "warm": warm,
    }
    emit(result, a.json)


if __name__ == "__main__":
    main()
