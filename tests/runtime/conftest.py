"""Real mosquitto brokers per test (installed by .ci/run); see tests/brokers.py."""

import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.brokers import Broker, start


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    b = start(tmp_path, auth=True)
    yield b
    b.stop()


@pytest.fixture
def broker_factory(tmp_path: Path) -> Iterator[Any]:
    made: list[Broker] = []

    def make(auth: bool = True, **kw: Any) -> tuple[subprocess.Popen[bytes], Broker]:
        b = start(tmp_path, auth=auth, **kw)
        made.append(b)
        assert b.proc is not None
        return b.proc, b

    yield make
    for b in made:
        b.stop()
