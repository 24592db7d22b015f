"""Time parameterisation: a path becomes a trajectory the controller can track.

Speeds stay under the cap and under a corner limit at each turn, accelerations under the
limit (forward/backward passes over arc length), the trajectory starts and ends at rest,
and it comes to a full stop for the given duration at each stop point (rule 4.2),
decelerating into it (rule 4.1). Near a stop sign a stop's approach never speeds up again
once slow, except to a creep well under `stopped` (`Creep`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """Samples every `dt_s`: time from start, horizontal position and velocity (NED)."""

    t_s: np.ndarray  # (k,)
    pos_ne_m: np.ndarray  # (k, 2)
    vel_ne_m_s: np.ndarray  # (k, 2)
    down_m: float  # altitude to hold (NED down, negative above home)
    stops: tuple[tuple[float, float], ...] = ()  # (t_start, t_end) of each full stop
    # (t_start, t_end, creep m/s): each stop's approach within the zone of its sign and its
    # pause (`Creep`); the tracker's whole command, feedback included, stays under the
    # larger of the creep and the reference's speed there
    creep: tuple[tuple[float, float, float], ...] = ()
    # each pause next to a sign (`Creep`): what the pilot guards once it is over, whatever
    # route flies next (`control.DepartureGuard`)
    departures: tuple[Departure, ...] = ()

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if len(self.t_s) else 0.0

    @property
    def end_ne_m(self) -> np.ndarray:
        return np.asarray(self.pos_ne_m[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference position and velocity at time t (clamped to the ends)."""
        t = min(max(t, 0.0), self.duration_s)
        pos = np.array([np.interp(t, self.t_s, self.pos_ne_m[:, i]) for i in range(2)])
        vel = np.array([np.interp(t, self.t_s, self.vel_ne_m_s[:, i]) for i in range(2)])
        return pos, vel

    @property
    def speed_m_s(self) -> np.ndarray:
        return np.hypot(self.vel_ne_m_s[:, 0], self.vel_ne_m_s[:, 1])

    def creep_m_s(self, t: float) -> float | None:
        """The creep at time t: in a stop's approach next to a sign and its pause, the
        tracker's command stays under the larger of it and the reference's speed (None
        elsewhere)."""
        return next((c for a, b, c in self.creep if a <= t <= b), None)


@dataclass(frozen=True)
class Departure:
    """A pause next to a stop sign, as the pilot guards the departure from it: from the
    pause's end `t_s`, the command stays under `speed_m_s` while the truth could first be
    reaching the sign's `ring_m` ring (true offsets up to `error_m` from the believed one)
    and for `hold_s` after (rule 4.2's pause, and a margin)."""

    t_s: float
    sign_ne_m: tuple[float, float]
    ring_m: float
    error_m: float
    hold_s: float
    speed_m_s: float


@dataclass(frozen=True)
class Creep:
    """How a stop next to a stop sign is approached. Rule 4.2's pause starts at the first
    sample the vehicle is within 1 m of the sign under `stopped`: an approach that is slow
    there and then speeds up breaks it. On PX4 (`stopped` 1.5 km/h):
    - a replan 1.1 m from the sign with the vehicle passing at 3 km/h made a 0.7 m hop to
      the new stop point; PX4 lags, so it crossed the 1 m ring at 1.26 km/h while still
      speeding up, and reached 1.56 km/h (a CI flight);
    - a vehicle that overshot its stop was pulled back by the tracker's feedback (up to
      0.6 m/s), its truth at 2.1 km/h after its pause had started;
    - in low battery (3 km/h) the route speed is 1.76 km/h and PX4's truth 1.3 km/h: the
      vehicle cruised into the ring "stopped" and flew on at up to 1.86 km/h;
    - PX4's estimate drifts in a pause: the truth reached the ring 1 s before the pause's
      end, and the vehicle moved off at 2 km/h.
    So within `zone_m` of the sign, before its stop, the planned speed never rises again
    once it fell, and once under `slow_m_s` (too close to `stopped` for PX4's true speed to
    stay on one side of it) it is a creep, `speed_m_s` (a third of `stopped`); the first
    `depart_m` after the stop is a creep too, and longer where the truth could first reach
    the ring only after the stop: the vehicle's true offset from the mapped sign is its
    believed offset give or take `error_m` (the mapped sign's error plus the estimate's), so
    the departure creeps up to the last point where, for some offset the stop point leaves
    outside the `ring_m` ring, the truth could enter it, and `depart_m` beyond (a real-PX4
    flight stopped 1.08 m from the true sign, departed past it at 0.86 m, creeping into the
    ring, then sped up: R4.2 broken). From the zone's edge to the end of the departure's
    creep the tracker's whole command stays under the larger of the reference's speed and
    `speed_m_s`."""

    signs_ne_m: tuple[tuple[float, float], ...]
    zone_m: float
    speed_m_s: float
    slow_m_s: float
    depart_m: float = 0.0
    ring_m: float = 1.0  # rule 4.2's "at the stop" distance (`SignalParams.at_stop_m`)
    error_m: float = 0.0  # how far the truth may be from the believed offset to the sign


def parameterise(
    path_ne_m: np.ndarray,
    speed_m_s: float,
    accel_m_s2: float,
    down_m: float,
    dt_s: float = 0.1,
    stops: tuple[tuple[int, float], ...] = (),
    ds_m: float = 0.02,
    initial_speed_m_s: float = 0.0,
    creep: Creep | None = None,
) -> Trajectory:
    """`path_ne_m` (m, 2) waypoints; `stops` as (waypoint index, duration s);
    `initial_speed_m_s`: the speed along the path at its start (a replan in motion starts
    at the vehicle's speed instead of from rest; capped at `speed_m_s`); `creep`: how the
    stops next to stop signs are approached."""
    path = np.asarray(path_ne_m, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 1:
        raise ValueError(f"path must be (m, 2) waypoints, got shape {path.shape}")
    if not np.isfinite(path).all():
        raise ValueError("path contains non-finite waypoints")
    if not (speed_m_s > 0 and accel_m_s2 > 0 and dt_s > 0):
        raise ValueError("speed, acceleration and dt must be positive")
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    index_map = np.cumsum(keep) - 1
    path = path[keep]
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    length = float(cum[-1])
    stop_s = {float(cum[index_map[i]]): d for i, d in stops}
    if length < 1e-9:
        dwell = sum(stop_s.values())
        t = np.arange(0.0, dwell + dt_s / 2, dt_s) if dwell > 0 else np.zeros(1)
        return Trajectory(
            t,
            np.repeat(path[:1], len(t), 0),
            np.zeros((len(t), 2)),
            down_m,
            ((0.0, dwell),) if dwell > 0 else (),
        )
    n = max(2, int(np.ceil(length / ds_m)) + 1)
    s = np.linspace(0.0, length, n)
    for ss in stop_s:  # exact samples at the stop points
        s = np.union1d(s, [ss])
    corners = corner_speeds(path, speed_m_s)
    s = np.union1d(s, cum[1:-1])  # exact samples at the corners
    vmax = np.full(len(s), speed_m_s)
    for k, vc in enumerate(corners, start=1):
        vmax[int(np.argmin(np.abs(s - cum[k])))] = vc
    vmax[0] = min(max(0.0, initial_speed_m_s), speed_m_s)
    vmax[-1] = 0.0
    stop_idx = {int(np.argmin(np.abs(s - ss))): d for ss, d in stop_s.items()}
    for i in stop_idx:
        vmax[i] = 0.0
    v = _accel_limited(s, vmax, accel_m_s2)
    capped: dict[int, tuple[int, int]] = {}  # stop sample -> its capped command's arc samples
    if creep is not None and stop_idx:
        pos_s = np.column_stack([np.interp(s, cum, path[:, i]) for i in range(2)])
        capped = _approach_caps(s, v, vmax, pos_s, sorted(stop_idx), creep)
        v = _accel_limited(s, vmax, accel_m_s2)
    # time at each arc-length sample; dwell inserted at the stop samples
    ds = np.diff(s)
    vm = v[:-1] + v[1:]
    dt_seg = np.where(vm > 0, 2 * ds / np.maximum(vm, 1e-12), 0.0)
    t_arc = np.concatenate([[0.0], np.cumsum(dt_seg)])
    windows = []
    offset = np.zeros(len(s))
    for i, d in sorted(stop_idx.items()):
        windows.append((float(t_arc[i] + offset[i]), float(t_arc[i] + offset[i] + d)))
        offset[i + 1 :] += d
    cap = creep.speed_m_s if creep is not None else 0.0
    end = {i: t_arc[i] + offset[i] + d for i, d in stop_idx.items()}  # each pause's end
    creeps = tuple(
        (float(t_arc[a] + offset[a]), float(max(end[i], t_arc[b] + offset[b])), cap)
        for i, (a, b) in sorted(capped.items())
    )
    departures: tuple[Departure, ...] = ()
    if creep is not None and capped:
        hold_s = creep.depart_m / creep.speed_m_s + HOLD_MARGIN_S
        departures = tuple(
            Departure(
                float(end[i]),
                _nearest_sign(creep, pos_s[i]),
                creep.ring_m,
                creep.error_m,
                hold_s,
                creep.speed_m_s,
            )
            for i in sorted(capped)
        )
    # each stop sample appears twice in time: arrival and departure
    times, arcs, speeds = [], [], []
    for i in range(len(s)):
        times.append(t_arc[i] + offset[i])
        arcs.append(s[i])
        speeds.append(v[i])
        if i in stop_idx:
            times.append(t_arc[i] + offset[i] + stop_idx[i])
            arcs.append(s[i])
            speeds.append(0.0)
    times_a, arcs_a, speeds_a = np.array(times), np.array(arcs), np.array(speeds)
    t_grid = np.arange(0.0, times_a[-1] + 1e-9, dt_s)
    if t_grid[-1] < times_a[-1] - 1e-9:
        t_grid = np.append(t_grid, times_a[-1])
    s_t = np.interp(t_grid, times_a, arcs_a)
    v_t = np.interp(t_grid, times_a, speeds_a)
    for a, b in windows:
        v_t[(t_grid >= a) & (t_grid <= b)] = 0.0
    pos = np.column_stack([np.interp(s_t, cum, path[:, i]) for i in range(2)])
    seg_i = np.clip(np.searchsorted(cum, s_t, side="right") - 1, 0, len(path) - 2)
    direction = path[seg_i + 1] - path[seg_i]
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
    vel = direction * v_t[:, None]
    return Trajectory(t_grid, pos, vel, down_m, tuple(windows), creeps, departures)


def _approach_caps(
    s: np.ndarray,
    v: np.ndarray,
    vmax: np.ndarray,
    pos_s: np.ndarray,
    stop_samples: list[int],
    creep: Creep,
) -> dict[int, tuple[int, int]]:
    """Lower `vmax` (in place) over each stop's approach within `creep.zone_m` of its sign
    (the sign nearest to the stop point) so that the profile `v` never rises again there,
    except up to the creep, and to the creep over the first `creep.depart_m` after it.
    Returns, for each stop next to a sign, the arc samples its capped command runs between
    (the approach's entry into the zone, the end of the departure's creep)."""
    window: dict[int, tuple[int, int]] = {}
    if not creep.signs_ne_m:
        return window
    bounds = [*stop_samples, len(s) - 1]
    prev = 0
    for n, i in enumerate(stop_samples):
        sign = np.array(_nearest_sign(creep, pos_s[i]))
        near = np.linalg.norm(pos_s[prev : i + 1] - sign, axis=1) <= creep.zone_m
        if near[-1]:
            far = np.flatnonzero(~near)
            j0 = prev + (int(far[-1]) + 1 if len(far) else 0)
            run = np.minimum.accumulate(v[j0 : i + 1])
            cap = np.where(run >= creep.slow_m_s, run, creep.speed_m_s)
            vmax[j0 : i + 1] = np.minimum(vmax[j0 : i + 1], cap)
            last = _last_entry_m(s, pos_s, i, bounds[n + 1], sign, creep)
            if last > s[i]:  # the pause and the margin the guard holds (`Departure.hold_s`)
                last += creep.speed_m_s * HOLD_MARGIN_S
            j1 = min(int(np.searchsorted(s, last + creep.depart_m)), bounds[n + 1])
            vmax[i : j1 + 1] = np.minimum(vmax[i : j1 + 1], creep.speed_m_s)
            window[i] = (j0, j1)
        prev = i
    return window


ERROR_STEP_M = 0.1  # the grid of true offsets `missed_offsets` tries
# the departure's guard lasts the rule's pause and this much more: the truth's speed is
# sampled every 0.1 s and lags the command (`Departure.hold_s`)
HOLD_MARGIN_S = 0.5


def _nearest_sign(creep: Creep, ne_m: np.ndarray) -> tuple[float, float]:
    signs = np.asarray(creep.signs_ne_m, float).reshape(-1, 2)
    n, e = signs[int(np.argmin(np.linalg.norm(signs - ne_m, axis=1)))]
    return float(n), float(e)


def missed_offsets(
    sign_ne_m: np.ndarray, stop_ne_m: np.ndarray, ring_m: float, error_m: float
) -> np.ndarray:
    """Where the true sign may be, relative to the believed position, given that the truth
    was not inside its ring at the stop: the sign's positions on a grid within `error_m` of
    `sign_ne_m` not well inside the ring from `stop_ne_m` (by half the grid's spacing: a
    position between grid points counts as missed by its neighbours)."""
    g = np.arange(-error_m, error_m + 1e-9, ERROR_STEP_M)
    cn, ce = np.meshgrid(g, g, indexing="ij")
    c = np.column_stack([cn.ravel(), ce.ravel()])
    c = c[np.hypot(c[:, 0], c[:, 1]) <= error_m] + np.asarray(sign_ne_m, float)
    return c[np.hypot(*(np.asarray(stop_ne_m, float) - c).T) > ring_m - ERROR_STEP_M / 2]


def _last_entry_m(
    s: np.ndarray, pos_s: np.ndarray, i: int, end: int, sign: np.ndarray, creep: Creep
) -> float:
    """The arc length, from stop sample `i` up to sample `end`, of the last point where the
    truth could first come within `creep.ring_m` of the sign: for every true offset `c`
    (the sign at `sign + c` relative to the believed path, |c| <= `error_m`) that leaves
    the stop point outside the ring, the first departure sample inside it. `s[i]` where no
    offset enters it after the stop."""
    if creep.error_m <= 0 or end <= i:
        return float(s[i])
    c, ring = missed_offsets(sign, pos_s[i], creep.ring_m, creep.error_m), creep.ring_m
    dep = pos_s[i : end + 1]
    near = np.hypot(*(dep - sign).T) <= ring + creep.error_m
    if not near.any() or not len(c):
        return float(s[i])
    k = np.flatnonzero(near)
    d = np.hypot(dep[k, None, 0] - c[None, :, 0], dep[k, None, 1] - c[None, :, 1])
    inside = d <= ring
    enters = inside.any(axis=0)
    if not enters.any():
        return float(s[i])
    first = np.argmax(inside[:, enters], axis=0)  # each entering offset's first sample
    return float(s[i + k[int(first.max())]])


def corner_speeds(path: np.ndarray, speed_m_s: float, floor: float = 0.1) -> np.ndarray:
    """Speed allowed at each interior waypoint: `speed x (1 + cos(turn)) / 2` (full speed
    straight on, half at a right angle, `floor x speed` at a reversal). A vehicle that
    lags its reference overshoots a corner taken at full speed: a 90 degree jog to a stop
    sign at 1 m/s overshot 0.6 m and the stop came 5.2 s after the sign was in range (the
    rule allows 5)."""
    if len(path) < 3:
        return np.zeros(0)
    d = np.diff(path, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    cos_turn = np.clip((d[:-1] * d[1:]).sum(axis=1), -1.0, 1.0)
    return np.asarray(speed_m_s * np.maximum(floor, (1.0 + cos_turn) / 2.0))


def _accel_limited(s: np.ndarray, vmax: np.ndarray, a: float) -> np.ndarray:
    """Largest speed profile under vmax with |dv²/ds| <= 2a (forward then backward pass)."""
    v = vmax.copy()
    ds = np.diff(s)
    for i in range(1, len(s)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * a * ds[i - 1]))
    for i in range(len(s) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * a * ds[i]))
    return v


def stops_at_signs(
    path_ne_m: np.ndarray,
    signs_ne_m: list[tuple[float, float]],
    pause_s: float,
    approach_m: float = 3.0,
    stop_within_m: float = 0.5,
) -> tuple[np.ndarray, tuple[tuple[int, float], ...]]:
    """Insert, for each stop sign the path passes within `approach_m` of, a waypoint with a
    full stop of `pause_s` (rules 4.1 and 4.2): the path's closest point to the sign, pulled
    to `stop_within_m` of it when farther. Rule 4.2's pause starts when the vehicle is
    stopped within 1 m of the sign; a stop planned 1.0 m from the mapped sign (mapped up to
    0.3 m from the true one) counted as "at the stop" on the truth and not on the belief,
    and the vehicle moved on to get closer during the true pause."""
    path = [np.asarray(p, float) for p in np.asarray(path_ne_m, float)]
    inserts: list[tuple[int, float, np.ndarray]] = []
    for s in signs_ne_m:
        sv = np.asarray(s, float)
        best: tuple[float, int, float, np.ndarray] | None = None
        for k in range(len(path) - 1):
            a, b = path[k], path[k + 1]
            d = b - a
            t = float(np.clip((sv - a) @ d / max(float(d @ d), 1e-12), 0, 1))
            q = a + t * d
            dist = float(np.linalg.norm(sv - q))
            if best is None or dist < best[0]:
                best = (dist, k, t, q)
        if best is not None and best[0] <= approach_m:
            dist, k, t, q = best
            if dist > stop_within_m:  # a detour to the sign: a new waypoint mid-segment
                q = sv + (q - sv) * (stop_within_m / dist)
                t = min(max(t, 1e-6), 1 - 1e-6)
            inserts.append((k, t, q))
    out: list[np.ndarray] = []
    stops: list[tuple[int, float]] = []
    for k, p in enumerate(path):
        out.append(p)
        for _, t, q in sorted((x for x in inserts if x[0] == k), key=lambda x: x[1]):
            if 0 < t < 1:
                out.append(q)
                stops.append((len(out) - 1, pause_s))
            elif t == 0:
                stops.append((len(out) - 1, pause_s))
            else:  # path[k + 1], appended next
                stops.append((len(out), pause_s))
    return np.array(out), tuple(stops)
