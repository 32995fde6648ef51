"""qpik's dashboard server: the page of ``viz/`` and a WebSocket, on 127.0.0.1 only.

It runs tornado (already a dependency through meshcat) on its own thread and event
loop. ``broadcast`` may be called from any thread; a page that has not taken the
previous telemetry message gets no new one (frames are dropped, nothing queues up),
so a slow or closed page never slows the controller.
"""

from __future__ import annotations

import asyncio
import json
import threading
from typing import Any

import tornado.httpserver
import tornado.netutil
import tornado.web
import tornado.websocket

from ..paths import data_dir
from ..viz.origins import LOOPBACK, allowed_host, allowed_origin


class _Socket(tornado.websocket.WebSocketHandler):
    def initialize(self, server: DashboardServer) -> None:
        self.server = server
        self.pending: Any = None

    def prepare(self) -> None:
        self.server.check_host(self)

    def check_origin(self, origin: str) -> bool:
        return allowed_origin(origin, self.server.host, self.request.headers.get("Host"),
                              (self.server.port,))

    def open(self) -> None:
        self.server.clients.add(self)

    def on_message(self, message: str | bytes) -> None:
        reply = self.server.session.handle_message(message)
        try:
            self.write_message(json.dumps(reply))
        except tornado.websocket.WebSocketClosedError:
            pass

    def on_close(self) -> None:
        self.server.clients.discard(self)


class _Config(tornado.web.RequestHandler):
    def initialize(self, server: DashboardServer) -> None:
        self.server = server

    def prepare(self) -> None:
        self.server.check_host(self)

    def get(self) -> None:
        self.set_header("Content-Type", "application/javascript")
        self.set_header("Cache-Control", "no-store")
        self.write("window.QPIK = " + json.dumps(self.server.config) + ";\n")


class _Static(tornado.web.StaticFileHandler):
    def initialize(self, path: str, server: DashboardServer,  # type: ignore[override]
                   default_filename: str | None = None) -> None:
        super().initialize(path, default_filename)
        self.server = server

    def prepare(self) -> None:
        self.server.check_host(self)

    def set_extra_headers(self, path: str) -> None:
        self.set_header("Cache-Control", "no-store")


def bind(port: int, host: str = LOOPBACK) -> list:
    """The dashboard's listening sockets, bound now (its port is known before the MeshCat
    server starts, which must accept the dashboard's page)."""
    try:
        return tornado.netutil.bind_sockets(port, address=host)
    except OSError as exc:
        raise ValueError(f"the dashboard cannot listen on {host}:{port}: "
                         f"{exc.strerror}") from None


class DashboardServer:
    """Serves ``viz/`` at http://HOST:PORT/ for a :class:`DashboardSession` (127.0.0.1 and
    a free port unless told otherwise)."""

    def __init__(self, session: Any, config: dict[str, Any], port: int = 0,
                 host: str = LOOPBACK, sockets: list | None = None) -> None:
        self.session = session
        self.config = config
        self.host = host
        self.clients: set[_Socket] = set()
        # Bound here (or by bind(), earlier), before the thread starts: the port is ours.
        self._sockets = sockets if sockets is not None else bind(port, host)
        self.port = self._sockets[0].getsockname()[1]
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._serve, name="qpik-dashboard",
                                        daemon=True)
        self._thread.start()
        if not self._ready.wait(10) or self._error is not None:
            raise RuntimeError(f"the dashboard server did not start: {self._error}")

    def check_host(self, handler: tornado.web.RequestHandler) -> None:
        if not allowed_host(handler.request.headers.get("Host"), self.host, self.port):
            raise tornado.web.HTTPError(403, "Host header does not name this server")

    @property
    def url(self) -> str:
        host = self.host if ":" not in self.host else f"[{self.host}]"
        return f"http://{host}:{self.port}/"

    def _serve(self) -> None:
        self.loop = asyncio.new_event_loop()
        asyncio.set_event_loop(self.loop)
        try:
            viz = str(data_dir("viz"))
            app = tornado.web.Application([
                (r"/ws", _Socket, {"server": self}),
                (r"/config.js", _Config, {"server": self}),
                (r"/()", _Static, {"path": viz, "default_filename": "index.html",
                                   "server": self}),
                (r"/(.*)", _Static, {"path": viz, "server": self}),
            ])
            self.http = tornado.httpserver.HTTPServer(app)
            self.http.add_sockets(self._sockets)
        except Exception as exc:
            self._error = exc
            self._ready.set()
            self.loop.close()
            return
        self._ready.set()
        self.loop.run_forever()
        self.loop.close()

    def broadcast(self, text: str) -> None:
        """Send to every page that has taken the previous message (any thread)."""
        self.loop.call_soon_threadsafe(self._send_all, text)

    def _send_all(self, text: str) -> None:
        for client in list(self.clients):
            if client.pending is not None and not client.pending.done():
                continue  # this page is behind: drop the frame
            try:
                client.pending = client.write_message(text)
            except tornado.websocket.WebSocketClosedError:
                self.clients.discard(client)

    def stop(self) -> None:
        def shutdown() -> None:
            self.http.stop()
            for client in list(self.clients):
                client.close()
            self.loop.stop()

        if self._thread.is_alive():
            self.loop.call_soon_threadsafe(shutdown)
            self._thread.join(5)
