"""Which requests and pages may reach qpik's servers (the dashboard's, the MeshCat
view's): loopback names, our own ports, the Host header naming us.

Standard library only: the MeshCat server process (:mod:`qpik.viz.meshcat_server`)
imports this module alone, not the qpik package.
"""

from __future__ import annotations

from collections.abc import Collection
from urllib.parse import urlparse

LOOPBACK = "127.0.0.1"


def is_loopback(host: str) -> bool:
    return host in (LOOPBACK, "localhost", "::1")


def _split(host_port: str | None) -> tuple[str | None, int | None]:
    """(host name, port) of a Host header or an origin's netloc; (None, None) if bad."""
    try:
        parsed = urlparse(f"//{host_port or ''}")
        return parsed.hostname, parsed.port
    except ValueError:  # a port that is not a number
        return None, None


def allowed_host(request_host: str | None, bind_host: str, port: int) -> bool:
    """Whether a request's Host header names this server: a loopback name with our port
    (a page from a rebound DNS name — DNS rebinding — is refused). A server bound to
    another interface (``--host``) answers to any name, on our port."""
    name, asked_port = _split(request_host)
    if name is None or asked_port != port:
        return False
    return is_loopback(name) or not is_loopback(bind_host)


def allowed_origin(origin: str, bind_host: str, request_host: str | None,
                   ports: Collection[int]) -> bool:
    """Whether a page from ``origin`` may drive a server bound to ``bind_host``: only
    pages served by qpik itself, over http on one of ``ports`` (the dashboard's; the
    MeshCat view's own), from a loopback name — or, bound to another interface
    (``--host``), from the very name the browser used for this request (its Host
    header). Another local web app's page (another port) or another site cannot."""
    try:
        parsed = urlparse(origin)
        port = parsed.port
    except ValueError:
        return False
    host = parsed.hostname
    if parsed.scheme != "http" or host is None or port not in ports:
        return False
    if is_loopback(host):
        return True
    if is_loopback(bind_host):
        return False
    return host == _split(request_host)[0]

