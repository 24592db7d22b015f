from __future__ import annotations

import io
import json

from agent.logs import bind_flight_context, clear_flight_context, configure_logging, get_logger


def test_json_lines_carry_the_flight_context():
    buf = io.StringIO()
    configure_logging("info", json_output=None, stream=buf)  # not a TTY -> JSON
    bind_flight_context(mode="normal", phase="fly", vehicle_id="v1")
    try:
        get_logger("t").info("setpoint", north_m_s=1.0)
        get_logger("t").debug("hidden")
    finally:
        clear_flight_context()
    lines = [json.loads(x) for x in buf.getvalue().splitlines()]
    assert len(lines) == 1
    rec = lines[0]
    assert rec["event"] == "setpoint" and rec["mode"] == "normal" and rec["phase"] == "fly"
    assert rec["vehicle_id"] == "v1" and rec["level"] == "info" and "timestamp" in rec


def test_console_output_when_forced():
    buf = io.StringIO()
    configure_logging("debug", json_output=False, stream=buf)
    get_logger("t").info("hello", x=1)
    out = buf.getvalue()
    assert "hello" in out and not out.startswith("{")
