"""The Review tab: frames where depth says the target may be occluded, and boxes that jump."""

from __future__ import annotations

import threading

from app.web import review
from app.web.context import ClientView, Panel
from app.web.player_panel import player_of, saved, writes

class ScanCancelled(Exception):
    """The annotator pressed Cancel during a scan (raised from its progress callback)."""


def progress_line(what: str, done: int, total: int) -> str:
    """The line under a panel's progress bar: "Scanning: 40 / 100 frames"."""
    return f"{what}: **{done} / {total}** frames"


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
        # The scan reads every labelled frame's depth (seconds on a long session): a bar, a line and
        # a Cancel button under the button while it runs; the callback runs in viser's pool, so a
        # Cancel click is handled while the scan goes on.
        self.progress = gui.add_progress_bar(0.0, animated=False, visible=False)
        self.progress_md = gui.add_markdown("")
        self.cancel = gui.add_button("Cancel scan", visible=False)
        self._cancel = threading.Event()
        self.summary = gui.add_markdown("")
        self.list = gui.add_dropdown("Flagged", ("—",), initial_value="—")
        self.actions = gui.add_button_group("Flag", ("Go", "Confirm occluded", "Next"))

        @self.scan.on_click
        @view.guarded("Scan failed")
        def _(_) -> None:
            self.run_scan()

        @self.cancel.on_click
        def _(_) -> None:
            self._cancel.set()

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
        depths: dict[int, float | None] = {}
        self._cancel.clear()
        self.progress.value = 0.0
        self.progress_md.content = "Scanning: reading depth…"
        self.progress.visible = self.cancel.visible = True
        self.scan.disabled = True

        def load_depth(i: int):
            d = frames.sequence.load_depth(i)
            if d is not None and ann[i].box is not None:
                depths[i] = review.box_depth(d, ann[i].box)
            return d

        def progress(k: int, n: int) -> None:
            if self._cancel.is_set():
                raise ScanCancelled(f"{k} / {n}")
            if k == n or k % max(n // 100, 1) == 0:  # at most ~100 updates, whatever the length
                self.progress.value = 100.0 * k / n
                self.progress_md.content = progress_line("Scanning", k, n)

        try:
            occl = review.occlusion_flags(ann, load_depth, progress=progress)
            jumps = review.jump_flags(ann, depths)
        except ScanCancelled as stop:
            self.progress_md.content = f"Scan cancelled after {stop} frames; the previous flags are kept."
            return
        finally:
            self.progress.visible = self.cancel.visible = False
            self.scan.disabled = False
        self.progress_md.content = ""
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
        player = player_of(v)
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

    def status_note(self, index: int) -> str | None:
        flags = self.flags_at(index)
        return f"Review: **{'; '.join(flags)}**" if flags else None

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
