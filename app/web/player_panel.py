"""The Annotate tab's player: frame status, stepping, slider, play/pause, view toggles; and the saved
indicator every editing panel reports to (:func:`saved`, :func:`writes`)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from app.web import pointer, render
from app.web.context import ClientView, Panel
from app.web.events import Event, Topic
from sessions.store.types import Origin
from tracker.types import BoxXYWH

NO_EDITS = "*No edits in this tab yet*"
PLAY, PAUSE = "Play (Space)", "Pause (Space)"  # the button names its hotkey
PAGE_ANSWER_TIMEOUT_S = 5.0  # a page that has not taken a frame by then is sent the next one anyway


def _fmt_box(box: BoxXYWH) -> str:
    return f"{box.x:.0f}, {box.y:.0f}, {box.w:.0f}×{box.h:.0f}"


class PlayerPanel(Panel):
    """Frame status, stepping, slider, play/pause, view toggles; and the canvas mouse bindings."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        gui = view.client.gui
        self.playing = False
        self._last_toggle = 0.0
        self._play_thread: threading.Thread | None = None
        self.status = gui.add_markdown("")
        # Holds its line from the start (it appearing with the first edit shifted the player down).
        self.saved = gui.add_markdown(NO_EDITS)
        gui.add_markdown("*Keys: ← → step (Shift: 10), Space play, A absent, Ctrl+Z undo — **Ctrl+K** lists every "
                         "command with its key. Wheel: zoom at the pointer; right-drag: pan; R: whole frame.*")
        self.buttons = gui.add_button_group("Step", ("First", "−10", "◀", "▶", "+10", "Last"))
        self.play = gui.add_button(PLAY, icon=None)
        n = max(view.ctx.n_frames, 1)
        self.slider = gui.add_slider("Frame", min=0, max=n - 1, step=1, initial_value=0)
        self.zoom = gui.add_checkbox("Zoom on box (M)", initial_value=False)
        self.enhanced = gui.add_checkbox("Enhanced depth (E)", initial_value=False)
        self.reset_view = gui.add_button("Whole frame (R)", disabled=True,
                                         hint="Undo the wheel zoom and the pan (and the M zoom).")
        self._free: pointer.FreeZoom | None = None  # this tab's wheel-zoomed region, if any
        self._pointer_lock = threading.Lock()
        # Called with the pointer's canvas position as it hovers (None when it leaves): the depth readout.
        self.hover_listeners: list[Callable[[pointer.Hover], None]] = []
        self.pointer = pointer.PointerChannel(gui, on_wheel=self.wheel, on_pan=self.pan,
                                              on_error=lambda err: view.notify_error("Zoom", err),
                                              on_hover=lambda uv: [fn(uv) for fn in list(self.hover_listeners)])
        steps = {"First": -10**9, "−10": -10, "◀": -1, "▶": 1, "+10": 10, "Last": 10**9}

        @self.buttons.on_click
        @view.guarded("Cannot step")
        def _(ev) -> None:
            view.step(steps[ev.target.value], t0=time.perf_counter())

        @self.play.on_click
        @view.guarded("Cannot play")
        def _(_) -> None:
            self.toggle_play()

        @self.slider.on_update
        @view.guarded("Cannot step")
        def _(ev) -> None:
            # Only the annotator's moves step. on_frame sets the slider to the cursor, and viser runs
            # this callback for that assignment too (with no client); by then the cursor may have
            # moved on (a queued key press, playback), and "going" to the stale value stepped back.
            if ev.client is None:
                return
            if int(self.slider.value) != view.index:
                view.goto(int(self.slider.value), t0=time.perf_counter())

        @self.reset_view.on_click
        @view.guarded("Cannot reset the view")
        def _(_) -> None:
            self.whole_frame()

        @self.zoom.on_update
        def _(_) -> None:
            if self.zoom.value:
                self._set_free(None, redraw=False)  # M zooms on the box instead of the wheel's region
            view.zoom = bool(self.zoom.value)
            self.reset_view.disabled = view.free_view is None and not view.zoom
            view.request_redraw()
            self.on_frame()  # the status line names the region shown
            self._view_changed()

        @self.enhanced.on_update
        def _(_) -> None:
            view.enhanced = bool(self.enhanced.value)
            view.request_redraw()

        self.enhanced.disabled = view.ctx.frames is None or view.ctx.frames.enhance is None
        self._hotkeys(gui)
        self.on_frame()

    def _hotkeys(self, gui) -> None:
        v = self.view
        table = [
            ("Next frame", "arrowright", None, lambda: v.step(1, t0=time.perf_counter())),
            ("Previous frame", "arrowleft", None, lambda: v.step(-1, t0=time.perf_counter())),
            ("Forward 10 frames", "arrowright", "shift", lambda: v.step(10, t0=time.perf_counter())),
            ("Back 10 frames", "arrowleft", "shift", lambda: v.step(-10, t0=time.perf_counter())),
            ("First frame", "home", None, lambda: v.goto(0, t0=time.perf_counter())),
            ("Last frame", "end", None, lambda: v.goto(v.ctx.n_frames - 1, t0=time.perf_counter())),
            ("Play / pause", "space", None, self.toggle_play),
            ("Zoom on box", "M", None, lambda: setattr(self.zoom, "value", not self.zoom.value)),
            ("Enhanced depth", "E", None, lambda: setattr(self.enhanced, "value", not self.enhanced.value)),
            ("Whole frame (reset zoom and pan)", "R", None, self.whole_frame),
        ]
        for label, key, mod, fn in table:
            cmd = gui.add_command(label, hotkey=key, modifier=mod)
            cmd.on_trigger(v.guarded(label)(lambda _ev, fn=fn: fn()))

    # -- wheel zoom and pan (app.web.pointer) ---------------------------------------------------------
    def wheel(self, u: float, v: float, delta_y: float) -> None:
        """The wheel over canvas point (u, v): zoom in or out about the frame point under it."""
        if self.view.canvas_owner is not None:  # the canvas shows another panel's image (the live stream)
            return
        with self._pointer_lock:
            cur, box = self.view.view, self.view.letterbox
            if cur is None or box is None:
                return
            x, y, half = render.canvas_to_frame(u, v, cur, box)
            if half < 0:  # off the halves (the band, the padding): nothing to zoom on
                return
            self._set_free(self._region(cur).zoom_about(x, y, pointer.wheel_factor(delta_y)))

    def pan(self, du: float, dv: float) -> None:
        """A drag by (du, dv) of the canvas: the frame follows the pointer."""
        if self.view.canvas_owner is not None:
            return
        with self._pointer_lock:
            cur, box = self.view.view, self.view.letterbox
            if cur is None or box is None:
                return
            region = self._region(cur)
            if region.whole:
                return  # the whole frame is shown: nothing to pan to
            self._set_free(region.pan(du * box.padded_w / cur.scale, dv * box.padded_h / cur.scale))

    def whole_frame(self) -> None:
        with self._pointer_lock:
            self._set_free(None)
            if self.zoom.value:
                self.zoom.value = False

    def _region(self, cur: render.View) -> pointer.FreeZoom:
        """The region to zoom or pan from: the wheel's own, else what is shown (the M zoom's crop)."""
        free = self._free
        same_frames = free is not None and (free.frame_w, free.frame_h) == (cur.frame_w, cur.frame_h)
        if free is not None and same_frames and self.view.free_view is not None:
            return free
        return pointer.FreeZoom.of(cur)

    def _set_free(self, region: pointer.FreeZoom | None, *, redraw: bool = True) -> None:
        v = self.view
        self._free = None if region is None or region.whole else region
        v.free_view = self._free.view() if self._free is not None else None
        if v.free_view is not None and self.zoom.value:
            self.zoom.value = False  # the wheel's region replaces the M zoom (its callback keeps free_view)
            v.zoom = False
        self.reset_view.disabled = v.free_view is None and not v.zoom
        if redraw:
            v.request_redraw()
            self.on_frame()  # the status line names the region shown
            self._view_changed()

    def _view_changed(self) -> None:
        """Tell the other tabs (presenter mode: the viewers show the same region)."""
        self.view.ctx.bus.publish(Event(Topic.VIEW_CHANGED, view=self.view))

    def toggle_play(self) -> None:
        # Space on a focused Play button is both a click and the hotkey: one toggle, not two.
        now = time.monotonic()
        if now - self._last_toggle < 0.25:
            return
        self._last_toggle = now
        if self.playing:
            self.playing = False
            return
        self.playing = True
        self.play.label = PAUSE
        self._play_thread = threading.Thread(target=self._play_loop, name=f"play-{self.view.author}", daemon=True)
        self._play_thread.start()

    def _play_loop(self) -> None:
        """Play in real time: the frame shown is the one due at this instant of the sequence.

        When a step costs more than a frame period (a loaded machine), frames are skipped rather
        than slowing the sequence down, as a video player does; ``sent`` counts frames shown. A frame
        is sent only once the page has taken the one before (a busy page or a slow link shows fewer
        frames rather than falling behind and keeping the user's own input waiting behind the queue).
        """
        v = self.view
        fps = max(v.ctx.fps, 1.0)
        start_index, last = v.index, v.ctx.n_frames - 1
        t_start = time.perf_counter()
        sent = 0
        paced = True
        try:
            while self.playing and v.index < last:
                due = start_index + int((time.perf_counter() - t_start) * fps) + 1
                v.goto(min(max(due, v.index + 1), last), t0=time.perf_counter(), playback=True)
                sent += 1
                if paced:
                    try:
                        v.page_round_trip(PAGE_ANSWER_TIMEOUT_S)
                    except TimeoutError:
                        pass  # a stalled page: playback goes on, the next frame replaces this one there
                    except RuntimeError:
                        paced = False  # no answers from this page: play unpaced, as before
                wait = t_start + (v.index - start_index) / fps - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
        finally:
            v.ctx.latency.add_playback(sent, time.perf_counter() - t_start)
            self.playing = False
            self.play.label = PLAY

    def on_frame(self) -> None:
        v, ctx = self.view, self.view.ctx
        if ctx.n_frames == 0:
            self.status.content = "**No session open.** Pick one in the *Session* tab."
            return
        i = v.index
        if int(self.slider.value) != i:
            self.slider.value = i
        t = ctx.sequence.timestamp(i) if ctx.sequence is not None else 0.0
        ann = ctx.gt.get(i) if ctx.gt is not None else None
        if ann is None:
            state = "unlabelled"
        elif ann.box is None:
            state = "**out of view**" if ann.out_of_view else "**absent**"
        else:
            kind = "interpolated" if ann.origin is Origin.INTERPOLATED else ("keyframe" if ann.keyframe else ann.origin.value)
            state = f"box {_fmt_box(ann.box)} ({kind}{', occluded' if ann.occluded else ''})"
        self.status.content = (
            f"**{ctx.session_name}** — frame **{i}** / {ctx.n_frames - 1} · t = {t:.3f} s  \nGT: {state}{self._zoom_text()}"
            f"{self._review_text(i)}"
        )

    def _review_text(self, index: int) -> str:
        """Other panels' notes on this frame (the Review tab's flags), so the annotator sees them while
        stepping, not only in their lists."""
        return "".join(f"  \n{note}" for p in self.view.panels if (note := p.status_note(index)))

    def _zoom_text(self) -> str:
        return self.view.zoom_text()

    def on_annotations(self) -> None:
        self.on_frame()

    def show_saved(self, ok: bool, text: str = "") -> None:
        if ok:
            stamp = time.strftime("%H:%M:%S")
            self.saved.content = f"**Saved** {stamp} · rev {self.view.ctx.gt.revision if self.view.ctx.gt else 0} {text}"
        else:
            self.saved.content = f"**NOT SAVED**: {text}"

    def on_session(self) -> None:
        self.saved.content = NO_EDITS  # the last session's "Saved … rev N" says nothing about this one
        n = max(self.view.ctx.n_frames, 1)
        self.slider.value = 0
        self.slider.max = n - 1
        self.enhanced.disabled = self.view.ctx.frames is None or self.view.ctx.frames.enhance is None
        self._set_free(None, redraw=False)  # a region of the last session's frames
        self.on_frame()

    def close(self) -> None:
        self.playing = False


def player_of(view: ClientView) -> PlayerPanel | None:
    return next((p for p in view.panels if isinstance(p, PlayerPanel)), None)


def saved(view: ClientView, ok: bool = True, text: str = "") -> None:
    """After a store write: every tab updates, this tab shows the saved indicator."""
    view.ctx.annotations_written(view)
    player = player_of(view)
    if player is not None:
        player.show_saved(ok, text)


def writes(view: ClientView, title: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """:meth:`ClientView.guarded` for a UI action that writes to the store.

    A refused action (``ValueError``: e.g. no box to flag occluded; checked before anything is
    written) is a notification only. Any other failure is a write that did not happen (the store
    raised: disk full, database locked, ...): the saved indicator then reads NOT SAVED until the
    next write succeeds, so the last "Saved" line never vouches for an edit that was lost.
    """

    def failed(err: Exception) -> None:
        player = player_of(view)
        if player is not None and not isinstance(err, ValueError):
            player.show_saved(False, str(err) or type(err).__name__)

    return view.guarded(title, on_error=failed)
