"""The part-1 panels: player, annotation, propagation (tab "Annotate"), review, session and export.

Each panel owns its widgets (built with ``view.client.gui`` inside the tab the server opened) and
talks to the rest only through its :class:`~app.web.context.ClientView` and the shared
:class:`~app.web.context.AppContext`. Hotkeys are viser commands (``gui.add_command``), so they
also appear in the command palette (Ctrl+K).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from functools import partial
from typing import Any

from app.web import propagation as prop
from app.web import review
from app.web.context import PANELS, ClientView, Event, Panel, PanelSpec, Topic
from app.web.render import COLOUR_PROPOSAL, BoxDraw, canvas_rect_to_box, canvas_to_frame, rect_touches_band
from sessions.store.types import Origin, UndoState
from tracker import registry
from tracker.types import BoxXYWH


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
        self.saved = gui.add_markdown("")
        self.buttons = gui.add_button_group("Step", ("First", "−10", "◀", "▶", "+10", "Last"))
        self.play = gui.add_button("Play", icon=None)
        n = max(view.ctx.n_frames, 1)
        self.slider = gui.add_slider("Frame", min=0, max=n - 1, step=1, initial_value=0)
        self.zoom = gui.add_checkbox("Zoom on box (M)", initial_value=False)
        self.enhanced = gui.add_checkbox("Enhanced depth (E)", initial_value=False)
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

        @self.zoom.on_update
        def _(_) -> None:
            view.zoom = bool(self.zoom.value)
            view.request_redraw()
            self.on_frame()  # the status line names the region shown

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
        ]
        for label, key, mod, fn in table:
            cmd = gui.add_command(label, hotkey=key, modifier=mod)
            cmd.on_trigger(v.guarded(label)(lambda _ev, fn=fn: fn()))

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
        self.play.label = "Pause"
        self._play_thread = threading.Thread(target=self._play_loop, name=f"play-{self.view.author}", daemon=True)
        self._play_thread.start()

    def _play_loop(self) -> None:
        """Play in real time: the frame shown is the one due at this instant of the sequence.

        When a step costs more than a frame period (a loaded machine), frames are skipped rather
        than slowing the sequence down, as a video player does; ``sent`` counts frames shown.
        """
        v = self.view
        fps = max(v.ctx.fps, 1.0)
        start_index, last = v.index, v.ctx.n_frames - 1
        t_start = time.perf_counter()
        sent = 0
        try:
            while self.playing and v.index < last:
                due = start_index + int((time.perf_counter() - t_start) * fps) + 1
                v.goto(min(max(due, v.index + 1), last), t0=time.perf_counter(), playback=True)
                sent += 1
                wait = t_start + (v.index - start_index) / fps - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
        finally:
            v.ctx.latency.add_playback(sent, time.perf_counter() - t_start)
            self.playing = False
            self.play.label = "Play"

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
        """The Review tab's flags on this frame, so the annotator sees them while stepping, not only in its list."""
        rev = next((p for p in self.view.panels if isinstance(p, ReviewPanel)), None)
        flags = rev.flags_at(index) if rev is not None else []
        return f"  \nReview: **{'; '.join(flags)}**" if flags else ""

    def _zoom_text(self) -> str:
        """Which part of the frame the zoom view shows (frame pixels), so a magnified view is not
        mistaken for the whole frame."""
        v = self.view
        if not v.zoom or v.view is None:
            return ""
        zv = v.current_view(v.view.frame_w, v.view.frame_h)
        rx, ry, rw, rh = zv.region
        if zv.scale <= 1.0 and (rw, rh) == (zv.frame_w, zv.frame_h):
            return "  \nZoom: no box to zoom on yet"
        return f"  \nZoom: x {rx}–{rx + rw}, y {ry}–{ry + rh} (×{zv.scale:.1f})"

    def on_annotations(self) -> None:
        self.on_frame()

    def show_saved(self, ok: bool, text: str = "") -> None:
        if ok:
            stamp = time.strftime("%H:%M:%S")
            self.saved.content = f"**Saved** {stamp} · rev {self.view.ctx.gt.revision if self.view.ctx.gt else 0} {text}"
        else:
            self.saved.content = f"**NOT SAVED**: {text}"

    def on_session(self) -> None:
        n = max(self.view.ctx.n_frames, 1)
        self.slider.value = 0
        self.slider.max = n - 1
        self.enhanced.disabled = self.view.ctx.frames is None or self.view.ctx.frames.enhance is None
        self.on_frame()

    def close(self) -> None:
        self.playing = False


class ProposalLayer:
    """This tab's propagation proposals (not stored until accepted), drawn magenta."""

    name = "proposals"

    def __init__(self, panel: PropagatePanel) -> None:
        self.panel = panel

    def boxes(self, view: ClientView, index: int) -> list[BoxDraw]:
        result = self.panel.result
        if result is None:
            return []
        p = result.at(index)
        if p is None or p.box is None:
            return []
        return [BoxDraw(p.box, COLOUR_PROPOSAL, f"{result.tracker} proposal", label_below=True)]


def _player(view: ClientView) -> PlayerPanel | None:
    return next((p for p in view.panels if isinstance(p, PlayerPanel)), None)


def saved(view: ClientView, ok: bool = True, text: str = "") -> None:
    """After a store write: every tab updates, this tab shows the saved indicator."""
    view.ctx.annotations_written(view)
    player = _player(view)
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
        player = _player(view)
        if player is not None and not isinstance(err, ValueError):
            player.show_saved(False, str(err) or type(err).__name__)

    return view.guarded(title, on_error=failed)


class AnnotatePanel(Panel):
    """Draw (drag), adjust (fields, shift-click a corner), delete, absent/occluded/out of view, undo/redo."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        gui = view.client.gui
        self._syncing = False
        self._field_timer: threading.Timer | None = None
        self._field_pending: tuple[int, BoxXYWH] | None = None
        with gui.add_folder("Box"):
            gui.add_markdown(
                "Drag on the image to draw; **shift-click** moves the nearest corner. "
                "Boxes: green = GT keyframe, cyan = initial box, yellow dashed = interpolated, "
                "magenta = tracker proposal."
            )
            self.xy = gui.add_vector2("x, y", (0.0, 0.0), step=1.0)
            self.wh = gui.add_vector2("w, h", (0.0, 0.0), step=1.0)
            self.flags = gui.add_button_group("Mark", ("Absent", "Occluded", "Out of view"))
            self.edit = gui.add_button_group("Edit", ("Delete", "Keyframe", "Undo", "Redo"))
            # Undo is shared by every tab on the session: say whose edit it would take back.
            self.undo_info = gui.add_markdown("")

        @self.xy.on_update
        @self.wh.on_update
        def _(_) -> None:
            if self._syncing:
                return
            # Typing "120" sends 1, 12, 120: write once the fields rest, as one undo step.
            (x, y), (w, h) = self.xy.value, self.wh.value
            box = (view.index, BoxXYWH(float(x), float(y), float(w), float(h)))
            if self._field_timer is not None:
                self._field_timer.cancel()
                if self._field_pending is not None and self._field_pending[0] != box[0]:
                    writes(view, "Box not saved")(self._apply_fields)(*self._field_pending)  # another frame's edit
            self._field_pending = box
            self._field_timer = threading.Timer(0.4, writes(view, "Box not saved")(self._apply_fields), args=box)
            self._field_timer.daemon = True
            self._field_timer.start()

        @self.flags.on_click
        @writes(view, "Not saved")
        def _(ev) -> None:
            {"Absent": self.absent, "Occluded": self.toggle_occluded, "Out of view": self.out_of_view}[ev.target.value]()

        @self.edit.on_click
        @writes(view, "Not saved")
        def _(ev) -> None:
            {"Delete": self.delete, "Keyframe": self.keyframe, "Undo": self.undo, "Redo": self.redo}[ev.target.value]()

        @view.client.scene.on_rect_select()
        def _(ev) -> None:
            self._on_rect(ev.screen_min, ev.screen_max)

        @view.client.scene.on_click(modifier="shift")
        def _(ev) -> None:
            self._on_shift_click(ev.screen_pos)

        for label, key, mod, fn in (
            ("Delete box", "delete", None, self.delete),
            ("Delete box (Backspace)", "backspace", None, self.delete),
            ("Mark absent", "A", None, self.absent),
            ("Toggle occluded", "O", None, self.toggle_occluded),
            ("Mark out of view", "V", None, self.out_of_view),
            ("Make keyframe", "K", None, self.keyframe),
            ("Undo", "Z", "cmd/ctrl", self.undo),
            ("Redo", "Z", "cmd/ctrl+shift", self.redo),
            ("Redo (Ctrl+Y)", "Y", "cmd/ctrl", self.redo),
        ):
            cmd = gui.add_command(label, hotkey=key, modifier=mod)
            cmd.on_trigger(writes(view, f"{label} failed")(lambda _ev, fn=fn: fn()))
        self.on_frame()
        self.show_undo_state()

    def show_undo_state(self) -> None:
        gt = self.view.ctx.gt
        self.undo_info.content = undo_text(gt.undo_state()) if gt is not None else ""

    def _apply_fields(self, frame: int, box: BoxXYWH) -> None:
        """Write the fields' box to the frame they were typed on (even if the cursor moved since)."""
        gt = self.view.ctx.gt
        if gt is None or box.w < 1 or box.h < 1:
            return
        cur = gt.get(frame)
        if cur is not None and cur.box is not None and max(abs(a - b) for a, b in zip(cur.box, box)) < 0.01:
            return
        gt.set_box(frame, box, self.view.author)
        self._wrote(f"· box on {frame}")

    # -- mouse ------------------------------------------------------------------------------
    def _on_rect(self, uv_min, uv_max) -> None:
        v = self.view
        if v.view is None or v.letterbox is None or v.ctx.gt is None:
            return
        if v.band_shown and rect_touches_band(tuple(uv_min), tuple(uv_max), v.view, v.letterbox):
            return  # a drag to or from the timeline band under the image is not a box
        box = canvas_rect_to_box(tuple(uv_min), tuple(uv_max), v.view, v.letterbox)
        if box is None:
            return
        writes(v, "Box not saved")(self.set_box)(box)

    def _on_shift_click(self, uv) -> None:
        v = self.view
        if v.view is None or v.letterbox is None or v.ctx.gt is None:
            return
        x, y, half = canvas_to_frame(uv[0], uv[1], v.view, v.letterbox)
        cur = v.ctx.gt.get(v.index)
        if half < 0 or cur is None or cur.box is None:
            return
        b = cur.box
        corners = [(b.x, b.y), (b.x + b.w, b.y), (b.x, b.y + b.h), (b.x + b.w, b.y + b.h)]
        k = min(range(4), key=lambda c: (corners[c][0] - x) ** 2 + (corners[c][1] - y) ** 2)
        ox, oy = corners[3 - k]  # the opposite corner stays put
        x0, x1 = sorted((ox, x))
        y0, y1 = sorted((oy, y))
        if x1 - x0 >= 1 and y1 - y0 >= 1:
            writes(v, "Box not saved")(self.set_box)(BoxXYWH(x0, y0, x1 - x0, y1 - y0))

    # -- actions ----------------------------------------------------------------------------
    def _gt(self):
        gt = self.view.ctx.gt
        if gt is None:
            raise ValueError("no session is open")
        return gt

    def _wrote(self, text: str) -> None:
        saved(self.view, True, text)

    def set_box(self, box: BoxXYWH) -> None:
        self._gt().set_box(self.view.index, box, self.view.author)
        self._wrote(f"· box on {self.view.index}")

    def absent(self) -> None:
        self._gt().set_absent(self.view.index, self.view.author)
        self._wrote(f"· {self.view.index} absent")

    def out_of_view(self) -> None:
        self._gt().set_absent(self.view.index, self.view.author, out_of_view=True)
        self._wrote(f"· {self.view.index} out of view")

    def toggle_occluded(self) -> None:
        cur = self._gt().get(self.view.index)
        occ = not (cur is not None and cur.occluded)
        self._gt().set_occluded(self.view.index, occ, self.view.author)
        self._wrote(f"· {self.view.index} {'occluded' if occ else 'not occluded'}")

    def keyframe(self) -> None:
        self._gt().make_keyframe(self.view.index, self.view.author)
        self._wrote(f"· keyframe {self.view.index}")

    def delete(self) -> None:
        self._gt().delete(self.view.index, self.view.author)
        self._wrote(f"· deleted {self.view.index}")

    def undo(self) -> None:
        if not self._gt().undo(self.view.author):
            self.view.notify("Nothing to undo")
            return
        self._wrote("· undone")

    def redo(self) -> None:
        if not self._gt().redo(self.view.author):
            self.view.notify("Nothing to redo")
            return
        self._wrote("· redone")

    # -- sync -------------------------------------------------------------------------------
    def on_frame(self) -> None:
        gt = self.view.ctx.gt
        ann = gt.get(self.view.index) if gt is not None else None
        self._syncing = True
        try:
            if ann is not None and ann.box is not None:
                self.xy.value = (round(ann.box.x, 2), round(ann.box.y, 2))
                self.wh.value = (round(ann.box.w, 2), round(ann.box.h, 2))
            else:
                self.xy.value = (0.0, 0.0)
                self.wh.value = (0.0, 0.0)
        finally:
            self._syncing = False

    def on_annotations(self) -> None:
        self.on_frame()
        self.show_undo_state()

    def on_session(self) -> None:
        self.on_frame()
        self.show_undo_state()


def undo_text(state: UndoState) -> str:
    """'Undo: <description> by <author>' (and the redo) — the history is the session's, not the tab's."""
    def who(edit) -> str:
        return f"{edit.description} by {edit.author or 'unknown'}"

    parts = [f"Undo: {who(state.undo)}" if state.undo is not None else "Nothing to undo"]
    if state.redo is not None:
        parts.append(f"Redo: {who(state.redo)}")
    return "  \n".join(parts)


def default_propagator(names: list[str], has_depth: bool) -> str:
    """The tracker "Propagate" starts with: the paper's RGB-D tracker where there is depth (on the
    synthetic Kinect scenarios it holds the target through occlusions where CT loses it, and it
    proposes "absent" while the target is hidden), else CT; never one that needs depth the sequence lacks."""
    usable = [n for n in names if has_depth or not registry.get(n).uses_depth]
    for preferred in ("rgbd", "ct") if has_depth else ("ct",):
        if preferred in usable:
            return preferred
    return usable[0] if usable else names[0]


def proposals_text(result: prop.Propagation | None, index: int) -> str:
    """The Propagate panel's summary. Absent proposals (the tracker lost the target, e.g. rgbd while
    it is hidden) draw no box, so they are counted here, and named when the cursor is on one."""
    if result is None:
        return "No proposals."
    lo, hi = sorted((result.start, result.last_index))
    text = f"**{len(result.proposals)}** proposals by `{result.tracker}`, frames {lo}–{hi} (magenta)."
    absent = [p.index for p in result.proposals if p.box is None]
    if absent:
        text += f" {len(absent)} of them **absent** (frames {min(absent)}–{max(absent)}): accepting marks those frames absent."
        here = result.at(index)
        if here is not None and here.box is None:
            text += f" Frame {index}: proposed absent."
    return text


class PropagatePanel(Panel):
    """Run a registered tracker from this frame's box, show proposals, accept up to frame k."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        gui = view.client.gui
        self.result: prop.Propagation | None = None
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        self._names = list(registry.names())
        self._default = default_propagator(self._names, self._has_depth())
        with gui.add_folder("Propagate"):
            self.tracker = gui.add_dropdown("Tracker", tuple(self._names), initial_value=self._default)
            self.direction = gui.add_dropdown("Direction", ("forward", "backward"), initial_value="forward")
            self.count = gui.add_number("Frames", initial_value=30, min=1, max=10000, step=1)
            self.run = gui.add_button("Propagate (P)")
            self.info = gui.add_markdown("")
            self.upto = gui.add_number("Accept up to frame", initial_value=0, min=0, max=max(view.ctx.n_frames - 1, 0), step=1)
            self.actions = gui.add_button_group("Proposals", ("Accept", "Discard"))

        @self.run.on_click
        @view.guarded("Propagation failed")
        def _(_) -> None:
            self.start()

        @self.actions.on_click
        @writes(view, "Not saved")
        def _(ev) -> None:
            self.accept() if ev.target.value == "Accept" else self.discard()

        view.add_overlay(ProposalLayer(self))
        for label, key, mod, fn, guard in (
            ("Propagate", "P", None, self.start, view.guarded),
            ("Accept proposals up to this frame", "C", None, lambda: self.accept(self.view.index),
             partial(writes, view)),
        ):
            cmd = gui.add_command(label, hotkey=key, modifier=mod)
            cmd.on_trigger(guard(f"{label} failed")(lambda _ev, fn=fn: fn()))
        self._show()

    def start(self) -> None:
        v = self.view
        gt = v.ctx.gt
        if gt is None or v.ctx.frames is None:
            raise ValueError("no session is open")
        ann = gt.get(v.index)
        if ann is None or ann.box is None:
            raise ValueError(f"frame {v.index} has no box to start from; draw one first")
        if self._thread is not None and self._thread.is_alive():
            self._cancel.set()
            self._thread.join()
        self._cancel = cancel = threading.Event()
        direction = 1 if self.direction.value == "forward" else -1
        tracker, start, n, box = str(self.tracker.value), v.index, int(self.count.value), ann.box
        frames = v.ctx.frames
        n_frames = v.ctx.n_frames
        note = v.client.add_notification(f"Propagating {tracker}", f"from frame {start}", loading=True, with_close_button=False)
        self.run.disabled = True

        def load(i: int):
            e = frames.get(i)
            return e.colour_bgr, e.depth_m

        def work() -> None:
            done = [0]

            def progress(p: prop.Proposal) -> None:
                done[0] += 1
                if done[0] % 10 == 0:
                    note.body = f"frame {p.index} ({done[0]}/{n})"

            try:
                result = prop.propagate(
                    tracker, load, n_frames, start, box, direction=direction, n=n, cancel=cancel, on_proposal=progress
                )
                if cancel.is_set():  # discarded, or superseded by a newer propagation
                    note.remove()
                    return
                self.result = result
                self.upto.value = self.result.last_index
                note.title = f"{tracker}: {len(self.result.proposals)} proposals"
                note.body = "step through them; Accept keeps frames up to the chosen one"
                note.loading = False
                note.with_close_button = True
                note.auto_close_seconds = 8.0
                self._show()
                v.request_redraw()
            except Exception as err:  # noqa: BLE001 - shown to the user
                note.remove()
                v.notify_error("Propagation failed", err)
            finally:
                self.run.disabled = False

        self._thread = threading.Thread(target=work, name=f"propagate-{v.author}", daemon=True)
        self._thread.start()

    def accept(self, upto: int | None = None) -> None:
        if self.result is None:
            raise ValueError("no proposals to accept; propagate first")
        k = int(self.upto.value) if upto is None else int(upto)
        chosen = prop.accepted(self.result, k)
        if not chosen:
            raise ValueError(f"no proposals between frame {self.result.start} and frame {k}")
        gt = self.view.ctx.gt
        assert gt is not None
        gt.accept(chosen, self.result.tracker, self.view.author)
        lo, hi = sorted((chosen[0].index, chosen[-1].index))
        self.result = None
        self._show()
        saved(self.view, True, f"· accepted {lo}–{hi}")
        self.view.request_redraw()

    def discard(self) -> None:
        self._cancel.set()  # a propagation still running stops at its next frame
        self.result = None
        self._show()
        self.view.request_redraw()

    def _show(self) -> None:
        text = proposals_text(self.result, self.view.index)
        if text != self.info.content:  # on_frame calls this on every step: send only a change
            self.info.content = text

    def on_frame(self) -> None:
        if self.result is not None:
            self._show()

    def _has_depth(self) -> bool:
        seq = self.view.ctx.sequence
        return seq is not None and seq.has_depth

    def on_session(self) -> None:
        self.result = None
        self.upto.max = max(self.view.ctx.n_frames - 1, 0)
        # Follow the new sequence's default unless the annotator picked another tracker that still runs on it.
        default = default_propagator(self._names, self._has_depth())
        chosen = str(self.tracker.value)
        if chosen == self._default or (registry.get(chosen).uses_depth and not self._has_depth()):
            self.tracker.value = default
        self._default = default
        self._show()

    def close(self) -> None:
        self._cancel.set()


class ReviewPanel(Panel):
    """Depth-aware help: possibly occluded frames and implausible jumps, listed for review (and named
    in the Annotate tab's status line on the frames they flag)."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        gui = view.client.gui
        self.items: list[tuple[int, str]] = []
        self._occluded: dict[int, float] = {}  # frame -> occluder fraction, from the last scan
        self._jumps: dict[int, list[str]] = {}
        gui.add_markdown("Frames where depth inside the box is much nearer than the target, and boxes that jump.")
        self.scan = gui.add_button("Scan session")
        self.summary = gui.add_markdown("")
        self.list = gui.add_dropdown("Flagged", ("—",), initial_value="—")
        self.actions = gui.add_button_group("Flag", ("Go", "Confirm occluded", "Next"))

        @self.scan.on_click
        @view.guarded("Scan failed")
        def _(_) -> None:
            self.run_scan()

        @self.list.on_update
        @view.guarded("Cannot go")
        def _(_) -> None:
            self._go()

        @self.actions.on_click
        @writes(view, "Not saved")
        def _(ev) -> None:
            if ev.target.value == "Go":
                self._go()
            elif ev.target.value == "Next":
                self._next()
            else:
                gt = view.ctx.gt
                assert gt is not None
                gt.set_occluded(view.index, True, view.author)
                saved(view, True, f"· {view.index} occluded")

    def run_scan(self) -> None:
        v = self.view
        gt, frames = v.ctx.gt, v.ctx.frames
        if gt is None or frames is None:
            raise ValueError("no session is open")
        ann = gt.all()
        note = v.client.add_notification("Scanning", "reading depth", loading=True, with_close_button=False)
        depths: dict[int, float | None] = {}

        def load_depth(i: int):
            d = frames.sequence.load_depth(i)
            if d is not None and ann[i].box is not None:
                depths[i] = review.box_depth(d, ann[i].box)
            return d

        def progress(k: int, n: int) -> None:
            if k % 25 == 0:
                note.body = f"{k}/{n} frames"

        try:
            occl = review.occlusion_flags(ann, load_depth, progress=progress)
            jumps = review.jump_flags(ann, depths)
        finally:
            note.remove()
        self.items = [(f.frame, f"frame {f.frame}: possibly occluded ({f.fraction:.0%} nearer)") for f in occl]
        self.items += [(j.frame, j.text) for j in jumps]
        self.items.sort()
        self._occluded = {f.frame: f.fraction for f in occl}
        self._jumps = {}
        for j in jumps:
            self._jumps.setdefault(j.frame, []).append(j.detail)
        self.summary.content = f"**{len(occl)}** possibly occluded, **{len(jumps)}** jumps."
        labels = tuple(t for _, t in self.items) or ("—",)
        self.list.options = labels
        self.list.value = labels[0]
        player = _player(v)
        if player is not None:
            player.on_frame()

    def flags_at(self, index: int) -> list[str]:
        """What the last scan flagged on frame ``index``; an occlusion the annotator has since
        confirmed (the frame is flagged occluded) is no longer a question."""
        out = []
        if index in self._occluded:
            gt = self.view.ctx.gt
            ann = gt.get(index) if gt is not None else None
            if not (ann is not None and ann.occluded):
                share = f"{self._occluded[index]:.0%}"
                out.append(f"possibly occluded ({share} of the box nearer than the target; O confirms)")
        return out + self._jumps.get(index, [])

    def on_session(self) -> None:
        # The flags name frames of the session scanned; another session's frames are not them.
        self.items, self._occluded, self._jumps = [], {}, {}
        self.summary.content = ""
        self.list.options = ("—",)
        self.list.value = "—"

    def _go(self) -> None:
        for i, t in self.items:
            if t == self.list.value:
                if i != self.view.index:
                    self.view.goto(i)
                return

    def _next(self) -> None:
        later = [(i, t) for i, t in self.items if i > self.view.index]
        if later:
            self.list.value = later[0][1]


class SessionPanel(Panel):
    """Pick a session, create one (dataset folder under the data roots, uploaded zip, synthetic), export."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        from app.web import sessions_ui as sui

        self.sui = sui
        gui = view.client.gui
        ctx = view.ctx
        self.current = gui.add_markdown("")
        with gui.add_folder("Open"):
            self.pick = gui.add_dropdown("Session", sui.session_names(ctx) or ("—",))
            self.open_btn = gui.add_button("Open session")
        with gui.add_folder("New session", expand_by_default=False):
            self.name = gui.add_text("Name", initial_value="")
            self.with_gt = gui.add_checkbox("Start from dataset GT", initial_value=True)
            self.folder = gui.add_dropdown("Dataset folder", sui.dataset_folders(ctx) or ("—",))
            self.from_folder = gui.add_button("Create from folder")
            self.upload = gui.add_upload_button("Create from zip…", mime_type="application/zip")
            self.scenario = gui.add_dropdown("Scenario", sui.scenario_names() or ("—",))
            self.seed = gui.add_number("Seed", initial_value=0, min=0, max=10**6, step=1)
            self.nframes = gui.add_number("Frames", initial_value=300, min=30, max=5000, step=10)
            self.synth = gui.add_button("Create synthetic")
        with gui.add_folder("Export ground truth", expand_by_default=False):
            self.fmt = gui.add_dropdown("Format", sui.EXPORT_FORMATS, initial_value=sui.EXPORT_FORMATS[0])
            self.export = gui.add_button("Export")

        @self.open_btn.on_click
        @view.guarded("Cannot open session")
        def _(_) -> None:
            ctx.open_session(str(self.pick.value))

        @self.from_folder.on_click
        @view.guarded("Cannot create session")
        def _(_) -> None:
            name = sui.create_from_folder(ctx, self.name.value, str(self.folder.value), view.author, import_gt=self.with_gt.value)
            self._created(name)

        @self.upload.on_upload
        @view.guarded("Cannot import archive")
        def _(_) -> None:
            f = self.upload.value
            note = view.client.add_notification("Importing", f.name, loading=True, with_close_button=False)
            try:
                name = sui.create_from_zip(ctx, self.name.value, f.name, f.content, view.author, import_gt=self.with_gt.value)
            finally:
                note.remove()
            self._created(name)

        @self.synth.on_click
        @view.guarded("Cannot create session")
        def _(_) -> None:
            note = view.client.add_notification("Rendering scenario", str(self.scenario.value), loading=True, with_close_button=False)
            try:
                name = sui.create_synthetic(
                    ctx, self.name.value, str(self.scenario.value), int(self.seed.value), int(self.nframes.value), view.author,
                    import_gt=self.with_gt.value,
                )
            finally:
                note.remove()
            self._created(name)

        @self.export.on_click
        @view.guarded("Export failed")
        def _(_) -> None:
            done = sui.export_gt(ctx, str(self.fmt.value))
            view.client.send_file_download(done.filename, done.data)
            # What the format could not hold (e.g. OTB/PTB have no occlusion flags) is said, not dropped.
            notes = "".join(f". Note: {n}" for n in done.notes)
            view.notify("Exported", f"{done.filename} (also saved to {done.path}){notes}",
                        colour="yellow" if done.notes else None, seconds=12.0 if done.notes else 3.0)

        self.on_session()

    def _created(self, name: str) -> None:
        self.view.ctx.open_session(name)
        self.view.notify("Session created", name)

    def on_session(self) -> None:
        ctx = self.view.ctx
        names = self.sui.session_names(ctx) or ("—",)
        self.pick.options = names
        if ctx.session_name in names:
            self.pick.value = ctx.session_name
        seq = ctx.sequence
        where = f"`{short_path(str(seq.path))}`" if seq is not None else "—"
        header = f"Session **{ctx.session_name or '—'}** · {ctx.n_frames} frames · {where}"
        if ctx.sequence_problems:
            # The folder was edited since the session was made: the boxes may no longer sit on the target.
            said = "; ".join(ctx.sequence_problems)
            header += f"\n\n**Sequence changed since this session was made:** {said}"
            self.view.notify("Sequence changed", f"{ctx.session_name}: {said}", colour="yellow", seconds=12.0)
        self.current.content = header  # one update to the browser, not two


def short_path(path: str, keep: int = 44) -> str:
    """A long path as its last ``keep`` characters after an ellipsis: the panel is narrow, and the
    end of a path (the sequence folder's own name) is the part that tells sessions apart."""
    return path if len(path) <= keep else "…" + path[-(keep - 1):]


def _register() -> None:
    for spec in (
        PanelSpec("player", "Annotate", 0, PlayerPanel),
        PanelSpec("annotate", "Annotate", 10, AnnotatePanel),
        PanelSpec("propagate", "Annotate", 20, PropagatePanel),
        PanelSpec("review", "Review", 30, ReviewPanel),
        PanelSpec("session", "Session", 40, SessionPanel),
    ):
        if all(p.name != spec.name for p in PANELS):
            PANELS.append(spec)


_register()


def panel_events(view: ClientView) -> None:
    """Route bus events to this tab's panels (and redraw)."""

    def frame(ev: Event) -> None:
        if ev.view is view:
            for p in view.panels:
                p.on_frame()

    def annotations(ev: Event) -> None:
        for p in view.panels:
            p.on_annotations()
        view.request_redraw()

    def session(ev: Event) -> None:
        view.index = 0
        for p in view.panels:
            p.on_session()
        view.goto(0)

    view.subscribe(Topic.FRAME_CHANGED, frame)
    view.subscribe(Topic.ANNOTATION_CHANGED, annotations)
    view.subscribe(Topic.SESSION_CHANGED, session)


