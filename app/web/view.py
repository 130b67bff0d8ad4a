"""One browser tab of the web tool (:mod:`app.web.context` is the extension point): :class:`ClientView`, its
cursor, view options and canvas, composing and sending its frames; the box overlays it draws
(:class:`OverlayLayer`, the ground truth's :class:`GTLayer`) and the band under them (:data:`BandSource`)."""

from __future__ import annotations

import functools
import threading
import time
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

from app.web import render
from app.web.appcontext import AppContext, TabContext
from app.web.events import Event, Topic
from sessions.store.types import Origin

if TYPE_CHECKING:
    import numpy as np
    import viser

    from app.web.context import Panel


class OverlayLayer(Protocol):
    name: str

    def boxes(self, view: ClientView, index: int) -> list[render.BoxDraw]: ...


# A strip drawn under the colour|depth halves (``ClientView.band``): ``(view, index, width)`` ->
# RGB ``render.BAND_H`` × ``width`` uint8, or None for no band. Return the same array object while
# nothing changed: the tab then skips re-sending an unchanged image.
BandSource = Callable[["ClientView", int, int], "np.ndarray | None"]


class GTLayer:
    """The session's ground truth: keyframes solid, interpolated dashed, the initial box marked."""

    name = "gt"

    def boxes(self, view: ClientView, index: int) -> list[render.BoxDraw]:
        gt = view.ctx.gt
        if gt is None:
            return []
        ann = gt.get(index)
        if ann is None or ann.box is None:
            return []
        if index == gt.first_box_frame():
            return [render.BoxDraw(ann.box, render.COLOUR_INITIAL, "init", thickness=2)]
        if ann.origin is Origin.INTERPOLATED:
            return [render.BoxDraw(ann.box, render.COLOUR_INTERPOLATED, "interp", dashed=True, thickness=2)]
        label = {Origin.PROPOSED_ACCEPTED: "GT (tracker)", Origin.IMPORTED: "GT"}.get(ann.origin, "GT")
        if ann.occluded:
            label += " occl"
        return [render.BoxDraw(ann.box, render.COLOUR_KEYFRAME, label)]


class ClientView:
    """One tab: its own frame cursor, view options and canvas mapping; composes and sends frames."""

    def __init__(self, ctx: AppContext | TabContext, client: viser.ClientHandle) -> None:
        server = ctx.server if isinstance(ctx, TabContext) else ctx
        self.ctx = TabContext(server, self)  # the tab's own session; the rest is the server's
        self.client = client
        browser = server.client_browser(client)
        self.author = f"browser-{browser}" if browser else f"tab-{client.client_id}"
        self.is_viewer = ctx.client_is_viewer(client)  # watch-only: fixed at the handshake
        self.index = 0
        self.zoom = False
        self.free_view: render.View | None = None  # wheel zoom / drag pan (app.web.pointer); over M zoom
        self.enhanced = False
        self.panels: list[Panel] = []
        self.overlays: list[OverlayLayer] = [GTLayer()]
        self.canvas_wh: tuple[float, float] = (0.0, 0.0)
        self.view: render.View | None = None
        self.letterbox: render.Letterbox | None = None
        self.band: BandSource | None = None  # e.g. the tuning timeline; clicked via render.canvas_to_band
        self.band_shown = False  # whether the image last sent has the band
        self.last_latency_ms: float | None = None
        # Set by a panel that draws the canvas itself (the Live tab's stream): the tab's frame redraws are
        # skipped and the Annotate tab ignores box gestures until release_canvas().
        self.canvas_owner: str | None = None
        self._zoom_box = None
        self._sent_key: tuple[Any, ...] | None = None  # what the last image sent showed
        self._warned: set[str] = set()  # damaged-image warnings already shown in this tab
        self._sent_entry: Any = None
        self._sent_band: Any = None
        self._draw_lock = threading.Lock()
        self._cursor_lock = threading.Lock()
        self._dirty = threading.Event()
        self._pending_t0: float | None = None
        self._pending_playback = False  # whether _pending_t0 is a playback tick, not an input
        self._unsubs: list[Callable[[], None]] = []
        self._notify_cv = threading.Condition()
        self._notify_pending = False
        self._notifier: threading.Thread | None = None
        self._closed = False

    # -- cursor ---------------------------------------------------------------------------------
    def goto(self, index: int, *, t0: float | None = None, playback: bool = False) -> None:
        """Move this tab's cursor (clamped) and redraw; ``t0`` is when the input (or, with
        ``playback``, the playback tick) arrived."""
        self._move(lambda _cur: index, t0, playback)

    def step(self, delta: int, *, t0: float | None = None) -> None:
        """Move the cursor by ``delta`` frames from where it is when the move is made: viser runs
        hotkey callbacks on a thread pool, so two quick presses may run at once, and reading the
        cursor outside the lock would turn them into one step."""
        self._move(lambda cur: cur + delta, t0, False)

    def _move(self, target: Callable[[int], int], t0: float | None, playback: bool) -> None:
        n = self.ctx.n_frames
        if n == 0:
            return
        with self._cursor_lock:
            old = self.index
            new = int(min(max(target(old), 0), n - 1))
            self.index = new
        direction = 1 if new >= old else -1
        if self.ctx.frames is not None:
            self.ctx.frames.prefetch(new, direction)
        self.request_redraw(t0=t0 if t0 is not None else time.perf_counter(), playback=playback)
        self._announce_frame()

    def frame_on_band(self, uv: tuple[float, float], n: int) -> int | None:
        """The frame under canvas point ``uv`` on the timeline band of ``n`` frames the tab shows (None off
        the band, with no band shown or no frames)."""
        if not self.band_shown or self.view is None or self.letterbox is None or n == 0:
            return None
        u = render.canvas_to_band(uv[0], uv[1], self.view, self.letterbox)
        return None if u is None else render.band_frame(u, n)

    def band_click(self, frame_at: Callable[[tuple[float, float]], int | None],
                   elsewhere: Callable[[tuple[float, float]], None] | None = None) -> Callable[[Any], None]:
        """The canvas-click handler of a panel that draws a timeline band, for ``client.scene.on_click()``
        (plain click only: shift-click is the Annotate corner move): a click on the band goes to the frame
        under it (``frame_at``: canvas point -> frame, None off the band), a click elsewhere is ``elsewhere``'s;
        nothing while another panel's image is on the canvas (the live stream)."""

        def on_click(ev: Any) -> None:
            if self.canvas_owner is not None:
                return
            t0 = time.perf_counter()
            uv = tuple(ev.screen_pos)
            frame = frame_at(uv)
            if frame is None:
                if elsewhere is not None:
                    elsewhere(uv)
            elif frame != self.index:
                self.goto(frame, t0=t0)

        return on_click

    def _announce_frame(self) -> None:
        """Publish FRAME_CHANGED from this tab's notifier thread, coalesced (latest cursor wins).

        The image is sent first, on the caller's thread; panels (frame number, plots, timeline)
        update just after, so a slow panel can neither delay the image nor slow playback down.
        """
        with self._notify_cv:
            self._notify_pending = True
            if self._notifier is None:
                self._notifier = threading.Thread(target=self._notify_loop, name=f"frame-events-{self.author}",
                                                  daemon=True)
                self._notifier.start()
            self._notify_cv.notify()

    def _notify_loop(self) -> None:
        while True:
            with self._notify_cv:
                while not self._notify_pending and not self._closed:
                    self._notify_cv.wait()
                if self._closed:
                    return
                self._notify_pending = False
            self.ctx.bus.publish(Event(Topic.FRAME_CHANGED, view=self, data=self.index))

    def add_overlay(self, layer: OverlayLayer) -> None:
        self.overlays = [o for o in self.overlays if o.name != layer.name] + [layer]
        self.request_redraw()

    def remove_overlay(self, name: str) -> None:
        self.overlays = [o for o in self.overlays if o.name != name]
        self.request_redraw()

    def release_canvas(self) -> None:
        """Give the canvas back to the tab's frames (after ``canvas_owner`` was set): redrawn now."""
        self.canvas_owner = None
        self._sent_key = None  # the image on screen is the other panel's
        self.request_redraw()

    def set_canvas(self, width: float, height: float) -> None:
        if (width, height) != self.canvas_wh and width > 0 and height > 0:
            self.canvas_wh = (width, height)
            self.request_redraw()

    def page_round_trip(self, timeout_s: float) -> None:
        """Return once this tab's page has applied every message sent to it before (it answers in order).

        viser has no flow control: a sender that does not wait for this can queue frames faster than a
        busy page or a slow link takes them, and everything the user does then waits behind the queue.
        Raises TimeoutError if the page did not answer within ``timeout_s``, RuntimeError if the tab has
        gone (or the browser refuses the local storage the round trip goes through)."""
        self.client.local_storage.get_item("ctrack-page-ack", timeout=timeout_s)

    # -- drawing --------------------------------------------------------------------------------
    def request_redraw(self, *, t0: float | None = None, playback: bool = False) -> None:
        """Redraw now on this thread, or leave it to the redraw already running (latest state wins)."""
        if t0 is not None and self._pending_t0 is None:
            self._pending_t0, self._pending_playback = t0, playback
        self._dirty.set()
        while self._dirty.is_set():
            if not self._draw_lock.acquire(blocking=False):
                return  # the thread holding the lock sees _dirty and draws again
            try:
                if not self._dirty.is_set():
                    return
                self._dirty.clear()
                t0, playback, self._pending_t0 = self._pending_t0, self._pending_playback, None
                self._redraw()
                if t0 is not None:
                    ms = (time.perf_counter() - t0) * 1e3
                    self.last_latency_ms = ms
                    self.ctx.latency.add(ms, playback=playback)
            except Exception as err:  # noqa: BLE001 - a bad frame shows as a notification
                self.notify_error("Cannot show frame", err)
            finally:
                self._draw_lock.release()

    def overlay_boxes(self, index: int) -> list[render.BoxDraw]:
        out: list[render.BoxDraw] = []
        for layer in [*self.ctx.overlays, *self.overlays]:
            out.extend(layer.boxes(self, index))
        return out

    def current_view(self, width: int, height: int) -> render.View:
        fv = self.free_view
        if fv is not None and (fv.frame_w, fv.frame_h) == (width, height):
            return fv
        if self.zoom:
            box = self.zoom_target()
            if box is not None:
                return render.View.zoom_on(box, width, height)
        return render.View.full(width, height)

    def zoom_text(self) -> str:
        """Which part of the frame the zoom view shows (frame pixels), as a status line (with its line
        break), so a magnified view is not mistaken for the whole frame; "" on the whole frame."""
        if self.view is None or not (self.zoom or self.free_view is not None):
            return ""
        zv = self.current_view(self.view.frame_w, self.view.frame_h)
        rx, ry, rw, rh = zv.region
        if zv.scale <= 1.0 and (rw, rh) == (zv.frame_w, zv.frame_h):
            return "  \nZoom: no box to zoom on yet"
        return f"  \nZoom: x {rx}–{rx + rw}, y {ry}–{ry + rh} (×{zv.scale:.1f})"

    def zoom_target(self):
        """The box the zoom view centres on: this frame's GT, else the nearest labelled frame's box
        (so zooming works on a frame still to be drawn), else the last zoom target."""
        gt = self.ctx.gt
        if gt is not None:
            ann = gt.get(self.index)
            box = ann.box if ann is not None and ann.box is not None else gt.nearest_box(self.index)
            if box is not None:
                self._zoom_box = box
        return self._zoom_box

    def state_banner(self, index: int) -> tuple[str, tuple[int, int, int]] | None:
        """A label on the image for frames without a box, so "absent" is seen, not only read."""
        gt = self.ctx.gt
        ann = gt.get(index) if gt is not None else None
        if ann is None:
            return ("unlabelled", (200, 200, 200))
        if ann.box is None:
            return ("OUT OF VIEW" if ann.out_of_view else "ABSENT", (255, 90, 90))
        return None

    def _redraw(self) -> None:
        frames = self.ctx.frames
        if frames is None or self.canvas_owner is not None:
            return
        index = self.index
        entry = frames.get(index)
        if entry.warning is not None and entry.warning not in self._warned:
            self._warned.add(entry.warning)  # the frame is shown as decoded; said once per tab
            self.notify("Damaged image", entry.warning, colour="yellow", seconds=12.0)
        h, w = entry.colour_bgr.shape[:2]
        view = self.current_view(w, h)
        depth_vis = frames.depth_vis(entry, self.enhanced)
        cw, ch = self.canvas_wh
        content_w, content_h = view.composite_size
        band = self.band(self, index, content_w) if self.band is not None else None
        box = render.fit_with_band(content_w, content_h, band is not None, cw, ch)
        # No more pixels than the canvas shows (encoding dominates the cost of a step).
        out_scale = min(1.0, cw / box.padded_w) if cw > 0 else 1.0
        boxes = self.overlay_boxes(index)
        banner = self.state_banner(index)
        # Redraws are requested for every tab on every run update, edit or poll; when nothing that
        # is drawn changed (same frame, view, boxes, banner, canvas), the image sent last still holds.
        # ``entry`` is compared by identity and kept referenced, so a reloaded frame or another session's
        # frame (a new entry) is always drawn.
        key = (index, self.enhanced, id(depth_vis), view, box, out_scale, tuple(boxes), banner)
        if entry is self._sent_entry and band is self._sent_band and key == self._sent_key:
            self.view, self.letterbox = view, box
            return
        image = render.compose(entry.colour_bgr, depth_vis, view, boxes, box, out_scale, band)
        if banner is not None:
            render.draw_banner(image, banner[0], int(box.pad_x * out_scale) + 8, int(box.pad_y * out_scale) + 8,
                               banner[1])
        self.client.scene.set_background_image(image, format="jpeg", jpeg_quality=85)
        self.view, self.letterbox, self.band_shown = view, box, band is not None
        self._sent_key, self._sent_entry, self._sent_band = key, entry, band

    # -- panels and errors ------------------------------------------------------------------------
    # Colours of notifications that stay until the user closes them: an error or a warning missed
    # because it vanished after a few seconds is worse than one more click.
    STICKY_COLOURS = ("red", "yellow", "orange")

    def notify(self, title: str, body: str = "", *, colour: str | None = None, seconds: float = 3.0) -> None:
        """A toast; a red/yellow one (error, warning) stays until closed, any other closes after ``seconds``."""
        sticky = colour in self.STICKY_COLOURS
        self.client.add_notification(title, body, auto_close_seconds=None if sticky else seconds,
                                     color=colour, with_close_button=True)  # type: ignore[arg-type]

    def notify_error(self, title: str, err: BaseException | str) -> None:
        """A red notification that stays until the user closes it."""
        msg = str(err) if str(err) else type(err).__name__
        expected = (ValueError, KeyError, FileNotFoundError, IndexError)
        if isinstance(err, BaseException) and not isinstance(err, expected):
            traceback.print_exception(err)  # unexpected: full trace on the server console only
        try:
            self.notify(title, msg, colour="red")
        except Exception:  # noqa: BLE001 - the tab may be gone
            pass

    def guarded(
        self, title: str, *, on_error: Callable[[Exception], None] | None = None
    ) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        """Decorator for UI callbacks: exceptions become a red notification titled ``title``
        (``on_error`` sees the exception first, e.g. to mark an edit as not saved)."""

        def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
            @functools.wraps(fn)
            def wrapper(*args: Any, **kwargs: Any) -> Any:
                try:
                    return fn(*args, **kwargs)
                except Exception as err:  # noqa: BLE001 - shown to the user, never as a traceback
                    if on_error is not None:
                        try:
                            on_error(err)
                        except Exception:  # noqa: BLE001 - the notification below must still be shown
                            traceback.print_exc()
                    self.notify_error(title, err)
                    return None

            return wrapper

        return deco

    def subscribe(self, topic: Topic, callback: Callable[[Event], None]) -> None:
        """Subscribe for the lifetime of this tab (unsubscribed on disconnect)."""
        self._unsubs.append(self.ctx.bus.subscribe(topic, callback))

    def close(self) -> None:
        with self._notify_cv:
            self._closed = True
            self._notify_cv.notify()
        for unsub in self._unsubs:
            unsub()
        handle = self.__dict__.get("_tab_tuning")
        if handle is not None:
            handle.close()
        try:
            self.ctx.release_unused()  # the session this tab had open, if no other tab has
        except Exception:  # noqa: BLE001
            traceback.print_exc()
        for p in self.panels:
            try:
                p.close()
            except Exception:  # noqa: BLE001
                traceback.print_exc()
