"""STL benchmark: offline and online robustness of the paper's rules against rtamt.

`safenav bench stl [--json]`. Rules R1-R4.2 come from the rules file (normal mode), traces
are synthetic flights at dt = 0.1 s. The references run in the same process on the same
traces: rtamt's discrete-time offline monitor on the same formulas, and rtamt's online
monitor on hand-pastified formulas (rtamt's online monitors accept past-time formulas only).
"""

from __future__ import annotations

import gc
import platform
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.rules import load_rules
from agent.stl import OnlineMonitor, parse, robustness

DT = 0.1
RULES = ("R1", "R2", "R3", "R4.1", "R4.2")
# rtamt online needs past-time formulas: each rule checked `horizon` seconds late.
PASTIFIED = {
    "R1": "historically(speed_kph < 5)",
    "R2": "historically(dist_o_m >= 1)",
    "R3": "historically((once[5,5](sidewalk > 0.5)) implies (once[0,5](not(sidewalk > 0.5))))",
    "R4.1": "historically((once[5,5](stop_obs > 0.5)) implies "
    "((once[0,5](speed_kph < 2)) and (once[0,5](speed_kph < 0.2))))",
    "R4.2": "historically((once[3,3](at_stop > 0.5)) implies (historically[0,3](speed_kph < 0.2)))",
}


def synthetic_trace(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """A plausible flight: speed random walk, obstacle distance, runs of sidewalk and stops."""
    rng = np.random.default_rng(seed)
    speed = np.clip(np.cumsum(rng.normal(0, 0.15, n)) % 6.0, 0, 6)
    dist = np.abs(3 + np.cumsum(rng.normal(0, 0.05, n)) % 8)

    def runs(p_on: float, p_off: float) -> np.ndarray:
        flips = rng.random(n)
        out = np.zeros(n)
        on = False
        for k in range(n):
            on = (flips[k] > p_off) if on else (flips[k] < p_on)
            out[k] = 0.9 if on else 0.1
        return out

    return {
        "speed_kph": speed,
        "dist_o_m": dist,
        "sidewalk": runs(0.01, 0.02),
        "stop_obs": runs(0.002, 0.05),
        "at_stop": runs(0.001, 0.05),
    }


def _best_of(fn: Callable[[], Any], repeat: int) -> float:
    """Best of `repeat` calls with the garbage collector off, as `timeit` does (a collection
    before *each* call evicts the caches and made a 60 us call read 250 us here)."""
    best = float("inf")
    gc.collect()
    gc.disable()
    try:
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
    finally:
        gc.enable()
    return best


def _offline_time(phi: Any, trace: dict[str, np.ndarray], repeat: int = 15) -> float:
    return _best_of(lambda: robustness(phi, trace, DT), repeat)


def _to_stlrom(f: Any, horizon_s: float) -> str:
    """Our syntax tree in stlrom's (Breach's) syntax; unbounded windows end at the trace."""
    from agent.stl import Always, And, Eventually, Implies, Not, Or, Pred

    def iv(lo: float, hi: float) -> str:
        return f"[{lo:g}, {min(hi, horizon_s):g}]"

    if isinstance(f, Pred):
        ((name, _),) = f.terms
        return f"({name}[t] {f.op} {f.threshold:g})"
    if isinstance(f, Not):
        return f"(not {_to_stlrom(f.arg, horizon_s)})"
    if isinstance(f, (And, Or, Implies)):
        op = {And: "and", Or: "or", Implies: "=>"}[type(f)]
        return f"({_to_stlrom(f.left, horizon_s)} {op} {_to_stlrom(f.right, horizon_s)})"
    if isinstance(f, (Always, Eventually)):
        kw = "alw_" if isinstance(f, Always) else "ev_"
        return f"({kw}{iv(f.lo, f.hi)} {_to_stlrom(f.arg, horizon_s)})"
    raise ValueError(f"no stlrom form for {f}")


def _stlrom_offline(phi: Any, trace: dict[str, np.ndarray]) -> float | None:
    """stlrom's robustness computation time per sample (samples added beforehand), or None
    when stlrom is not installed (it builds from source: needs bison and flex)."""
    try:
        import stlrom
    except ImportError:
        return None
    from agent.stl import signals_of

    names = sorted(signals_of(phi))
    n = len(trace[names[0]])
    d = stlrom.STLDriver()
    d.parse_string(f"signal {', '.join(names)}\nphi := {_to_stlrom(phi, n * DT)}\n")
    cols = [trace[k] for k in names]
    for k in range(n):
        d.add_sample([k * DT, *(float(c[k]) for c in cols)])
    mon = d.get_monitor("phi")
    return _best_of(mon.eval_rob, 3) / n * 1e6


def _rtamt_offline(text: str, trace: dict[str, np.ndarray]) -> Callable[[], Any]:
    import rtamt

    spec = rtamt.StlDiscreteTimeSpecification()
    for s in trace:
        spec.declare_var(s, "float")
    spec.set_sampling_period(100, "ms", 0.1)
    spec.spec = _to_rtamt(text)
    spec.parse()
    n = len(trace["speed_kph"])
    data = {
        "time": [round(k * DT, 10) for k in range(n)],
        **{k: v.tolist() for k, v in trace.items()},
    }
    return lambda: spec.evaluate(data)


def _to_rtamt(text: str) -> str:
    out = text.replace("G[0,inf]", "always").replace("G[", "always[").replace("F[", "eventually[")
    out = out.replace("!", "not ").replace("&", "and").replace("->", "implies")
    for s in ("sidewalk", "stop_obs", "at_stop"):
        out = out.replace(f"{s} > 0.5", f"({s} > 0.5)")
    return out


def _online_ours(phi: Any, samples: list[dict[str, float]]) -> np.ndarray:
    mon = OnlineMonitor(phi, DT)
    update = mon.update
    clock = time.perf_counter_ns
    out = np.empty(len(samples))
    for k, s in enumerate(samples):
        t0 = clock()
        update(s)
        out[k] = clock() - t0
    return out / 1000.0


def _online_rtamt(text: str, samples: list[dict[str, float]]) -> np.ndarray:
    import rtamt

    spec = rtamt.StlDiscreteTimeSpecification()
    for s in samples[0]:
        spec.declare_var(s, "float")
    spec.set_sampling_period(100, "ms", 0.1)
    spec.spec = text
    spec.parse()
    names = list(samples[0])
    clock = time.perf_counter_ns
    out = np.empty(len(samples))
    for k, sample in enumerate(samples):
        values = [(n, sample[n]) for n in names]
        t0 = clock()
        spec.update(k * DT, values)
        out[k] = clock() - t0
    return out / 1000.0


@dataclass
class RuleResult:
    rule: str
    formula: str
    n: int
    offline_us_per_sample: float
    rtamt_offline_us_per_sample: float | None
    offline_speedup: float | None
    stlrom_offline_us_per_sample: float | None
    online_p50_us: float
    online_p99_us: float
    rtamt_online_p50_us: float | None
    online_speedup: float | None


def run(
    rules_file: Path,
    sizes: tuple[int, ...] = (10_000, 100_000),
    online_n: int = 20_000,
    rtamt_online_n: int = 5_000,
    with_rtamt: bool = True,
) -> dict[str, Any]:
    warnings.simplefilter("ignore")
    mode = load_rules(rules_file).modes["normal"]
    formulas = {s.rule_id: s.formula for s in mode.specs if s.rule_id in RULES}
    results: list[RuleResult] = []
    for n in sizes:
        trace = synthetic_trace(n)
        samples = [{k: float(v[i]) for k, v in trace.items()} for i in range(min(n, online_n))]
        for rid in RULES:
            phi = formulas[rid]
            ours = _offline_time(phi, trace) / n * 1e6
            ref = None
            if with_rtamt:
                ref_fn = _rtamt_offline(str(phi), trace)
                ref = _best_of(ref_fn, 1) / n * 1e6
            rom = _stlrom_offline(phi, trace) if with_rtamt else None
            lat = _online_ours(phi, samples)
            ref_on = None
            if with_rtamt:
                ref_on = float(np.median(_online_rtamt(PASTIFIED[rid], samples[:rtamt_online_n])))
            p50 = float(np.median(lat))
            results.append(
                RuleResult(
                    rid,
                    str(phi),
                    n,
                    ours,
                    ref,
                    (ref / ours) if ref else None,
                    rom,
                    p50,
                    float(np.percentile(lat, 99)),
                    ref_on,
                    (ref_on / p50) if ref_on else None,
                )
            )
    scaling = window_scaling(sizes[-1], min(online_n, sizes[-1]))
    short = synthetic_trace(10, seed=3)
    return {
        # the fixed cost of one offline call (10 samples: almost nothing but overhead)
        "offline_call_us_at_10_samples": {
            rid: _offline_time(formulas[rid], short, 200) * 1e6 for rid in RULES
        },
        "per_estimate_50hz": per_estimate(rules_file, min(online_n, 20_000)),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "python": platform.python_version(),
        "dt_s": DT,
        "rules": [asdict(r) for r in results],
        "window_scaling": scaling,
    }


def per_estimate(rules_file: Path, n: int, rate_hz: float = 50.0) -> dict[str, Any]:
    """Every rule of each mode monitored on every estimate at `rate_hz` (dt = 1/rate, so
    the windows are 5x as many samples as at 0.1 s): the cost of one estimate for the whole
    mode, p50/p99/max, and the share of one core that monitoring at that rate takes."""
    rules = load_rules(rules_file)
    dt = 1.0 / rate_hz
    trace = synthetic_trace(n, seed=2)
    samples = [{k: float(v[i]) for k, v in trace.items()} for i in range(n)]
    out: dict[str, Any] = {}
    for name, mode in rules.modes.items():
        specs = (*mode.specs, *mode.soft)
        mons = [OnlineMonitor(s.formula, dt, rules.signal_ranges) for s in specs]
        updates = [m.update for m in mons]
        clock = time.perf_counter_ns
        lat = np.empty(n)
        for k, sample in enumerate(samples):
            t0 = clock()
            for u in updates:
                u(sample)
            lat[k] = clock() - t0
        us = lat / 1000.0
        p50 = float(np.median(us))
        out[name] = {
            "rules": len(mons),
            "p50_us": p50,
            "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()),
            "core_share_at_rate": p50 * rate_hz / 1e6,
        }
    return out


def window_scaling(n: int, online_n: int) -> dict[str, float]:
    """The sidewalk rule with F[0,5] against F[0,500]: cost must not grow with the window."""
    trace = synthetic_trace(n, seed=1)
    samples = [{"sidewalk": float(v)} for v in trace["sidewalk"][:online_n]]
    out: dict[str, float] = {}
    for w in (5, 500):
        phi = parse(f"G[0,inf](sidewalk -> F[0,{w}](!sidewalk))")
        out[f"offline_us_F{w}"] = _offline_time(phi, {"sidewalk": trace["sidewalk"]}) / n * 1e6
        out[f"online_p50_us_F{w}"] = float(np.median(_online_ours(phi, samples)))
    out["offline_ratio"] = out["offline_us_F500"] / out["offline_us_F5"]
    out["online_ratio"] = out["online_p50_us_F500"] / out["online_p50_us_F5"]
    return out


def table(res: dict[str, Any]) -> str:
    lines = [
        f"STL benchmark, dt={res['dt_s']} s, {res['machine']}, Python {res['python']}",
        f"{'rule':6} {'n':>7} {'offline us/s':>13} {'rtamt us/s':>11} {'x':>7} {'stlrom':>7} "
        f"{'online p50':>11} {'p99':>7} {'rtamt p50':>10} {'x':>6}",
    ]
    for r in res["rules"]:

        def f(x: float | None, fmt: str) -> str:
            return format(x, fmt) if x is not None else "-"

        lines.append(
            f"{r['rule']:6} {r['n']:>7} {r['offline_us_per_sample']:>13.4f} "
            f"{f(r['rtamt_offline_us_per_sample'], '>11.3f')} {f(r['offline_speedup'], '>7.0f')} "
            f"{f(r['stlrom_offline_us_per_sample'], '>7.3f')} "
            f"{r['online_p50_us']:>11.2f} {r['online_p99_us']:>7.2f} "
            f"{f(r['rtamt_online_p50_us'], '>10.2f')} {f(r['online_speedup'], '>6.0f')}"
        )
    calls = res.get("offline_call_us_at_10_samples", {})
    if calls:
        lines.append(
            "offline call at 10 samples (fixed overhead): "
            + ", ".join(f"{k} {v:.1f} us" for k, v in calls.items())
        )
    for mode, r in res.get("per_estimate_50hz", {}).items():
        lines.append(
            f"all {r['rules']} rules of {mode} per estimate at 50 Hz: p50 {r['p50_us']:.1f} us, "
            f"p99 {r['p99_us']:.1f} us, max {r['max_us']:.0f} us "
            f"({100 * r['core_share_at_rate']:.3f} % of a core)"
        )
    w = res["window_scaling"]
    lines.append(
        f"window scaling (R3 F[0,500] / F[0,5]): offline {w['offline_ratio']:.2f}x, "
        f"online {w['online_ratio']:.2f}x"
    )
    return "\n".join(lines)
