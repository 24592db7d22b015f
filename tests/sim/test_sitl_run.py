"""`python -m sitl run --scenario paper`: a vehicle MAVSDK flies and a camera OpenCV reads;
`python -m sitl camera` beside any PX4."""

from __future__ import annotations

import cv2

from agent.perception.camera import FrameSource
from sitl.processes import spawn_sitl, spawn_vehicle

from ..helpers import free_udp_port, vehicle_check


def _url(proc) -> str:
    line = proc.stdout.readline()
    assert "simulated camera (paper)" in line, line
    return line.split(": ", 1)[1].strip()


def test_sitl_run_serves_vehicle_and_camera():
    p_in, p_out, cam_port = free_udp_port(), free_udp_port(), free_udp_port()
    proc = spawn_sitl(
        "run",
        "--scenario",
        "paper",
        "--listen",
        f"127.0.0.1:{p_in}",
        "--send-to",
        f"127.0.0.1:{p_out}",
        "--camera-port",
        str(cam_port),
    )
    try:
        url = _url(proc)
        with FrameSource(url) as src:
            f = src.wait_newer(-1, 15.0)
            assert f is not None and f.image_bgr.shape == (352, 352, 3)
        cap = cv2.VideoCapture(url)  # a plain OpenCV client too
        ok, img = cap.read()
        cap.release()
        assert ok and img.shape == (352, 352, 3)
        out = vehicle_check(p_out)
        assert out.returncode == 0, out.stderr
        assert "remaining_percent=42.0" in out.stdout  # the scenario's battery
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_sitl_camera_renders_from_a_mavlink_pose():
    p_in, p_pose, cam_port = free_udp_port(), free_udp_port(), free_udp_port()
    veh = spawn_vehicle(p_in, p_pose, quiet=True)
    cam = spawn_sitl(
        "camera",
        "--scenario",
        "paper",
        "--mavlink",
        f"udpin://0.0.0.0:{p_pose}",
        "--port",
        str(cam_port),
    )
    try:
        with FrameSource(_url(cam)) as src:
            f = src.wait_newer(-1, 15.0)  # frames start once the first pose arrived
            assert f is not None and f.image_bgr.shape == (352, 352, 3)
    finally:
        for p in (cam, veh):
            p.terminate()
            p.wait(timeout=10)
