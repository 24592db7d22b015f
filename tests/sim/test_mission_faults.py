"""The mission's guarantees in full-agent lockstep flights with faults, judged on what the
simulated vehicle did (its mode, the setpoints it received, the true state).

Each check returns the list of problems it found; every test also flies once with the guard
under test removed and shows that the check then finds the problem (a test that cannot fail
proves nothing).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.config import load_config
from agent.control import StaleGuard
from agent.evaluation import load_record
from agent.evaluation.report import write_report
from agent.mission import machine
from agent.rules import load_rules
from sitl.agent_sim import fly_lockstep
from sitl.scenario import FaultSpec as Fault
from sitl.scenario import load_scenario, scenario_path

CFG = load_config("config/agent.yaml")
RULES = load_rules(CFG.rules_file)


def _short(*faults: Fault) -> Any:
    return load_scenario(scenario_path("short")).model_copy(update={"faults": list(faults)})


def _t(rec: Any, e: dict[str, Any]) -> float:
    return float(e["t_s"] - rec.meta["clock_t0_s"])


# -- a mode switch during a hold ---------------------------------------------------------
def switch_problems(rec_dir: Path) -> list[str]:
    rec = load_record(rec_dir)
    problems = []
    (trigger,) = rec.events_of("mode_trigger")
    t_trig = _t(rec, trigger)
    done = rec.events_of("mode_switched")
    if not done:
        problems.append("the mode switch was never applied")
    elif done[0]["applied_t_s"] - done[0]["trigger_t_s"] > 1.0:
        problems.append(
            f"switch applied {done[0]['applied_t_s'] - done[0]['trigger_t_s']:.2f} s late"
        )
    for e in rec.events_of("plan") + rec.events_of("replan"):
        if _t(rec, e) > t_trig and e["mode"] != "low_battery":
            problems.append(f"a route planned under {e['mode']} at {_t(rec, e):.1f} s")
    # judged on the truth: no true speed above the low-battery limit once its rules apply
    active = rec.events_of("rules_active")
    t_act = _t(rec, active[0]) if active else t_trig + 3.0
    t = rec.samples["t_s"] - rec.meta["clock_t0_s"]
    v = np.hypot(rec.samples["true_north_m_s"], rec.samples["true_east_m_s"]) * 3.6
    fast = (t > t_act + 1.0) & (v > RULES.modes["low_battery"].speed_limit_kph)
    if fast.any():
        problems.append(f"true speed {v[fast].max():.2f} km/h after the switch")
    return problems


def _lose_switch_in_hold(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bug of issue 13 put back: a switch arriving during a hold is dropped."""
    orig = machine._switch

    def lossy(s: Any, ev: Any, out: list[Any]) -> Any:
        return s if s.holds else orig(s, ev, out)

    monkeypatch.setattr(machine, "_switch", lossy)


@pytest.mark.parametrize("guard", ["on", "removed"])
def test_mode_switch_during_a_camera_hold(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, guard: str
) -> None:
    """The battery trigger (~8 s) fires while the agent holds for a camera dropout."""
    if guard == "removed":
        _lose_switch_in_hold(monkeypatch)
    sc = _short(Fault(kind="camera_dropout", start_s=5.0, duration_s=6.0))
    run = fly_lockstep(sc, CFG, RULES, record_dir=tmp_path)
    rec = load_record(tmp_path)
    holds = [e for e in rec.events_of("hold") if e["cause"] == "camera"]
    (trigger,) = rec.events_of("mode_trigger")
    assert holds and _t(rec, holds[0]) < _t(rec, trigger)  # the trigger came during the hold
    problems = switch_problems(tmp_path)
    if guard == "removed":
        assert problems
        return
    assert problems == []
    assert run.outcome.ok, run.outcome.reason
    assert write_report(rec, RULES)["hard_violations"] == 0


# -- stale state while hovering ----------------------------------------------------------
class SetpointSpy:
    """Every setpoint the vehicle received (simulator time, age of the agent's state)."""

    def __init__(self) -> None:
        self.sent: list[tuple[float, float]] = []
        self.sim: Any = None

    def install(self, agent: Any, veh: Any) -> None:
        orig = veh.set_velocity
        self.sim = veh.sim

        async def spy(sp: Any) -> None:
            self.sent.append((veh.sim.t_s, agent.pilot.estimate_age_s()))
            await orig(sp)

        veh.set_velocity = spy

    @property
    def modes(self) -> list[tuple[float, str]]:
        """(simulator time, PX4 mode entered), from the simulator's own log."""
        out = []
        for t, text in self.sim.events:
            if text.startswith("mode ") and " -> " in text:
                out.append((t, text.split(" -> ")[1].split(":")[0]))
        return out


def stale_problems(spy: SetpointSpy, t_drop: float, t_back: float) -> list[str]:
    problems = []
    period = 1.0 / CFG.rates.control_hz
    late = [(t, a) for t, a in spy.sent if a > 0.5 + period]
    if late:
        problems.append(
            f"{len(late)} setpoints on a state up to {max(a for _, a in late):.2f} s old"
        )
    held = [t for t, m in spy.modes if m == "HOLD" and t_drop <= t <= t_back + 0.1]
    if not held or held[0] > t_drop + 0.5 + 1.0:
        problems.append(f"PX4 not in HOLD within 1 s of the state going stale: {spy.modes}")
    return problems


@pytest.mark.parametrize("guard", ["on", "removed"])
def test_stale_state_while_hovering_goes_to_px4_hold_then_resumes(
    tmp_path: Path, guard: str
) -> None:
    """Camera lost 6-12 s (the agent hovers) and telemetry lost 8-11 s meanwhile."""
    spy = SetpointSpy()

    def setup(agent: Any, veh: Any) -> None:
        spy.install(agent, veh)
        if guard == "removed":  # dead reckoning allowed: the guard never trips
            agent.pilot.cfg = dataclasses.replace(agent.pilot.cfg, guard=StaleGuard(estimate_s=1e9))

    sc = _short(
        Fault(kind="camera_dropout", start_s=6.0, duration_s=6.0),
        Fault(kind="telemetry_dropout", start_s=8.0, duration_s=3.0),
    )
    run = fly_lockstep(sc, CFG, RULES, record_dir=tmp_path, setup=setup)
    problems = stale_problems(spy, 8.0, 11.0)
    if guard == "removed":
        assert problems
        return
    assert problems == []
    assert run.outcome.ok, run.outcome.reason  # resumed, not failed
    rec = load_record(tmp_path)
    (fresh,) = rec.events_of("estimate_fresh")
    cleared = [e for e in rec.events_of("hold_cleared") if e["cause"] == "estimate"]
    assert (
        cleared and 0.9 <= _t(rec, cleared[0]) - _t(rec, fresh) <= CFG.recovery.resume_after_s + 0.2
    )


# -- a perception crash loop -------------------------------------------------------------
def crash_problems(rec_dir: Path, t_crash: float) -> list[str]:
    rec = load_record(rec_dir)
    problems = []
    lost = rec.events_of("perception_lost")
    k_s = CFG.recovery.perception_fail_k / CFG.rates.perception_hz
    if not lost or _t(rec, lost[0]) > t_crash + k_s + 0.5:
        problems.append("perception failing on every frame was not treated as lost")
    lands = [e for e in rec.events_of("phase") if e["to_phase"] == "land"]
    if lost and (
        not lands or _t(rec, lands[0]) > _t(rec, lost[0]) + CFG.recovery.camera_hold_s + 0.5
    ):
        problems.append("the perception hold did not end in a landing")
    d = rec.samples["true_dist_o_m"]
    mode = rec.samples["mode"]
    codes = json.loads((rec_dir / "record.json").read_text())["codes"]["mode"]
    for code, name in enumerate(codes):
        need = RULES.modes[name].clearance_m
        bad = (mode == code) & (d < need)
        if bad.any():
            problems.append(f"true distance {d[bad].min():.2f} m under the {need} m buffer")
    return problems


@pytest.mark.parametrize("guard", ["on", "removed"])
def test_perception_crash_loop_holds_then_lands(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, guard: str
) -> None:
    cfg = CFG
    if guard == "removed":  # failures never count: the agent flies on its frozen map
        rec_cfg = CFG.recovery.model_copy(update={"perception_fail_k": 10**6})
        cfg = CFG.model_copy(update={"recovery": rec_cfg})
    sc = _short(Fault(kind="perception_crash", start_s=7.0, duration_s=100.0))
    cfg = cfg.model_copy(
        update={"recovery": cfg.recovery.model_copy(update={"camera_hold_s": 5.0})}
    )
    run = fly_lockstep(sc, cfg, RULES, record_dir=tmp_path)
    problems = crash_problems(tmp_path, 7.0)
    if guard == "removed":
        assert problems
        return
    assert problems == []
    assert run.outcome.phase == "landed" and not run.outcome.ok
    assert "perception" in run.outcome.reason or "frames failed" in run.outcome.reason


# -- never take over an airborne vehicle ---------------------------------------------------
def _airborne_first(agent: Any, veh: Any) -> None:
    """Before the agent runs, someone else has the vehicle armed and holding in the air."""
    sim = veh.sim
    sim.armed = sim.flown = True
    sim.on_ground = False
    sim.state.pos_ned_m = [0.0, 0.0, -4.0]
    sim.hold_point = [0.0, 0.0, -4.0]


def _record_calls(veh: Any, names: tuple[str, ...], calls: list[str]) -> None:
    """Note the name of every vehicle command among `names` the agent sends."""
    for name in names:
        orig = getattr(veh, name)

        async def spy(*a: Any, _n: str = name, _o: Any = orig, **k: Any) -> Any:
            calls.append(_n)
            return await _o(*a, **k)

        setattr(veh, name, spy)


def test_refuses_an_airborne_vehicle_and_commands_nothing(tmp_path: Path) -> None:
    commanded: list[str] = []

    def setup(agent: Any, veh: Any) -> None:
        _airborne_first(agent, veh)
        names = ("arm", "takeoff", "start_offboard", "set_velocity", "hold", "land")
        _record_calls(veh, names, commanded)

    run = fly_lockstep(_short(), CFG, RULES, record_dir=tmp_path, setup=setup)
    assert run.outcome.refused and not run.outcome.ok
    assert commanded == []
    from agent.cli_flight import exit_code

    assert exit_code(run.outcome) == 3
    assert load_record(tmp_path).events_of("refused")


def test_resume_airborne_takes_over_without_arming(tmp_path: Path) -> None:
    calls: list[str] = []

    def setup(agent: Any, veh: Any) -> None:
        _airborne_first(agent, veh)
        agent.opt = dataclasses.replace(agent.opt, resume_airborne=True)
        _record_calls(veh, ("arm", "takeoff"), calls)

    run = fly_lockstep(_short(), CFG, RULES, record_dir=tmp_path, setup=setup)
    assert calls == []  # never armed, never took off
    assert run.outcome.goal_reached, run.outcome.reason


# -- the recorder never raises into flight -----------------------------------------------
def test_a_record_that_cannot_be_written_does_not_affect_flight(tmp_path: Path) -> None:
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("a file where the record folder should be")
    run = fly_lockstep(_short(), CFG, RULES, record_dir=blocked)
    assert run.outcome.ok, run.outcome.reason
    assert run.outcome.record_lost.get("sample", 0) > 100
    assert run.outcome.record_lost.get("open") == 1


def test_disk_full_mid_flight_is_logged_counted_and_dropped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from agent.evaluation.record import Recorder

    orig = Recorder.sample

    def full(self: Recorder, t_s: float, values: Any) -> None:
        if self.rows >= 50:
            raise OSError(28, "No space left on device")
        orig(self, t_s, values)

    monkeypatch.setattr(Recorder, "sample", full)
    run = fly_lockstep(_short(), CFG, RULES, record_dir=tmp_path)
    assert run.outcome.ok, run.outcome.reason
    assert run.outcome.record_lost["sample"] > 100
    rec = load_record(tmp_path)
    assert rec.events[-1]["kind"] == "end" and rec.events[-1]["record_lost"]["sample"] > 0


# -- the new mode's rules start at the latest HANDOVER_MAX_S after the switch -----------
@pytest.mark.parametrize("guard", ["on", "removed"])
def test_the_new_rules_start_by_the_deadline_where_they_cannot_be_met(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, guard: str
) -> None:
    """The new mode's rules wait for the vehicle to meet them (out of the new buffer with
    a margin, under the new limit), but never longer than `HANDOVER_MAX_S`: a vehicle that
    cannot leave the buffer is judged by the new rules all the same. Here no position is
    ever far enough out (an impossible margin); the rules still start on time."""
    import agent.flight as flight

    monkeypatch.setattr(flight, "handover_margin_m", lambda res: 1e6)
    if guard == "removed":
        monkeypatch.setattr(flight, "HANDOVER_MAX_S", float("inf"))
    fly_lockstep(_short(), CFG, RULES, record_dir=tmp_path)
    rec = load_record(tmp_path)
    (switched,) = rec.events_of("mode_switched")
    active = rec.events_of("rules_active")
    if guard == "removed":
        assert active == []
        return
    assert active and active[0]["mode"] == "low_battery"
    wait = active[0]["t_s"] - switched["applied_t_s"]
    assert flight.HANDOVER_MAX_S - 0.2 <= wait <= flight.HANDOVER_MAX_S + 0.2, wait
