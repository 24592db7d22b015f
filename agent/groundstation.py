"""The operator's side of the ground link: sign a command, publish it, wait for its answer.

`safenav cmd send ...` uses this, so operators never hand-craft signatures. It connects with
the same `mqtt:` settings the agent uses (broker, credentials, TLS, key), subscribes to the
vehicle's `cmd/result` first, publishes the signed command with QoS 1 and returns the answer
whose nonce matches (or None when none came in time).
"""

from __future__ import annotations

import asyncio
import json
import ssl
import time
from typing import Any

import aiomqtt

from .command_auth import sign
from .config import MqttConfig


def signed(cfg: MqttConfig, vehicle_id: str, command: dict[str, Any]) -> dict[str, Any]:
    key = cfg.signing_key()
    if key is None:
        raise ValueError("no command key: set mqtt.command_key_file (or SAFENAV_MQTT__COMMAND_KEY)")
    return sign(key, command, vehicle_id, time.time())


def client_for(cfg: MqttConfig, **extra: Any) -> aiomqtt.Client:
    """An aiomqtt client with the config's broker, credentials and TLS (the agent's link
    adds its last will and keepalive through `extra`)."""
    tls = None
    if cfg.tls:
        tls = aiomqtt.TLSParameters(
            ca_certs=str(cfg.ca_file) if cfg.ca_file else None,
            certfile=str(cfg.cert_file) if cfg.cert_file else None,
            keyfile=str(cfg.key_file) if cfg.key_file else None,
            cert_reqs=ssl.CERT_REQUIRED,
        )
    pw = cfg.password.get_secret_value() if cfg.password else None
    kw: dict[str, Any] = {"timeout": 5, **extra}
    return aiomqtt.Client(
        cfg.host, cfg.port, username=cfg.username, password=pw, tls_params=tls, **kw
    )


async def send(
    cfg: MqttConfig, vehicle_id: str, payload: dict[str, Any], wait_s: float = 5.0
) -> dict[str, Any] | None:
    """Publish a (signed) command to the vehicle; its `cmd/result` answer, or None."""
    base = f"{cfg.topic_prefix}/{vehicle_id}"
    async with client_for(cfg) as client:
        await client.subscribe(f"{base}/cmd/result", qos=1)
        await client.publish(f"{base}/cmd", json.dumps(payload).encode(), qos=1)
        try:
            async with asyncio.timeout(wait_s):
                async for msg in client.messages:
                    raw = msg.payload if isinstance(msg.payload, bytes) else b""
                    try:
                        answer = json.loads(raw)
                    except ValueError:
                        continue
                    if isinstance(answer, dict) and answer.get("nonce") == payload.get("nonce"):
                        return answer
        except TimeoutError:
            return None
    return None
