"""The same open-loop flight on real PX4 and on our simulated vehicle (issue 14, item 4).

A fixed schedule: take-off, then velocity-setpoint legs in offboard (steps of several speeds
and directions, each followed by a zero-velocity stop, a climb and a descent), then PX4's
land. Nothing closes a loop on the vehicle's position, so both vehicles receive exactly the
same commands and their responses can be compared leg by leg: where each leg ends on the
truth, how fast the speed settles, how far it overshoots, how the height drifts at zero
vertical setpoint, how long take-off and landing take.

`bench/px4_legs.py` flies the schedule on PX4 SITL (SIH) through MAVSDK and writes
`tests/data/px4_legs.npz`; `fly_sim` flies it on `sitl.px4.SimPX4` through MAVLink;
`sitl.vehicle_fit` compares the two (tests/sim/test_vehicle_fit.py, docs/BENCHMARKS.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .px4 import SimParams

TAKEOFF_ALT_M = 3.0
SETTLE_S = 3.0  # zero-velocity offboard before the first leg
# (duration s, north, east, down m/s): each step is followed by a stop of its own
LEGS: tuple[tuple[float, float, float, float], ...] = (
    (6.0, 1.0, 0.0, 0.0),
    (5.0, 0.0, 0.0, 0.0),
    (4.0, 0.0, 2.0, 0.0),
    (5.0, 0.0, 0.0, 0.0),
    (5.0, -1.5, 0.0, 0.0),
    (5.0, 0.0, 0.0, 0.0),
    (8.0, 0.0, -0.5, 0.0),
    (5.0, 0.0, 0.0, 0.0),
    (5.0, 0.7, 0.7, 0.0),
    (5.0, 0.0, 0.0, 0.0),
    (3.0, 0.0, 0.0, -0.5),
    (4.0, 0.0, 0.0, 0.0),
    (3.0, 0.0, 0.0, 0.5),
    (4.0, 0.0, 0.0, 0.0),
)
SETPOINT_HZ = 20.0


def leg_starts_s() -> np.ndarray:
    """Each leg's start, seconds after offboard began (SETTLE_S of zero velocity first)."""
    return SETTLE_S + np.concatenate([[0.0], np.cumsum([d for d, *_ in LEGS])])


def setpoint_at(t_offboard_s: float) -> tuple[float, float, float]:
    """The schedule's velocity setpoint `t_offboard_s` after offboard began."""
    starts = leg_starts_s()
    i = int(np.searchsorted(starts, t_offboard_s, side="right")) - 1
    if i < 0 or i >= len(LEGS):
        return (0.0, 0.0, 0.0)
    _, n, e, d = LEGS[i]
    return (n, e, d)


@dataclass(frozen=True)
class LegFlight:
    """One flight of the schedule. Times are seconds from arming."""

    truth: np.ndarray  # (m, 7): t_s, north/east/down m, north/east/down m/s
    states: np.ndarray  # (n, 7): the same columns as the vehicle reported them
    takeoff_s: float  # take-off command
    offboard_s: float  # offboard started (the schedule's zero)
    land_s: float  # land command
    landed_s: float  # the vehicle reported itself landed (nan if never)
    disarmed_s: float  # nan if never

    def save(self, path: str | Path, note: str) -> None:
        np.savez_compressed(
            path,
            truth=self.truth,
            states=self.states,
            events=np.array(
                [self.takeoff_s, self.offboard_s, self.land_s, self.landed_s, self.disarmed_s]
            ),
            note=np.array(note),
        )

    @staticmethod
    def load(path: str | Path) -> LegFlight:
        with np.load(path) as z:
            ev = [float(x) for x in z["events"]]
            return LegFlight(z["truth"], z["states"], *ev)


def _interp(a: np.ndarray, t: np.ndarray, col: int) -> np.ndarray:
    return np.interp(t, a[:, 0], a[:, col])


def flight_metrics(f: LegFlight) -> dict[str, float]:
    """Take-off (command -> 95 % of the height the vehicle settled at before offboard, on
    the truth); landing (land command -> touch-down on the truth, and the mean descent rate
    to it from 1 m or more; -> the vehicle reporting itself landed, and how long after the
    touch-down; -> disarmed: nan if it never did); the height drift over the schedule's
    horizontal legs (m/s of climb at a zero vertical setpoint, truth)."""
    tt, down = f.truth[:, 0], f.truth[:, 3]
    before = tt < f.takeoff_s
    ground = float(np.median(down[before])) if before.any() else 0.0
    height = ground - float(np.interp(f.offboard_s, tt, down))
    up = np.nonzero((tt > f.takeoff_s) & (ground - down >= 0.95 * height))[0]
    down_after = np.nonzero((tt > f.land_s) & (ground - down <= 0.05))[0]
    starts = f.offboard_s + leg_starts_s()
    horiz = [k for k, (_, _, _, d) in enumerate(LEGS) if d == 0.0 and k < 10]
    t_a, t_b = f.offboard_s + SETTLE_S, starts[horiz[-1] + 1]
    drift = (np.interp(t_b, tt, down) - np.interp(t_a, tt, down)) / (t_b - t_a)
    touchdown_s = float(tt[down_after[0]] - f.land_s) if len(down_after) else math.nan
    height_at_land = ground - float(np.interp(f.land_s, tt, down))
    return {
        "takeoff_height_m": height,
        "takeoff_s": float(tt[up[0]] - f.takeoff_s) if len(up) else math.nan,
        "touchdown_s": touchdown_s,
        "descent_m_s": height_at_land / touchdown_s if height_at_land > 1.0 else math.nan,
        "landed_reported_s": f.landed_s - f.land_s,
        "land_detect_s": f.landed_s - f.land_s - touchdown_s,
        "disarmed_s": f.disarmed_s - f.land_s,
        "vertical_drift_m_s": float(drift),
    }


def fly_sim(params: SimParams | None = None, dt_s: float = 0.01) -> LegFlight:
    """The schedule on our simulated vehicle (`sitl.px4.SimPX4`), commanded over MAVLink as
    MAVSDK would (arm, take-off, offboard with a first setpoint, setpoints at 20 Hz, land)."""
    from pymavlink.dialects.v20 import common as mavlink

    from .px4 import SimParams, SimPX4
    from .px4_modes import Px4Mode

    now = [0.0]
    gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    states: list[tuple[float, ...]] = []  # what the vehicle reported: LOCAL_POSITION_NED
    truth: list[tuple[float, ...]] = []

    on_ground = [True]  # as the vehicle reports it (EXTENDED_SYS_STATE)

    def reported(data: bytes) -> None:
        for m in gcs.parse_buffer(data) or []:
            if m.get_type() == "LOCAL_POSITION_NED":
                states.append((now[0], m.x, m.y, m.z, m.vx, m.vy, m.vz))
            elif m.get_type() == "EXTENDED_SYS_STATE":
                on_ground[0] = m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND

    sim = SimPX4(params or SimParams(), lambda: now[0], reported)

    def cmd(c: int, *p: float) -> None:
        q = [*p, *([0.0] * (7 - len(p)))]
        sim.receive(gcs.command_long_encode(1, 1, c, 0, *q).pack(gcs))

    def setpoint(v: tuple[float, float, float]) -> None:
        mask = 0b0000_1100_0000_0111 | 1024  # velocity only, yaw ignored
        msg = gcs.set_position_target_local_ned_encode(
            int(now[0] * 1000), 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask,
            0, 0, 0, *v, 0, 0, 0, 0, 0)  # fmt: skip
        sim.receive(msg.pack(gcs))

    def run_until(t_end: float, offboard_t0: float | None = None) -> None:
        next_sp = now[0]
        while now[0] < t_end - 1e-9:
            if offboard_t0 is not None and now[0] >= next_sp - 1e-9:
                setpoint(setpoint_at(now[0] - offboard_t0))
                next_sp += 1.0 / SETPOINT_HZ
            now[0] += dt_s
            sim.tick()
            s = sim.state
            truth.append((now[0], *s.pos_ned_m, *s.ground_vel_ned_m_s))

    cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    run_until(1.0)
    takeoff_s = now[0]
    cmd(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
        sim.p.home_alt_m + TAKEOFF_ALT_M)  # fmt: skip
    run_until(takeoff_s + 12.0)
    offboard_s = now[0]
    setpoint((0.0, 0.0, 0.0))
    main, sub = Px4Mode.OFFBOARD.value
    cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub)
    run_until(offboard_s + float(leg_starts_s()[-1]), offboard_t0=offboard_s)
    land_s = now[0]
    cmd(mavlink.MAV_CMD_NAV_LAND)
    landed = disarmed = math.nan
    while now[0] < land_s + 40.0 and math.isnan(disarmed):
        run_until(now[0] + 0.1)
        if math.isnan(landed) and on_ground[0]:
            landed = now[0]
        if not sim.armed:
            disarmed = now[0]
    return LegFlight(np.array(truth), np.array(states), takeoff_s, offboard_s, land_s,
                     landed, disarmed)  # fmt: skip


def controlled_legs(f: LegFlight) -> list[dict[str, float]]:
    """Per leg, what the vehicle's velocity loop flew, judged on the *reported* velocity
    (the estimate PX4's controller closes on, free of the estimator's drift): the leg's
    displacement as the integral of that velocity (north, east, down m) and the time to 63 %
    of the step along the commanded change (s)."""
    starts = f.offboard_s + leg_starts_s()
    a = f.states
    out = []
    for k, (dur, n, e, d) in enumerate(LEGS):
        t = np.linspace(starts[k], starts[k] + dur, max(int(dur * 50), 2))
        vel = np.stack([_interp(a, t, c) for c in (4, 5, 6)], axis=1)
        disp = np.trapezoid(vel, t, axis=0)
        prev = np.array(LEGS[k - 1][1:]) if k else np.zeros(3)
        step = np.array([n, e, d]) - prev
        size = float(np.linalg.norm(step))
        along = (vel - prev) @ (step / max(size, 1e-9))
        reached = np.nonzero(along >= 0.63 * size)[0]
        out.append(
            {
                "leg": float(k),
                "d_north_m": float(disp[0]),
                "d_east_m": float(disp[1]),
                "d_down_m": float(disp[2]),
                "rise_s": float(t[reached[0]] - t[0]) if len(reached) else math.nan,
            }
        )
    return out
