"""Access control for `ctrack serve`: loopback by default, an access token on any other interface.

Threat model: the web tool can read every session on the machine and write annotations, so a
server reachable from a network must not talk to anyone who merely finds the port. viser 1.1.1 has
no authentication, so this module enforces it where every byte enters — the HTTP/websocket
handshake of viser's ``websockets`` server (``process_request``) — before viser creates a client,
sends a message or accepts one:

* ``resolve_token(host, token)``: on a loopback host the token is optional; on any other interface
  (``0.0.0.0``, a LAN address) serving without one is refused with a clear error.
* A browser presents the token once, as ``http://host:port/?token=T``. The HTTP response sets an
  ``HttpOnly; SameSite=Strict`` cookie, because viser's client opens its websocket to the bare URL
  (it drops the query string, ``getDefaultServerFromUrl`` in its App.tsx) and the browser then
  sends the cookie on that same-origin handshake. Scripts may instead pass ``?token=T`` on the
  websocket URL or an ``Authorization: Bearer T`` header.
* Without a valid token: HTTP requests get **401**, websocket upgrades **403** — the connection is
  never opened, so the client receives no frame and can send no edit.

Roles: a second token (``viewer_token``) admits *viewers* for presenter mode; the role of each
connection is recorded here and read back by the app with :func:`role_of_client`, so the
"viewers cannot edit" rule is enforced on the server, not by hiding widgets.

How the hook is installed (the one place that touches viser internals): viser builds its
websockets server inside ``viser.infra._infra`` by calling ``websockets.asyncio.server.serve``
through that module's ``websockets`` global. :func:`create_server` swaps that global, in that
module only, for a thin proxy whose ``serve`` composes our check in front of viser's own
``process_request`` (its static-file server). Nothing else in the process sees the proxy.
"""

from __future__ import annotations

import enum
import hmac
import http
import ipaddress
import os
import secrets
import socket
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, parse_qsl, urlencode, urlsplit

import viser
import viser.infra._infra as _viser_infra
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

TOKEN_ENV = "CTRACK_TOKEN"
VIEWER_TOKEN_ENV = "CTRACK_VIEWER_TOKEN"
COOKIE = "ctrack_token"
BROWSER_COOKIE = "ctrack_browser"
"""A random id the first page load gives the browser, so a reloaded tab is still "you" (its
undo history stays its own, issue #19); not a credential, only a name for the edits."""
# Attribute set on a websockets ServerConnection once its handshake passed the policy.
_ROLE_ATTR = "_ctrack_role"
_BROWSER_ATTR = "_ctrack_browser"


class Role(enum.Enum):
    """What a connected client may do."""

    EDITOR = "editor"  # annotate, change parameters, run trackers (the presenter, in presenter mode)
    VIEWER = "viewer"  # watch only: follows the presenter; every edit is refused server-side


class AuthError(ValueError):
    """Serving configuration that would expose the tool without protection."""


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost' — addresses no other machine can reach."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def resolve_token(host: str, token: str | None, env: dict[str, str] | None = None) -> str | None:
    """The access token to enforce, from ``--token`` or ``$CTRACK_TOKEN``; required off loopback.

    Raises:
        AuthError: ``host`` is not a loopback address and no token was given.
    """
    env = os.environ if env is None else env
    token = token if token else env.get(TOKEN_ENV) or None
    if token is not None and len(token) < 8:
        # Short tokens can be guessed over the network in minutes; refuse rather than pretend.
        raise AuthError(f"access token must be at least 8 characters (got {len(token)})")
    if token is None and not is_loopback(host):
        raise AuthError(
            f"serving on {host} exposes the tool to the network: pass --token T or set {TOKEN_ENV} "
            f"(e.g. {TOKEN_ENV}={secrets.token_urlsafe(16)}), or bind 127.0.0.1 and use an SSH tunnel"
        )
    return token


@dataclass(frozen=True)
class AccessPolicy:
    """Which credentials admit which role. ``token=None`` means open (loopback only)."""

    token: str | None
    viewer_token: str | None = None

    def __post_init__(self) -> None:
        if self.viewer_token is not None and self.token is None:
            raise AuthError("a viewer token needs an editor token too (--token)")
        if self.viewer_token is not None and self.viewer_token == self.token:
            raise AuthError("the viewer token must differ from the editor token")

    @property
    def open(self) -> bool:
        return self.token is None

    def role_for(self, presented: str | None) -> Role | None:
        """The role a presented token grants, or None if it grants nothing."""
        if self.token is None:
            return Role.EDITOR
        if presented is None:
            return None
        # Constant-time comparisons: response timing must not leak how much of a guess was right.
        if hmac.compare_digest(presented.encode(), self.token.encode()):
            return Role.EDITOR
        if self.viewer_token is not None and hmac.compare_digest(presented.encode(), self.viewer_token.encode()):
            return Role.VIEWER
        return None

    def check(self, request: Request) -> tuple[Role | None, str | None, Response | None]:
        """Decide one handshake: (role, token from the URL to remember in a cookie, refusal)."""
        url_token = _query_token(request.path)
        presented = url_token or _cookie_token(request.headers) or _bearer_token(request.headers)
        role = self.role_for(presented)
        if role is not None:
            return role, url_token, None
        is_ws = request.headers.get("Upgrade", "").lower() == "websocket"
        status = http.HTTPStatus.FORBIDDEN if is_ws else http.HTTPStatus.UNAUTHORIZED
        body = (
            b"ctrack: access token required. Open the URL with ?token=<token> "
            b"(the token was given to whoever started the server).\n"
        )
        headers = Headers({"Content-Type": "text/plain; charset=utf-8", "Content-Length": str(len(body))})
        if not is_ws:
            headers["WWW-Authenticate"] = 'Bearer realm="ctrack"'
        return None, None, Response(status.value, status.phrase, headers, body)


def _query_token(path: str) -> str | None:
    values = parse_qs(urlsplit(path).query).get("token")
    return values[0] if values else None


def _without_token(path: str) -> str:
    """``path`` with its ``token`` query parameter removed (the other parameters kept)."""
    parts = urlsplit(path)
    query = urlencode([(k, v) for k, v in parse_qsl(parts.query, keep_blank_values=True) if k != "token"])
    return (parts.path or "/") + (f"?{query}" if query else "")


def _cookie_token(headers: Headers, cookie: str = COOKIE) -> str | None:
    for header in headers.get_all("Cookie"):
        for part in header.split(";"):
            name, _, value = part.strip().partition("=")
            if name == cookie and value:
                return value
    return None


def _bearer_token(headers: Headers) -> str | None:
    value = headers.get("Authorization", "")
    scheme, _, credential = value.partition(" ")
    return credential.strip() or None if scheme.lower() == "bearer" else None


def _guarded(policy: AccessPolicy, inner: Callable[[Any, Request], Any] | None) -> Callable[[Any, Request], Any]:
    """``process_request`` that runs the policy, then viser's own static-file handler."""

    def process_request(connection: Any, request: Request) -> Any:
        role, url_token, refusal = policy.check(request)
        if refusal is not None:
            return refusal
        setattr(connection, _ROLE_ATTR, role)
        browser = _cookie_token(request.headers, BROWSER_COOKIE)
        setattr(connection, _BROWSER_ATTR, browser)
        response = inner(connection, request) if inner is not None else None
        if response is not None and url_token is not None:
            # The page was opened with ?token=T: remember it for the websocket handshake that follows,
            # and send the browser on to the same page without it, so the token does not stay in the
            # address bar (a presenter's screen is shared; issue #19 item 6).
            response = Response(http.HTTPStatus.SEE_OTHER.value, "See Other",
                                Headers({"Location": _without_token(request.path), "Content-Length": "0"}), b"")
            response.headers["Set-Cookie"] = f"{COOKIE}={url_token}; HttpOnly; SameSite=Strict; Path=/"
        if response is not None and browser is None:
            # A year: the id outlives the server, as the edits it names do.
            response.headers["Set-Cookie"] = (f"{BROWSER_COOKIE}={secrets.token_urlsafe(12)}; HttpOnly; "
                                              "SameSite=Strict; Path=/; Max-Age=31536000")
        return response

    return process_request


class _Proxy:
    """Stands in for a module, overriding some attributes and delegating the rest."""

    def __init__(self, real: Any, **overrides: Any) -> None:
        self._real = real
        self._overrides = overrides

    def __getattr__(self, name: str) -> Any:
        if name in self._overrides:
            return self._overrides[name]
        return getattr(self._real, name)


# One ViserServer is constructed at a time, so the background thread's call to ``serve`` (which
# happens before the constructor returns) picks up the policy of the server being built.
_build_lock = threading.Lock()
_pending: list[AccessPolicy] = []
_real_websockets = _viser_infra.websockets


def _serve(handler: Any, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
    if not _pending:
        return _real_websockets.asyncio.server.serve(handler, *args, process_request=process_request, **kwargs)
    return _real_websockets.asyncio.server.serve(
        handler, *args, process_request=_guarded(_pending[-1], process_request), **kwargs
    )


def _install() -> None:
    if isinstance(_viser_infra.websockets, _Proxy):
        return
    server_mod = _Proxy(_real_websockets.asyncio.server, serve=_serve)
    asyncio_mod = _Proxy(_real_websockets.asyncio, server=server_mod)
    _viser_infra.websockets = _Proxy(_real_websockets, asyncio=asyncio_mod)  # type: ignore[assignment]


def create_server(host: str, port: int, policy: AccessPolicy, **kwargs: Any) -> viser.ViserServer:
    """A ViserServer whose every HTTP request and websocket handshake passes ``policy`` first.

    Raises:
        AuthError: an open policy on a non-loopback host.
    """
    if policy.open and not is_loopback(host):
        raise AuthError(f"refusing to serve on {host} without an access token")
    _install()
    with _build_lock:
        _pending.append(policy)
        try:
            server = viser.ViserServer(host=host, port=port, **kwargs)
        finally:
            _pending.pop()
    _policies[server] = policy
    return server


# Servers built here → their policy, so role_of_client can tell a guarded server from a plain one.
_policies: weakref.WeakKeyDictionary[viser.ViserServer, AccessPolicy] = weakref.WeakKeyDictionary()


def policy_of(server: viser.ViserServer) -> AccessPolicy | None:
    return _policies.get(server)


def role_of_client(server: viser.ViserServer, client: viser.ClientHandle) -> Role:
    """The role the client's websocket handshake was admitted with.

    Servers not built by :func:`create_server` have no policy: every client is an editor (the
    single-user, loopback case).
    """
    if server not in _policies:
        return Role.EDITOR
    connection = server._websock_server._live_connections.get(client.client_id)  # noqa: SLF001 - see module doc
    role = getattr(connection, _ROLE_ATTR, None)
    if role is None:
        # Admitted without passing the policy would be a bug in the hook; never default to editing.
        return Role.VIEWER
    return role


def browser_of_client(server: viser.ViserServer, client: viser.ClientHandle) -> str | None:
    """The ``BROWSER_COOKIE`` id the client's websocket handshake carried (None: no cookie yet, or
    a server not built by :func:`create_server`)."""
    if server not in _policies:
        return None
    connection = server._websock_server._live_connections.get(client.client_id)  # noqa: SLF001 - see role_of_client
    browser = getattr(connection, _BROWSER_ATTR, None)
    # Only what a token from secrets.token_urlsafe can hold: the id ends up in author names.
    return browser if isinstance(browser, str) and browser.replace("-", "").replace("_", "").isalnum() else None


WILDCARD_HOSTS = ("0.0.0.0", "::", "")


def reachable_addresses(host: str) -> list[str]:
    """Addresses a browser on another machine can use for a server bound to ``host``: ``host`` itself,
    or for a wildcard bind, this machine's IPv4 addresses (the default route's first; 127.0.0.1 only
    when there is no other), so the printed URL is not the loopback one nobody else can open."""
    if host not in WILDCARD_HOSTS:
        return [host]
    found: list[str] = []
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: picks the outgoing interface, sends nothing
            found.append(s.getsockname()[0])
    except OSError:
        pass
    try:
        found += [info[4][0] for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)]
    except OSError:
        pass
    out = [a for a in dict.fromkeys(found) if not ipaddress.ip_address(a).is_loopback and a != "0.0.0.0"]
    return out or ["127.0.0.1"]


def url_with_token(host: str, port: int, token: str | None) -> str:
    """The URL to print for the user: includes ``?token=`` so the first visit sets the cookie; for a
    wildcard ``host``, on this machine's first reachable address."""
    shown = reachable_addresses(host)[0]
    shown = f"[{shown}]" if ":" in shown else shown
    base = f"http://{shown}:{port}/"
    return base if token is None else f"{base}?token={token}"
