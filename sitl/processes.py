"""Starting the simulator as separate processes (as PX4 SITL runs beside the agent)."""

from __future__ import annotations

import socket
import subprocess
import sys


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def spawn_sitl(*args: str, quiet: bool = False) -> subprocess.Popen[str]:
    """`python -m sitl ARGS...`; stdout is a pipe (the first line says where it serves)
    unless `quiet`."""
    out = subprocess.DEVNULL if quiet else subprocess.PIPE
    return subprocess.Popen(
        [sys.executable, "-m", "sitl", *args],
        stdout=out,
        stderr=subprocess.DEVNULL if quiet else None,
        text=True,
    )


def spawn_vehicle(
    listen_port: int, send_port: int, *extra: str, quiet: bool = False
) -> subprocess.Popen[str]:
    return spawn_sitl(
        "vehicle",
        "--listen",
        f"127.0.0.1:{listen_port}",
        "--send-to",
        f"127.0.0.1:{send_port}",
        *extra,
        quiet=quiet,
    )
