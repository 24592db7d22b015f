"""`python -m sitl run --scenario paper`: a vehicle MAVSDK flies and a camera OpenCV reads."""

from __future__ import annotations

import subprocess
import sys
import time

import cv2

from agent.perception.camera import FrameSource

from ..flight.conftest import free_udp_port


def test_sitl_run_serves_vehicle_and_camera():
    p_in, p_out = free_udp_port(), free_udp_port()
    cam_port = free_udp_port()  # any free number; the HTTP server binds TCP
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl",
            "run",
            "--scenario",
            "paper",
            "--listen",
            f"127.0.0.1:{p_in}",
            "--send-to",
            f"127.0.0.1:{p_out}",
            "--camera-port",
            str(cam_port),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        first = proc.stdout.readline()
        assert "simulated camera (paper)" in first, first
        url = first.split(": ", 1)[1].strip()
        with FrameSource(url) as src:
            f = src.wait_newer(-1, 15.0)
            assert f is not None and f.image_bgr.shape == (352, 352, 3)
        cap = cv2.VideoCapture(url)  # a plain OpenCV client too
        ok, img = cap.read()
        cap.release()
        assert ok and img.shape == (352, 352, 3)
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "agent.cli",
                "vehicle",
                "check",
                "--url",
                f"udpin://0.0.0.0:{p_out}",
                "--timeout-s",
                "20",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 0, out.stderr
        assert "remaining_percent=40.0" in out.stdout  # the scenario's battery
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        time.sleep(0.1)


def test_sitl_camera_renders_from_a_mavlink_pose():
    """`python -m sitl camera --mavlink ...` beside any PX4 (here the simulated one)."""
    p_in, p_pose = free_udp_port(), free_udp_port()
    cam_port = free_udp_port()
    veh = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl",
            "vehicle",
            "--listen",
            f"127.0.0.1:{p_in}",
            "--send-to",
            f"127.0.0.1:{p_pose}",
        ],
        stdout=subprocess.DEVNULL,
    )
    cam = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl",
            "camera",
            "--scenario",
            "paper",
            "--mavlink",
            f"udpin://0.0.0.0:{p_pose}",
            "--port",
            str(cam_port),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        line = cam.stdout.readline()
        assert "simulated camera (paper)" in line
        url = line.split(": ", 1)[1].strip()
        with FrameSource(url) as src:
            f = src.wait_newer(-1, 15.0)  # frames start once the first pose arrived
            assert f is not None and f.image_bgr.shape == (352, 352, 3)
    finally:
        for p in (cam, veh):
            p.terminate()
            p.wait(timeout=10)
