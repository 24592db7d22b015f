"""MQTT ground link against a real mosquitto: telemetry out, commands validated in."""

import asyncio
import json
import time
from typing import Any

import aiomqtt
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import SecretStr

from agent.command_auth import CommandRejected, Verifier, new_key, sign
from agent.config import MqttConfig
from agent.groundlink import Command, CommandAuth, GroundLink, parse_command

KEY_HEX = new_key()
KEY = bytes.fromhex(KEY_HEX)
MODES = ("normal", "low_battery")
VALID: list[dict[str, Any]] = [
    {"cmd": "switch_mode", "mode": "low_battery"},
    {"cmd": "switch_mode", "mode": "normal", "override": True},
    {"cmd": "goal", "north_m": 12.5, "east_m": -3.0, "id": "g1"},
    {"cmd": "hold"},
    {"cmd": "resume"},
    {"cmd": "land"},
]


def _auth() -> CommandAuth:
    return CommandAuth(Verifier(KEY, "uav"), None, time.time)


def _signed(d: dict[str, Any], vehicle: str = "uav") -> bytes:
    return json.dumps(sign(KEY, d, vehicle, time.time())).encode()


@pytest.mark.parametrize("body", VALID)
def test_valid_commands_parse(body: dict[str, Any]) -> None:
    cmd = parse_command(_signed(body), _auth(), MODES)
    assert cmd.cmd == body["cmd"]


def _mutations() -> st.SearchStrategy[bytes]:
    """Payloads that must all be rejected: each is broken in at least one way. Those that
    are JSON objects are validly signed, so they are judged by the schema."""
    base = st.sampled_from(VALID)
    extra = (
        st.tuples(base, st.text(min_size=1, max_size=8))
        .filter(lambda t: t[1] not in Command.model_fields)
        .map(lambda t: {**t[0], t[1]: 1})
    )
    bad_field = st.sampled_from(
        [
            ("cmd", None),
            ("cmd", 3),
            ("cmd", "fly_away"),
            ("cmd", ""),
            ("mode", 3),
            ("mode", "fly_away"),
            ("mode", ""),
            ("mode", [1]),
            ("override", "yes"),
            ("override", 1),
            ("north_m", "x"),
            ("north_m", [1]),
            ("north_m", 1e9),
            ("east_m", True),
            ("id", "x" * 65),
        ]
    )
    bad_value = st.tuples(base, bad_field).map(lambda t: {**t[0], t[1][0]: t[1][1]})
    wrong_shape = st.sampled_from(
        [
            {"cmd": "switch_mode"},
            {"cmd": "goal", "north_m": 1.0},
            {"cmd": "hold", "mode": "normal"},
            {"cmd": "land", "override": True},
            {"cmd": "switch_mode", "mode": "turbo"},
        ]
    )
    as_signed = st.one_of(extra, bad_value, wrong_shape).map(_signed)
    junk = st.one_of(
        st.binary(max_size=64),
        st.text(max_size=40).map(str.encode),
        st.just(b"[1, 2]"),
        st.just(b"[" * 5000),
        st.just(b"x" * 5000),
    )
    return st.one_of(as_signed, junk)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(_mutations())
def test_malformed_commands_are_rejected(payload: bytes) -> None:
    applied: list[Command] = []
    link = GroundLink(MqttConfig(), "uav", MODES, applied.append, lambda: 0.0, auth=_auth())
    assert link.handle(payload) is None
    assert applied == [] and link.rejected == 1 and link.accepted == 0  # nothing changed
    with pytest.raises(CommandRejected):
        parse_command(payload, _auth(), MODES)


def test_commands_are_disabled_without_a_key() -> None:
    with pytest.raises(CommandRejected, match="disabled"):
        parse_command(_signed(VALID[3]), CommandAuth(), MODES)


def _cfg(b: Any, **kw: Any) -> MqttConfig:
    return MqttConfig(
        enabled=True,
        host=b.host,
        port=b.port,
        username=b.username,
        password=SecretStr(b.password) if b.password else None,
        command_key=SecretStr(KEY_HEX),
        status_hz=50,
        **kw,
    )


async def _wait(pred: Any, timeout_s: float = 10.0) -> None:
    t_end = asyncio.get_running_loop().time() + timeout_s
    while not pred():
        if asyncio.get_running_loop().time() > t_end:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.02)


async def test_link_publishes_and_takes_only_valid_commands(broker: Any) -> None:
    got: list[Command] = []
    loop = asyncio.get_running_loop()
    link = GroundLink(_cfg(broker), "uav-7", MODES, got.append, loop.time)
    task = asyncio.create_task(link.run())
    seen: dict[str, list[Any]] = {}
    async with aiomqtt.Client(
        broker.host, broker.port, username=broker.username, password=broker.password
    ) as client:
        await client.subscribe("safenav/uav-7/#")
        await _wait(lambda: link.connected)

        async def listen() -> None:
            async for m in client.messages:
                seen.setdefault(str(m.topic), []).append(m.payload)

        lt = asyncio.create_task(listen())
        link.publish_state(
            {"t_s": 1.0, "mode": "normal", "speed_kph": float("nan")},
            {"R1": {"lower": -1.0, "upper": 2.0, "status": "undecided"}},
        )
        link.publish_mode("normal", "start")
        bad = [
            b"{",
            json.dumps({**VALID[0], "token": "nope"}).encode(),
            _signed({"cmd": "self_destruct"}, "uav-7"),
        ]
        for p in bad:
            await client.publish("safenav/uav-7/cmd", p, qos=1)
        await client.publish("safenav/uav-7/cmd", _signed(VALID[2], "uav-7"), qos=1)
        await _wait(lambda: len(seen.get("safenav/uav-7/cmd/result", [])) == 4)
        lt.cancel()
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    assert [c.cmd for c in got] == ["goal"] and got[0].north_m == 12.5
    assert link.rejected == 3 and link.accepted == 1
    results = [json.loads(p) for p in seen["safenav/uav-7/cmd/result"]]
    assert [r["accepted"] for r in results] == [False, False, False, True]
    assert "unsigned" in results[1]["reason"]
    assert seen["safenav/uav-7/status"][0] == b"online"
    state = json.loads(seen["safenav/uav-7/state"][0])
    assert state["mode"] == "normal" and state["speed_kph"] is None  # NaN -> null
    assert json.loads(seen["safenav/uav-7/robustness"][0])["R1"]["upper"] == 2.0


async def test_broker_down_then_up_never_blocks(broker_factory: Any) -> None:
    """Publishing while the broker is down returns at once; the link connects when the
    broker appears and then delivers the newest messages."""
    proc, b = broker_factory(auth=False)
    proc.terminate()
    proc.wait(5)
    loop = asyncio.get_running_loop()
    link = GroundLink(_cfg(b), "uav-8", MODES, lambda c: None, loop.time, outbox_size=8)
    task = asyncio.create_task(link.run())
    t0 = loop.time()
    for k in range(100):
        link.publish_event({"t_s": float(k), "kind": "tick"})
    assert loop.time() - t0 < 0.05 and len(link.outbox) == 8  # bounded: the oldest dropped
    await asyncio.sleep(1.0)
    assert not link.connected and task.done() is False
    # the broker comes back on the same port
    import shutil
    import subprocess
    from pathlib import Path

    conf = Path(proc.args[2]).read_text()
    cf = Path(proc.args[2])
    cf.write_text(conf)
    p2 = subprocess.Popen(
        [shutil.which("mosquitto") or "/usr/sbin/mosquitto", "-c", str(cf)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        await _wait(lambda: link.connected, 40)
        await _wait(lambda: not link.outbox, 10)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        p2.terminate()
        p2.wait(5)
    assert link.connects == 1


async def test_wrong_credentials_are_survived(broker: Any) -> None:
    broker.password = "wrong"
    loop = asyncio.get_running_loop()
    link = GroundLink(_cfg(broker), "uav-9", MODES, lambda c: None, loop.time)
    task = asyncio.create_task(link.run())
    await asyncio.sleep(1.5)
    assert not link.connected and not task.done()
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
