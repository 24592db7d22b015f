"""The full agent in real time through real MAVSDK against the simulated PX4 in its own
process (with its MJPEG camera read by OpenCV), and `safenav run` under SIGTERM with a
systemd notify socket."""

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from agent.config import load_config
from agent.evaluation import load_record
from agent.evaluation.report import write_report
from agent.rules import load_rules
from sitl.realtime import fly_realtime, spawn_sim
from sitl.scenario import load_scenario, scenario_path

CFG = load_config("config/agent.yaml")
RULES = load_rules(CFG.rules_file)


def test_short_scenario_in_real_time_through_mavsdk(tmp_path: Path) -> None:
    sc = load_scenario(scenario_path("short"))
    outcome = fly_realtime(sc, CFG, RULES, tmp_path, "short")
    assert outcome.goal_reached and outcome.phase == "landed", outcome.reason
    summ = write_report(load_record(tmp_path), RULES)
    assert summ["signal_source"] == "estimate"  # no ground truth across the process line
    assert summ["hard_violations"] == 0, summ["rules"]
    (sw,) = summ["mode_switches"]
    assert sw["to"] == "low_battery" and sw["latency_s"] < 1.5
    assert all(e["reason"] for e in load_record(tmp_path).events_of("replan"))


def test_sigterm_mid_flight_holds_and_notifies(tmp_path: Path) -> None:
    sock_path = str(tmp_path / "notify.sock")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(sock_path)
    notify.settimeout(0.2)
    events_log = tmp_path / "px4-events.tsv"
    sim, p_out, p_cam = spawn_sim("short", events_log=str(events_log))
    env = {
        **os.environ,
        "NOTIFY_SOCKET": sock_path,
        "WATCHDOG_USEC": "2000000",
        "SAFENAV_VEHICLE__CONNECTION_URL": f"udpin://0.0.0.0:{p_out}",
        "SAFENAV_CAMERA__SOURCE": f"http://127.0.0.1:{p_cam}/stream.mjpg",
    }
    out = tmp_path / "rec"
    agent = subprocess.Popen(
        [sys.executable, "-m", "agent.cli", "run", "--goal", "16,0", "--out", str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    got: list[str] = []
    try:
        t_end = time.monotonic() + 60
        flying = False
        while time.monotonic() < t_end and not flying:
            with contextlib.suppress(TimeoutError):
                got.append(notify.recv(256).decode())
            if (out / "events.jsonl").exists():
                flying = any(
                    json.loads(line).get("to_phase") == "fly"
                    for line in (out / "events.jsonl").read_text().splitlines()
                    if line.strip()
                )
        assert flying, "the agent never started flying"
        time.sleep(2.0)
        agent.send_signal(signal.SIGTERM)
        stdout, _ = agent.communicate(timeout=30)
        while True:
            try:
                got.append(notify.recv(256).decode())
            except TimeoutError:
                break
    finally:
        if agent.poll() is None:
            agent.kill()
        sim.terminate()
        sim.wait(10)
        notify.close()
    assert agent.returncode == 1  # the flight did not complete
    assert json.loads(stdout.strip().splitlines()[-1])["reason"] == "stopped by signal"
    assert any(m.startswith("READY=1") for m in got)
    assert "WATCHDOG=1" in got
    assert any(m.startswith("STOPPING=1") for m in got)
    rec = load_record(out)
    assert not rec.truncated and rec.events[-1]["kind"] == "end"
    # judged on the vehicle: the simulated PX4's last mode change is into HOLD, commanded
    # after SIGTERM (not its offboard-loss failsafe), and it stays armed in the air
    modes = [line.split("\t")[1] for line in events_log.read_text().splitlines()]
    last = [m for m in modes if m.startswith("mode ")][-1]
    assert last.startswith("mode OFFBOARD -> HOLD"), modes[-5:]
    assert "Offboard signal lost" not in last
