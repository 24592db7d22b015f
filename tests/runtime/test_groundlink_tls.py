"""The ground link through a real mosquitto over TLS (certificates made in the test), the
shipped ACL file, and the operator's `safenav cmd` workflow end to end."""

from __future__ import annotations

import asyncio
import json
import sys
import time
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from pydantic import SecretStr

from agent import groundstation
from agent.command_auth import new_key, sign
from agent.config import MqttConfig
from agent.groundlink import Command, GroundLink
from tests.brokers import Broker, start

MODES = ("normal", "low_battery")
KEY_HEX = new_key()
ACL = Path(__file__).resolve().parents[2] / "config" / "mosquitto" / "acl.conf"


def _cfg(b: Broker, **kw: Any) -> MqttConfig:
    base: dict[str, Any] = dict(
        enabled=True,
        host="127.0.0.1",
        port=b.port,
        username=b.username,
        password=SecretStr(b.password) if b.password else None,
        command_key=SecretStr(KEY_HEX),
        status_hz=50,
    )
    if b.certs:
        base.update(tls=True, ca_file=b.certs["ca_crt"])
    base.update(kw)
    return MqttConfig(**base)


async def _wait(pred: Any, timeout_s: float = 10.0) -> None:
    loop = asyncio.get_running_loop()
    t_end = loop.time() + timeout_s
    while not pred():
        if loop.time() > t_end:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.02)


class Running:
    """A GroundLink serving in the background for the length of an `async with`."""

    def __init__(self, cfg: MqttConfig, vehicle: str = "uav-7") -> None:
        self.applied: list[Command] = []
        loop = asyncio.get_running_loop()
        self.link = GroundLink(cfg, vehicle, MODES, self.applied.append, loop.time)
        self.task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> Running:
        self.task = asyncio.create_task(self.link.run())
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self.task is not None
        alive = not self.task.done()
        self.task.cancel()
        await asyncio.gather(self.task, return_exceptions=True)
        assert alive, "the link task must survive a broker it cannot use"


@pytest.fixture
def tls_broker(tmp_path: Path) -> Any:
    b = start(tmp_path, auth=True, tls=True)
    yield b
    b.stop()


async def test_signed_command_over_tls_is_applied_once(tls_broker: Broker) -> None:
    cfg = _cfg(tls_broker)
    async with Running(cfg) as r:
        await _wait(lambda: r.link.connected)
        payload = groundstation.signed(cfg, "uav-7", {"cmd": "goal", "north_m": 3.0, "east_m": 1.0})
        answer = await groundstation.send(cfg, "uav-7", payload)
        assert answer is not None and answer["accepted"], answer
        # the broker delivers it again (QoS 1 redelivery, or a replay by a listener)
        again = await groundstation.send(cfg, "uav-7", payload)
        assert again is not None and not again["accepted"] and "replayed" in again["reason"]
        # tampered (the goal moved after signing) and stale (signed 60 s ago) copies
        moved = {**payload, "north_m": 30.0}
        stale = sign(bytes.fromhex(KEY_HEX), {"cmd": "land"}, "uav-7", time.time() - 60)
        for bad, why in ((moved, "bad signature"), (stale, "old")):
            answer = await groundstation.send(cfg, "uav-7", bad)
            assert answer is not None and not answer["accepted"] and why in answer["reason"]
        assert [(c.cmd, c.north_m) for c in r.applied] == [("goal", 3.0)]


async def test_wrong_ca_or_plain_tcp_to_the_tls_port_fails_cleanly(
    tls_broker: Broker, caplog: Any
) -> None:
    wrong = _cfg(tls_broker, ca_file=tls_broker.certs["wrong_ca_crt"])
    plain = _cfg(tls_broker, tls=False, ca_file=None)
    async with Running(wrong) as a, Running(plain) as b:
        t0 = asyncio.get_running_loop().time()
        for _ in range(20):
            a.link.publish_event({"t_s": 0.0, "kind": "tick"})  # never blocks
        assert asyncio.get_running_loop().time() - t0 < 0.05
        await asyncio.sleep(2.0)
        assert not a.link.connected and not b.link.connected
    # an operator with the wrong CA gets a clear error, not a hang
    with pytest.raises(aiomqtt.MqttError, match="CERTIFICATE_VERIFY_FAILED|certificate verify"):
        await groundstation.send(wrong, "uav-7", {"cmd": "land", "nonce": "x"}, wait_s=1)


async def test_client_certificate_when_the_broker_requires_one(tmp_path: Path) -> None:
    b = start(tmp_path, auth=True, tls=True, require_cert=True)
    try:
        c = b.certs
        with_cert = _cfg(b, cert_file=c["client_crt"], key_file=c["client_key"])
        without = _cfg(b)
        async with Running(with_cert) as ok, Running(without) as refused:
            await _wait(lambda: ok.link.connected)
            await asyncio.sleep(1.0)
            assert not refused.link.connected
            payload = groundstation.signed(with_cert, "uav-7", {"cmd": "hold"})
            answer = await groundstation.send(with_cert, "uav-7", payload)
            assert answer is not None and answer["accepted"]
    finally:
        b.stop()


async def test_acl_file_confines_each_vehicle_to_its_own_topics(tmp_path: Path) -> None:
    users = {"ground": "g-pass", "uav-7": "v7-pass", "uav-8": "v8-pass"}
    b = start(tmp_path, tls=True, acl_file=ACL, users=users)
    try:
        ground = _cfg(b, username="ground", password=SecretStr("g-pass"))
        v7 = _cfg(b, username="uav-7", password=SecretStr("v7-pass"))
        v8_cfg = _cfg(b, username="uav-8", password=SecretStr("v8-pass"))
        seen: list[tuple[str, bytes]] = []
        async with (
            Running(v7, "uav-7") as r7,
            groundstation.client_for(ground) as g,
            groundstation.client_for(v8_cfg) as v8,
        ):
            await g.subscribe("safenav/#")
            await v8.subscribe("safenav/uav-7/#")  # another vehicle's topics: denied

            async def listen(client: aiomqtt.Client, tag: str) -> None:
                async for m in client.messages:
                    raw = m.payload if isinstance(m.payload, bytes) else b""
                    seen.append((f"{tag}:{m.topic}", raw))

            tasks = [asyncio.create_task(listen(c, tag)) for c, tag in ((g, "ground"), (v8, "v8"))]
            await _wait(lambda: r7.link.connected)
            r7.link.publish_state({"t_s": 1.0, "mode": "normal"}, {})
            # uav-8 tries to command uav-7, and to pose as uav-7's status: both dropped
            await v8.publish("safenav/uav-7/cmd", b'{"cmd": "land"}', qos=1)
            await v8.publish("safenav/uav-7/status", b"offline", qos=1)
            payload = groundstation.signed(ground, "uav-7", {"cmd": "hold"})
            await g.publish("safenav/uav-7/cmd", json.dumps(payload).encode(), qos=1)
            await _wait(lambda: any(t == "ground:safenav/uav-7/cmd/result" for t, _ in seen))
            await asyncio.sleep(0.5)
            for t in tasks:
                t.cancel()
        topics = [t for t, _ in seen]
        assert "ground:safenav/uav-7/state" in topics
        assert not [t for t in topics if t.startswith("v8:")], topics  # read nothing of uav-7
        assert [raw for t, raw in seen if t == "ground:safenav/uav-7/status"] == [b"online"]
        assert [c.cmd for c in r7.applied] == ["hold"]  # only the ground station's command
        assert r7.link.rejected == 0  # uav-8's forged command never reached the vehicle
    finally:
        b.stop()


async def test_safenav_cmd_cli_signs_sends_and_reports(tls_broker: Broker, tmp_path: Path) -> None:
    """The operator workflow of the README: keygen, then `safenav cmd send` over TLS."""
    key_file = tmp_path / "cmd.key"
    keygen = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "agent.cli", "cmd", "keygen", str(key_file)
    )
    assert await keygen.wait() == 0 and oct(key_file.stat().st_mode & 0o777) == "0o600"
    conf = tmp_path / "ground.yaml"
    conf.write_text(
        "vehicle:\n  vehicle_id: uav-7\nmqtt:\n  enabled: true\n  host: 127.0.0.1\n"
        f"  port: {tls_broker.port}\n  username: pilot\n  password: s3cret\n  tls: true\n"
        f"  ca_file: {tls_broker.certs['ca_crt']}\n  command_key_file: cmd.key\n"
    )
    vehicle_cfg = _cfg(tls_broker, command_key=None, command_key_file=key_file)

    async def cli(*args: str) -> tuple[int, str, str]:
        p = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "agent.cli",
            "cmd",
            "send",
            *args,
            "--config",
            str(conf),
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
        )
        out, err = await p.communicate()
        assert p.returncode is not None
        return p.returncode, out.decode(), err.decode()

    async with Running(vehicle_cfg) as r:
        await _wait(lambda: r.link.connected)
        rc, out, _ = await cli("goal", "--north-m", "4", "--east-m", "-2", "--id", "g7")
        assert rc == 0 and json.loads(out)["accepted"] and json.loads(out)["id"] == "g7"
        rc, out, _ = await cli("switch_mode", "--mode", "turbo")
        assert rc == 1 and "unknown mode" in json.loads(out)["reason"]
        rc, out, _ = await cli("land", "--print-only")
        assert rc == 0 and set(json.loads(out)) == {"cmd", "vehicle", "ts_ms", "nonce", "sig"}
        assert KEY_HEX not in out and key_file.read_text().strip() not in out
    assert [(c.cmd, c.north_m, c.east_m) for c in r.applied] == [("goal", 4.0, -2.0)]
    rc, _, err = await cli("fly_away")
    assert rc == 2 and "unknown command" in err
