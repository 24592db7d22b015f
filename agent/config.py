"""Agent settings: config/agent.yaml, overridden by SAFENAV_* environment variables.

Nested keys use `__` in variable names: `SAFENAV_VEHICLE__CONNECTION_URL=udpin://0.0.0.0:14550`.
Relative paths in the file are relative to the file's folder. Errors name the file, the
line (or the environment variable) and the field, and say what was expected.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

from .yamlio import FileError, from_validation, load_yaml

ENV_PREFIX = "SAFENAV_"
Positive = Annotated[float, Field(gt=0)]


class ConfigError(FileError):
    """An agent config that cannot be used."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class VehicleConfig(_Section):
    connection_url: Annotated[
        str, Field(pattern=r"^(udpin|udpout|tcpin|tcpout|serial|raw)://.*")
    ] = "udpin://0.0.0.0:14540"
    vehicle_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]+$")] = "safenav-1"
    connect_timeout_s: Positive = 30.0
    health_timeout_s: Positive = 60.0
    takeoff_altitude_m: Annotated[float, Field(gt=0, le=120)] = 5.0
    # the vehicle's measured estimate errors against ground truth (docs/BENCHMARKS.md, "Real
    # PX4"): how much faster than its estimate it may truly fly (0.25: 25 %), and how far its
    # true position may be from the estimate; the shield's speed cap and the planner's buffer
    # grow by them. 0 for our simulated vehicle, whose estimate is the truth plus 2 cm noise.
    speed_error_fraction: Annotated[float, Field(ge=0, le=1)] = 0.0
    position_error_m: Annotated[float, Field(ge=0, le=5)] = 0.0
    # time constant of the vehicle's velocity response to offboard setpoints: the model the
    # disturbance observer subtracts from the estimated ground velocity to find the wind the
    # velocity loop leaves (commands are then offset by it); 0 turns the compensation off,
    # as for a vehicle whose own loop rejects wind (PX4's has integral action: `safenav sim
    # --px4` flies with 0)
    velocity_response_tau_s: Annotated[float, Field(ge=0, le=5)] = 0.35
    # how much the state estimator trusts the vehicle's reported position and velocity (the
    # measurement noise it assumes). 0.1 / 0.1 suits our simulated vehicle (the truth plus
    # white 2 cm noise); PX4's EKF2 output is smooth but its velocity disagrees with its
    # position in every transient: `safenav sim --px4` flies with 0.05 / 0.2, chosen on a
    # recorded PX4 flight (docs/BENCHMARKS.md, "The estimator on recorded PX4 telemetry")
    telemetry_position_std_m: Annotated[float, Field(gt=0, le=10)] = 0.1
    telemetry_velocity_std_m_s: Annotated[float, Field(gt=0, le=10)] = 0.1


class RatesConfig(_Section):
    control_hz: Annotated[float, Field(ge=20, le=200)] = 20.0
    perception_hz: Annotated[float, Field(gt=0, le=60)] = 5.0
    planning_hz: Annotated[float, Field(gt=0, le=50)] = 2.0
    monitor_dt_s: Annotated[float, Field(gt=0, le=1)] = 0.1


class CameraConfig(_Section):
    source: int | str = "http://127.0.0.1:8554/stream.mjpg"
    width_px: Annotated[int, Field(ge=16, le=8192)] = 352
    height_px: Annotated[int, Field(ge=16, le=8192)] = 352
    fx_px: Positive = 300.0
    fy_px: Positive = 300.0
    cx_px: float | None = None  # default: image centre
    cy_px: float | None = None
    pitch_deg: Annotated[float, Field(ge=0, le=90)] = 60.0  # below the horizon; 90 = nadir
    forward_m: float = 0.0
    right_m: float = 0.0
    down_m: float = 0.0
    reconnect_backoff_s: Positive = 0.5
    stale_after_s: Positive = 2.0


class SegmenterConfig(_Section):
    backend: Literal["clipseg", "color"] = "color"
    model: str = "CIDAS/clipseg-rd64-refined"
    threads: Annotated[int, Field(ge=1, le=64)] = 2
    # auto: bf16 where the CPU has it natively, else fp32; int8: the vision encoder in int8
    # through ONNX Runtime (exported and quantised once, cached in onnx_cache_dir)
    dtype: Literal["auto", "fp32", "bf16", "int8"] = "auto"
    background_prompt: str | None = None
    onnx_cache_dir: Path | None = None  # None: $XDG_CACHE_HOME/safenav/clipseg-onnx
    # int8: frames (PNG/JPEG) from the camera that set the activation ranges (None: smooth
    # synthetic frames; calibrate on real frames for a real checkpoint)
    int8_calibration_dir: Path | None = None
    # colour backend: a palette fitted by `safenav perception calibrate` (None: the built-in
    # palette, the colours of the simulator's flat `warp` renderer)
    palette: Path | None = None


class MapConfig(_Section):
    size_m: Annotated[float, Field(gt=0, le=2000)] = 100.0
    resolution_m: Annotated[float, Field(gt=0, le=5)] = 0.25
    origin_north_m: float = -50.0
    origin_east_m: float = -50.0
    decay_per_s: Annotated[float, Field(ge=0)] = 0.0
    unknown_cost_per_m: Annotated[float, Field(ge=0)] = 2.0
    # labels of objects that stand above the ground, with the height of their centre (a
    # stop sign's plate on its pole): mapped where the ray through the object's centre meets
    # that height, not the ground (which would put a 2 m high sign metres too far)
    raised_labels_m: dict[str, Annotated[float, Field(gt=0, le=50)]] = Field(default_factory=dict)
    # obstacles with height (a tree): of each blob only the part within this depth beyond
    # its nearest edge in the image (where it meets the ground) is mapped; what it hides
    # behind is left unseen (projected, its top and shadow would land metres behind it)
    tall_obstacle_depth_m: dict[str, Annotated[float, Field(gt=0, le=50)]] = Field(
        default_factory=dict
    )
    # ground cells farther than this from the camera are not fused: far cells are seen at a
    # grazing angle, where an altitude error of 1 m moves them by several metres (PX4's
    # barometric altitude drifts 1-2 m)
    max_range_m: Annotated[float, Field(gt=0, le=200)] = 30.0


class ModesConfig(_Section):
    low_battery_percent: Annotated[float, Field(gt=0, lt=100)] = 30.0
    dwell_s: Annotated[float, Field(ge=0)] = 2.0
    hysteresis_percent: Annotated[float, Field(ge=0, le=20)] = 2.0
    use_px4_warning: bool = True
    auto_switch: bool = True  # False: stay in normal (campaign baseline "normal only")


class PlanningConfig(_Section):
    # rrtx: one persistent RRT-X round start and goal, repaired each round (grid: fallback);
    # grid: the 16-connected grid planner from scratch each round on the cropped map
    planner: Literal["rrtx", "grid"] = "rrtx"
    screen: bool = True  # screen candidates against the hard STL specs before flying them
    deadline_s: Positive = 5.0  # a plan not ready by then counts as failed
    retry_s: Positive = 20.0  # failed plans are retried (hovering) this long, then land


class RecoveryConfig(_Section):
    """Holds, their timeouts and escalations (docs/MISSION.md)."""

    resume_after_s: Positive = 1.0  # state fresh this long after a stale hold: resume
    stale_land_after_s: Positive = 10.0  # state stale this long: PX4 LAND
    camera_hold_s: Positive = 20.0  # camera or perception lost this long: land
    perception_fail_k: Annotated[int, Field(ge=1)] = 5  # consecutive failed frames: lost
    task_restarts_land: Annotated[int, Field(ge=1)] = 6  # a task restarted this often: land
    operator_hold_s: Positive = 600.0
    land_timeout_s: Positive = 120.0  # PX4 not landed/disarmed by then: exit non-zero
    energy_reserve_s: Annotated[float, Field(ge=0)] = 5.0  # kept above PX4's critical level
    critical_battery_percent: Annotated[float, Field(ge=0, lt=100)] = 7.0  # PX4 BAT_CRIT_THR


class MqttConfig(_Section):
    """MQTT ground link (README "MQTT ground link"): broker, TLS, command authentication."""

    enabled: bool = False
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=1, le=65535)] = 1883
    username: str | None = None
    password: SecretStr | None = None
    tls: bool = False
    ca_file: Path | None = None  # CA that signed the broker's certificate (tls)
    cert_file: Path | None = None  # client certificate, when the broker requires one (tls)
    key_file: Path | None = None  # its private key
    topic_prefix: Annotated[str, Field(pattern=r"^[A-Za-z0-9_/-]+$")] = "safenav"
    # commands are signed (agent/command_auth.py): the HMAC key is 64 hex digits, from a
    # file (`safenav cmd keygen FILE`) or SAFENAV_MQTT__COMMAND_KEY; neither: commands off
    command_key_file: Path | None = None
    command_key: SecretStr | None = None
    command_window_s: Annotated[float, Field(gt=0, le=300)] = 5.0  # +- around the agent's clock
    allow_override: bool = False  # accept "override": true on a relaxing switch_mode
    # legacy: a shared token in the command's JSON (anyone reading `cmd` learns it)
    allow_plain_token: bool = False
    command_token: SecretStr | None = None
    status_hz: Positive = 2.0

    @model_validator(mode="after")
    def _consistent(self) -> MqttConfig:
        if self.command_token is not None and not self.allow_plain_token:
            raise ValueError(
                "command_token is the plain-token mode, which sends the secret in every "
                "command: use command_key_file (signed commands), or set allow_plain_token: true"
            )
        if self.command_key_file is not None and self.command_key is not None:
            raise ValueError("give command_key_file or command_key, not both")
        if (self.cert_file is None) != (self.key_file is None):
            raise ValueError("a client certificate needs both cert_file and key_file")
        if not self.tls and any(
            f is not None for f in (self.ca_file, self.cert_file, self.key_file)
        ):
            raise ValueError("ca_file/cert_file/key_file are used only with tls: true")
        return self

    def signing_key(self) -> bytes | None:
        """The command key (KeyFileError when the file is unreadable or malformed)."""
        from .command_auth import parse_key, read_key_file

        if self.command_key_file is not None:
            return read_key_file(self.command_key_file)
        if self.command_key is not None:
            return parse_key(self.command_key.get_secret_value(), "the key")
        return None


class LoggingConfig(_Section):
    level: Literal["debug", "info", "warning", "error"] = "info"
    json_output: bool | None = None  # None: JSON lines unless stderr is a terminal


class AgentConfig(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, env_nested_delimiter="__", extra="forbid", case_sensitive=False
    )

    rules_file: Path = Path("rules.yaml")
    output_dir: Path = Path("../out")
    goal_north_east_m: tuple[float, float] | None = None
    vehicle: VehicleConfig = VehicleConfig()
    rates: RatesConfig = RatesConfig()
    camera: CameraConfig = CameraConfig()
    segmenter: SegmenterConfig = SegmenterConfig()
    map: MapConfig = MapConfig()
    modes: ModesConfig = ModesConfig()
    planning: PlanningConfig = PlanningConfig()
    recovery: RecoveryConfig = RecoveryConfig()
    mqtt: MqttConfig = MqttConfig()
    logging: LoggingConfig = LoggingConfig()

    @model_validator(mode="after")
    def _camera_centre(self) -> AgentConfig:
        cam = self.camera
        if cam.cx_px is None:
            cam.cx_px = cam.width_px / 2.0
        if cam.cy_px is None:
            cam.cy_px = cam.height_px / 2.0
        return self

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        # environment variables override the file's values
        return (env_settings, init_settings)


def load_config(path: str | Path | None) -> AgentConfig:
    """Load the YAML file (or only defaults + environment when path is None)."""
    data: dict[str, Any] = {}
    base = Path.cwd()
    marks = None
    if path is not None:
        raw, marks = load_yaml(path, ConfigError)
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise ConfigError(path, marks.line(()), "", "the file must be a mapping of settings")
        data = raw
        base = Path(path).resolve().parent
    try:
        cfg = AgentConfig(**data)
    except ValidationError as e:
        err = e.errors()[0]
        loc = tuple(err["loc"])
        env = ENV_PREFIX + "__".join(str(p).upper() for p in loc)
        from_env = {k.upper() for k in os.environ}
        if env in from_env or ENV_PREFIX + str(loc[0]).upper() in from_env or marks is None:
            raise ConfigError(
                "environment", None, env, f"{err['msg']}; got {err.get('input')!r}"
            ) from None
        raise from_validation(e, path or "<defaults>", marks, ConfigError) from None
    for name in ("rules_file", "output_dir"):
        p = getattr(cfg, name)
        if not p.is_absolute():
            setattr(cfg, name, (base / p).resolve())
    _check_mqtt_files(cfg.mqtt, base, path or "<defaults>", marks)
    _check_palette(cfg.segmenter, base, path or "<defaults>", marks)
    _resolve_segmenter_dirs(cfg.segmenter, base, path or "<defaults>", marks)
    return cfg


def _resolve_segmenter_dirs(seg: SegmenterConfig, base: Path, path: str | Path, marks: Any) -> None:
    """The int8 cache and calibration folders, relative to the config's folder; a
    calibration folder that is not there refuses the config."""
    for name in ("onnx_cache_dir", "int8_calibration_dir"):
        p = getattr(seg, name)
        if p is not None and not p.is_absolute():
            setattr(seg, name, (base / p).resolve())
    cal = seg.int8_calibration_dir
    if cal is not None and not cal.is_dir():
        line = marks.line(("segmenter", "int8_calibration_dir")) if marks is not None else None
        raise ConfigError(path, line, "segmenter.int8_calibration_dir", f"not a folder: {cal}")


def _check_palette(seg: SegmenterConfig, base: Path, path: str | Path, marks: Any) -> None:
    """Resolve the colour palette against the config's folder and load it once: the agent
    refuses to start on a missing or malformed palette."""
    from .perception.calibrate import load_histogram, load_palette

    if seg.palette is None:
        return
    if not seg.palette.is_absolute():
        seg.palette = (base / seg.palette).resolve()
    if marks is None or not marks.has(("segmenter", "palette")):
        where: tuple[str | Path, int | None, str] = (
            "environment",
            None,
            f"{ENV_PREFIX}SEGMENTER__PALETTE",
        )
    else:
        where = (path, marks.line(("segmenter", "palette")), "segmenter.palette")
    if not seg.palette.is_file():
        raise ConfigError(*where, f"file not found: {seg.palette}")
    try:
        load_palette(seg.palette)
        load_histogram(seg.palette)
    except ValueError as e:
        raise ConfigError(*where, f"invalid palette: {e}") from None


def _check_mqtt_files(mq: MqttConfig, base: Path, path: str | Path, marks: Any) -> None:
    """Resolve the link's files against the config's folder; refuse missing ones, and a
    command key that is not one, before anything connects."""
    from .command_auth import KeyFileError

    def where(name: str) -> tuple[str | Path, int | None, str]:
        if marks is None or not marks.has(("mqtt", name)):
            return "environment", None, f"{ENV_PREFIX}MQTT__{name.upper()}"
        return path, marks.line(("mqtt", name)), f"mqtt.{name}"

    for name in ("ca_file", "cert_file", "key_file", "command_key_file"):
        p = getattr(mq, name)
        if p is None:
            continue
        if not p.is_absolute():
            p = (base / p).resolve()
            setattr(mq, name, p)
        if mq.enabled and not p.is_file():
            raise ConfigError(*where(name), f"file not found: {p}")
    if not mq.enabled:
        return
    try:
        mq.signing_key()
    except KeyFileError as e:
        name = "command_key_file" if mq.command_key_file is not None else "command_key"
        raise ConfigError(*where(name), str(e)) from None
