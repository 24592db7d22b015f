"""Fault sets for campaigns: named lists of scenario faults (a YAML file, or the built-in
matrix of every fault kind at several times relative to the battery trigger).

A fault-set file maps names to fault lists, each fault as in a scenario's `faults:`:

    camera_at_trigger:
      - {kind: camera_dropout, start_s: 28, duration_s: 5}
    telemetry_in_camera_hold:
      - {kind: camera_dropout, start_s: 12, duration_s: 10}
      - {kind: telemetry_dropout, start_s: 15, duration_s: 4}
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..yamlio import FileError, load_yaml

# kind -> (duration_s, magnitude): each long enough to matter, short enough to recover from
KINDS: dict[str, tuple[float, float]] = {
    "camera_dropout": (5.0, 0.0),
    "telemetry_dropout": (3.0, 0.0),
    "link_loss": (3.0, 0.0),
    "nan_telemetry": (2.0, 0.0),
    "battery_noise": (20.0, 1.5),  # std, percent
    "gust": (10.0, 1.5),  # m/s
    "gps_noise": (15.0, 0.5),  # std, m
    "perception_crash": (4.0, 0.0),
}
OFFSETS_S = (-6.0, -2.0, 0.0, 2.0, 6.0)  # relative to the battery trigger


class FaultSetError(FileError):
    """A fault-set file that cannot be used."""


def matrix(trigger_s: float) -> dict[str, list[dict[str, Any]]]:
    """Every kind at every offset from `trigger_s` (the scenario's nominal battery trigger),
    plus coinciding pairs: 8 kinds x 5 offsets + 4 combinations = 44 sets."""
    sets: dict[str, list[dict[str, Any]]] = {}
    for kind, (dur, mag) in KINDS.items():
        for off in OFFSETS_S:
            start = max(0.0, trigger_s + off)
            sets[f"{kind}@{off:+g}s"] = [
                {"kind": kind, "start_s": start, "duration_s": dur, "magnitude": mag}
            ]
    t = trigger_s
    sets["camera+telemetry@-4s"] = [
        {"kind": "camera_dropout", "start_s": t - 4, "duration_s": 8.0},
        {"kind": "telemetry_dropout", "start_s": t - 2, "duration_s": 3.0},
    ]
    sets["perception+battery_noise@0s"] = [
        {"kind": "perception_crash", "start_s": t - 1, "duration_s": 4.0},
        {"kind": "battery_noise", "start_s": t - 10, "duration_s": 20.0, "magnitude": 1.5},
    ]
    sets["gust+gps@0s"] = [
        {"kind": "gust", "start_s": t - 5, "duration_s": 10.0, "magnitude": 1.5},
        {"kind": "gps_noise", "start_s": t - 5, "duration_s": 10.0, "magnitude": 0.5},
    ]
    sets["link_loss+camera@+2s"] = [
        {"kind": "link_loss", "start_s": t + 2, "duration_s": 3.0},
        {"kind": "camera_dropout", "start_s": t + 1, "duration_s": 5.0},
    ]
    return sets


def load_fault_sets(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """A fault-set file, each fault validated as a scenario fault (raises FaultSetError)."""
    from pydantic import ValidationError

    from sitl.scenario import FaultSpec

    data, marks = load_yaml(path, FaultSetError)
    if not isinstance(data, dict) or not data:
        raise FaultSetError(path, marks.line(()), "", "expected a mapping: name -> list of faults")
    out: dict[str, list[dict[str, Any]]] = {}
    for name, faults in data.items():
        if not isinstance(faults, list):
            raise FaultSetError(path, marks.line((name,)), str(name), "expected a list of faults")
        checked = []
        for i, f in enumerate(faults):
            try:
                checked.append(FaultSpec.model_validate(f).model_dump())
            except ValidationError as e:
                err = e.errors()[0]
                loc = ".".join(str(x) for x in err["loc"])
                raise FaultSetError(
                    path, marks.line((name, i)), f"{name}[{i}].{loc}", err["msg"]
                ) from None
        out[str(name)] = checked
    return out
