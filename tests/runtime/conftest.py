"""A real mosquitto broker per test module (installed by .ci/run)."""

import getpass
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest


@dataclass
class Broker:
    host: str
    port: int
    username: str | None = None
    password: str | None = None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(tmp: Path, auth: bool) -> tuple[subprocess.Popen[bytes], Broker]:
    exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    if not Path(exe).exists():
        pytest.fail("mosquitto is not installed (.ci/run installs it with apt-get)")
    port = _free_port()
    # as root, mosquitto drops to user "mosquitto", who cannot read the test's files
    conf = [f"listener {port} 127.0.0.1", "persistence false", f"user {getpass.getuser()}"]
    broker = Broker("127.0.0.1", port)
    if auth:
        pw = tmp / "passwd"
        subprocess.run(
            [
                shutil.which("mosquitto_passwd") or "mosquitto_passwd",
                "-b",
                "-c",
                str(pw),
                "pilot",
                "s3cret",
            ],
            check=True,
        )
        pw.chmod(0o600)
        conf += ["allow_anonymous false", f"password_file {pw}"]
        broker.username, broker.password = "pilot", "s3cret"
    else:
        conf += ["allow_anonymous true"]
    cf = tmp / "mosquitto.conf"
    cf.write_text("\n".join(conf) + "\n")
    proc = subprocess.Popen(
        [exe, "-c", str(cf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    t_end = time.monotonic() + 10
    while time.monotonic() < t_end:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return proc, broker
        except OSError:
            time.sleep(0.05)
    proc.kill()
    pytest.fail("mosquitto did not start")


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    proc, b = _start(tmp_path, auth=True)
    yield b
    proc.terminate()
    proc.wait(5)


@pytest.fixture
def broker_factory(tmp_path: Path) -> Iterator[object]:
    procs: list[subprocess.Popen[bytes]] = []

    def make(auth: bool = True) -> tuple[subprocess.Popen[bytes], Broker]:
        p, b = _start(tmp_path, auth)
        procs.append(p)
        return p, b

    yield make
    for p in procs:
        if p.poll() is None:
            p.terminate()
            p.wait(5)
