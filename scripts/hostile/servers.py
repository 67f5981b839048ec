"""Local peers that misbehave: TCP sockets that accept and never answer, closed ports, UDP sinks,
an HTTP server that answers garbage. Each runs in a daemon thread; :meth:`Servers.close_all` ends them."""

from __future__ import annotations

import select
import socket
import threading
import time


class _Server:
    def __init__(self) -> None:
        self.stop = threading.Event()
        self.sockets: list[socket.socket] = []
        self.thread: threading.Thread | None = None

    def close(self) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join(timeout=2)
        for s in self.sockets:
            try:
                s.close()
            except OSError:
                pass


class SilentTCP(_Server):
    """Accepts every connection and never sends a byte; ``accepted`` holds the times."""

    def __init__(self, host: str = "127.0.0.1") -> None:
        super().__init__()
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.listener = socket.socket(fam, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((host, 0))
        self.listener.listen(64)
        self.port = self.listener.getsockname()[1]
        self.sockets.append(self.listener)
        self.accepted: list[float] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def first(self) -> float | None:
        return self.accepted[0] if self.accepted else None

    def _run(self) -> None:
        while not self.stop.is_set():
            r, _, _ = select.select([self.listener], [], [], 0.05)
            if r:
                try:
                    conn, _ = self.listener.accept()
                except OSError:
                    continue
                self.sockets.append(conn)  # held open, never answered, never read
                self.accepted.append(time.monotonic())


class GarbageHTTP(_Server):
    """Answers every request with HTTP 200 and seeded junk bytes (not a raster)."""

    def __init__(self, payload: bytes) -> None:
        super().__init__()
        self.listener = socket.socket()
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(64)
        self.port = self.listener.getsockname()[1]
        self.sockets.append(self.listener)
        self.payload = payload
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            r, _, _ = select.select([self.listener], [], [], 0.05)
            if not r:
                continue
            try:
                conn, _ = self.listener.accept()
                conn.settimeout(2)
                conn.recv(65536)
                head = (f"HTTP/1.1 200 OK\r\nContent-Length: {len(self.payload)}\r\n"
                        "Accept-Ranges: none\r\nConnection: close\r\n\r\n").encode()  # fmt: skip
                conn.sendall(head + self.payload)
                conn.close()
            except OSError:
                continue


class UdpSink(_Server):
    """A UDP port that reads and counts datagrams and never answers (a dead peer)."""

    def __init__(self) -> None:
        super().__init__()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.sockets.append(self.sock)
        self.count = 0
        self.first: float | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            r, _, _ = select.select([self.sock], [], [], 0.05)
            if r:
                try:
                    self.sock.recv(65536)
                    self.count += 1
                    if self.first is None:
                        self.first = time.monotonic()
                except OSError:
                    continue


class Servers:
    def __init__(self) -> None:
        self.all: list[_Server] = []
        self.lock = threading.Lock()

    def _keep(self, s):
        with self.lock:
            self.all.append(s)
        return s

    def silent_tcp(self, host: str = "127.0.0.1") -> SilentTCP:
        return self._keep(SilentTCP(host))

    def garbage_http(self, payload: bytes) -> GarbageHTTP:
        return self._keep(GarbageHTTP(payload))

    def udp_sink(self) -> UdpSink:
        return self._keep(UdpSink())

    def range_http(self, payload: bytes, validators: bool = True) -> RangeHTTP:
        return self._keep(RangeHTTP(payload, validators))

    @staticmethod
    def closed_port(kind=socket.SOCK_STREAM) -> int:
        """A port nobody listens on (bound, then closed: the kernel will not hand it out at once)."""
        s = socket.socket(socket.AF_INET, kind)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()
        return port

    def close_all(self) -> None:
        with self.lock:
            servers, self.all = self.all, []
        for s in servers:
            s.close()


class RangeHTTP(_Server):
    """Serves one file at ``/dem.tif`` with HTTP range requests, as a Cloud-Optimised GeoTIFF
    server does; ``payload`` may be replaced while it runs (the DEM updated on the server).
    ``validators``: send an ETag and a Last-Modified derived from the payload (a server that
    sends neither cannot tell a client that the file changed). Other paths are 404."""

    def __init__(self, payload: bytes, validators: bool = True) -> None:
        import hashlib
        from email.utils import formatdate
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        super().__init__()
        self.payload = payload
        self.validators = validators
        self.version = 0
        self.requests: list[str] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # quiet
                pass

            def _head(self, status: int, length: int, extra: dict) -> None:
                self.send_response(status)
                self.send_header("Content-Length", str(length))
                self.send_header("Accept-Ranges", "bytes")
                if server.validators:
                    self.send_header("ETag", '"' + hashlib.sha256(server.payload).hexdigest()[:16] + '"')
                    self.send_header("Last-Modified", formatdate(1_700_000_000 + 3600 * server.version, usegmt=True))
                for k, v in extra.items():
                    self.send_header(k, v)
                self.end_headers()

            def _serve(self, body: bool) -> None:
                server.requests.append(f"{self.command} {self.path} {self.headers.get('Range', '')}")
                if self.path != "/dem.tif":
                    self.send_response(404)
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                data = server.payload
                rng = self.headers.get("Range")
                if rng and rng.startswith("bytes="):
                    a, _, b = rng[6:].partition("-")
                    start = int(a) if a else 0
                    end = min(int(b) if b else len(data) - 1, len(data) - 1)
                    part = data[start : end + 1]
                    self._head(206, len(part), {"Content-Range": f"bytes {start}-{end}/{len(data)}"})
                    if body:
                        self.wfile.write(part)
                    return
                self._head(200, len(data), {})
                if body:
                    self.wfile.write(data)

            def do_GET(self) -> None:  # noqa: N802 (http.server's names)
                self._serve(True)

            def do_HEAD(self) -> None:  # noqa: N802
                self._serve(False)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def replace(self, payload: bytes) -> None:
        self.payload = payload
        self.version += 1

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        super().close()
