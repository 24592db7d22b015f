"""MQTT ground link (aiomqtt): telemetry out, validated commands in.

Topics under `<prefix>/<vehicle_id>/`:
  status      retained: "online" on connect; the broker's last will sets "offline"
  state       JSON state (t_s, mode, phase, position, speed) at `status_hz`
  robustness  JSON per-rule online bounds {rule: {lower, upper, status}} at `status_hz`
  mode        retained: the active mode and why
  events      JSON events (phase changes, replans, violations, mode switches)
  cmd         subscribed: commands (`Command`), JSON
  cmd/result  the outcome of each command: accepted or rejected with the reason

A command is accepted only if it is signed with the configured key, addressed to this
vehicle, timestamped within `command_window_s` of the agent's clock, carries a nonce not seen
in that window (`agent/command_auth.py`), and matches the schema exactly; anything else is
rejected, logged, published on `cmd/result` (with a reason that never holds key material),
and changes nothing. A repeated delivery (MQTT QoS 1) is applied once. The legacy plain-token
mode (the secret in every command) works only with `mqtt.allow_plain_token: true`. What a
command may do is the runtime's decision (`Agent.apply_command`: e.g. no remote relaxing of
the low-battery mode); it refuses by raising `CommandRejected`, which is answered the same way.

Publishing never blocks flight: messages go to a bounded outbox the link drains while
connected (oldest dropped when it is full), and the link reconnects with jittered
exponential backoff.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import random
import time
from collections import deque
from collections.abc import Callable
from typing import Annotated, Any, Literal

import aiomqtt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .command_auth import CommandRejected, Verifier
from .config import MqttConfig
from .evaluation.record import jsonable
from .logs import get_logger

log = get_logger("groundlink")


class Command(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    cmd: Literal["switch_mode", "goal", "hold", "resume", "land"]
    id: Annotated[str, Field(max_length=64)] | None = None
    mode: Annotated[str, Field(pattern=r"^[a-z_]{1,32}$")] | None = None
    override: bool | None = None  # switch_mode only: relax the mode while the battery is low
    north_m: Annotated[float, Field(ge=-10_000, le=10_000, allow_inf_nan=False)] | None = None
    east_m: Annotated[float, Field(ge=-10_000, le=10_000, allow_inf_nan=False)] | None = None
    # authentication: signed (vehicle, ts_ms, nonce, sig) or, where allowed, a plain token
    vehicle: Annotated[str, Field(max_length=64)] | None = None
    ts_ms: int | None = None
    nonce: Annotated[str, Field(max_length=64)] | None = None
    sig: Annotated[str, Field(max_length=64)] | None = None
    token: Annotated[str, Field(min_length=1, max_length=256)] | None = None

    @model_validator(mode="after")
    def _fields_for_cmd(self) -> Command:
        if self.cmd == "switch_mode" and self.mode is None:
            raise ValueError("switch_mode needs 'mode'")
        if self.cmd == "goal" and (self.north_m is None or self.east_m is None):
            raise ValueError("goal needs 'north_m' and 'east_m'")
        if self.cmd != "switch_mode" and (self.mode is not None or self.override is not None):
            raise ValueError(f"{self.cmd} takes no 'mode' or 'override'")
        if self.cmd != "goal" and (self.north_m is not None or self.east_m is not None):
            raise ValueError(f"{self.cmd} takes no position")
        return self


class CommandAuth:
    """How commands are authenticated: signed with `verifier`, or (legacy, only where the
    config allows it) a plain `token`. Neither: commands are disabled."""

    def __init__(
        self,
        verifier: Verifier | None = None,
        token: str | None = None,
        wall_clock_s: Callable[[], float] = time.time,
    ) -> None:
        self.verifier = verifier
        self.token = token
        self.wall_clock_s = wall_clock_s

    @classmethod
    def from_config(cls, cfg: MqttConfig, vehicle_id: str) -> CommandAuth:
        key = cfg.signing_key()
        verifier = Verifier(key, vehicle_id, cfg.command_window_s) if key else None
        token = None
        if cfg.allow_plain_token and cfg.command_token is not None:
            token = cfg.command_token.get_secret_value()
        return cls(verifier, token)

    def check(self, data: dict[str, Any]) -> None:
        if "sig" in data:
            if self.verifier is None:
                raise CommandRejected("signed commands are disabled: no command key configured")
            self.verifier.check(data, self.wall_clock_s())
            if "token" in data:
                raise CommandRejected("token: a signed command carries no token")
            return
        if "token" in data and self.token is not None:
            tok = data["token"]
            ok = isinstance(tok, str) and hmac.compare_digest(tok.encode(), self.token.encode())
            if not ok:
                raise CommandRejected("unauthorised: wrong token")
            return
        if self.verifier is None and self.token is None:
            raise CommandRejected("commands are disabled: no command key configured")
        raise CommandRejected("unsigned: commands must be signed (vehicle, ts_ms, nonce, sig)")


def parse_command(payload: bytes, auth: CommandAuth, modes: tuple[str, ...]) -> Command:
    """The command in `payload`, or `CommandRejected` saying why. Authentication comes
    before the schema, so an unauthenticated sender learns nothing about it."""
    if len(payload) > 4096:
        raise CommandRejected("payload larger than 4096 bytes")
    try:
        data = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise CommandRejected(f"not JSON: {e}") from None
    if not isinstance(data, dict):
        raise CommandRejected("a command is a JSON object")
    auth.check(data)
    try:
        cmd = Command.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(x) for x in first["loc"]) or "command"
        raise CommandRejected(f"{where}: {first['msg']}") from None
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
        auth: CommandAuth | None = None,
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
        self.auth = auth if auth is not None else CommandAuth.from_config(cfg, vehicle_id)
        if self.auth.token is not None:
            log.warning(
                "plain-token commands allowed (mqtt.allow_plain_token): anyone who reads the "
                "cmd topic once can command this vehicle; use signed commands"
            )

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
        from .groundstation import client_for

        will = aiomqtt.Will(f"{self.base}/status", b"offline", qos=1, retain=True)
        return client_for(self.cfg, will=will, keepalive=10)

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
        """Validate one command payload; apply it through `on_command` or reject it. The
        answer on `cmd/result` comes after `on_command`, so its refusals are answered too."""
        try:
            cmd = parse_command(payload, self.auth, self.modes)
            self.on_command(cmd)
        except CommandRejected as e:
            self._reject(payload, str(e))
            return None
        except Exception as e:  # a bug in applying it must not take the link down
            log.exception("command failed", error=str(e))
            self._reject(payload, f"internal error applying it: {type(e).__name__}")
            return None
        self.accepted += 1
        ref = {"id": cmd.id, "nonce": cmd.nonce}
        self._put("cmd/result", _json({"accepted": True, "cmd": cmd.cmd, **ref}))
        return cmd

    def _reject(self, payload: bytes, reason: str) -> None:
        self.rejected += 1
        log.warning("command rejected", reason=reason)
        self._put("cmd/result", _json({"accepted": False, "reason": reason, **_ref(payload)}))


def _ref(payload: bytes) -> dict[str, str]:
    """The id and nonce of a rejected command, where it has them, so its sender can match
    the answer (strings only, at most 64 characters: nothing else of it is echoed)."""
    try:
        data = json.loads(payload.decode("utf-8")) if len(payload) <= 4096 else None
    except (UnicodeDecodeError, ValueError, RecursionError):
        return {}
    if not isinstance(data, dict):
        return {}
    return {k: v for k in ("id", "nonce") if isinstance(v := data.get(k), str) and len(v) <= 64}
