"""MQTT ground link (aiomqtt): telemetry out, validated commands in.

Topics under `<prefix>/<vehicle_id>/`:
  status      retained: "online" on connect; the broker's last will sets "offline"
  state       JSON state (t_s, mode, phase, position, speed) at `status_hz`
  robustness  JSON per-rule online bounds {rule: {lower, upper, status}} at `status_hz`
  mode        retained: the active mode and why
  events      JSON events (phase changes, replans, violations, mode switches)
  cmd         subscribed: commands (`Command`), JSON
  cmd/result  the outcome of each command: accepted or rejected with the reason

A command is accepted only if it parses, matches the schema and carries the configured
token (compared in constant time); anything else is rejected, logged, published on
`cmd/result`, and changes nothing. Publishing never blocks flight: messages go to a
bounded outbox the link drains while connected (oldest dropped when it is full), and the
link reconnects with jittered exponential backoff.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import random
import ssl
from collections import deque
from collections.abc import Callable
from typing import Annotated, Any, Literal

import aiomqtt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .config import MqttConfig
from .evaluation.record import jsonable
from .logs import get_logger

log = get_logger("groundlink")


class Command(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    cmd: Literal["switch_mode", "goal", "hold", "resume", "land"]
    token: Annotated[str, Field(min_length=1, max_length=256)]
    id: Annotated[str, Field(max_length=64)] | None = None
    mode: Annotated[str, Field(pattern=r"^[a-z_]{1,32}$")] | None = None
    north_m: Annotated[float, Field(ge=-10_000, le=10_000, allow_inf_nan=False)] | None = None
    east_m: Annotated[float, Field(ge=-10_000, le=10_000, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _fields_for_cmd(self) -> Command:
        if self.cmd == "switch_mode" and self.mode is None:
            raise ValueError("switch_mode needs 'mode'")
        if self.cmd == "goal" and (self.north_m is None or self.east_m is None):
            raise ValueError("goal needs 'north_m' and 'east_m'")
        if self.cmd != "switch_mode" and self.mode is not None:
            raise ValueError(f"{self.cmd} takes no 'mode'")
        if self.cmd != "goal" and (self.north_m is not None or self.east_m is not None):
            raise ValueError(f"{self.cmd} takes no position")
        return self


class CommandRejected(ValueError):
    pass


def parse_command(payload: bytes, token: str | None, modes: tuple[str, ...]) -> Command:
    """The command in `payload`, or `CommandRejected` saying why."""
    if len(payload) > 4096:
        raise CommandRejected("payload larger than 4096 bytes")
    try:
        data = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CommandRejected(f"not JSON: {e}") from None
    if not isinstance(data, dict):
        raise CommandRejected("a command is a JSON object")
    try:
        cmd = Command.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(x) for x in first["loc"]) or "command"
        raise CommandRejected(f"{where}: {first['msg']}") from None
    if token is None:
        raise CommandRejected("commands are disabled: no command token configured")
    if not hmac.compare_digest(cmd.token.encode(), token.encode()):
        raise CommandRejected("unauthorised: wrong token")
    if cmd.cmd == "switch_mode" and cmd.mode not in modes:
        raise CommandRejected(f"unknown mode {cmd.mode!r}")
    return cmd


def _json(obj: Any) -> str:
    return json.dumps(jsonable(obj))


class GroundLink:
    def __init__(
        self,
        cfg: MqttConfig,
        vehicle_id: str,
        modes: tuple[str, ...],
        on_command: Callable[[Command], None],
        clock: Callable[[], float],
        outbox_size: int = 256,
    ) -> None:
        self.cfg = cfg
        self.base = f"{cfg.topic_prefix}/{vehicle_id}"
        self.modes = modes
        self.on_command = on_command
        self.clock = clock
        self.outbox: deque[tuple[str, str, bool]] = deque(maxlen=outbox_size)
        self._wake = asyncio.Event()
        self._last_state_t = -math.inf
        self.connected = False
        self.rejected = 0
        self.accepted = 0
        self.connects = 0
        token = cfg.command_token
        self.token = token.get_secret_value() if token is not None else None

    # -- publishing (never blocks) --------------------------------------------------------
    def _put(self, topic: str, payload: str, retain: bool = False) -> None:
        self.outbox.append((f"{self.base}/{topic}", payload, retain))
        self._wake.set()

    def publish_state(self, state: dict[str, Any], robustness: dict[str, Any]) -> None:
        t = self.clock()
        if t - self._last_state_t < 1.0 / self.cfg.status_hz:
            return
        self._last_state_t = t
        self._put("state", _json(state))
        self._put("robustness", _json(robustness))

    def publish_event(self, event: dict[str, Any]) -> None:
        self._put("events", _json({k: v for k, v in event.items() if k != "path"}))

    def publish_mode(self, mode: str, reason: str) -> None:
        self._put("mode", _json({"mode": mode, "reason": reason}), retain=True)

    # -- connection -----------------------------------------------------------------------
    def _client(self) -> aiomqtt.Client:
        tls = None
        if self.cfg.tls:
            tls = aiomqtt.TLSParameters(
                ca_certs=str(self.cfg.ca_file) if self.cfg.ca_file else None,
                cert_reqs=ssl.CERT_REQUIRED,
            )
        pw = self.cfg.password.get_secret_value() if self.cfg.password else None
        return aiomqtt.Client(
            self.cfg.host,
            self.cfg.port,
            username=self.cfg.username,
            password=pw,
            tls_params=tls,
            will=aiomqtt.Will(f"{self.base}/status", b"offline", qos=1, retain=True),
            keepalive=10,
            timeout=5,
        )

    async def run(self) -> None:
        """Connect, serve, and reconnect with jittered backoff for as long as the agent runs."""
        delay = 0.5
        while True:
            try:
                async with self._client() as client:
                    await client.subscribe(f"{self.base}/cmd", qos=1)
                    await client.publish(f"{self.base}/status", b"online", qos=1, retain=True)
                    self.connected = True
                    self.connects += 1
                    delay = 0.5
                    log.info("ground link connected", host=self.cfg.host, port=self.cfg.port)
                    async with asyncio.TaskGroup() as tg:
                        tg.create_task(self._drain(client), name="groundlink-out")
                        tg.create_task(self._receive(client), name="groundlink-in")
            except* aiomqtt.MqttError as eg:
                log.warning("ground link down", error=str(eg.exceptions[0]), retry_s=delay)
            self.connected = False
            await asyncio.sleep(delay * random.uniform(0.5, 1.5))
            delay = min(delay * 2, 30.0)

    async def _drain(self, client: aiomqtt.Client) -> None:
        while True:
            while self.outbox:
                topic, payload, retain = self.outbox[0]
                await client.publish(topic, payload.encode(), qos=0, retain=retain)
                self.outbox.popleft()
            self._wake.clear()
            await self._wake.wait()

    async def _receive(self, client: aiomqtt.Client) -> None:
        async for msg in client.messages:
            payload = msg.payload if isinstance(msg.payload, bytes) else str(msg.payload).encode()
            self.handle(payload)

    def handle(self, payload: bytes) -> Command | None:
        """Validate one command payload; apply it through `on_command` or reject it."""
        try:
            cmd = parse_command(payload, self.token, self.modes)
        except CommandRejected as e:
            self.rejected += 1
            log.warning("command rejected", reason=str(e))
            self._put("cmd/result", _json({"accepted": False, "reason": str(e)}))
            return None
        self.accepted += 1
        self._put("cmd/result", _json({"accepted": True, "id": cmd.id, "cmd": cmd.cmd}))
        self.on_command(cmd)
        return cmd
