"""A small threaded loopback HTTP server for tests: XYZ tiles from a folder, fixed routes, faults.

Bound to 127.0.0.1 on a free port (port 0). Not a mock: real sockets, real HTTP/1.1 through
:class:`http.server.ThreadingHTTPServer`.

* ``/tiles/{z}/{x}/{y}.png`` serves ``<tile_dir>/{z}/{x}/{y}.png`` (404 when absent).
* :meth:`TileServer.route` adds a fixed response for a path (any method), e.g. an Overpass
  ``/api/interpreter`` JSON or ``/api/status`` text, or one a function computes from the
  request's body (an Overpass answer to the query sent).
* :meth:`TileServer.inject` queues faults for a path, consumed one per request (then normal
  service resumes): an int status (``500``, ``404``...), ``("status", code, headers)``,
  ``("slow", seconds)`` (sleep before answering), ``"truncate"`` (serve the first half of the
  file with a matching Content-Length: a truncated PNG), ``"short_read"`` (announce the full
  Content-Length, send half, close), ``"drop"`` (close the connection without answering),
  ``("drip", seconds)`` (the answer one byte every ``seconds``), ``("declare", n)`` (a
  Content-Length of ``n`` bytes, whatever the body), ``"no_length"`` (no Content-Length: the body
  until the connection closes).
  :meth:`TileServer.always` makes a fault permanent for a path.
* Every request is logged in :attr:`TileServer.log` as ``(method, path, monotonic time, headers)``.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict, deque
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.1"

    def log_message(self, *args: Any) -> None:  # quiet
        pass

    def do_GET(self) -> None:  # noqa: N802
        self._serve()

    def do_POST(self) -> None:  # noqa: N802
        n = int(self.headers.get("Content-Length") or 0)
        body = self.rfile.read(n) if n else b""
        self._serve(body)

    def _send(self, code: int, body: bytes, headers: dict[str, str] | None = None, *, truncate: bool = False,
              short_read: bool = False, drip: float = 0.0, declare: int | None = None,
              no_length: bool = False) -> None:
        if truncate:  # a truncated file, served consistently
            body = body[: len(body) // 2]
        self.send_response(code)
        hdrs = {"Content-Type": "application/octet-stream", **(headers or {})}
        for k, v in hdrs.items():
            self.send_header(k, v)
        if not no_length:
            self.send_header("Content-Length", str(len(body) if declare is None else declare))
        if short_read or no_length or declare is not None:
            self.send_header("Connection", "close")
            self.close_connection = True
        self.end_headers()
        if drip:
            for i in range(len(body)):
                try:
                    self.wfile.write(body[i:i + 1])
                    self.wfile.flush()
                except (ConnectionError, OSError):  # the client gave up
                    return
                time.sleep(drip)
            return
        if short_read:  # fewer bytes than Content-Length announced, then close
            self.wfile.write(body[: len(body) // 2])
            self.wfile.flush()
            self.close_connection = True
            return
        self.wfile.write(body)

    def _serve(self, body: bytes = b"") -> None:
        srv = self.server.owner
        path = self.path.split("?")[0]
        srv._record(self.command, path, dict(self.headers.items()), body)
        with srv._lock:
            srv._inflight += 1
            srv.max_inflight = max(srv.max_inflight, srv._inflight)
        try:
            self._answer(srv, path, body)
        finally:
            with srv._lock:
                srv._inflight -= 1

    def _answer(self, srv: TileServer, path: str, request: bytes = b"") -> None:
        fault = srv._next_fault(path)
        truncate = short_read = no_length = False
        drip, declare = 0.0, None
        if fault is not None:
            if isinstance(fault, int):
                self._send(fault, b"fault", {"Content-Type": "text/plain"})
                return
            if fault == "drop":
                self.close_connection = True
                try:
                    self.connection.shutdown(2)
                except OSError:
                    pass
                return
            if fault == "truncate":
                truncate = True
            elif fault == "short_read":
                short_read = True
            elif fault == "no_length":
                no_length = True
            elif fault[0] == "drip":
                drip = float(fault[1])
            elif fault[0] == "declare":
                declare = int(fault[1])
            elif fault[0] == "slow":
                time.sleep(float(fault[1]))
            elif fault[0] == "status":
                self._send(int(fault[1]), b"fault", {"Content-Type": "text/plain", **dict(fault[2])})
                return
        if path in srv.routes:
            code, ctype, data = srv.routes[path]
            if callable(data):
                got = data(request)
                data = got.encode("utf-8") if isinstance(got, str) else got
            self._send(code, data, {"Content-Type": ctype}, truncate=truncate, short_read=short_read, drip=drip,
                       declare=declare, no_length=no_length)
            return
        if path.startswith("/tiles/") and srv.tile_dir is not None:
            rel = path[len("/tiles/"):]
            f = (srv.tile_dir / rel).resolve()
            if srv.tile_dir.resolve() in f.parents and f.is_file():
                ctype = "image/png" if f.suffix == ".png" else "image/jpeg"
                self._send(200, f.read_bytes(), {"Content-Type": ctype}, truncate=truncate, short_read=short_read,
                           drip=drip, declare=declare, no_length=no_length)
                return
        self._send(404, b"not found", {"Content-Type": "text/plain"})


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    owner: TileServer

    def handle_error(self, request: Any, client_address: Any) -> None:
        # clients that gave up (timeouts) close their socket: not an error of the server
        import sys

        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


class TileServer:
    """Loopback HTTP server (context manager); see the module docstring."""

    def __init__(self, tile_dir: str | Path | None = None):
        self.tile_dir = Path(tile_dir) if tile_dir is not None else None
        self.routes: dict[str, tuple[int, str, Any]] = {}
        self.log: list[tuple[str, str, float, dict[str, str]]] = []
        self.bodies: list[bytes] = []
        self._faults: dict[str, deque] = defaultdict(deque)
        self._always: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._inflight = 0
        #: Largest number of requests being answered at the same time.
        self.max_inflight = 0
        self._httpd = _Server(("127.0.0.1", 0), _Handler)
        self._httpd.owner = self
        self.port = int(self._httpd.server_address[1])
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)

    @property
    def url(self) -> str:
        """``http://127.0.0.1:<port>``."""
        return f"http://127.0.0.1:{self.port}"

    @property
    def template(self) -> str:
        """The XYZ template of the served tile folder."""
        return f"{self.url}/tiles/{{z}}/{{x}}/{{y}}.png"

    def route(self, path: str, body: bytes | str | Callable[[bytes], bytes | str], *,
              content_type: str = "application/json", code: int = 200) -> None:
        """Answer ``path`` with a fixed body, or with what ``body(request_body)`` returns."""
        data = body.encode("utf-8") if isinstance(body, str) else body
        self.routes[path] = (code, content_type, data)

    def inject(self, path: str, *faults: Any) -> None:
        """Queue faults for ``path`` (consumed one per request)."""
        with self._lock:
            self._faults[path].extend(faults)

    def always(self, path: str, fault: Any) -> None:
        """Make ``fault`` permanent for ``path`` (None removes it)."""
        with self._lock:
            if fault is None:
                self._always.pop(path, None)
            else:
                self._always[path] = fault

    def _next_fault(self, path: str) -> Any:
        with self._lock:
            q = self._faults.get(path)
            if q:
                return q.popleft()
            return self._always.get(path)

    def _record(self, method: str, path: str, headers: dict[str, str], body: bytes) -> None:
        with self._lock:
            self.log.append((method, path, time.monotonic(), headers))
            self.bodies.append(body)

    def requests_for(self, path: str | None = None, *, prefix: str | None = None) -> list[tuple[str, str, float, dict]]:
        """Logged requests for one path (or with a path prefix, or all)."""
        with self._lock:
            return [r for r in self.log if (path is None or r[1] == path) and (prefix is None or r[1].startswith(prefix))]

    def reset_log(self) -> None:
        """Forget the request log."""
        with self._lock:
            self.log.clear()
            self.bodies.clear()

    def start(self) -> TileServer:
        """Start serving in a daemon thread."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop and close the socket."""
        self._httpd.shutdown()
        self._httpd.server_close()

    def __enter__(self) -> TileServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
