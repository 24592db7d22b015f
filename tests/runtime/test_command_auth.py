"""Signed commands: tampering, timestamps, replays and missing fields are all rejected with
no state change; a valid command is applied exactly once; the key never leaves the agent."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import SecretStr

from agent.command_auth import CommandRejected, Verifier, canonical, new_key, sign, signature
from agent.config import ConfigError, MqttConfig, load_config
from agent.groundlink import Command, CommandAuth, GroundLink, parse_command

KEY_HEX = new_key()
KEY = bytes.fromhex(KEY_HEX)
MODES = ("normal", "low_battery")
VEHICLE = "uav-7"
NOW = 1_800_000_000.0  # the agent's wall clock in these tests (unix s)
BODIES: list[dict[str, Any]] = [
    {"cmd": "switch_mode", "mode": "low_battery"},
    {"cmd": "goal", "north_m": 12.5, "east_m": -3.0, "id": "g1"},
    {"cmd": "hold"},
    {"cmd": "resume"},
    {"cmd": "land", "id": "final"},
]


class Clock:
    def __init__(self, t: float = NOW) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _link(clock: Clock | None = None, window_s: float = 5.0, **kw: Any) -> tuple[GroundLink, list]:
    applied: list[Command] = []
    auth = CommandAuth(Verifier(KEY, VEHICLE, window_s, **kw), None, clock or Clock())
    link = GroundLink(MqttConfig(), VEHICLE, MODES, applied.append, lambda: 0.0, auth=auth)
    return link, applied


def _signed(body: dict[str, Any], t: float = NOW, key: bytes = KEY, **kw: Any) -> dict[str, Any]:
    return sign(key, body, kw.pop("vehicle", VEHICLE), t, **kw)


def _bytes(d: dict[str, Any]) -> bytes:
    return json.dumps(d).encode()


def _results(link: GroundLink) -> list[dict[str, Any]]:
    return [json.loads(p) for t, p, _ in link.outbox if t.endswith("cmd/result")]


@pytest.mark.parametrize("body", BODIES)
def test_a_signed_command_is_applied_exactly_once(body: dict[str, Any]) -> None:
    link, applied = _link()
    payload = _bytes(_signed(body))
    assert link.handle(payload) is not None
    assert link.handle(payload) is None  # MQTT QoS 1 redelivery: the same nonce again
    assert [c.cmd for c in applied] == [body["cmd"]]
    first, second = _results(link)
    assert first["accepted"] and first["nonce"] == json.loads(payload)["nonce"]
    assert not second["accepted"] and "replayed" in second["reason"]
    assert second["nonce"] == first["nonce"]  # the sender can match its answer


def _tampered() -> st.SearchStrategy[tuple[str, bytes, bytes]]:
    """(what, original, tampered): each tampered payload differs from a valid one."""
    base = st.sampled_from(BODIES).map(_signed)

    def flip(t: tuple[dict[str, Any], int, int]) -> tuple[str, bytes, bytes]:
        d, pos, bit = t
        raw = bytearray(_bytes(d))
        raw[pos % len(raw)] ^= 1 << bit
        return "flipped bit", _bytes(d), bytes(raw)

    flipped = st.tuples(base, st.integers(0, 10_000), st.integers(0, 7)).map(flip)

    def change(t: tuple[dict[str, Any], str, Any]) -> tuple[str, bytes, bytes]:
        d, k, v = t
        return f"changed {k}", _bytes(d), _bytes({**d, k: v})

    changed = st.tuples(
        base,
        st.sampled_from(["cmd", "mode", "north_m", "east_m", "id", "vehicle", "ts_ms", "nonce"]),
        st.one_of(st.text(max_size=8), st.integers(-5, 5), st.floats(-1e3, 1e3), st.none()),
    ).map(change)

    def drop(t: tuple[dict[str, Any], str]) -> tuple[str, bytes, bytes]:
        d, k = t
        return f"missing {k}", _bytes(d), _bytes({x: v for x, v in d.items() if x != k})

    missing = st.tuples(base, st.sampled_from(["vehicle", "ts_ms", "nonce", "sig", "cmd"])).map(
        drop
    )

    def resign(t: tuple[dict[str, Any], float, str]) -> tuple[str, bytes, bytes]:
        d, dt_s, how = t
        body = {k: v for k, v in d.items() if k not in ("vehicle", "ts_ms", "nonce", "sig")}
        if how == "time":  # validly signed, outside the +-5 s window
            return "stale/future", b"", _bytes(_signed(body, NOW + dt_s))
        if how == "key":
            return "other key", b"", _bytes(_signed(body, key=bytes(32)))
        return "other vehicle", b"", _bytes(_signed(body, vehicle="uav-8"))

    resigned = st.tuples(
        base,
        st.one_of(st.floats(5.01, 1e6), st.floats(-1e6, -5.01)),
        st.sampled_from(["time", "key", "vehicle"]),
    ).map(resign)
    plain = base.map(
        lambda d: (
            "plain token",
            b"",
            _bytes({**{k: v for k, v in d.items() if k != "sig"}, "token": "x"}),
        )
    )
    return st.one_of(flipped, changed, missing, resigned, plain)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(_tampered())
def test_tampered_commands_are_rejected_with_no_state_change(
    case: tuple[str, bytes, bytes],
) -> None:
    what, original, tampered = case
    if original:
        try:
            same = json.loads(tampered) == json.loads(original)
        except ValueError:
            same = False
        if same:  # the flip left the same content (e.g. inside whitespace): not a tampering
            return
    link, applied = _link()
    assert link.handle(tampered) is None, what
    assert applied == [] and link.accepted == 0 and link.rejected == 1
    assert link.auth.verifier is not None
    assert link.auth.verifier.remembered == 0  # a rejected command uses up no nonce
    reason = _results(link)[0]["reason"]
    assert KEY_HEX not in reason and signature(KEY, json.loads(original or tampered)) not in reason


def test_reordered_fields_are_the_same_command_and_so_a_replay() -> None:
    link, applied = _link()
    d = _signed(BODIES[1])
    assert link.handle(_bytes(d)) is not None
    reordered = dict(reversed(list(d.items())))
    assert _bytes(reordered) != _bytes(d)
    assert link.handle(_bytes(reordered)) is None
    assert "replayed" in _results(link)[-1]["reason"]
    swapped = {**d, "north_m": d["east_m"], "east_m": d["north_m"]}  # same fields, new meaning
    assert link.handle(_bytes(swapped)) is None
    assert "bad signature" in _results(link)[-1]["reason"] and len(applied) == 1


def test_a_new_command_cannot_reuse_a_nonce() -> None:
    link, applied = _link()
    first = _signed(BODIES[2], nonce="n" * 20)
    assert link.handle(_bytes(first)) is not None
    again = _signed(BODIES[4], NOW + 1.0, nonce="n" * 20)  # validly signed, same nonce
    assert link.handle(_bytes(again)) is None and [c.cmd for c in applied] == ["hold"]


def test_the_window_is_around_the_agents_clock_and_configurable() -> None:
    clock = Clock()
    link, applied = _link(clock, window_s=2.0)
    assert link.handle(_bytes(_signed(BODIES[2], NOW - 1.9))) is not None
    assert link.handle(_bytes(_signed(BODIES[2], NOW + 1.9))) is not None
    assert link.handle(_bytes(_signed(BODIES[2], NOW - 2.1))) is None
    assert "old" in _results(link)[-1]["reason"]
    assert link.handle(_bytes(_signed(BODIES[2], NOW + 2.1))) is None
    assert "future" in _results(link)[-1]["reason"]
    clock.t = NOW + 100  # later, the clock has moved on: a command signed then is old
    assert link.handle(_bytes(_signed(BODIES[3], NOW))) is None
    assert len(applied) == 2


def test_nonce_memory_is_bounded_and_fails_closed() -> None:
    clock = Clock()
    link, applied = _link(clock, window_s=5.0, capacity=8)
    v = link.auth.verifier
    assert v is not None
    for k in range(8):
        assert link.handle(_bytes(_signed(BODIES[2], NOW))) is not None, k
    assert link.handle(_bytes(_signed(BODIES[2], NOW))) is None  # full of unexpired nonces
    assert "too many" in _results(link)[-1]["reason"] and v.remembered == 8
    clock.t = NOW + 5.5  # they have left the window: forgotten, and new ones fit
    assert link.handle(_bytes(_signed(BODIES[2], clock.t))) is not None
    assert v.remembered == 1 and len(applied) == 9


def test_canonical_form_is_sorted_compact_and_refuses_non_finite() -> None:
    assert canonical({"b": 1, "a": [1.5, "x"]}) == b'{"a":[1.5,"x"],"b":1}'
    with pytest.raises(CommandRejected, match="not signable"):
        canonical({"north_m": float("nan")})
    link, _ = _link()
    raw = _bytes(_signed(BODIES[1])).replace(b"12.5", b"NaN")
    assert link.handle(raw) is None


def test_plain_token_only_when_allowed_and_never_with_a_signature() -> None:
    with pytest.raises(ValueError, match="allow_plain_token"):
        MqttConfig(command_token=SecretStr("t"))
    cfg = MqttConfig(command_token=SecretStr("tok"), allow_plain_token=True)
    auth = CommandAuth.from_config(cfg, VEHICLE)
    assert auth.verifier is None and auth.token == "tok"
    cmd = parse_command(_bytes({"cmd": "land", "token": "tok"}), auth, MODES)
    assert cmd.cmd == "land"
    with pytest.raises(CommandRejected, match="wrong token"):
        parse_command(_bytes({"cmd": "land", "token": "tik"}), auth, MODES)
    signed_auth = CommandAuth(Verifier(KEY, VEHICLE), None, Clock())
    with pytest.raises(CommandRejected, match="unsigned"):
        parse_command(_bytes({"cmd": "land", "token": "tok"}), signed_auth, MODES)
    both = _signed({"cmd": "land", "token": "tok"})
    with pytest.raises(CommandRejected, match="carries no token"):
        parse_command(_bytes(both), signed_auth, MODES)
    with pytest.raises(CommandRejected, match="disabled"):
        parse_command(_bytes(_signed({"cmd": "land"})), CommandAuth(), MODES)


def test_refusals_of_the_runtime_are_answered_and_count_as_rejected() -> None:
    def refuse(cmd: Command) -> None:
        raise CommandRejected("refused: the battery is low")

    auth = CommandAuth(Verifier(KEY, VEHICLE), None, Clock())
    link = GroundLink(MqttConfig(), VEHICLE, MODES, refuse, lambda: 0.0, auth=auth)
    assert link.handle(_bytes(_signed(BODIES[0]))) is None
    assert _results(link)[0] == {
        "accepted": False,
        "reason": "refused: the battery is low",
        "nonce": _results(link)[0]["nonce"],
    }
    assert link.rejected == 1 and link.accepted == 0


def _write_cfg(tmp: Path, mqtt: str) -> Path:
    p = tmp / "agent.yaml"
    p.write_text(f"rules_file: rules.yaml\nmqtt:\n{mqtt}")
    return p


def test_config_refuses_bad_keys_and_missing_files(tmp_path: Path) -> None:
    (tmp_path / "cmd.key").write_text("not hex\n")
    cfg = _write_cfg(tmp_path, "  enabled: true\n  command_key_file: cmd.key\n")
    with pytest.raises(ConfigError, match=r"agent.yaml:4: mqtt.command_key_file: .*64 hex"):
        load_config(cfg)
    (tmp_path / "cmd.key").write_text(KEY_HEX + "\n")
    assert load_config(cfg).mqtt.signing_key() == KEY  # relative to the config's folder
    cfg = _write_cfg(tmp_path, "  enabled: true\n  tls: true\n  ca_file: nope.crt\n")
    with pytest.raises(ConfigError, match=r"mqtt.ca_file: file not found"):
        load_config(cfg)
    cfg = _write_cfg(tmp_path, "  enabled: true\n  command_token: abc\n")
    with pytest.raises(ConfigError, match="allow_plain_token"):
        load_config(cfg)
    cfg = _write_cfg(tmp_path, "  enabled: true\n  cert_file: c.crt\n  key_file: c.key\n")
    with pytest.raises(ConfigError, match="only with tls"):
        load_config(cfg)
