"""Start, drain, connect to and stop qpik's own MeshCat server.

Pitfalls this avoids (see meshcat's own launcher): its output is read continuously by
a daemon thread (a full pipe would block the server), it binds 127.0.0.1 only, it dies
with this process (normal exit, Ctrl-C, SIGTERM; and PR_SET_PDEATHSIG if we are
killed), and client sockets have send/receive timeouts so no call blocks forever.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import io
import os
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Sequence

import zmq

from ..errors import QpikError

#: Milliseconds a zmq send or receive may wait before the viewer gives up on a call.
ZMQ_TIMEOUT_MS = 3000


class MeshcatServer:
    """A MeshCat server subprocess owned by this process."""

    def __init__(self, port: int | None = None, startup_timeout: float = 30.0,
                 host: str = "127.0.0.1", allow_ports: Sequence[int] = ()) -> None:
        # run as a file, so that the child imports meshcat, not the whole qpik package
        cmd = [sys.executable, "-u", os.path.join(os.path.dirname(__file__),
                                                  "meshcat_server.py"), "--parent",
               str(os.getpid()), "--host", host]
        for p in allow_ports:  # pages of these ports may connect (the dashboard's)
            cmd += ["--allow-port", str(int(p))]
        if port is not None:
            cmd += ["--port", str(port)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, text=True, bufsize=1)
        self.output: collections.deque[str] = collections.deque(maxlen=200)
        self.zmq_url = ""
        self.web_url = ""
        ready = threading.Event()
        threading.Thread(target=self._drain, args=(ready,), daemon=True).start()
        if not ready.wait(startup_timeout) or not self.web_url:
            self.stop()
            raise QpikError("the MeshCat server did not start: " + " | ".join(self.output))
        atexit.register(self.stop)

    def _drain(self, ready: threading.Event) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:  # read to the end, forever: never let the pipe fill
            line = line.rstrip("\n")
            self.output.append(line)
            if line.startswith("zmq_url="):
                self.zmq_url = line.split("=", 1)[1]
            elif line.startswith("web_url="):
                self.web_url = line.split("=", 1)[1]
                ready.set()
        ready.set()

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def web_port(self) -> int:
        return int(self.web_url.rsplit(":", 1)[1].split("/", 1)[0])

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def visualizer(self):  # -> meshcat.Visualizer
        """A meshcat.Visualizer connected to this server, with zmq timeouts set."""
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="zmq.eventloop.ioloop is deprecated")
            import meshcat

        with contextlib.redirect_stdout(io.StringIO()):  # it prints a URL we print ourselves
            vis = meshcat.Visualizer(zmq_url=self.zmq_url)
        set_timeouts(vis)
        return vis

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def set_timeouts(vis) -> None:
    sock = vis.window.zmq_socket
    sock.setsockopt(zmq.RCVTIMEO, ZMQ_TIMEOUT_MS)
    sock.setsockopt(zmq.SNDTIMEO, ZMQ_TIMEOUT_MS)
    sock.setsockopt(zmq.LINGER, 0)


def reconnect(vis) -> None:
    """After a timeout the REQ socket is stuck mid-exchange: replace it."""
    vis.window.zmq_socket.close(linger=0)
    vis.window.connect_zmq()
    set_timeouts(vis)
    time.sleep(0.01)
