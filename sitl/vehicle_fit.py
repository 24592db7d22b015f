"""How well the simulated vehicle (`sitl.dynamics`) matches real PX4: the setpoints a pilot
sent to PX4 SITL replayed through our dynamics, against SIH's true velocity recorded in the
same flight (`bench/px4_telemetry.py` writes the recording).

`response_error` is the check (tests/sim/test_vehicle_fit.py); `fit` searches the velocity
response time constant and the link delay that explain PX4's truth best, which is how
`DynamicsParams.tau_s` is chosen.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .dynamics import DynamicsParams, State, step


@dataclass(frozen=True)
class Recording:
    setpoints: np.ndarray  # (k, 4): t_s, north/east/down m/s as sent
    truth: np.ndarray  # (m, 7): t_s, north/east/down m, north/east/down m/s (SIH)
    states: np.ndarray  # (n, 7): the same columns as PX4 reported them (EKF2)

    @staticmethod
    def load(path: str | Path) -> Recording:
        with np.load(path) as z:
            return Recording(z["setpoints"], z["truth"], z["states"])

    def airborne(self) -> tuple[float, float]:
        """From the first offboard setpoint to the last one (take-off and landing are PX4's
        own modes, not a response to our setpoints)."""
        return float(self.setpoints[0, 0]), float(self.setpoints[-1, 0])


def replay(rec: Recording, params: DynamicsParams, delay_s: float = 0.0) -> np.ndarray:
    """Our vehicle's horizontal velocity at the truth's sample times (k, 2), started from
    the true velocity at the first setpoint and driven by the setpoints sent (each applied
    `delay_s` later: the link and PX4's loop)."""
    t0, t1 = rec.airborne()
    tt = rec.truth[:, 0]
    sel = (tt >= t0) & (tt <= t1)
    times = tt[sel]
    s = State()
    i0 = int(np.argmax(sel))
    s.vel_ned_m_s = [float(rec.truth[i0, 4]), float(rec.truth[i0, 5]), 0.0]
    sp_t = rec.setpoints[:, 0] + delay_s
    dt = 0.005
    out = np.zeros((len(times), 2))
    t = t0
    for k, target_t in enumerate(times):
        while t < target_t:
            j = int(np.searchsorted(sp_t, t, side="right")) - 1
            cmd = [0.0, 0.0, 0.0] if j < 0 else [*rec.setpoints[j, 1:3], 0.0]
            step(s, params, [float(cmd[0]), float(cmd[1]), 0.0], t, dt, False, False)
            t += dt
        out[k] = s.vel_ned_m_s[:2]
    return out


def response_error(
    rec: Recording, params: DynamicsParams, delay_s: float = 0.0
) -> dict[str, float]:
    """RMS and p99 of |our velocity - SIH's true velocity| (m/s) over the offboard flight."""
    t0, t1 = rec.airborne()
    sel = (rec.truth[:, 0] >= t0) & (rec.truth[:, 0] <= t1)
    err = np.linalg.norm(replay(rec, params, delay_s) - rec.truth[sel][:, 4:6], axis=1)
    return {
        "rms_m_s": float(np.sqrt(np.mean(err**2))),
        "p99_m_s": float(np.percentile(err, 99)),
        "samples": float(len(err)),
    }


def fit(
    rec: Recording,
    base: DynamicsParams | None = None,
    taus_s: tuple[float, ...] = (0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.6, 0.8),
    delays_s: tuple[float, ...] = (0.0, 0.05, 0.1, 0.15, 0.2),
    accels_m_s2: tuple[float, ...] = (1.0, 2.0, 3.0, 5.0),
) -> dict[str, float]:
    """Grid search of (tau, delay, acceleration limit) by RMS velocity error."""
    base = base or DynamicsParams()
    best: dict[str, float] | None = None
    for tau in taus_s:
        for delay in delays_s:
            for acc in accels_m_s2:
                e = response_error(rec, replace(base, tau_s=tau, max_accel_m_s2=acc), delay)
                if best is None or e["rms_m_s"] < best["rms_m_s"]:
                    best = {"tau_s": tau, "delay_s": delay, "max_accel_m_s2": acc, **e}
    assert best is not None
    return best


def main() -> None:
    """`python -m sitl.vehicle_fit [RECORDING]`: our vehicle against PX4's recorded truth."""
    import json
    import sys

    rec = Recording.load(sys.argv[1] if len(sys.argv) > 1 else "tests/data/px4_telemetry.npz")
    print(json.dumps({"ours": response_error(rec, DynamicsParams()), "best_fit": fit(rec)}))


if __name__ == "__main__":
    main()
