"""The MeshCat server process as qpik starts it: ``python -u <this file>`` (run as a file,
it imports meshcat, tornado and :mod:`qpik.viz.origins` alone, not the qpik package:
a start takes 0.4 s instead of 1.05; ``python -m qpik.viz.meshcat_server`` works too).

Differences from ``meshcat-server``: the web server listens on 127.0.0.1 only (the
stock one listens on every interface) unless ``--host`` names another interface, zmq
always on 127.0.0.1, its WebSocket accepts pages from loopback origins (qpik's
dashboard embeds the viewer; see :func:`qpik.dashboard.server.allowed_origin`), and
the process dies with its parent (PR_SET_PDEATHSIG on Linux, and a watchdog on the
parent's pid everywhere).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import signal
import sys
import threading
import time
import warnings
from types import ModuleType


def _die_with_parent(parent: int) -> None:
    try:  # Linux: the kernel sends SIGTERM when the parent thread exits
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
    except OSError:
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(0)

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(0)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()


def _origins() -> ModuleType:
    """qpik.viz.origins, without the qpik package where this runs as a file."""
    if __package__:
        from . import origins
        return origins
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "origins.py")
    spec = importlib.util.spec_from_file_location("qpik_viz_origins", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    here = os.path.dirname(os.path.abspath(__file__))
    if not __package__ and sys.path and os.path.abspath(sys.path[0] or ".") == here:
        sys.path.pop(0)  # run as a file: its folder (qpik/viz) must not shadow modules
    origins = _origins()
    parser = argparse.ArgumentParser(description="MeshCat server bound to 127.0.0.1")
    parser.add_argument("--parent", type=int, required=True, help="pid to die with")
    parser.add_argument("--port", type=int, default=None, help="web port (default: free)")
    parser.add_argument("--host", default=origins.LOOPBACK, help="interface to listen on")
    parser.add_argument("--allow-port", type=int, action="append", default=[],
                        help="a port whose pages may connect (the dashboard's)")
    args = parser.parse_args()
    _die_with_parent(args.parent)
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="zmq.eventloop.ioloop is deprecated")
        from meshcat.servers import zmqserver
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

    import tornado.web

    allowed_host, allowed_origin = origins.allowed_host, origins.allowed_origin

    served: dict[str, int] = {}  # our web port, once bound

    # qpik's dashboard (another port on this host) embeds this viewer: accept WebSocket
    # connections from this server's own page and the dashboard's (--allow-port), served
    # on the loopback interface (or, bound elsewhere, under the name the browser used
    # for us), and only from those.
    def check_origin(self, origin: str) -> bool:
        return allowed_origin(origin, args.host, self.request.headers.get("Host"),
                              {served.get("port"), *args.allow_port})

    zmqserver.WebSocketHandler.check_origin = check_origin

    # Every request must name this server in its Host header (no DNS rebinding); this
    # process serves nothing else, so the check goes on every handler.
    def prepare(self) -> None:
        if not allowed_host(self.request.headers.get("Host"), args.host,
                            served.get("port", -1)):
            raise tornado.web.HTTPError(403, "Host header does not name this server")

    tornado.web.RequestHandler.prepare = prepare

    class HostBridge(ZMQWebSocketBridge):
        def make_app(self):  # type: ignore[no-untyped-def]
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kw: listen(port, address=args.host, **kw)
            return app

    # zmq (scene commands, no authentication) stays on loopback whatever --host says.
    bridge = HostBridge(host=origins.LOOPBACK, port=args.port)
    served["port"] = bridge.fileserver_port
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    sys.exit(0)


if __name__ == "__main__":
    main()
