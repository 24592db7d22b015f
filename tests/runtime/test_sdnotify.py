"""systemd notify protocol over a real Unix datagram socket."""

import socket
from pathlib import Path

import pytest

from agent.sdnotify import Notifier, watchdog_period_s


def test_messages_arrive_on_the_socket(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = str(tmp_path / "notify.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.settimeout(2)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    n = Notifier()
    assert n.enabled
    assert n.ready("connected")
    assert server.recv(256) == b"READY=1\nSTATUS=connected"
    assert n.watchdog()
    assert server.recv(256) == b"WATCHDOG=1"
    assert n.stopping()
    assert server.recv(256) == b"STOPPING=1"
    n.close()
    server.close()


def test_abstract_socket(monkeypatch: pytest.MonkeyPatch) -> None:
    name = f"safenav-test-{id(monkeypatch)}"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind("\0" + name)
    server.settimeout(2)
    monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
    assert Notifier().watchdog()
    assert server.recv(64) == b"WATCHDOG=1"
    server.close()


def test_without_systemd_everything_is_a_no_op(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    n = Notifier()
    assert not n.enabled and not n.ready() and not n.watchdog()


def test_a_dead_socket_never_raises(tmp_path: Path) -> None:
    n = Notifier(address=str(tmp_path / "missing.sock"))
    assert n.enabled and not n.watchdog() and not n.watchdog()


def test_watchdog_period_is_half_of_watchdog_usec(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WATCHDOG_USEC", "4000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    assert watchdog_period_s() == 2.0
    monkeypatch.setenv("WATCHDOG_PID", "1")  # another process's watchdog
    assert watchdog_period_s() is None
