"""Signed ground-link commands (pure): HMAC-SHA256, a timestamp window, a nonce cache.

Modelled on MAVLink 2 message signing: a shared secret key that never travels, a sender
timestamp the receiver checks against its own clock, and a replay cache. A signed command is
a JSON object

    {"cmd": ..., <its fields>, "vehicle": <id>, "ts_ms": <sender unix ms>,
     "nonce": <16-64 of [A-Za-z0-9_-]>, "sig": <64 hex digits>}

where `sig` = HMAC-SHA256(key, canonical(command without "sig")) and canonical is JSON with
sorted keys, no whitespace, ASCII only, no NaN/Infinity (what `canonical` below returns; the
same as Python's `json.dumps(d, sort_keys=True, separators=(",", ":"))`). The signature covers
the content, not the byte order: a reordered copy of a command is the same command and is
rejected as a replay of its nonce. `vehicle` binds a command to one vehicle, so a command for
one vehicle cannot be replayed to another that shares the key.

Nonces are remembered for the window (older commands are rejected by their timestamp anyway),
at most `capacity` of them: when the cache is full of unexpired nonces, new commands are
refused (fail closed) rather than forgetting one that could then be replayed.
"""

from __future__ import annotations

import hashlib
import heapq
import hmac
import json
import re
import secrets
from pathlib import Path
from typing import Any

KEY_BYTES = 32
NONCE_RE = re.compile(r"^[A-Za-z0-9_-]{16,64}$")
SIG_RE = re.compile(r"^[0-9a-f]{64}$")


class CommandRejected(ValueError):
    """A command that is not applied; the message is safe to publish (it never holds key
    material or the expected signature)."""


class KeyFileError(ValueError):
    pass


def canonical(data: dict[str, Any]) -> bytes:
    """The bytes that are signed: sorted keys, no whitespace, ASCII, finite numbers only."""
    try:
        text = json.dumps(
            data, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
        )
    except ValueError as e:
        raise CommandRejected(f"not signable: {e}") from None
    return text.encode("ascii")


def signature(key: bytes, data: dict[str, Any]) -> str:
    body = {k: v for k, v in data.items() if k != "sig"}
    return hmac.new(key, canonical(body), hashlib.sha256).hexdigest()


def sign(
    key: bytes, command: dict[str, Any], vehicle: str, now_unix_s: float, nonce: str | None = None
) -> dict[str, Any]:
    """`command` with vehicle, ts_ms, nonce and sig added (what `safenav cmd` publishes)."""
    out = dict(command)
    out.update(vehicle=vehicle, ts_ms=int(round(now_unix_s * 1000)))
    out["nonce"] = nonce if nonce is not None else secrets.token_urlsafe(18)
    out.pop("sig", None)
    out["sig"] = signature(key, out)
    return out


def new_key() -> str:
    """A fresh key as the key file holds it: 64 hex digits (32 random bytes)."""
    return secrets.token_hex(KEY_BYTES)


def parse_key(text: str, where: str) -> bytes:
    s = text.strip()
    if len(s) != 2 * KEY_BYTES or not re.fullmatch(r"[0-9a-fA-F]+", s):
        raise KeyFileError(
            f"{where}: expected {2 * KEY_BYTES} hexadecimal digits (a {KEY_BYTES}-byte key; "
            "`safenav cmd keygen FILE` writes one)"
        )
    return bytes.fromhex(s)


def read_key_file(path: Path) -> bytes:
    try:
        text = Path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as e:
        raise KeyFileError(f"{path}: cannot read the command key: {e}") from None
    return parse_key(text, str(path))


class Verifier:
    """Checks signature, vehicle, timestamp window and nonce of parsed commands.

    `check(data, now_unix_s)` raises `CommandRejected` or returns (and remembers the nonce);
    the checks run in that order, so an unsigned sender can neither fill the nonce cache nor
    learn anything but "bad signature".
    """

    def __init__(
        self, key: bytes, vehicle: str, window_s: float = 5.0, capacity: int = 1024
    ) -> None:
        if len(key) < 16:
            raise ValueError("a command key has at least 16 bytes")
        self._key = key
        self.vehicle = vehicle
        self.window_s = window_s
        self.capacity = capacity
        self._seen: set[str] = set()
        self._expiry: list[tuple[float, str]] = []  # heap of (unix s it expires, nonce)

    def check(self, data: dict[str, Any], now_unix_s: float) -> None:
        sig = data.get("sig")
        if not isinstance(sig, str) or not SIG_RE.fullmatch(sig):
            raise CommandRejected("unsigned: 'sig' must be 64 lowercase hex digits")
        if not hmac.compare_digest(sig, signature(self._key, data)):
            raise CommandRejected("bad signature")
        if data.get("vehicle") != self.vehicle:
            raise CommandRejected(f"vehicle: addressed to {data.get('vehicle')!r}, not this one")
        ts = data.get("ts_ms")
        if not isinstance(ts, int) or isinstance(ts, bool):
            raise CommandRejected("ts_ms: expected an integer (sender's unix time in ms)")
        nonce = data.get("nonce")
        if not isinstance(nonce, str) or not NONCE_RE.fullmatch(nonce):
            raise CommandRejected("nonce: expected 16-64 characters of [A-Za-z0-9_-]")
        offset_s = ts / 1000.0 - now_unix_s
        if abs(offset_s) > self.window_s:
            when = "in the future" if offset_s > 0 else "old"
            raise CommandRejected(
                f"ts_ms: {abs(offset_s):.1f} s {when}, outside the +-{self.window_s:g} s window"
            )
        self._expire(now_unix_s)
        if nonce in self._seen:
            raise CommandRejected("replayed: this nonce was already used")
        if len(self._seen) >= self.capacity:
            raise CommandRejected(
                f"too many commands: {self.capacity} in the last {self.window_s:g} s"
            )
        # a nonce is forgotten once its timestamp has left the window
        self._seen.add(nonce)
        heapq.heappush(self._expiry, (ts / 1000.0 + self.window_s, nonce))

    def _expire(self, now_unix_s: float) -> None:
        while self._expiry and self._expiry[0][0] < now_unix_s:
            self._seen.discard(heapq.heappop(self._expiry)[1])

    @property
    def remembered(self) -> int:
        return len(self._seen)
