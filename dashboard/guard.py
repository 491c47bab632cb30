"""Same-origin and Host checks in front of viser's server, which has no hook for them.

A page on another site that the user has open may open a websocket to a local port (browsers
send its Origin, and do not block it); a DNS-rebinding page reaches the port under a name of
the attacker's. So every request must name this server in its Host header (an IP literal, a
local name or this machine's name, never an arbitrary DNS name), and a websocket upgrade must
come from a page this server served (its Origin the same host and port as its Host).

viser builds its server with ``websockets.asyncio.server.serve(..., process_request=...)``;
``guarded`` wraps that call so that the checks run before viser's own request handler.
"""

from __future__ import annotations

import contextlib
import http
import ipaddress
import socket
import urllib.parse
from collections.abc import Callable, Iterator
from typing import Any

import websockets.asyncio.server
from websockets import Headers
from websockets.http11 import Request, Response

LOCAL_NAMES = ("localhost",)


def host_of(authority: str) -> str:
    """The host of ``host[:port]`` (``[v6]:port`` too), lower-case."""
    return (urllib.parse.urlsplit(f"//{authority}").hostname or "").lower()


def is_own_name(host: str) -> bool:
    """An IP literal, a local name, or this machine's own name: what no rebinding can be."""
    with contextlib.suppress(ValueError):
        ipaddress.ip_address(host)
        return True
    own = {socket.gethostname().lower(), socket.getfqdn().lower()}
    return host in LOCAL_NAMES or host in own


def refusal(request: Request) -> str | None:
    """Why ``request`` is refused, or None to let viser answer it. A header given twice
    (two Hosts, two Origins) is refused: which one a proxy or browser read is unknown."""
    hosts = request.headers.get_all("Host")
    authority = hosts[0] if len(hosts) == 1 else ""
    if not authority or not is_own_name(host_of(authority)):
        return f"Host {', '.join(hosts)[:100]!r} is not this server's"
    if any(value.lower() == "websocket" for value in request.headers.get_all("Upgrade")):
        origins = request.headers.get_all("Origin")
        if not origins:
            return None  # not a browser (a script the user runs): browsers always send one
        if len(origins) > 1:
            return "more than one Origin header"
        origin = origins[0]
        parts = urllib.parse.urlsplit(origin)
        if parts.scheme not in ("http", "https") or parts.netloc.lower() != authority.lower():
            return f"Origin {origin!r} is not this server ({authority})"
    return None


def _checked(process_request: Callable[..., Any] | None) -> Callable[..., Any]:
    def process(connection: Any, request: Request) -> Response | None:
        reason = refusal(request)
        if reason is not None:
            return Response(http.HTTPStatus.FORBIDDEN, "Forbidden", Headers(), reason.encode())
        return process_request(connection, request) if process_request is not None else None

    return process


@contextlib.contextmanager
def guarded() -> Iterator[None]:
    """While open, servers started through ``websockets.asyncio.server.serve`` check Host
    and Origin first (viser starts its server on a thread of its own, inside this block)."""
    serve = websockets.asyncio.server.serve

    def checked_serve(*args: Any, **kwargs: Any) -> Any:
        kwargs["process_request"] = _checked(kwargs.get("process_request"))
        return serve(*args, **kwargs)

    websockets.asyncio.server.serve = checked_serve  # type: ignore[misc,assignment]
    try:
        yield
    finally:
        websockets.asyncio.server.serve = serve  # type: ignore[misc]
