"""The full agent in lockstep: the paper scenario end to end, the report, and faults."""

import asyncio
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.config import load_config
from agent.evaluation import load_record
from agent.evaluation.report import write_report
from agent.groundlink import GroundLink
from agent.rules import load_rules
from sitl.agent_sim import fly_lockstep
from sitl.scenario import FaultSpec as Fault
from sitl.scenario import load_scenario, scenario_path

CFG = load_config("config/agent.yaml")
RULES = load_rules(CFG.rules_file)


def _scenario(name: str, **changes: Any) -> Any:
    sc = load_scenario(scenario_path(name))
    return sc.model_copy(update=changes) if changes else sc


def _check_flight(rec_dir: Path, switches: int = 1) -> dict[str, Any]:
    summ = write_report(load_record(rec_dir), RULES)
    assert summ["goal_reached"], summ
    assert summ["hard_violations"] == 0, summ["rules"]
    assert len(summ["mode_switches"]) == switches
    rec = load_record(rec_dir)
    for e in rec.events_of("replan") + rec.events_of("plan"):
        assert e["reason"], e  # every replan says why
    return summ


@pytest.fixture(scope="module")
def paper_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    out = tmp_path_factory.mktemp("paper")
    # deterministic, as the README's main job (`safenav sim`): with compute charged the
    # flight differs per run, and about 1 in 20 breaks a stop-sign rule by a few hundredths
    # of a km/h (docs/eval/paper-200-seeds.md), which a test of one flight cannot assert away
    run = fly_lockstep(_scenario("paper"), CFG, RULES, record_dir=out, charge_compute=False)
    write_report(load_record(out), RULES)  # as `safenav sim` does: the tests read it alone too
    return run, out


def test_paper_scenario_end_to_end(paper_flight: tuple[Any, Path]) -> None:
    run, out = paper_flight
    assert run.outcome.phase == "landed"
    summ = _check_flight(out)
    sw = summ["mode_switches"][0]
    assert (sw["from"], sw["to"]) == ("normal", "low_battery")
    assert 0 <= sw["latency_s"] < 1.0  # trigger -> flying the new plan (no compute charged)
    rec = load_record(out)
    # the switch came after the battery had been below the threshold for the dwell
    t, batt = rec.samples["t_s"], rec.samples["battery_percent"]
    t0 = rec.meta["clock_t0_s"]
    before = batt[(t < sw["t_s"] + t0 - CFG.modes.dwell_s) & (t > t0 + 5)]
    assert before.min() >= CFG.modes.low_battery_percent - 1.5
    k = t.searchsorted(sw["t_s"] + t0)
    assert batt[k] < CFG.modes.low_battery_percent
    # both modes' rules were judged, on the true signals
    assert summ["signal_source"] == "truth"
    assert set(summ["rules"]["R1"]) == {"normal", "low_battery"}
    assert "low_battery" not in summ["rules"]["R5"]  # the preference is dropped on low battery
    assert summ["rules"]["R1"]["low_battery"]["robustness"] > 0


def test_the_paper_flight_plans_with_one_persistent_rrtx(paper_flight: tuple[Any, Path]) -> None:
    """The default planner is RRT-X: the first plan builds the tree, every later round
    repairs that same tree (the mode switch's new costs included), and each new route's
    latency from its request to flying is recorded."""
    _, out = paper_flight
    rec = load_record(out)
    assert CFG.planning.planner == "rrtx"
    first, later = rec.events_of("plan"), rec.events_of("replan")
    assert [e["planner"] for e in first] == ["build"]
    assert later and all(e["planner"] in ("repair", "unchanged") for e in later), later
    assert any(e["mode"] == "low_battery" for e in later)  # the switch repaired it too
    flying = rec.events_of("route_flying")
    assert 0 < len(flying) <= len(first) + len(later)  # a discarded plan never flies
    assert all(0 <= e["latency_s"] < 1.0 and e["planner"] for e in flying)


def test_report_renders_every_figure(paper_flight: tuple[Any, Path]) -> None:
    _, out = paper_flight
    for f in ("trajectory.png", "robustness.png", "limits.png", "report.md", "summary.json"):
        assert (out / f).stat().st_size > 1000 or f == "summary.json"
    md = (out / "report.md").read_text()
    assert "![trajectory](trajectory.png)" in md and "| R4.2 |" in md
    summ = json.loads((out / "summary.json").read_text())
    for key in ("goal_reached", "duration_s", "mode_switches", "hard_violations", "rules"):
        assert key in summ
    for sw in summ["mode_switches"]:
        assert {"t_s", "from", "to", "reason", "latency_s"} <= set(sw)
    r1 = summ["rules"]["R1"]["normal"]
    assert {"robustness", "worst", "violations"} <= set(r1)


def test_camera_dropout_holds_then_resumes(tmp_path: Path) -> None:
    sc = _scenario("short", faults=[Fault(kind="camera_dropout", start_s=9.0, duration_s=4.0)])
    fly_lockstep(sc, CFG, RULES, record_dir=tmp_path)
    rec = load_record(tmp_path)
    lost, back = rec.events_of("camera_lost"), rec.events_of("camera_back")
    assert len(lost) == 1 and len(back) == 1
    holds = [e for e in rec.events_of("phase") if e["to_phase"] == "hold"]
    assert any(e["reason"] == "camera lost" for e in holds)
    _check_flight(tmp_path)


def test_a_crashed_task_is_restarted(tmp_path: Path) -> None:
    crashed = []

    def setup(agent: Any, veh: Any) -> None:
        def inject(task: str) -> None:
            if task == "perception" and not crashed and agent.world.frames > 10:
                crashed.append(task)
                raise RuntimeError("injected segmenter crash")

        agent.fault_injector = inject

    fly_lockstep(_scenario("short"), CFG, RULES, record_dir=tmp_path, setup=setup)
    rec = load_record(tmp_path)
    (fail,) = rec.events_of("task_failed")
    assert fail["task"] == "perception" and "injected" in fail["error"]
    _check_flight(tmp_path)


def test_a_stalled_control_loop_is_held_by_the_watchdog_then_the_flight_goes_on(
    tmp_path: Path,
) -> None:
    """The control loop stalls 1.5 s in the air (a real-PX4 flight's stalled 5.8 s compiling
    kernels): the watchdog puts PX4 in HOLD, the agent holds as for a stale state, resumes
    offboard once the state is fresh and reaches the goal. It read the watchdog's HOLD as
    PX4 taking control, and hovered in HOLD until the mission's end."""
    stalled: list[float] = []

    def setup(agent: Any, veh: Any) -> None:
        pilot = agent.pilot
        real = pilot._command_step

        async def step(cmd: Any, est: Any) -> None:
            if not stalled and agent.world.frames > 20:
                stalled.append(agent.clock.now())
                await agent.clock.sleep(1.5)  # no setpoint for 1.5 s: the watchdog's 0.5 s
            await real(cmd, est)

        pilot._command_step = step

    fly_lockstep(_scenario("short"), CFG, RULES, record_dir=tmp_path, setup=setup)
    rec = load_record(tmp_path)
    assert stalled
    (wd,) = rec.events_of("watchdog_hold")
    assert "no setpoint from the control loop" in wd["reason"]
    assert not rec.events_of("px4_took_control")
    holds = [e for e in rec.events_of("hold") if e["cause"] == "estimate"]
    assert len(holds) == 1 and 0 <= holds[0]["t_s"] - stalled[0] < 1.0
    assert any(
        e["to_phase"] == "fly" and e["t_s"] > holds[0]["t_s"] for e in rec.events_of("phase")
    )
    _check_flight(tmp_path)


def test_noisy_battery_switches_once(tmp_path: Path) -> None:
    sc = _scenario("short")
    sc = sc.model_copy(update={"battery": sc.battery.model_copy(update={"noise_percent": 1.5})})
    # deterministic: with compute charged on a loaded machine the flight is slow enough that
    # the energy check (rightly) lands short of the goal, which is not what this tests
    fly_lockstep(sc, CFG, RULES, record_dir=tmp_path, charge_compute=False)
    _check_flight(tmp_path, switches=1)
    assert len(load_record(tmp_path).events_of("mode_trigger")) == 1


def test_telemetry_link_loss_holds_then_resumes(tmp_path: Path) -> None:
    """3 s with the link down both ways: the agent sends nothing on its stale state and
    commands HOLD (PX4 holds meanwhile on the offboard-loss failsafe); when telemetry is
    back the mission resumes and reaches the goal instead of failing."""
    sc = _scenario("short", faults=[Fault(kind="link_loss", start_s=14.0, duration_s=3.0)])
    run = fly_lockstep(sc, CFG, RULES, record_dir=tmp_path)
    assert run.outcome.ok, run.outcome.reason
    rec = load_record(tmp_path)
    (stale,) = rec.events_of("estimate_stale")
    assert 14.0 <= stale["t_s"] - rec.meta["clock_t0_s"] <= 14.0 + 0.5 + 0.2
    assert rec.events_of("estimate_fresh")
    _check_flight(tmp_path)


def test_cancelled_mid_flight_ends_in_hold(tmp_path: Path) -> None:
    """What SIGTERM does to `safenav run`: the run is cancelled; the vehicle holds."""
    seen: dict[str, Any] = {}

    def setup(agent: Any, veh: Any) -> None:
        async def stopper() -> None:
            while agent.phase != "fly" or agent.clock.now() < 12:
                await asyncio.sleep(0.1)
            seen["task"].cancel()

        loop = asyncio.get_running_loop()
        seen["task"] = asyncio.current_task()
        seen["veh"] = veh
        loop.create_task(stopper())

    with pytest.raises(asyncio.CancelledError):
        fly_lockstep(_scenario("short"), CFG, RULES, record_dir=tmp_path, setup=setup)
    sim = seen["veh"].sim
    assert sim.mode.name == "HOLD" and sim.armed
    assert sim.setpoint_vel == [0.0, 0.0, 0.0]  # the last setpoint was zero velocity
    rec = load_record(tmp_path)  # the record was closed cleanly
    assert not rec.truncated and rec.events[-1]["kind"] == "end"


@pytest.mark.parametrize("broker", ["down", "wrong_ca"])
def test_a_broken_ground_link_never_affects_flight(tmp_path: Path, broker: str) -> None:
    """No broker at all, or a TLS broker whose certificate the link must refuse."""
    from pydantic import SecretStr

    from agent.command_auth import new_key
    from sitl.realtime import free_tcp_port
    from tests.brokers import start

    update: dict[str, Any] = {"enabled": True, "command_key": SecretStr(new_key())}
    b = None
    if broker == "down":
        update["port"] = free_tcp_port()
    else:
        b = start(tmp_path / "broker", auth=False, tls=True)
        update.update(port=b.port, tls=True, ca_file=b.certs["wrong_ca_crt"])
    mq = CFG.mqtt.model_copy(update=update)
    links: list[GroundLink] = []

    def setup(agent: Any, veh: Any) -> None:
        agent.groundlink = GroundLink(
            mq, "uav", tuple(RULES.modes), agent.apply_command, agent.clock.now
        )
        links.append(agent.groundlink)

    try:
        fly_lockstep(_scenario("short"), CFG, RULES, record_dir=tmp_path, setup=setup)
    finally:
        if b is not None:
            b.stop()
    _check_flight(tmp_path)
    assert links[0].connects == 0


def _relax_after_the_switch(mq: Any, body: dict[str, Any], answers: list[Any]) -> Any:
    """A setup that, the moment the battery switch is posted, delivers a signed `body` from
    the ground (through the link's real parsing and the runtime's `apply_command`)."""
    import time

    from agent.command_auth import sign

    def setup(agent: Any, veh: Any) -> None:
        agent.groundlink = GroundLink(
            mq, "uav", tuple(RULES.modes), agent.apply_command, agent.clock.now
        )
        trigger = agent._trigger

        def spy(sw: Any) -> None:
            trigger(sw)
            if sw.to_mode == "low_battery":
                payload = json.dumps(sign(mq.signing_key(), body, "uav", time.time()))
                answers.append(agent.groundlink.handle(payload.encode()))

        agent._trigger = spy

    return setup


@pytest.mark.parametrize("allow", [False, True])
def test_no_remote_relaxing_of_the_low_battery_mode(tmp_path: Path, allow: bool) -> None:
    """While the battery is low, a signed `switch_mode normal` is refused (and answered) unless
    it carries override and the config allows it; an accepted override is an event."""
    from pydantic import SecretStr

    from agent.command_auth import new_key
    from sitl.realtime import free_tcp_port

    mq = CFG.mqtt.model_copy(
        update={
            "enabled": True,
            "port": free_tcp_port(),
            "command_key": SecretStr(new_key()),
            "allow_override": allow,
        }
    )
    cfg = CFG.model_copy(update={"mqtt": mq})
    answers: list[Any] = []
    body = {"cmd": "switch_mode", "mode": "normal", "override": True}
    setup = _relax_after_the_switch(mq, body, answers)
    fly_lockstep(_scenario("short"), cfg, RULES, record_dir=tmp_path, setup=setup)
    rec = load_record(tmp_path)
    summ = write_report(rec, RULES)
    assert summ["goal_reached"]
    assert len(answers) == 1
    modes = [(s["from"], s["to"]) for s in summ["mode_switches"]]
    if not allow:
        assert answers == [None]  # rejected, answered on cmd/result
        assert modes == [("normal", "low_battery")]
        (ev,) = rec.events_of("command_rejected")
        assert "battery is low" in ev["error"] and not rec.events_of("mode_override")
        assert summ["hard_violations"] == 0, summ["rules"]
    else:
        assert answers[0] is not None and answers[0].override
        assert modes == [("normal", "low_battery"), ("low_battery", "normal")]
        (ev,) = rec.events_of("mode_override")
        assert ev["battery_percent"] < CFG.modes.low_battery_percent


def test_px4s_own_battery_warning_switches_the_mode(tmp_path: Path) -> None:
    """PX4's warning switches at once, before the agent's own 30 % threshold: here PX4's
    BAT_LOW_THR is set to 85 % on the simulated PX4. Our simulated PX4 warns both ways
    (charge state and STATUSTEXT), so this is the mission's end of it; that the charge state
    alone reaches a companion is test_mavsdk_flight's and test_px4_sitl's to show."""

    def setup(agent: Any, veh: Any) -> None:
        veh.sim.battery.p.low_percent = 85.0

    sc = _scenario("short")
    fly_lockstep(sc, CFG, RULES, record_dir=tmp_path, setup=setup)
    summ = write_report(load_record(tmp_path), RULES)
    (sw,) = summ["mode_switches"]
    assert sw["reason"] == "PX4 battery warning" and sw["to"] == "low_battery", sw


def test_a_stop_sign_that_moves_in_the_map_before_its_pause_is_replanned_to(
    tmp_path: Path,
) -> None:
    """A real-PX4 flight: the sign's mapped position moved 0.8 m after the route's stop was
    planned; the vehicle paused at the old stop, 1.2-1.5 m from the sign as mapped, the
    belief never counted it served, and a later route stopped for it again behind the
    vehicle, on the sidewalk. Here the map moves the sign 0.85 m once a route stops for it:
    the route is replanned to stop by the sign as mapped now, and the belief serves it."""
    from agent.mapping.view import BeliefView

    moved = (15.0, 1.85)  # the sign is at (15, 1): 0.85 m, the same sign to `new_signs`
    state: dict[str, Any] = {}

    def setup(agent: Any, veh: Any) -> None:
        world = agent.world
        real = world.observe

        def observe(*a: Any, **k: Any) -> Any:
            win = real(*a, **k)
            route = agent.flight.route
            if "at" not in state and route is not None and route.trajectory.stops:
                state["at"] = agent.clock.now()
            if "at" in state and world.view.stop_signs:
                world.view = BeliefView(world.cmap, world.sgrid.snapshot(), [moved])
            return win

        world.observe = observe

    fly_lockstep(_scenario("stop"), CFG, RULES, record_dir=tmp_path, setup=setup)
    rec = load_record(tmp_path)
    reasons = [e["reason"] for e in rec.events_of("replan")]
    assert "a stop sign's mapped position moved away from its stop" in reasons, reasons
    last = [p for p in rec.plans if p.get("stops")][-1]
    (stop,) = last["stops"]
    assert np.hypot(*(np.array(stop["at_ne_m"]) - moved)) <= 0.55  # pulled to 0.5 m of it
    at = rec.samples["at_stop"] > 0.5  # the belief's: the pause counted at the moved sign
    assert at.any()
    k = int(np.flatnonzero(at)[0])
    pos = np.array([rec.samples["north_m"][k], rec.samples["east_m"][k]])
    assert np.hypot(*(pos - moved)) <= 1.0


def test_a_held_pause_at_a_sign_serves_it_in_the_flight(tmp_path: Path) -> None:
    """The fitted vehicle with PX4's rules (whose stops creep, so the pilot reports each
    held pause): the flight serves the sign as planned (`sign_served`), so a later route
    would not stop for it again wherever the map moves it."""
    rules = load_rules("config/rules-px4-sih.yaml")
    served: list[Any] = []

    def setup(agent: Any, veh: Any) -> None:
        served.append(agent.flight.deriver.served)  # the deriver's own list, read after

    sc = _scenario("stop", vehicle="px4_fit")
    fly_lockstep(sc, CFG, rules, record_dir=tmp_path, setup=setup)
    rec = load_record(tmp_path)
    (ev,) = rec.events_of("sign_served")
    assert np.hypot(ev["sign_ne_m"][0] - 15.0, ev["sign_ne_m"][1] - 1.0) < 1.0
    assert any(np.hypot(n - ev["sign_ne_m"][0], e - ev["sign_ne_m"][1]) < 1.5 for n, e in served[0])
