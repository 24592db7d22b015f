"""The suite in two parts: the CPU-bound tests (pure code and lockstep flights, whose
simulated time does not depend on the machine's load) run on both cores with pytest-xdist,
then the tests that run in wall-clock time (real PX4 SITL, the real-time agent, MAVSDK over
UDP, the MQTT broker, camera streams, subprocesses with deadlines) run alone, one at a time,
so a busy neighbour cannot make them late. The README's test command runs both:
`python -m pytest -n 2 --dist loadgroup -m "not serial" && python -m pytest -m serial`.
In the parallel part tests are shared out one by one, except that a file with a module-scoped
fixture (a campaign, a lockstep flight several tests read) stays on one worker, so the
fixture is built once. A bare `python -m pytest` still runs everything, serially."""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

# files whose tests keep wall-clock deadlines (a setpoint stream, a broker, a process)
SERIAL = {
    "px4/test_px4_paper.py",
    "px4/test_px4_sitl.py",
    "sim/test_agent_realtime.py",
    "sim/test_sitl_run.py",
    "sim/test_px4_battery_drop.py",
    "flight/test_mavsdk_flight.py",
    "flight/test_raw_link.py",
    "flight/test_cli_vehicle.py",
    "runtime/test_groundlink.py",
    "runtime/test_groundlink_tls.py",
    "perception/test_color_and_camera.py",
}


def _shares_a_module_fixture(item: pytest.Item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    defs = info.name2fixturedefs.values() if info is not None else ()
    return any(fd.scope in ("module", "package", "class") for fds in defs for fd in fds)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        rel = Path(str(item.path)).resolve().relative_to(HERE).as_posix()
        if rel in SERIAL or item.get_closest_marker("px4") is not None:
            item.add_marker(pytest.mark.serial)
        elif _shares_a_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(name=rel))


def pytest_sessionstart(session: pytest.Session) -> None:
    """Every SERIAL entry names a file that exists (a renamed file must not slip into the
    parallel part unnoticed)."""
    missing = sorted(p for p in SERIAL if not (HERE / p).is_file())
    if missing:
        raise pytest.UsageError(f"tests/conftest.py SERIAL names missing files: {missing}")
