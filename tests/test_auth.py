"""app.auth: token required off loopback; token-less clients refused at the handshake (HTTP and raw websocket)."""

from __future__ import annotations

import asyncio
import http.client
import threading
import time
import urllib.error
import urllib.request

import msgspec
import pytest
import viser
import websockets
from viser._messages import ViewerCameraMessage

from app import auth
from app.auth import (
    COOKIE,
    AccessPolicy,
    AuthError,
    Role,
    create_server,
    is_loopback,
    resolve_token,
    role_of_client,
    url_with_token,
)

TOKEN = "editor-token-123"
VIEWER = "viewer-token-456"


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("127.8.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("example.org")


def test_token_required_off_loopback():
    assert resolve_token("127.0.0.1", None, env={}) is None
    with pytest.raises(AuthError, match="--token"):
        resolve_token("0.0.0.0", None, env={})
    assert resolve_token("0.0.0.0", None, env={"CTRACK_TOKEN": TOKEN}) == TOKEN
    # The flag wins over the environment.
    assert resolve_token("0.0.0.0", "flag-token-xyz", env={"CTRACK_TOKEN": TOKEN}) == "flag-token-xyz"
    with pytest.raises(AuthError, match="at least 8"):
        resolve_token("0.0.0.0", "short", env={})


def test_policy_roles():
    p = AccessPolicy(TOKEN, VIEWER)
    assert p.role_for(TOKEN) is Role.EDITOR
    assert p.role_for(VIEWER) is Role.VIEWER
    assert p.role_for("nope") is None and p.role_for(None) is None
    assert p.role_for(TOKEN[:-1]) is None
    assert AccessPolicy(None).role_for(None) is Role.EDITOR
    with pytest.raises(AuthError):
        AccessPolicy(TOKEN, TOKEN)
    with pytest.raises(AuthError):
        AccessPolicy(None, VIEWER)


def test_open_policy_refused_on_network_interface():
    with pytest.raises(AuthError):
        create_server("0.0.0.0", 0, AccessPolicy(None), verbose=False)


def test_url_with_token():
    # A wildcard bind prints an address other machines can open, not 127.0.0.1 (issue #19 item 6).
    addrs = auth.reachable_addresses("0.0.0.0")
    assert addrs and all(not a.startswith("127.") for a in addrs) or addrs == ["127.0.0.1"]
    assert url_with_token("0.0.0.0", 8080, "abc") == f"http://{addrs[0]}:8080/?token=abc"
    assert auth.reachable_addresses("192.168.1.5") == ["192.168.1.5"]
    assert url_with_token("127.0.0.1", 8080, None) == "http://127.0.0.1:8080/"


@pytest.fixture
def guarded():
    server = create_server("127.0.0.1", 0, AccessPolicy(TOKEN, VIEWER), verbose=False)
    connected: list[viser.ClientHandle] = []
    server.on_client_connect(connected.append)
    yield server, connected
    server.stop()


def _http(url: str, headers: dict[str, str] | None = None) -> tuple[int, str | None]:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=10) as r:
            return r.status, r.headers.get("Set-Cookie")
    except urllib.error.HTTPError as err:
        return err.code, None


def _camera_message() -> bytes:
    # viser counts a client as connected once it reports its camera; a raw client does it by hand.
    msg = ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, -1.0), 1.0, 0.01, 100.0, 480, 640,
                              (0.0, 0.0, 0.0), (0.0, -1.0, 0.0))
    return msgspec.msgpack.encode(msg.as_serializable_dict())


def _ws(url: str, headers: dict[str, str] | None = None) -> tuple[str, int]:
    """('open', size of the first message) or ('refused', HTTP status).

    Runs the client on its own thread's event loop: a session-scoped Playwright sync browser (the e2e
    tests) keeps a loop running on the main thread, where asyncio.run() is refused.
    """
    result: list[tuple[str, int]] = []
    errors: list[BaseException] = []

    def target() -> None:
        try:
            result.append(asyncio.run(_ws_async(url, headers)))
        except BaseException as err:  # re-raised on the test's thread
            errors.append(err)

    thread = threading.Thread(target=target)
    thread.start()
    thread.join(30)
    if errors:
        raise errors[0]
    if not result:
        raise TimeoutError(f"websocket client to {url} did not finish in 30 s")
    return result[0]


async def _ws_async(url: str, headers: dict[str, str] | None = None) -> tuple[str, int]:
    try:
        async with websockets.connect(
            url, subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")], additional_headers=headers
        ) as conn:
            first = await asyncio.wait_for(conn.recv(), 10)
            await conn.send(_camera_message())
            await asyncio.sleep(0.5)  # stay connected while the server runs its connect callbacks
            return "open", len(first)
    except websockets.exceptions.InvalidStatus as err:
        return "refused", err.response.status_code


def test_http_needs_token_and_sets_cookie(guarded):
    server, _ = guarded
    base = f"http://127.0.0.1:{server.get_port()}/"
    assert _http(base)[0] == 401
    assert _http(base + "?token=wrong-token-000")[0] == 401
    # The page opened with ?token=T sets the cookie and sends the browser on to the URL without the
    # token, so it does not stay in the address bar of a shared screen.
    conn = http.client.HTTPConnection("127.0.0.1", server.get_port(), timeout=10)
    conn.request("GET", f"/?token={TOKEN}")
    r = conn.getresponse()
    cookie = r.getheader("Set-Cookie")
    assert r.status == 303 and r.getheader("Location") == "/"
    conn.close()
    assert cookie is not None and cookie.startswith(f"{COOKIE}={TOKEN};") and "HttpOnly" in cookie
    assert auth._without_token("/?a=1&token=x&b=2") == "/?a=1&b=2"
    assert _http(base, {"Cookie": f"{COOKIE}={TOKEN}"})[0] == 200
    # Static assets are behind the token too.
    assert _http(base + "index.html")[0] == 401


def test_raw_websocket_without_token_is_refused_and_never_connects(guarded):
    server, connected = guarded
    ws = f"ws://127.0.0.1:{server.get_port()}/"
    assert _ws(ws) == ("refused", 403)
    assert _ws(ws + "?token=wrong-token-000") == ("refused", 403)
    assert _ws(ws, {"Cookie": f"{COOKIE}=wrong-token-000"}) == ("refused", 403)
    time.sleep(0.2)
    assert connected == []  # the app never saw a client: no frames sent, no callbacks reachable


@pytest.mark.slow
@pytest.mark.parametrize(
    "how",
    ["query", "cookie", "bearer"],
)
def test_raw_websocket_with_token_connects(guarded, how):
    server, connected = guarded
    ws = f"ws://127.0.0.1:{server.get_port()}/"
    url, headers = {
        "query": (ws + f"?token={TOKEN}", None),
        "cookie": (ws, {"Cookie": f"{COOKIE}={TOKEN}"}),
        "bearer": (ws, {"Authorization": f"Bearer {TOKEN}"}),
    }[how]
    state, size = _ws(url, headers)
    assert state == "open" and size > 0
    deadline = time.monotonic() + 5
    while not connected and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(connected) == 1


@pytest.mark.slow
def test_role_of_client_follows_the_token(guarded):
    server, connected = guarded
    roles: list[Role] = []
    server.on_client_connect(lambda c: roles.append(role_of_client(server, c)))
    ws = f"ws://127.0.0.1:{server.get_port()}/"
    _ws(ws + f"?token={VIEWER}")
    _ws(ws + f"?token={TOKEN}")
    deadline = time.monotonic() + 5
    while len(roles) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert roles == [Role.VIEWER, Role.EDITOR]


@pytest.mark.slow
def test_plain_server_is_unaffected():
    # The hook is installed process-wide in viser's infra module; a server built without a policy
    # must keep serving without a token (the loopback single-user case).
    create_server("127.0.0.1", 0, AccessPolicy(TOKEN), verbose=False).stop()
    plain = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        assert _http(f"http://127.0.0.1:{plain.get_port()}/")[0] == 200
        assert _ws(f"ws://127.0.0.1:{plain.get_port()}/")[0] == "open"
    finally:
        plain.stop()


def test_the_first_page_load_names_the_browser_and_its_websocket_carries_the_name(guarded):
    # Issue #19: a per-browser id (a cookie set on the first load), so a reloaded tab keeps its edits.
    server, connected = guarded
    base = f"http://127.0.0.1:{server.get_port()}/"
    conn = http.client.HTTPConnection("127.0.0.1", server.get_port(), timeout=10)
    conn.request("GET", "/", headers={"Cookie": f"{COOKIE}={TOKEN}"})
    r = conn.getresponse()
    r.read()
    cookies = [v for k, v in r.getheaders() if k.lower() == "set-cookie"]
    conn.close()
    assert r.status == 200 and len(cookies) == 1 and cookies[0].startswith(f"{auth.BROWSER_COOKIE}=")
    browser = cookies[0].split(";")[0].split("=", 1)[1]
    assert len(browser) >= 16 and "Max-Age=" in cookies[0]
    # A browser that has one keeps it (no new cookie).
    conn = http.client.HTTPConnection("127.0.0.1", server.get_port(), timeout=10)
    conn.request("GET", "/", headers={"Cookie": f"{COOKIE}={TOKEN}; {auth.BROWSER_COOKIE}={browser}"})
    r = conn.getresponse()
    r.read()
    assert r.status == 200 and not [k for k, _ in r.getheaders() if k.lower() == "set-cookie"]
    conn.close()
    # The websocket handshake that follows carries it: the tab's author name comes from it.
    names: list[str | None] = []
    server.on_client_connect(lambda client: names.append(auth.browser_of_client(server, client)))
    ws = f"ws://127.0.0.1:{server.get_port()}/"
    assert _ws(ws, {"Cookie": f"{COOKIE}={TOKEN}; {auth.BROWSER_COOKIE}={browser}"})[0] == "open"
    assert _ws(ws, {"Cookie": f"{COOKIE}={TOKEN}; {auth.BROWSER_COOKIE}=x<script>"})[0] == "open"
    wait = time.monotonic() + 10
    while len(names) < 2 and time.monotonic() < wait:
        time.sleep(0.05)
    assert names == [browser, None]  # an id that a token cannot be is no name
