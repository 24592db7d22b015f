"""The ONE place STL signals come from: (position, velocity) samples and a map view become
the signals the rules file declares (`speed_kph`, `dist_o_m`, the label probabilities such as
`sidewalk` and `grass`, `stop_obs`, `at_stop`). Planning feeds it a planned trajectory, flight
feeds it the state estimate, T&E feeds it the ground truth: the same code, so a rule means
the same thing everywhere.

Unseen cells: by default a label signal at a cell the camera has not seen reads as the last
seen value along the same trace (a map view that knows what was seen has `seen(north,
east)`), so a route that enters a sidewalk whose far edge is not seen yet stays on the
sidewalk until a seen cell says otherwise. Planning screens routes on the optimistic reading
(`OPTIMISTIC`: unseen is nothing in particular) and uses this one for what it is about to
commit to (`planning.screening.commit_problems`).

Stop signs: `stop_obs` is 1 while a stop sign not yet served is within `approach_m` and not
behind the vehicle; `at_stop` is 1 at the sample where the vehicle has stopped within
`at_stop_m` of such a sign, which serves it (so rule 4.2 asks for the pause after arriving,
and leaving the sign afterwards is no violation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .planning.trajectory import Trajectory

KPH_PER_M_S = 3.6
SIGNAL_NAMES = ("speed_kph", "dist_o_m", "sidewalk", "grass", "stop_obs", "at_stop")
MAX_DIST_O_M = 1e4  # the rules file's range for dist_o_m: "no obstacle seen" reads as this


class MapView(Protocol):
    """What the signals read from a map: believed (cost map + semantic grid) or true (scene)."""

    def dist_o_m(self, north_m: float, east_m: float) -> float: ...
    def label_probability(self, label: str, north_m: float, east_m: float) -> float: ...
    @property
    def stop_signs(self) -> Sequence[tuple[float, float]]: ...


@dataclass(frozen=True)
class SignalParams:
    labels: tuple[str, ...] = ("sidewalk", "grass")  # label signals to derive
    approach_m: float = 3.0
    at_stop_m: float = 1.0
    stopped_kph: float = 0.2  # the rules file's `stopped` (`ModeRules.stopped_kph`)
    # under this speed the heading means nothing: a sign beside or behind a vehicle that
    # has (nearly) stopped still counts as ahead
    turning_kph: float = 1.0
    # an unseen cell reads as the last seen label along the trace (False: as the map's
    # prior, i.e. as nothing in particular: the optimistic reading)
    hold_unseen: bool = True


OPTIMISTIC = SignalParams(hold_unseen=False)


def params_for(stopped_kph: float, optimistic: bool = False) -> SignalParams:
    """The signal settings of a rules file's modes (`ModeRules.stopped_kph`); `optimistic`:
    unseen cells read as the map's prior (planning's reading)."""
    return SignalParams(stopped_kph=stopped_kph, hold_unseen=not optimistic)


class SignalDeriver:
    """Stateful over one run (which stop signs were served, by position, so the view may be
    replaced as the map grows): call `step` in time order."""

    def __init__(self, view: MapView, params: SignalParams | None = None) -> None:
        self.view = view
        self.p = params or SignalParams()
        self.served: list[tuple[float, float]] = []
        self._last: dict[str, float] = {}  # each label's value at the last seen cell

    def serve(self, sign_ne_m: tuple[float, float]) -> None:
        """Count the sign at `sign_ne_m` served: the vehicle held a planned pause for it,
        even where the sign's mapped position has since moved out of `at_stop_m` of where
        it paused (then the belief's `at_stop` never fired, and a later route stopped for
        the same sign again, behind the vehicle)."""
        if not self._is_served(*sign_ne_m):
            self.served.append((float(sign_ne_m[0]), float(sign_ne_m[1])))

    def _is_served(self, sn: float, se: float) -> bool:
        r = 1.5 * self.p.at_stop_m
        return any(math.hypot(sn - a, se - b) <= r for a, b in self.served)

    def step(
        self, north_m: float, east_m: float, north_m_s: float, east_m_s: float
    ) -> dict[str, float]:
        speed_kph = math.hypot(north_m_s, east_m_s) * KPH_PER_M_S
        out = {
            "speed_kph": speed_kph,
            "dist_o_m": min(float(self.view.dist_o_m(north_m, east_m)), MAX_DIST_O_M),
        }
        seen_at = getattr(self.view, "seen", None)  # the view is replaced as the map grows
        seen = seen_at is None or not self.p.hold_unseen or seen_at(north_m, east_m)
        for lab in self.p.labels:
            if seen or lab not in self._last:
                out[lab] = float(self.view.label_probability(lab, north_m, east_m))
                if seen:
                    self._last[lab] = out[lab]
            else:
                out[lab] = self._last[lab]
        stop_obs = at_stop = 0.0
        for sn, se in self.view.stop_signs:
            if self._is_served(sn, se):
                continue
            d = math.hypot(sn - north_m, se - east_m)
            ahead = (sn - north_m) * north_m_s + (se - east_m) * east_m_s >= 0
            if d <= self.p.approach_m and (ahead or speed_kph < self.p.turning_kph):
                stop_obs = 1.0
            if d <= self.p.at_stop_m and speed_kph < self.p.stopped_kph:
                at_stop = 1.0
                self.served.append((sn, se))
        out["stop_obs"] = stop_obs
        out["at_stop"] = at_stop
        return out


def signals_along(
    traj: Trajectory, view: MapView, params: SignalParams | None = None
) -> dict[str, np.ndarray]:
    """The signals at every sample of a planned trajectory: the same values as stepping a
    `SignalDeriver` along it, read for all samples at once where the view can (a view with
    `dist_o_m_many`, `label_probability_many` and, where it has `seen`, `seen_many`)."""
    if not hasattr(view, "dist_o_m_many"):
        d = SignalDeriver(view, params)
        rows = [
            d.step(float(p[0]), float(p[1]), float(v[0]), float(v[1]))
            for p, v in zip(traj.pos_ne_m, traj.vel_ne_m_s, strict=True)
        ]
        return {k: np.array([r[k] for r in rows]) for k in (rows[0] if rows else {})}
    p = params or SignalParams()
    pos, vel = np.asarray(traj.pos_ne_m, float), np.asarray(traj.vel_ne_m_s, float)
    if not len(pos):
        return {}
    n, e = pos[:, 0], pos[:, 1]
    many: Any = view
    # math.hypot as the deriver's (numpy's differs in the last bit)
    speed = np.array([math.hypot(a, b) for a, b in vel.tolist()]) * KPH_PER_M_S
    out = {"speed_kph": speed, "dist_o_m": np.minimum(many.dist_o_m_many(n, e), MAX_DIST_O_M)}
    seen = many.seen_many(n, e) if p.hold_unseen and hasattr(view, "seen") else None
    for lab in p.labels:
        val = np.asarray(many.label_probability_many(lab, n, e), float)
        out[lab] = val if seen is None else _held(val, seen)
    out["stop_obs"], out["at_stop"] = _stop_signals(pos, vel, speed, view.stop_signs, p)
    return out


def _held(val: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Each unseen sample reads the last seen one before it (its own value before any)."""
    idx = np.maximum.accumulate(np.where(seen, np.arange(len(val)), -1))
    return np.where(seen | (idx < 0), val, val[np.maximum(idx, 0)])


def _stop_signals(
    pos: np.ndarray,
    vel: np.ndarray,
    speed_kph: np.ndarray,
    signs: Sequence[tuple[float, float]],
    p: SignalParams,
) -> tuple[np.ndarray, np.ndarray]:
    """`stop_obs` and `at_stop` as `SignalDeriver.step` derives them, sample by sample (a
    sign is served where the vehicle stops at it), over the samples near a sign only."""
    k_n = len(pos)
    stop_obs, at_stop = np.zeros(k_n), np.zeros(k_n)
    if not len(signs):
        return stop_obs, at_stop
    s = np.asarray(signs, float)
    d = np.hypot(s[None, :, 0] - pos[:, None, 0], s[None, :, 1] - pos[:, None, 1])
    near = np.flatnonzero((d <= max(p.approach_m, p.at_stop_m)).any(axis=1))
    served: list[tuple[float, float]] = []
    r = 1.5 * p.at_stop_m
    for k in near.tolist():
        for q, (sn, se) in enumerate(signs):
            if any(math.hypot(sn - a, se - b) <= r for a, b in served):
                continue
            dk = float(d[k, q])
            ahead = (sn - pos[k, 0]) * vel[k, 0] + (se - pos[k, 1]) * vel[k, 1] >= 0
            if dk <= p.approach_m and (ahead or speed_kph[k] < p.turning_kph):
                stop_obs[k] = 1.0
            if dk <= p.at_stop_m and speed_kph[k] < p.stopped_kph:
                at_stop[k] = 1.0
                served.append((sn, se))
    return stop_obs, at_stop


def held_labels(
    traj: Trajectory, view: MapView, sig: dict[str, np.ndarray], params: SignalParams | None = None
) -> dict[str, np.ndarray]:
    """`sig` (the optimistic signals of `traj`) with its label columns read the pessimistic
    way: an unseen cell continues the last seen label. Only labels differ between the two
    readings, so the distance lookups, the dearest part, are not repeated."""
    p = params or SignalParams()
    seen_at = getattr(view, "seen", None)
    if seen_at is None:
        return sig
    out = dict(sig)
    many = getattr(view, "seen_many", None)
    for lab in p.labels:
        if lab not in sig:
            continue
        col = np.asarray(sig[lab], float).copy()
        # `sig` may start later than the trajectory (a route that starts by leaving the
        # buffer is judged from when it is out): its samples are the trajectory's last ones
        pos = traj.pos_ne_m[len(traj.pos_ne_m) - len(col) :]
        if many is not None:
            out[lab] = _held(col, np.asarray(many(pos[:, 0], pos[:, 1]), bool))
            continue
        last: float | None = None
        for k, (n, e) in enumerate(pos):
            if seen_at(float(n), float(e)):
                last = float(col[k])
            elif last is not None:
                col[k] = last
        out[lab] = col
    return out
