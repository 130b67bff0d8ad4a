"""The Annotate tab's box editing: draw (drag), adjust (fields, shift-click a corner), delete,
absent / occluded / out of view, keyframe, undo / redo — each one :class:`sessions.annotator.Annotator` call."""

from __future__ import annotations

import threading
from collections.abc import Collection, Iterator

from app.web.context import ClientView, Panel
from app.web.player_panel import saved, writes
from app.web.render import canvas_rect_to_box, canvas_to_frame, rect_touches_band
from sessions.store.types import UndoState
from tracker.types import BoxXYWH

RANGE_BUTTONS = {"Hold box to k": "hold", "Absent": "absent", "Occluded": "occluded"}
# Button label (with its hotkey) -> action.
MARK_BUTTONS = {"Absent (A)": "Absent", "Occluded (O)": "Occluded", "Out of view (V)": "Out of view"}
EDIT_BUTTONS = {"Delete (Del)": "Delete", "Keyframe (K)": "Keyframe", "Undo (Ctrl+Z)": "Undo",
                "Redo (Ctrl+Shift+Z)": "Redo"}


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
            # On a frame with no box the fields are hidden (they read 0 0 0 0 as if that were a box).
            self.no_box = gui.add_markdown("", visible=False)
            # Each button names its hotkey.
            self.flags = gui.add_button_group("Mark", tuple(MARK_BUTTONS))
            self.edit = gui.add_button_group("Edit", tuple(EDIT_BUTTONS))
            # Undo is shared by every tab on the session: say whose edit it would take back.
            self.undo_info = gui.add_markdown("")
        with gui.add_folder("Range", expand_by_default=False):
            gui.add_markdown("From this frame to frame *k*, in one edit (one undo step).")
            n = max(view.ctx.n_frames, 1)
            self.range_to = gui.add_number("To frame k", initial_value=0, min=0, max=n - 1, step=1)
            self.range = gui.add_button_group("Over the range", tuple(RANGE_BUTTONS))

        @self.range.on_click
        @writes(view, "Not saved")
        def _(ev) -> None:
            self.over_range(RANGE_BUTTONS[ev.target.value])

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
            {"Absent": self.absent, "Occluded": self.toggle_occluded,
             "Out of view": self.out_of_view}[MARK_BUTTONS[ev.target.value]]()

        @self.edit.on_click
        @writes(view, "Not saved")
        def _(ev) -> None:
            {"Delete": self.delete, "Keyframe": self.keyframe, "Undo": self.undo,
             "Redo": self.redo}[EDIT_BUTTONS[ev.target.value]]()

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

    def others(self) -> OtherAuthors:
        """Whose edits this tab must not undo: the other tabs open on its session, and every other
        browser (app/auth.py's browser id), open or not. A tab of the same browser is the same author."""
        v = self.view
        return OtherAuthors(v.author, {o.author for o in list(v.ctx.views.values()) if o is not v
                                       and o.author != v.author and o.ctx.session_name == v.ctx.session_name})

    def show_undo_state(self) -> None:
        gt = self.view.ctx.gt
        if gt is None:
            self.undo_info.content = ""
            return
        others = self.others()
        self.undo_info.content = undo_text(gt.undo_state(), gt.next_undo(self.view.author, others=others),
                                           self.view.author, others)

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
        if v.view is None or v.letterbox is None or v.ctx.gt is None or v.canvas_owner is not None:
            return
        if v.band_shown and rect_touches_band(tuple(uv_min), tuple(uv_max), v.view, v.letterbox):
            return  # a drag to or from the timeline band under the image is not a box
        box = canvas_rect_to_box(tuple(uv_min), tuple(uv_max), v.view, v.letterbox)
        if box is None:
            return
        writes(v, "Box not saved")(self.set_box)(box)

    def _on_shift_click(self, uv) -> None:
        v = self.view
        if v.view is None or v.letterbox is None or v.ctx.gt is None or v.canvas_owner is not None:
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

    def over_range(self, what: str) -> None:
        """``hold`` (the box here, or the last one before, on every frame to k) or a range mark."""
        v = self.view
        k = int(self.range_to.value)
        if what == "hold":
            self._gt().hold_box(v.index, k, v.author)
        else:
            self._gt().mark_range(v.index, k, what, v.author)
        lo, hi = sorted((v.index, k))
        self._wrote(f"· {what} {lo}–{hi}")

    def undo(self) -> None:
        self._step(self._gt().undo(self.view.author, others=self.others()), "Undone", "undo")

    def redo(self) -> None:
        self._step(self._gt().redo(self.view.author, others=self.others()), "Redone", "redo")

    def _step(self, entry, title: str, verb: str) -> None:
        """After an undo/redo: say what it changed, and go to (the first of) the frames it changed."""
        if entry is None:
            self.view.notify(f"Nothing of yours to {verb}", "edits of the other tabs open on this session are theirs")
            return
        frames = sorted(entry.frames)
        what = entry.description.split(": ", 1)[-1]
        self._wrote(f"· {verb}: {what}")
        self.view.notify(title, f"{what} ({_frames_text(frames)})")
        if frames and self.view.index not in frames:
            self.view.goto(frames[0])

    # -- sync -------------------------------------------------------------------------------
    def on_frame(self) -> None:
        gt = self.view.ctx.gt
        ann = gt.get(self.view.index) if gt is not None else None
        self._syncing = True
        try:
            has_box = ann is not None and ann.box is not None
            if has_box:
                self.xy.value = (round(ann.box.x, 2), round(ann.box.y, 2))
                self.wh.value = (round(ann.box.w, 2), round(ann.box.h, 2))
            else:
                self.xy.value = (0.0, 0.0)
                self.wh.value = (0.0, 0.0)
                what = "unlabelled" if ann is None else ("out of view" if ann.out_of_view else "absent")
                self.no_box.content = f"*No box on this frame ({what}): drag on the image to draw one.*"
            self.xy.visible = self.wh.visible = has_box
            self.no_box.visible = not has_box
        finally:
            self._syncing = False

    def on_annotations(self) -> None:
        self.on_frame()
        self.show_undo_state()

    def on_session(self) -> None:
        self.range_to.max = max(self.view.ctx.n_frames - 1, 0)
        self.on_frame()
        self.show_undo_state()


def _frames_text(frames: list[int]) -> str:
    if not frames:
        return "no frame"
    if len(frames) == 1:
        return f"frame {frames[0]}"
    return f"frames {frames[0]}–{frames[-1]}" if frames[-1] - frames[0] + 1 == len(frames) else \
        f"{len(frames)} frames from {frames[0]}"


BROWSER_AUTHOR = "browser-"  # ClientView.author of a tab whose browser has an id (app/auth.py)


class OtherAuthors(Collection[str]):
    """The ``others`` of :meth:`sessions.annotator.Annotator.undo` for a tab: the other open tabs'
    authors, and any other browser's (a browser id names a person, whose edits stay theirs after
    they close the tab); scripts and the CLI stay undoable. Iterates the open tabs' authors.

    Empty (the session's linear history) only for a tab with no browser id and no other tab open,
    as before browsers had ids."""

    def __init__(self, me: str, open_authors: set[str]) -> None:
        self.me, self.open = me, frozenset(open_authors)

    def __contains__(self, author: object) -> bool:
        return author != self.me and (author in self.open or str(author).startswith(BROWSER_AUTHOR))

    def __iter__(self) -> Iterator[str]:
        return iter(self.open)

    def __len__(self) -> int:
        return len(self.open)

    def __bool__(self) -> bool:
        return bool(self.open) or self.me.startswith(BROWSER_AUTHOR)


def undo_text(state: UndoState, mine=None, author: str | None = None,
              others: Collection[str] = frozenset()) -> str:
    """What Undo would take back in this tab ('Undo: <description> by <author>') and the redo; the
    session's last edit is named as another browser's (or, for a tab without a browser id, another
    tab's) when it is (it is never undone from here).
    Without ``author``: the session's linear history."""
    def who(edit) -> str:
        return f"{edit.description} by {edit.author or 'unknown'}"

    if author is None:
        mine = state.undo
    parts = [f"Undo: {who(mine)}" if mine is not None else
             ("Nothing to undo" if author is None else "Nothing of yours to undo")]
    top = state.undo
    if top is not None and top.author in others and (mine is None or top.id != mine.id):
        # A browser id names another browser (a person, open or gone); a tab-<n> is a tab without one.
        whose = "another browser's" if str(top.author).startswith(BROWSER_AUTHOR) else "another tab's"
        parts.append(f"Last edit: {who(top)} ({whose})")
    if state.redo is not None and (author is None or state.redo.author not in others):
        parts.append(f"Redo: {who(state.redo)}")
    return "  \n".join(parts)
