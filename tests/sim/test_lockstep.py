"""Lockstep: the loop's clock jumps; the paper scenario flown by the pilot with the camera and
perception on one simulated clock, deterministic for a seed."""

from __future__ import annotations

import asyncio
import os
import signal

import numpy as np
import pytest

from agent.config import load_config
from agent.rules import load_rules
from sitl.lockstep import POLL_EVERY, run_lockstep
from sitl.lockstep_flight import fly_scenario
from sitl.scenario import load_scenario


def test_clock_jumps_to_the_next_timer():
    async def main():
        loop = asyncio.get_running_loop()
        await asyncio.sleep(5.0)
        t1 = loop.time()
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(asyncio.sleep(100), timeout=2.0)
        return t1, loop.time()

    (t1, t2), sim_s, wall_s, _ = run_lockstep(main())
    assert t1 == pytest.approx(5.0) and t2 == pytest.approx(7.0)
    assert sim_s == pytest.approx(7.0) and wall_s < 1.0


def test_idle_with_nothing_scheduled_is_a_deadlock_error():
    async def main():
        await asyncio.Event().wait()

    with pytest.raises(RuntimeError, match="idle"):
        run_lockstep(main())


def test_a_signal_is_handled_while_timers_run():
    """The loop polls its self-pipe (where signals land) only every few turns: a signal sent
    while a 100 Hz timer runs is still handled within a few of its turns."""

    async def main():
        loop = asyncio.get_running_loop()
        got: list[float] = []
        loop.add_signal_handler(signal.SIGUSR1, lambda: got.append(loop.time()))
        try:
            for _ in range(20):
                await asyncio.sleep(0.01)
            sent = loop.time()
            os.kill(os.getpid(), signal.SIGUSR1)
            for _ in range(200):
                await asyncio.sleep(0.01)
                if got:
                    break
        finally:
            loop.remove_signal_handler(signal.SIGUSR1)
        return sent, got

    (sent, got), _, _, _ = run_lockstep(main())
    assert got and got[0] - sent <= POLL_EVERY * 0.01 + 1e-6


@pytest.fixture(scope="module")
def setup():
    cfg = load_config("config/agent.yaml")
    return cfg, load_rules(cfg.rules_file), load_scenario("config/scenarios/paper.yaml")


def test_paper_scenario_in_lockstep_is_deterministic(setup):
    cfg, rules, sc = setup
    a = fly_scenario(sc, cfg, rules, seed=1)
    b = fly_scenario(sc, cfg, rules, seed=1)
    assert a.reached_goal and b.reached_goal
    assert a.true_ne_m == b.true_ne_m and a.est_ne_m == b.est_ne_m
    assert a.frames == b.frames > 100
    assert a.sim_s > 40
    # the camera saw the trees by the route: their cells are lethal in the cost map
    cm = a.costmap
    for t in ((10.0, 1.6), (30.0, -1.8)):
        assert cm.lethal[cm.spec.cell_of(*t)]
    # and the believed position tracked the truth
    err = np.linalg.norm(np.array(a.est_ne_m[-100:]) - np.array(a.true_ne_m[-100:]), axis=1)
    assert err.max() < 0.5


def test_charged_compute_moves_simulated_time(setup):
    """Charged compute is simulated time. Whether the flight still reaches the goal depends
    on this machine's load (on a loaded CI machine a charged perception step passed the
    0.5 s stale guard and the vehicle held, as it must): that is `safenav bench runtime`'s
    matter, not a test's."""
    cfg, rules, sc = setup
    r = fly_scenario(sc, cfg, rules, charge_compute=True)
    assert r.compute_charged_s > 0.1
    assert r.sim_s > r.compute_charged_s and r.frames > 0


def test_paper_scenario_with_a_screened_route_keeps_the_hard_rules(setup):
    """Route planned and screened on the true map, flown in lockstep: every hard rule of the
    normal mode holds on the executed trace (judged from the ground truth)."""
    cfg, rules, sc = setup
    r = fly_scenario(sc, cfg, rules, prior_map=True)
    assert r.reached_goal
    assert r.screening is not None and r.screening.best.satisfied
    for rule in ("R1", "R2", "R3", "R4.1", "R4.2"):
        assert r.rules[rule] >= 0, (rule, r.rules)
