"""The Live tab's display thread: each live frame drawn (colour | depth, the tracker's box and banner, the
floor points clicked so far) and JPEG-encoded once per canvas size, the same bytes sent to every tab of
that size (a room of viewers on one screen size costs one encode a frame, not one per viewer).

:class:`LiveDisplay` is a mailbox with its own thread: the live loop's thread only hands it each frame
(:meth:`LiveDisplay.offer`, O(1)); the newest frame is drawn and sent to every tab showing the stream, and
a frame that arrives while the last one is still being sent replaces it (counted as "not drawn"), so
neither a slow browser nor the JPEG encoding can hold the tracker up. The tabs' widgets, the floor
calibration and ``on_serve`` are :mod:`app.web.live_panel`'s.
"""

from __future__ import annotations

import threading
import time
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
                for ms in self.show(lf, panels):
                    self.samples_ms[lf.box is not None or lf.state != WAITING].append(ms)
            now = time.perf_counter()
            if poked or now - last_status >= STATUS_PERIOD_S:
                status = self.service.status()
                for p in panels:
                    p.show_status(status, self.not_drawn, self.last)
                last_status = now

    def show(self, lf: LiveFrame, panels: list[LivePanel]) -> list[float]:
        """Draw ``lf`` once per canvas size among the tabs showing the stream, encode it once, send those
        bytes to each of them; the frame-to-screen latencies, ms."""
        by_size: dict[tuple[float, float], list[LivePanel]] = {}
        for p in panels:
            if p.showing:
                by_size.setdefault(p.view.canvas_wh, []).append(p)
        if not by_size:
            return []
        depth_vis = render.colourise_depth(lf.frame.depth_m, lf.frame.colour_bgr.shape[:2])
        self.last = lf
        marks = tuple(self.floor_points)
        out = []
        for canvas_wh, group in by_size.items():
            shown = LiveImage.draw(lf, depth_vis, canvas_wh, marks)
            for p in group:
                ms = p.send(shown)
                if ms is not None:
                    out.append(ms)
        return out

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(5.0)

    def report(self) -> str | None:
        parts = []
        for tracked, what in ((True, "tracked"), (False, "untracked (before a box was drawn)")):
            s = self.samples_ms[tracked]
            if s:
                parts.append(f"{what}: p50 {np.percentile(s, 50):.1f} ms, p99 {np.percentile(s, 99):.1f} ms, "
                             f"max {max(s):.1f} ms over {len(s)} frame(s) sent")
        return "live: frame-to-screen latency, " + "; ".join(parts) if parts else None
