"""Our simulated vehicle fitted to real PX4 SITL (SIH) on `sitl.legs`' open-loop schedule
(issue 14, item 4; recordings in tests/data/px4_legs_*.npz by `bench/px4_legs.py`).

What PX4 showed (docs/BENCHMARKS.md "Simulated vehicle against PX4"):
- PX4 flies its *estimate* of the velocity to the setpoint through a PI loop against SIH's
  drag: the estimate reaches ~85 % of a step in 3 s and creeps on (the integrator). PX4's
  default gains with SIH's default drag explain PX4's reported velocity to ~0.11 m/s RMS and
  a free fit of the gains gains little (0.10 m/s), so the model keeps PX4's defaults.
- The estimate's velocity is off the truth by 0.14-0.36 m/s (std per axis), correlated over
  3-7 s, so the true vehicle drifts by metres from where the setpoints alone would take it
  (two PX4 flights of the same schedule end their legs up to 3.3 m apart); the position
  estimate stays within ~0.3 m of the truth (std), correlated over 4-7 s, with a barometric
  height offset of ~0.5 m.
- Take-off: ~3.3 s of spool-up after the command, then ~0.85 m/s of climb.

With EKF2's IMU noise set for SIH (`sitl.px4_sih.SIH_EKF2_PARAMS`, how the agent flies
PX4) the loop and take-off are the same, the estimate's errors smaller and faster (0.115 m/s,
1.5 s; 0.19 m, 2.0 s): `FIT_EKF2_FOR_SIH`.

`fitted()` applies these to `SimParams`; `loop_fit` re-derives the loop from recordings;
`error_stats` measures the estimate's errors on a flight (PX4's or ours).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .dynamics import DynamicsParams, State, step
from .legs import LegFlight, leg_starts_s, setpoint_at
from .px4 import SimParams

# fitted on the recordings (error_stats, pooled RMS over flights and horizontal axes):
# flights 1-4, 2026-12-20, velocity error 0.24-0.27 m/s per horizontal axis, e-fold 3.9-5.4 s;
# vertical 0.10-0.21 m/s; position error 0.24-0.32 m, e-fold 5.2-5.8 s; vertical 0.34-0.63 m,
# mostly the barometric offset; take-off 7.3-9.1 s; landing descent 0.41-0.56 m/s. Flights
# 5-6 (recorded later) agree.
FIT = {
    "bias_xy_m_s": 0.25,
    "bias_z_m_s": 0.165,
    "bias_tau_s": 4.3,
    # PX4's vertical error is not a free random walk (4 flights climbed 0.0-0.1 m/s, mean
    # 0.05, at a zero vertical setpoint; a 2.7 s correlation walked ours into the ground):
    # its size with a short correlation, and the steady climb
    "bias_z_tau_s": 0.5,
    "climb_drift_m_s": -0.05,
    "position_error_m": 0.30,
    "position_error_z_m": 0.45,
    "position_error_tau_s": 5.4,
    "takeoff_delay_s": 3.3,
    "takeoff_climb_m_s": 0.85,
    "land_descent_m_s": 0.47,
    "land_detect_s": 2.9,  # touch-down -> ON_GROUND: 3.1 and 2.7 s (flights 5, 6)
}


# PX4 with EKF2's IMU noise set for SIH (sitl.px4_sih.SIH_EKF2_PARAMS, how `--px4` flies it;
# tests/data/px4_ekf2sih_legs_{1,2,3}.npz, 2026-12-20): the same loop, take-off and landing,
# a smaller and faster estimate error (velocity 0.114-0.115 m/s per horizontal axis, e-fold
# 1.5 s; vertical 0.122-0.123 m/s; position 0.15-0.24 m, e-fold 2.0-2.1 s; vertical
# 0.25-0.26 m). The land detector took 3.9-4.6 s from touch-down to ON_GROUND (default-EKF2
# flights: 2.7-3.1 s); the fitted vehicle's 3.3 s is within 30 % of their mean (4.35 s), so
# it is not refitted.
FIT_EKF2_FOR_SIH = {
    **FIT,
    "bias_xy_m_s": 0.115,
    "bias_z_m_s": 0.122,
    "bias_tau_s": 1.5,
    "position_error_m": 0.19,
    "position_error_z_m": 0.25,
    "position_error_tau_s": 2.05,
}
FITS = {"sih": FIT_EKF2_FOR_SIH, "defaults": FIT}


def fitted(p: SimParams | None = None, ekf2: str = "sih") -> SimParams:
    """`p` (default SimParams()) with the vehicle fitted to PX4 SIH: PX4's velocity loop on a
    biased estimate, the estimate's position error, PX4's take-off. `ekf2`: "sih", PX4 with
    EKF2 set for SIH's IMU (as `safenav sim --px4` flies it), or "defaults", EKF2's
    defaults (tests/data/px4_legs_*.npz)."""
    p = p or SimParams()
    f = FITS[ekf2]
    dyn = replace(p.dynamics, model="px4", bias_xy_m_s=f["bias_xy_m_s"],
                  bias_z_m_s=f["bias_z_m_s"], bias_tau_s=f["bias_tau_s"],
                  bias_z_tau_s=f["bias_z_tau_s"],
                  climb_drift_m_s=f["climb_drift_m_s"])  # fmt: skip
    return replace(
        p,
        dynamics=dyn,
        position_error_m=f["position_error_m"],
        position_error_z_m=f["position_error_z_m"],
        position_error_tau_s=f["position_error_tau_s"],
        takeoff_delay_s=f["takeoff_delay_s"],
        takeoff_climb_m_s=f["takeoff_climb_m_s"],
        land_descent_m_s=f["land_descent_m_s"],
        land_detect_s=f["land_detect_s"],
        position_noise_m=0.0,  # EKF2's output is smooth: its error is the slow one above
        rangefinder_hz=50.0,  # SIH's distance sensor (true height to 0.01 m, 50 Hz)
    )


def replay_loop(f: LegFlight, dyn: DynamicsParams, delay_s: float = 0.05) -> np.ndarray:
    """The schedule's setpoints through the velocity loop with no estimate error, from the
    flight's reported velocity at offboard start: the model's velocity (k, 3) at the
    flight's reported samples over the schedule."""
    t0 = f.offboard_s
    st = f.states
    sel = (st[:, 0] >= t0) & (st[:, 0] <= t0 + leg_starts_s()[-1])
    s = State()
    s.vel_ned_m_s = [float(x) for x in st[int(np.argmax(sel)), 4:7]]
    s.pos_ned_m = [0.0, 0.0, -3.0]
    dyn = replace(dyn, bias_xy_m_s=0.0, bias_z_m_s=0.0)
    dt, t = 0.01, t0
    out = np.zeros((int(sel.sum()), 3))
    for k, target in enumerate(st[sel, 0]):
        while t < target:
            step(s, dyn, list(setpoint_at(t - t0 - delay_s)), t, dt, False, False)
            t += dt
        out[k] = s.vel_ned_m_s
    return out


def loop_error_m_s(flights: list[LegFlight], dyn: DynamicsParams) -> float:
    """RMS of |model velocity - the flight's reported velocity| (horizontal, m/s)."""
    errs = []
    for f in flights:
        st = f.states
        sel = (st[:, 0] >= f.offboard_s) & (st[:, 0] <= f.offboard_s + leg_starts_s()[-1])
        errs.append(np.linalg.norm(replay_loop(f, dyn)[:, :2] - st[sel, 4:6], axis=1))
    e = np.concatenate(errs)
    return float(np.sqrt(np.mean(e**2)))


def loop_fit(flights: list[LegFlight]) -> dict[str, float]:
    """Free fit of the loop's gains, drag and thrust lag (Nelder-Mead from PX4's defaults)."""
    from scipy.optimize import minimize

    base = DynamicsParams(model="px4")

    def params(x: np.ndarray) -> DynamicsParams:
        kp, ki, drag, tau, acc = (float(v) for v in x)
        return replace(base, kp_xy=kp, ki_xy=ki, drag_per_s=drag, thrust_tau_s=tau,
                       max_accel_m_s2=acc)  # fmt: skip

    def cost(x: np.ndarray) -> float:
        return 9.0 if np.min(x) <= 0 else loop_error_m_s(flights, params(x))

    x0 = np.array([base.kp_xy, base.ki_xy, base.drag_per_s, base.thrust_tau_s,
                   base.max_accel_m_s2])  # fmt: skip
    r = minimize(cost, x0, method="Nelder-Mead", options={"maxiter": 200, "xatol": 1e-3})
    names = ("kp_xy", "ki_xy", "drag_per_s", "thrust_tau_s", "max_accel_m_s2")
    return {**dict(zip(names, (float(v) for v in r.x), strict=True)),
            "rms_m_s": float(r.fun), "defaults_rms_m_s": cost(x0)}  # fmt: skip


def error_stats(f: LegFlight) -> dict[str, float]:
    """The reported state against the truth over the offboard schedule: velocity error and
    position error, RMS per horizontal axis (pooled) and vertical, and their correlation
    times (lag where the autocorrelation falls below 1/e, mean of the horizontal axes)."""
    t = np.arange(f.offboard_s, f.land_s, 0.04)
    est = np.stack([np.interp(t, f.states[:, 0], f.states[:, c]) for c in range(1, 7)], 1)
    tru = np.stack([np.interp(t, f.truth[:, 0], f.truth[:, c]) for c in range(1, 7)], 1)
    dv, dp = est[:, 3:] - tru[:, 3:], est[:, :3] - tru[:, :3]

    def efold_s(x: np.ndarray) -> float:
        y = x - x.mean()
        ac = np.correlate(y, y, "full")[len(y) - 1 :]
        return float(np.argmax(ac / ac[0] < np.exp(-1)) * 0.04)

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x**2)))

    return {
        "vel_error_xy_m_s": rms(dv[:, :2]),
        "vel_error_z_m_s": rms(dv[:, 2]),
        "vel_error_tau_s": float(np.mean([efold_s(dv[:, 0]), efold_s(dv[:, 1])])),
        "pos_error_xy_m": rms(dp[:, :2]),
        "pos_error_z_m": rms(dp[:, 2]),
        "pos_error_tau_s": float(np.mean([efold_s(dp[:, 0]), efold_s(dp[:, 1])])),
    }


def leg_misfit(legs: list[dict[str, float]], px4: list[list[dict[str, float]]]) -> dict[str, float]:
    """Worst and mean |leg displacement along its command - PX4's mean| (m), and worst
    |rise time / PX4's mean - 1| over the steps (`sitl.legs.controlled_legs` rows)."""
    from .legs import LEGS

    def along(leg: dict[str, float], k: int) -> float:
        d = np.array(LEGS[k][1:]) if any(LEGS[k][1:]) else np.array(LEGS[k - 1][1:])
        disp = np.array([leg["d_north_m"], leg["d_east_m"], leg["d_down_m"]])
        return float(disp @ d / np.linalg.norm(d))

    steps = [k for k in range(len(LEGS)) if k == 0 or LEGS[k][1:] != LEGS[k - 1][1:]]
    pos = [abs(along(legs[k], k) - np.mean([along(f[k], k) for f in px4]))
           for k in range(len(LEGS))]  # fmt: skip
    rise = [abs(legs[k]["rise_s"] / np.mean([f[k]["rise_s"] for f in px4]) - 1) for k in steps]
    return {"leg_error_max_m": float(max(pos)), "leg_error_mean_m": float(np.mean(pos)),
            "rise_error_max": float(max(rise))}  # fmt: skip


def report(
    flights: list[LegFlight], with_fit: bool = False, ekf2: str = "defaults"
) -> dict[str, object]:
    """Everything docs/BENCHMARKS.md quotes: the loop on PX4's reported velocity, the legs
    against PX4's mean (and PX4's own spread, each flight against the others), the
    estimator's errors and take-off/landing, for the fitted and the old vehicle."""
    from .legs import controlled_legs, flight_metrics, fly_sim

    px4_legs = [controlled_legs(f) for f in flights]

    def quiet(p: SimParams) -> SimParams:
        return replace(p, dynamics=replace(p.dynamics, bias_xy_m_s=0.0, bias_z_m_s=0.0),
                       position_error_m=0.0, position_error_z_m=0.0)  # fmt: skip

    def mean(rows: list[dict[str, float]]) -> dict[str, float]:
        return {k: float(np.nanmean([r[k] for r in rows])) for k in rows[0]}

    out: dict[str, object] = {
        "flights": len(flights),
        "px4_spread": [
            leg_misfit(px4_legs[i], px4_legs[:i] + px4_legs[i + 1 :]) for i in range(len(flights))
        ],  # fmt: skip
        "px4": [{**error_stats(f), **flight_metrics(f)} for f in flights],
    }
    for name, p in (("fitted", fitted(ekf2=ekf2)), ("lag", SimParams())):
        sims = [fly_sim(replace(p, seed=k)) for k in range(6)]
        out[name] = {
            "loop_rms_m_s": loop_error_m_s(flights, p.dynamics),
            **leg_misfit(controlled_legs(fly_sim(quiet(p))), px4_legs),
            **mean([{**error_stats(s), **flight_metrics(s)} for s in sims]),
        }
    if with_fit:
        out["loop_free_fit"] = loop_fit(flights)
    return out


def main() -> None:
    """`python -m sitl.vehicle_fit [--fit] [--ekf2-for-sih] [RECORDING...]`: the comparison
    as JSON, against the EKF2-defaults recordings or (--ekf2-for-sih) the SIH-set ones."""
    import json
    import sys
    from pathlib import Path

    sih = "--ekf2-for-sih" in sys.argv
    args = [a for a in sys.argv[1:] if a not in ("--fit", "--ekf2-for-sih")]
    pattern = "px4_ekf2sih_legs_*.npz" if sih else "px4_legs_*.npz"
    paths = args or sorted(str(p) for p in Path("tests/data").glob(pattern))
    rep = report([LegFlight.load(p) for p in paths], with_fit="--fit" in sys.argv,
                 ekf2="sih" if sih else "defaults")  # fmt: skip
    print(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
