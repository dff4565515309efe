"""The vehicle simulator's camera as a video stream: MJPEG over HTTP.

A real drone's FPV arrives as a network stream; the simulator offers the same, so the
console reads it with ``FreshestFrameReader`` (OpenCV's FFmpeg backend) exactly as it
would a drone's. ``GET /fpv.mjpg`` is a ``multipart/x-mixed-replace`` stream of JPEG
frames rendered at the simulated vehicle's pose at ``fps``; ``GET /fpv.jpg`` one frame.
Bound to loopback unless told otherwise.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

BOUNDARY = "sparfpv"


class FpvStreamServer:
    """Serves ``render()`` (an (H, W, 3) RGB image) as MJPEG; ``start`` / ``stop``."""

    def __init__(
        self,
        render: Callable[[], np.ndarray],
        *,
        host: str = "127.0.0.1",
        port: int = 8554,
        fps: float = 15.0,
        quality: int = 85,
    ) -> None:
        if not 0 < fps <= 60:
            raise ValueError(f"fps must be in (0, 60], got {fps}")
        self.render = render
        self.fps = fps
        self.quality = quality
        self._stop = threading.Event()
        self._httpd = ThreadingHTTPServer((host, port), self._handler())
        self._httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The MJPEG stream's URL."""
        host, port = self._httpd.server_address[:2]
        return f"http://{host!s}:{port}/fpv.mjpg"

    def start(self) -> FpvStreamServer:
        """Serve on a background thread."""
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, name="fpv-stream", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, end open streams and free the port."""
        self._stop.set()
        self._httpd.shutdown()
        self._httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def jpeg(self) -> bytes:
        """The current view, JPEG-encoded."""
        bgr = cv2.cvtColor(self.render(), cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: object) -> None:
                pass  # one line per frame request would drown the terminal

            def do_GET(self) -> None:
                if self.path == "/fpv.jpg":
                    body = server.jpeg()
                    self.send_response(200)
                    self.send_header("Content-Type", "image/jpeg")
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    self.wfile.write(body)
                elif self.path == "/fpv.mjpg":
                    self._stream()
                else:
                    self.send_error(404, "the stream is /fpv.mjpg (one frame: /fpv.jpg)")

            def _stream(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                period = 1.0 / server.fps
                next_at = time.monotonic()
                try:
                    while not server._stop.is_set():
                        body = server.jpeg()
                        head = (
                            f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                            f"Content-Length: {len(body)}\r\n\r\n"
                        )
                        self.wfile.write(head.encode() + body + b"\r\n")
                        self.wfile.flush()
                        next_at += period
                        delay = next_at - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                        else:
                            next_at = time.monotonic()  # a slow client: no catching up
                except (BrokenPipeError, ConnectionResetError):
                    return  # the viewer went away

        return Handler
