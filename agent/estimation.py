"""State estimate: a filterpy Kalman filter, constant-velocity model in NED, fed by position
and velocity telemetry.

Rejected (and counted, with the reason): non-finite samples, samples older than the estimate
(out of order or late), and outliers whose normalised innovation squared (NIS) exceeds the
chi-square gate. After `reset_after` consecutive rejections the filter re-initialises from
the newest sample, so a real jump (a GPS reset) cannot lock the estimate out for ever.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from .link import RangeSample, StateSample


@dataclass(frozen=True)
class Estimate:
    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    cov: np.ndarray  # 6x6 over (n, e, d, vn, ve, vd)

    @property
    def speed_m_s(self) -> float:
        """Horizontal ground speed."""
        return math.hypot(self.vel_ned_m_s[0], self.vel_ned_m_s[1])

    @property
    def speed_kph(self) -> float:
        return self.speed_m_s * 3.6

    @property
    def pos_std_m(self) -> float:
        return float(math.sqrt(max(0.0, np.trace(self.cov[:3, :3]) / 3)))


@dataclass(frozen=True)
class Update:
    accepted: bool
    reason: str = ""
    nis: float = math.nan


# (position m, velocity m/s) for PX4's EKF2 telemetry (docs/BENCHMARKS.md, "The estimator
# on recorded PX4 telemetry": 0 rejections, 0.18 m from PX4's position p99)
PX4_TELEMETRY_STD = (0.05, 0.2)


_EYE6 = np.eye(6)
_EYE6.setflags(write=False)


class StateEstimator:
    """`update(sample)` folds in a telemetry sample; `predict_at(t)` extrapolates."""

    def __init__(
        self,
        accel_noise_m_s2: float = 2.0,
        # the noise assumed on the reported position and velocity: our simulator's (white
        # 2 cm, 2 cm/s). PX4's EKF2 output is smooth, but its velocity disagrees with the
        # derivative of its position by 0.17-0.24 m/s RMS in transients: weighted alike the
        # filter sat 0.5 m (p99) off PX4's position and gated its samples as outliers.
        # PX4_TELEMETRY_STD is chosen on a recorded PX4 flight (test_estimation_px4.py);
        # in our simulator it differentiates the white position noise (velocity error
        # 0.020 -> 0.029 m/s RMS) and broke R4.2 in 9 of 36 campaign trials
        pos_std_m: float = 0.1,
        vel_std_m_s: float = 0.1,
        gate_probability: float = 0.9999,
        # PX4's telemetry is its EKF's estimate, smooth: a sustained innovation is motion the
        # constant-velocity model did not predict (take-off, braking), not a glitch. With 15
        # the rejected samples let the prediction run away (NIS rising 28 -> 52 over 0.35 s
        # on PX4 SITL, the estimate frozen half a metre short in the climb); after 3 samples
        # in a row the filter follows them, while a single glitch is still rejected
        reset_after: int = 3,
    ) -> None:
        self.q = accel_noise_m_s2
        self.R = np.diag([pos_std_m**2] * 3 + [vel_std_m_s**2] * 3)
        self.gate = float(chi2.ppf(gate_probability, df=6))
        self.reset_after = reset_after
        self.kf: KalmanFilter | None = None
        self.t_s = -math.inf
        self.rejected: dict[str, int] = {}
        self._q_cache: dict[float, np.ndarray] = {}
        self._streak = 0

    @staticmethod
    def _F(dt: float) -> np.ndarray:
        F = _EYE6.copy()  # what eye(6) with dt * eye(3) in the top right gave, built cheaper
        F[0, 3] = F[1, 4] = F[2, 5] = dt
        return F

    def _Q(self, dt: float) -> np.ndarray:
        """Discrete white-noise acceleration, per axis [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]
        (filterpy's Q_discrete_white_noise(dim=2)), laid out for (n, e, d, vn, ve, vd).
        Cached per dt (to the microsecond): telemetry arrives at a few fixed periods."""
        key = round(dt, 6)
        cached = self._q_cache.get(key)
        if cached is not None:
            return cached
        q = Q_discrete_white_noise(dim=2, dt=dt, var=self.q**2)
        Q = np.zeros((6, 6))
        i3 = np.eye(3)
        Q[0:3, 0:3] = q[0, 0] * i3
        Q[0:3, 3:6] = Q[3:6, 0:3] = q[0, 1] * i3
        Q[3:6, 3:6] = q[1, 1] * i3
        if len(self._q_cache) < 256:
            self._q_cache[key] = Q
        return Q

    def _init(self, s: StateSample) -> None:
        kf = KalmanFilter(dim_x=6, dim_z=6)
        kf.x = np.array([s.north_m, s.east_m, s.down_m, s.north_m_s, s.east_m_s, s.down_m_s])
        kf.P = self.R.copy() * 4.0
        kf.H = np.eye(6)
        kf.R = self.R.copy()
        self.kf = kf
        self.t_s = s.t_s
        self._streak = 0

    def _reject(self, reason: str, nis: float = math.nan) -> Update:
        key = reason.split(":")[0]
        self.rejected[key] = self.rejected.get(key, 0) + 1
        self._streak += 1
        return Update(False, reason, nis)

    def update(self, s: StateSample) -> Update:
        if not s.finite or not math.isfinite(s.t_s):
            return self._reject("non-finite sample")
        if self.kf is None:
            self._init(s)
            return Update(True, "initialised")
        if s.t_s < self.t_s:
            return self._reject(f"late sample: {self.t_s - s.t_s:.3f} s older than the estimate")
        dt = s.t_s - self.t_s
        if dt > 0:
            self.kf.predict(F=self._F(dt), Q=self._Q(dt))
            self.t_s = s.t_s
        z = np.array([s.north_m, s.east_m, s.down_m, s.north_m_s, s.east_m_s, s.down_m_s])
        x_prior, P_prior = self.kf.x.copy(), self.kf.P.copy()
        self.kf.update(z)
        y = self.kf.y
        nis = float(y @ self.kf.SI @ y)
        if nis > self.gate:
            self.kf.x, self.kf.P = x_prior, P_prior  # the outlier does not count
            if self._streak + 1 >= self.reset_after:
                self._init(s)
                self.rejected["reset"] = self.rejected.get("reset", 0) + 1
                return Update(True, "reset after repeated outliers", nis)
            return self._reject(f"outlier: NIS {nis:.1f} > {self.gate:.1f}", nis)
        self._streak = 0
        return Update(True, "", nis)

    @property
    def ready(self) -> bool:
        return self.kf is not None

    def predict_at(self, t_s: float) -> Estimate:
        """The estimate extrapolated to t_s (never before the last update)."""
        if self.kf is None:
            raise RuntimeError("no estimate yet: no valid telemetry received")
        dt = max(0.0, t_s - self.t_s)
        F = self._F(dt)
        x = F @ self.kf.x
        P = F @ self.kf.P @ F.T + (self._Q(dt) if dt > 0 else 0.0)
        return Estimate(
            max(t_s, self.t_s),
            (float(x[0]), float(x[1]), float(x[2])),
            (float(x[3]), float(x[4]), float(x[5])),
            np.asarray(P),
        )

    @property
    def estimate(self) -> Estimate:
        return self.predict_at(self.t_s)


# a distance reading this much older than the frame no longer says where the camera was
RANGE_MAX_AGE_S = 0.25


def camera_down_m(est_down_m: float, rng: RangeSample | None, t_s: float) -> tuple[float, bool]:
    """The camera's down coordinate for projecting a frame taken at `t_s` to the ground:
    minus the downward distance sensor's height above the ground where a valid reading is at
    most `RANGE_MAX_AGE_S` from the frame, else the state estimate's down; and whether the
    sensor gave it. The map is of flat ground under the vehicle, so what the projection
    needs is the height above that ground: PX4's altitude estimate on SIH was 0.6 m off it
    in 2 of 6 paper flights (GNSS height noise at alignment), which put ground points 16 %
    too far and a stop sign 2.5 m past where it stood."""
    if rng is not None and rng.valid and abs(t_s - rng.t_s) <= RANGE_MAX_AGE_S:
        return -rng.distance_m, True
    return est_down_m, False
