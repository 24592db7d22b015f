"""Scenario files (config/scenarios/*.yaml): the world, start and goal, wind, battery, faults.

Validated like the rules file: every problem is a `ScenarioError` naming the file, the line
and the field (unknown label, start inside a tree, goal outside the world, ...).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from agent.yamlio import FileError, Loc, Marks, field_name, from_validation, load_yaml

NE = tuple[float, float]
Positive = Annotated[float, Field(gt=0)]
LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign")


class ScenarioError(FileError):
    """A scenario file that cannot be used."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class World(_Strict):
    size_ne_m: tuple[Positive, Positive]
    origin_ne_m: NE = (0.0, 0.0)  # south-west corner
    resolution_m: Annotated[float, Field(gt=0, le=1)] = 0.1


class Patch(_Strict):
    """A terrain patch: a strip (a thick segment), a rectangle or a disc."""

    label: str
    kind: Literal["strip", "rect", "disc"]
    from_ne_m: NE | None = None
    to_ne_m: NE | None = None
    width_m: Positive | None = None
    min_ne_m: NE | None = None
    max_ne_m: NE | None = None
    centre_ne_m: NE | None = None
    radius_m: Positive | None = None


class Terrain(_Strict):
    base: str = "grass"
    patches: list[Patch] = Field(default_factory=list)


class Tree(_Strict):
    ne_m: NE
    radius_m: Positive = 0.8


class RandomTrees(_Strict):
    count: Annotated[int, Field(ge=0, le=2000)]
    radius_m: tuple[Positive, Positive] = (0.5, 1.0)
    min_ne_m: NE
    max_ne_m: NE
    keep_clear_m: Annotated[float, Field(ge=0)] = 3.0  # around start, goal and stop signs


class StopSign(_Strict):
    ne_m: NE
    pause_s: Positive = 3.0


class Wind(_Strict):
    north_m_s: float = 0.0
    east_m_s: float = 0.0
    gust_m_s: Annotated[float, Field(ge=0)] = 0.0
    gust_period_s: Positive = 6.0


class Battery(_Strict):
    start_percent: Annotated[float, Field(gt=0, le=100)] = 100.0
    drain_factor: Positive = 1.0
    noise_percent: Annotated[float, Field(ge=0)] = 0.0


# faults on the agent's side of the link (camera, segmenter), not the vehicle's
AGENT_SIDE_FAULTS = ("camera_dropout", "perception_crash")


class FaultSpec(_Strict):
    kind: Literal[
        "telemetry_dropout",
        "link_loss",
        "nan_telemetry",
        "gps_noise",
        "gust",
        "battery_noise",
        "camera_dropout",
        "perception_crash",
    ]
    start_s: Annotated[float, Field(ge=0)]
    duration_s: Positive
    magnitude: float = 0.0


class Camera(_Strict):
    noise_std: Annotated[float, Field(ge=0)] = 3.0
    blur_px: Annotated[float, Field(ge=0)] = 0.0
    dropout_probability: Annotated[float, Field(ge=0, le=1)] = 0.0
    # raycast: the independent renderer (`sitl.raycast`: its own camera, materials, sun, tree
    # domes with height, stop signs on poles); warp: the flat top-down raster warped with the
    # agent's own camera model and painted in the agent's palette (fast, but it validates the
    # agent against itself: for unit tests and comparison only)
    renderer: Literal["raycast", "warp"] = "raycast"
    lens_k1: float = 0.0  # raycast: radial distortion
    lens_k2: float = 0.0
    motion_blur_s: Annotated[float, Field(ge=0, le=0.2)] = 0.0  # raycast: exposure time
    tree_height_factor: Annotated[float, Field(gt=0, le=20)] = 1.5  # raycast: dome height / radius
    sign_height_m: Annotated[float, Field(gt=0, le=5)] = 2.0  # raycast: plate centre


class Scenario(_Strict):
    name: str
    description: str = ""
    seed: int = 0
    world: World
    terrain: Terrain = Terrain()
    trees: list[Tree] = Field(default_factory=list)
    random_trees: RandomTrees | None = None
    stop_signs: list[StopSign] = Field(default_factory=list)
    start_ne_m: NE
    goal_ne_m: NE
    altitude_m: Annotated[float, Field(gt=0.5, le=50)] = 5.0
    wind: Wind = Wind()
    battery: Battery = Battery()
    camera: Camera = Camera()
    faults: list[FaultSpec] = Field(default_factory=list)
    max_duration_s: Positive = 600.0
    # the simulated vehicle: `lag` (first-order velocity response, exact telemetry) or
    # `px4_fit` (fitted to PX4 SITL SIH: PX4's velocity loop on a drifting estimate; the
    # agent then flies with the margins and estimator weights of its real-PX4 runs)
    vehicle: Literal["lag", "px4_fit"] = "lag"

    def inside(self, p: NE, margin_m: float = 0.0) -> bool:
        (n0, e0), (sn, se) = self.world.origin_ne_m, self.world.size_ne_m
        return (
            n0 + margin_m <= p[0] <= n0 + sn - margin_m
            and e0 + margin_m <= p[1] <= e0 + se - margin_m
        )


def load_scenario(path: str | Path) -> Scenario:
    data, marks = load_yaml(path, ScenarioError)
    if not isinstance(data, dict):
        raise ScenarioError(path, marks.line(()), "", "a scenario file is a mapping")
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as e:
        raise from_validation(e, path, marks, ScenarioError) from None
    _check(sc, str(path), marks)
    return sc


def _check(sc: Scenario, path: str, marks: Marks) -> None:
    def fail(loc: Loc, msg: str) -> ScenarioError:
        return ScenarioError(path, marks.line(loc), field_name(loc), msg)

    def known(label: str, loc: Loc) -> None:
        if label not in LABELS:
            raise fail(loc, f"unknown label '{label}'; the simulator paints {list(LABELS)}")

    known(sc.terrain.base, ("terrain", "base"))
    for i, p in enumerate(sc.terrain.patches):
        loc: Loc = ("terrain", "patches", i)
        known(p.label, (*loc, "label"))
        need = {
            "strip": ("from_ne_m", "to_ne_m", "width_m"),
            "rect": ("min_ne_m", "max_ne_m"),
            "disc": ("centre_ne_m", "radius_m"),
        }[p.kind]
        for key in need:
            if getattr(p, key) is None:
                raise fail((*loc, key), f"a {p.kind} patch needs '{key}'")
    for key in ("start_ne_m", "goal_ne_m"):
        if not sc.inside(getattr(sc, key), margin_m=1.0):
            raise fail(
                (key,),
                f"{list(getattr(sc, key))} is outside the world (at least 1 m "
                f"inside {list(sc.world.origin_ne_m)} + {list(sc.world.size_ne_m)})",
            )
    for i, t in enumerate(sc.trees):
        if not sc.inside(t.ne_m):
            raise fail(("trees", i, "ne_m"), "tree outside the world")
        for key in ("start_ne_m", "goal_ne_m"):
            p = getattr(sc, key)
            if math.dist(p, t.ne_m) <= t.radius_m:
                raise fail(
                    (key,),
                    f"{key.split('_')[0]} is inside the tree at {list(t.ne_m)} "
                    f"(radius {t.radius_m} m)",
                )
    for i, s in enumerate(sc.stop_signs):
        if not sc.inside(s.ne_m):
            raise fail(("stop_signs", i, "ne_m"), "stop sign outside the world")
    rt = sc.random_trees
    if rt is not None and not (rt.min_ne_m[0] < rt.max_ne_m[0] and rt.min_ne_m[1] < rt.max_ne_m[1]):
        raise fail(("random_trees",), "min_ne_m must be south-west of max_ne_m")


def scenario_path(name_or_path: str, folder: Path = Path("config/scenarios")) -> Path:
    """`paper` -> config/scenarios/paper.yaml; a path is used as it is."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return folder / f"{name_or_path}.yaml"
