"""Flight record: round trip, crash safety, schema errors."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent.evaluation import Recorder, RecordError, load_record

COLS = ["t_s", "mode", "phase", "speed_kph"]
CODES = {"mode": ("normal", "low_battery"), "phase": ("fly", "hold")}


def test_round_trip(tmp_path: Path) -> None:
    with Recorder(tmp_path, COLS, CODES, 0.1, {"scenario": "x"}) as rec:
        for k in range(50):
            mode = rec.code("mode", "normal" if k < 30 else "low_battery")
            rec.sample(k * 0.1, [k * 0.1, mode, rec.code("phase", "fly"), float(k)])
        rec.event(1.0, "replan", reason="test", value=float("inf"))
        rec.plan(1.0, "initial", "normal", [{"path": np.zeros((2, 2)), "classification": "ok"}])
        rec.costmap("end", cost=np.ones((3, 3), np.float32))
    r = load_record(tmp_path)
    assert len(r) == 50 and r.dt == 0.1 and not r.truncated
    assert list(r.samples["mode"][:2]) == ["normal", "normal"]
    assert r.samples["mode"][-1] == "low_battery"
    np.testing.assert_array_equal(r.samples["speed_kph"], np.arange(50.0))
    assert r.events == [{"t_s": 1.0, "kind": "replan", "reason": "test", "value": "inf"}]
    assert r.plans[0]["candidates"][0]["path"] == [[0.0, 0.0], [0.0, 0.0]]
    assert r.meta["scenario"] == "x" and len(r.costmaps) == 1


def test_a_cut_record_is_still_readable(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, COLS, CODES, 0.1, flush_s=0.0)
    for k in range(10):
        rec.sample(k * 0.1, [k * 0.1, 0.0, 0.0, float(k)])
    rec.event(0.5, "phase", to_phase="fly")
    rec.flush()
    # a crash mid-write: half a row, half an event line
    with open(tmp_path / "samples.f64", "ab") as f:
        f.write(b"\x00" * 13)
    with open(tmp_path / "events.jsonl", "a") as f:
        f.write('{"t_s": 0.9, "kind": "rep')
    r = load_record(tmp_path)
    assert len(r) == 10 and r.truncated
    assert [e["kind"] for e in r.events] == ["phase"]


WRITER = """
import sys, time
from agent.evaluation import Recorder
rec = Recorder(sys.argv[1], ["t_s", "x"], {}, 0.01, flush_s=0.05)
k = 0
while True:
    rec.sample(k * 0.01, [k * 0.01, float(k)])
    if k % 10 == 0:
        rec.event(k * 0.01, "tick", k=k)
    k += 1
    if k == 20:
        print("writing", flush=True)
    time.sleep(0.001)
"""


def test_a_killed_writer_leaves_a_readable_record(tmp_path: Path) -> None:
    p = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    assert p.stdout is not None and p.stdout.readline().strip() == "writing"
    time.sleep(0.5)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    r = load_record(tmp_path)
    assert len(r) > 20
    x = r.samples["x"]
    np.testing.assert_array_equal(x, np.arange(len(x), dtype=float))  # no row is garbled
    assert all(e["kind"] == "tick" for e in r.events)


def test_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match="no record.json"):
        load_record(tmp_path)
    (tmp_path / "record.json").write_text(json.dumps({"schema_version": 99}))
    with pytest.raises(RecordError, match="schema_version 99"):
        load_record(tmp_path)
    (tmp_path / "record.json").write_text("{not json")
    with pytest.raises(RecordError, match="record.json: not JSON"):
        load_record(tmp_path)
