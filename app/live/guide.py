"""The guide stream: one JSON message per tracked frame, to a robot (UDP) or a browser (WebSocket).

Schema, version 1 (every key always present; ``null`` where a value cannot be had)::

    {"version": 1,
     "t": 12.3667,             camera time of the frame, s from the stream's first frame
     "frame": 371,             the source's frame id
     "state": "tracking",      "tracking" | "lost" | "recovering" (rgbd's feedback mode) | "absent"
                               (a tracker without modes reporting no box)
     "box": [x, y, w, h],      the tracker's box, 0-based px, or null
     "xyz_m": [X, Y, Z],       target in the camera frame from depth (x right, y down, z forward), or null
     "floor_m": [x, y],        target on the floor calibration's coordinates, or null
     "latency_ms": 4.21}       frame received by the host → message ready to send

A box can come with state "lost" (rgbd reports the last-seen box for a few frames after a loss, and
a tentative one while recovering): a follower should steer only on "tracking". A receiver must
ignore keys it does not know and refuse a different ``version``.

``udp://HOST:PORT`` sends each message as one datagram (UTF-8 JSON, well under 1 kB). ``ws://HOST:PORT``
starts a WebSocket server there and broadcasts each message as a text frame to every connected
client; a slow client is skipped rather than waited for (``websockets.broadcast``).
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
import threading
from dataclasses import dataclass
from typing import Any, Protocol
from urllib.parse import urlsplit

from tracker.types import BoxXYWH

GUIDE_VERSION = 1
KEYS = ("version", "t", "frame", "state", "box", "xyz_m", "floor_m", "latency_ms")
STATES = ("tracking", "lost", "recovering", "absent")


def _round(values: Any, ndigits: int) -> list[float] | None:
    return None if values is None else [round(float(v), ndigits) for v in values]


@dataclass(frozen=True)
class GuideMessage:
    t: float
    frame: int
    state: str
    box: BoxXYWH | None
    xyz_m: tuple[float, float, float] | None
    floor_m: tuple[float, float] | None
    latency_ms: float

    def to_dict(self) -> dict[str, Any]:
        return {"version": GUIDE_VERSION, "t": round(self.t, 6), "frame": self.frame, "state": self.state,
                "box": _round(self.box, 3), "xyz_m": _round(self.xyz_m, 5), "floor_m": _round(self.floor_m, 5),
                "latency_ms": round(self.latency_ms, 3)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), separators=(",", ":"), allow_nan=False)

    @classmethod
    def from_json(cls, text: str | bytes) -> GuideMessage:
        """Parse and check one message; ValueError names the key that is wrong."""
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"guide message: not JSON ({err})") from None
        if not isinstance(data, dict):
            raise ValueError("guide message: expected a JSON object")
        if data.get("version") != GUIDE_VERSION:
            raise ValueError(f"guide message: version {data.get('version')!r} (this reader speaks {GUIDE_VERSION})")
        missing = [k for k in KEYS if k not in data]
        if missing:
            raise ValueError(f"guide message: missing {', '.join(missing)}")
        if data["state"] not in STATES:
            raise ValueError(f"guide message: state {data['state']!r} (expected one of {', '.join(STATES)})")

        def vec(key: str, n: int) -> tuple[float, ...] | None:
            v = data[key]
            if v is None:
                return None
            if not isinstance(v, list) or len(v) != n or not all(_finite(x) for x in v):
                raise ValueError(f"guide message: {key} = {v!r} (expected {n} numbers or null)")
            return tuple(float(x) for x in v)

        for key in ("t", "latency_ms"):
            if not _finite(data[key]):
                raise ValueError(f"guide message: {key} = {data[key]!r} (expected a number)")
        if not isinstance(data["frame"], int) or isinstance(data["frame"], bool):
            raise ValueError(f"guide message: frame = {data['frame']!r} (expected an integer)")
        box = vec("box", 4)
        return cls(float(data["t"]), data["frame"], data["state"], None if box is None else BoxXYWH(*box),
                   vec("xyz_m", 3), vec("floor_m", 2), float(data["latency_ms"]))  # type: ignore[arg-type]


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_endpoint(url: str, schemes: tuple[str, ...]) -> tuple[str, str, int]:
    """``scheme://HOST:PORT`` → (scheme, host, port); ValueError naming the URL otherwise."""
    parts = urlsplit(url)
    if parts.scheme not in schemes or not parts.hostname:
        raise ValueError(f"{url!r}: expected {' or '.join(s + '://HOST:PORT' for s in schemes)}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if port is None:
        raise ValueError(f"{url!r}: expected a port (e.g. {parts.scheme}://{parts.hostname}:9870)")
    return parts.scheme, parts.hostname, port


class GuideSink(Protocol):
    url: str

    def send(self, message: GuideMessage) -> None: ...

    def close(self) -> None: ...


class UdpGuide:
    """Each message as one datagram to HOST:PORT. Sending never blocks; a lost datagram is lost (UDP)."""

    def __init__(self, host: str, port: int) -> None:
        self.address = (host, port)
        self.url = f"udp://{host}:{port}"
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.sent = 0
        self.failed = 0

    def send(self, message: GuideMessage) -> None:
        try:
            self._sock.sendto(message.to_json().encode(), self.address)
            self.sent += 1
        except OSError:  # no listener (ICMP refused), full buffer: the stream goes on
            self.failed += 1

    def close(self) -> None:
        self._sock.close()


class WsGuide:
    """A WebSocket server on HOST:PORT (port 0: any free port, see ``url``) broadcasting each message."""

    def __init__(self, host: str, port: int) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.new_event_loop()
        self._clients: set[Any] = set()
        ready = threading.Event()
        failure: list[BaseException] = []

        async def handler(conn: Any) -> None:
            self._clients.add(conn)
            try:
                await conn.wait_closed()
            finally:
                self._clients.discard(conn)

        async def main() -> None:
            try:
                self._server = await serve(handler, host, port)
            except OSError as err:
                failure.append(err)
                ready.set()
                return
            ready.set()
            await self._server.wait_closed()

        self._thread = threading.Thread(target=self._loop.run_until_complete, args=(main(),), daemon=True,
                                        name=f"guide ws {host}:{port}")
        self._thread.start()
        ready.wait(10)
        if failure:
            raise ValueError(f"ws://{host}:{port}: cannot listen ({failure[0]})")
        bound = self._server.sockets[0].getsockname()
        self.url = f"ws://{host}:{bound[1]}"
        self.sent = 0

    @property
    def clients(self) -> int:
        return len(self._clients)

    def send(self, message: GuideMessage) -> None:
        from websockets.asyncio.server import broadcast

        text = message.to_json()
        self._loop.call_soon_threadsafe(lambda: broadcast(set(self._clients), text))
        self.sent += 1

    def close(self) -> None:
        if self._loop.is_closed():
            return
        self._loop.call_soon_threadsafe(self._server.close)
        self._thread.join(10)
        self._loop.close()


def open_guide(url: str) -> GuideSink:
    scheme, host, port = parse_endpoint(url, ("udp", "ws"))
    return UdpGuide(host, port) if scheme == "udp" else WsGuide(host, port)


class UdpGuideReceiver:
    """Listens on ``udp://HOST:PORT`` (port 0: any free port, see ``url``) for guide messages."""

    def __init__(self, url: str) -> None:
        _, host, port = parse_endpoint(url, ("udp",))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Room for seconds of messages if the reader stalls (the default buffer holds a few hundred).
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        try:
            self._sock.bind((host, port))
        except OSError as err:
            self._sock.close()
            raise ValueError(f"{url}: cannot listen ({err.strerror})") from None
        self.url = f"udp://{host}:{self._sock.getsockname()[1]}"
        self.rejected: list[str] = []

    def receive(self, timeout_s: float | None) -> GuideMessage | None:
        """The next valid message, or None after ``timeout_s`` without one. Invalid datagrams are counted
        in ``rejected`` (their one-line reasons) and skipped."""
        self._sock.settimeout(timeout_s)
        while True:
            try:
                data, _ = self._sock.recvfrom(65536)
            except TimeoutError:
                return None
            try:
                return GuideMessage.from_json(data)
            except ValueError as err:
                self.rejected.append(str(err))

    def close(self) -> None:
        self._sock.close()
