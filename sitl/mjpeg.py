"""A real MJPEG-over-HTTP stream (multipart/x-mixed-replace), as IP cameras serve it, that
OpenCV's VideoCapture reads like any other camera URL."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

BOUNDARY = "safenavframe"


class MjpegServer:
    """Serves frames from `next_frame()` at `fps` on http://host:port/stream.mjpg.
    `next_frame` may return None to simulate a dropout (nothing is sent for that tick)."""

    def __init__(
        self,
        next_frame: Callable[[], np.ndarray | None],
        host: str = "127.0.0.1",
        port: int = 8554,
        fps: float = 10.0,
        quality: int = 85,
    ) -> None:
        self.next_frame = next_frame
        self.fps = fps
        self.quality = quality
        self._lock = threading.Lock()
        self._jpeg: bytes | None = None
        self._seq = 0
        self._stop = threading.Event()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:  # noqa: N802 - http.server's name
                if self.path.split("?")[0] != "/stream.mjpg":
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                seen = -1
                try:
                    while not server._stop.is_set():
                        jpeg, seq = server._current()
                        if jpeg is None or seq == seen:
                            time.sleep(0.005)
                            continue
                        seen = seq
                        self.wfile.write(
                            f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                            f"Content-Length: {len(jpeg)}\r\n\r\n".encode()
                        )
                        self.wfile.write(jpeg)
                        self.wfile.write(b"\r\n")
                        self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self.url = f"http://{host}:{self.port}/stream.mjpg"

    def _current(self) -> tuple[bytes | None, int]:
        with self._lock:
            return self._jpeg, self._seq

    def _produce(self) -> None:
        period = 1.0 / self.fps
        next_t = time.monotonic()
        while not self._stop.is_set():
            img = self.next_frame()
            if img is not None:
                ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
                if ok:
                    with self._lock:
                        self._jpeg, self._seq = buf.tobytes(), self._seq + 1
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def start(self) -> MjpegServer:
        threading.Thread(target=self.httpd.serve_forever, name="mjpeg-http", daemon=True).start()
        threading.Thread(target=self._produce, name="mjpeg-frames", daemon=True).start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()
