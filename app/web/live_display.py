"""The Live tab's display thread: each live frame drawn (colour | depth, the tracker's box and banner, the
floor points clicked so far) and JPEG-encoded once per canvas size, the same bytes sent to every tab of
that size (a room of viewers on one screen size costs one encode a frame, not one per viewer).

:class:`LiveDisplay` is a mailbox with its own thread: the live loop's thread only hands it each frame
(:meth:`LiveDisplay.offer`, O(1)); the newest frame is drawn and sent to every tab showing the stream, and
a frame that arrives while the last one is still being sent replaces it (counted as "not drawn"), so
neither a slow browser nor the JPEG encoding can hold the tracker up. The tabs' widgets, the floor
calibration and ``on_serve`` are :mod:`app.web.live_panel`'s.

Each tab is sent frames through its own :class:`BrowserPacer`: no faster than its browser takes them.
viser pushes every message to the browser at once and the page applies them on its one main thread,
which also handles the mouse; on a loaded machine with software WebGL a stream sent at the camera's
rate kept that thread busy all the time, and a box dragged on the image reached the server 6 to 49 s
later, or not within a minute (docs/experiments.md, "Live tab: drags under load"). The pacer sends a
frame, then two small round trips that the page answers only after it has applied everything before
them (``client.local_storage.get_item``, handled in order with the image; the second one after the
page's next frame, in which it drew the image), then rests as long as that took before the next frame:
the stream leaves about half of the page's time to the user. On a quick machine the round trips take a
few ms and the rate is the camera's.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from app.live.run import WAITING
from app.live.service import LiveFrame, LiveService
from app.web import render
from tracker.types import BoxXYWH

if TYPE_CHECKING:
    from app.web.live_panel import LivePanel

#: Box colour of the live tracker (BGR, as render.BoxDraw takes; orange), and its banner colours (RGB).
COLOUR_LIVE = (0, 140, 255)
_BANNER = {"tracking": (120, 230, 120), "lost": (255, 90, 90), "recovering": (255, 200, 0)}
COLOUR_FLOOR_MARK = (255, 0, 255)  # BGR: magenta marks where floor points were clicked
#: How often the status lines are refreshed, s (frames are sent as they come).
STATUS_PERIOD_S = 0.25
JPEG_QUALITY = 80
#: How long a tab's browser may take to apply a frame before the pacer sends it the next one anyway, s.
ACK_TIMEOUT_S = 3.0
#: The round trips kept for the status's "browser takes" figure.
ACK_WINDOW = 16


@dataclass(frozen=True)
class LiveImage:
    """One live frame drawn for one canvas size (colour | depth, the tracker's box and banner) and
    JPEG-encoded, as the message viser sends for a background image; with the mapping of its pixels."""

    frame: LiveFrame
    view: render.View
    letterbox: render.Letterbox
    message: Any  # viser's BackgroundImageMessage

    @classmethod
    def draw(cls, lf: LiveFrame, depth_vis: np.ndarray, canvas_wh: tuple[float, float],
             marks: tuple[tuple[float, float], ...] = ()) -> LiveImage:
        """``marks``: floor points clicked so far (frame px), drawn numbered."""
        f = lf.frame
        h, w = f.colour_bgr.shape[:2]
        view = render.View.full(w, h)
        cw, ch = canvas_wh
        box = render.Letterbox.fit(2 * w, h, cw, ch)
        out_scale = min(1.0, cw / box.padded_w) if cw > 0 else 1.0  # no more pixels than the canvas shows
        label = lf.state if lf.row is None else f"{lf.state} · row {lf.row}"
        if lf.floor_m is not None:
            label += f" · ({lf.floor_m[0]:.2f}, {lf.floor_m[1]:.2f}) m"  # on the floor
        boxes = [] if lf.box is None else [render.BoxDraw(lf.box, COLOUR_LIVE, label, thickness=3)]
        r = max(w / 160, 2.0)
        boxes += [render.BoxDraw(BoxXYWH(x - r, y - r, 2 * r, 2 * r), COLOUR_FLOOR_MARK, str(k + 1), thickness=2)
                  for k, (x, y) in enumerate(marks)]
        image = render.compose(f.colour_bgr, depth_vis, view, boxes, box, out_scale)
        banner = lf.state.upper() if lf.row is None else f"{lf.state.upper()} (row {lf.row})"
        render.draw_banner(image, banner, int(box.pad_x * out_scale) + 8, int(box.pad_y * out_scale) + 8,
                           _BANNER.get(lf.state, (200, 200, 200)))
        return cls(lf, view, box, background_message(image))


def background_message(image_rgb: np.ndarray, jpeg_quality: int = JPEG_QUALITY) -> Any:
    """The message ``client.scene.set_background_image(image, format="jpeg", jpeg_quality=q)`` sends,
    encoded here once so that several tabs can be sent the same bytes."""
    from viser import _messages  # noqa: PLC2701 - the message type set_background_image builds

    bgr = np.ascontiguousarray(image_rgb[:, :, ::-1])  # cv2 encodes BGR
    ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    if not ok:
        raise ValueError(f"cannot JPEG-encode a live image of shape {image_rgb.shape}")
    return _messages.BackgroundImageMessage(format="jpeg", rgb_data=jpeg.tobytes(), depth_data=None)


class BrowserPacer:
    """One tab's sender: the newest frame offered goes out when the tab's browser has taken the last one
    and rested as long as that took (see the module docstring); frames offered meanwhile are replaced.

    ``send`` queues a frame's message to the tab (False: the tab is not showing the stream any more);
    ``probe(timeout_s)`` is the round trip through the page's message queue (raises TimeoutError if the
    page did not answer in time, anything else once the tab has gone); ``taken(image, when)`` is called
    once the page has taken ``image``, with the ``time.perf_counter()`` of its first answer (it had applied
    the image then).
    """

    def __init__(self, send: Callable[[LiveImage], bool], probe: Callable[[float], Any],
                 taken: Callable[[LiveImage, float], None], name: str = "live-pacer") -> None:
        self._send, self._probe, self._taken = send, probe, taken
        self.replaced = 0
        """Frames this tab was not sent: a newer one came while its browser was still busy."""
        self.round_trips_ms: collections.deque[float] = collections.deque(maxlen=ACK_WINDOW)
        self._cv = threading.Condition()
        self._pending: LiveImage | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._body, name=name, daemon=True)
        self._thread.start()

    def offer(self, image: LiveImage) -> None:
        """The newest frame for this tab; O(1), never waits for the browser."""
        with self._cv:
            if self._pending is not None:
                self.replaced += 1
            self._pending = image
            self._cv.notify()

    def send_now(self, image: LiveImage) -> None:
        """Send ``image`` at once, busy page or not (its layout changed: the image on screen is stretched
        to a canvas it was not drawn for); a frame waiting for the page is dropped."""
        with self._cv:
            if self._pending is not None:
                self.replaced += 1
            self._pending = None
        self._send(image)

    def _body(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._pending is not None or self._closed)
                if self._closed:
                    return
                image, self._pending = self._pending, None
            assert image is not None
            t0 = time.perf_counter()
            if not self._send(image):
                continue
            try:
                self._probe(ACK_TIMEOUT_S)  # the page has applied the image (its decode has begun)
                applied = time.perf_counter()
                self._probe(ACK_TIMEOUT_S)  # ... and has had a frame since, in which it drew the image
            except TimeoutError:
                continue  # a stalled page: the next frame goes anyway (it replaces this one there)
            except Exception:  # noqa: BLE001 - the tab has gone; it is removed on disconnect
                return
            now = time.perf_counter()
            self.round_trips_ms.append((now - t0) * 1e3)
            self._taken(image, applied)
            with self._cv:  # the page's rest: as long as it took to take this frame
                self._cv.wait_for(lambda: self._closed, timeout=now - t0)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()


class LiveDisplay:
    """The server's display thread: newest frame to every tab showing the stream; status lines."""

    def __init__(self, service: LiveService) -> None:
        self.service = service
        self.panels: list[LivePanel] = []
        self.not_drawn = 0
        """Frames the display replaced with a newer one before drawing them (the tracker saw them)."""
        # Every frame-to-screen latency of this server, for its exit line: tracked frames, and frames shown
        # before a box was drawn (no tracker step in them).
        self.samples_ms: dict[bool, list[float]] = {True: [], False: []}
        # Floor points clicked so far (frame px, any editor's tab: the stream and its calibration are the
        # server's), while picking; drawn on the stream.
        self.floor_points: list[tuple[float, float]] = []
        self.picking = False
        self.last: LiveFrame | None = None  # the frame shown last (its floor position is in the status)
        self._cv = threading.Condition()
        self._latest: LiveFrame | None = None
        self._poked = False
        self._closed = False
        self._thread = threading.Thread(target=self._body, name="live-display", daemon=True)
        self._thread.start()

    def offer(self, lf: LiveFrame) -> None:
        """Called on the live loop's thread: O(1), never waits for the browser."""
        with self._cv:
            if self._latest is not None:
                self.not_drawn += 1
            self._latest = lf
            self._cv.notify()

    def poke(self) -> None:
        """Refresh the status lines now (the phase, the recording or an error changed)."""
        with self._cv:
            self._poked = True
            self._cv.notify()

    def add(self, panel: LivePanel) -> None:
        with self._cv:
            self.panels = [*self.panels, panel]

    def remove(self, panel: LivePanel) -> None:
        with self._cv:
            self.panels = [p for p in self.panels if p is not panel]

    def _body(self) -> None:
        last_status = 0.0
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._latest is not None or self._poked or self._closed, STATUS_PERIOD_S)
                if self._closed:
                    return
                lf, self._latest = self._latest, None
                poked, self._poked = self._poked, False
                panels = self.panels
            if lf is not None:
                self.show(lf, panels)
            now = time.perf_counter()
            if poked or now - last_status >= STATUS_PERIOD_S:
                status = self.service.status()
                for p in panels:
                    p.show_status(status, self.not_drawn, self.last)
                last_status = now

    def taken(self, image: LiveImage, ms: float) -> None:
        """A tab's browser took ``image``, ``ms`` after the camera gave its frame (for the exit line)."""
        self.samples_ms[image.frame.box is not None or image.frame.state != WAITING].append(ms)

    def show(self, lf: LiveFrame, panels: list[LivePanel]) -> None:
        """Draw ``lf`` once per canvas size among the tabs showing the stream, encode it once, offer those
        bytes to each of them (each tab's pacer sends them when its browser is ready)."""
        by_size: dict[tuple[float, float], list[LivePanel]] = {}
        for p in panels:
            if p.showing:
                by_size.setdefault(p.view.canvas_wh, []).append(p)
        if not by_size:
            return
        depth_vis = render.colourise_depth(lf.frame.depth_m, lf.frame.colour_bgr.shape[:2])
        self.last = lf
        marks = tuple(self.floor_points)
        for canvas_wh, group in by_size.items():
            shown = LiveImage.draw(lf, depth_vis, canvas_wh, marks)
            for p in group:
                p.offer(shown)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
            panels = self.panels
        for p in panels:
            p.pacer.close()
        self._thread.join(5.0)

    def report(self) -> str | None:
        parts = []
        for tracked, what in ((True, "tracked"), (False, "untracked (before a box was drawn)")):
            s = self.samples_ms[tracked]
            if s:
                parts.append(f"{what}: p50 {np.percentile(s, 50):.1f} ms, p99 {np.percentile(s, 99):.1f} ms, "
                             f"max {max(s):.1f} ms over {len(s)} frame(s) sent")
        return "live: frame-to-screen latency, " + "; ".join(parts) if parts else None
