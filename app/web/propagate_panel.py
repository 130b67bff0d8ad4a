"""The Annotate tab's propagation: run a registered tracker from this frame's box, show its proposals
(magenta, this tab only), accept them up to a frame as one edit."""

from __future__ import annotations

import threading
from functools import partial

from app.web import propagation as prop
from app.web.context import ClientView, Panel
from app.web.player_panel import saved, writes
from app.web.review_panel import progress_line
from app.web.render import COLOUR_PROPOSAL, BoxDraw
from tracker import registry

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

    def proposal_frames(self) -> tuple[int, ...]:
        """The frames with a pending proposal (the labelling timeline shows them)."""
        result = self.panel.result
        return tuple(p.index for p in result.proposals) if result is not None else ()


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
        self._keep = threading.Event()  # Cancel pressed: stop, and keep the proposals made so far
        self._thread: threading.Thread | None = None
        self._names = list(registry.names())
        self._default = default_propagator(self._names, self._has_depth())
        with gui.add_folder("Propagate"):
            self.tracker = gui.add_dropdown("Tracker", tuple(self._names), initial_value=self._default)
            self.direction = gui.add_dropdown("Direction", ("forward", "backward"), initial_value="forward")
            self.count = gui.add_number("Frames", initial_value=30, min=1, max=10000, step=1)
            self.run = gui.add_button("Propagate (P)")
            # While a propagation runs: frames done / total, and Cancel (which keeps the proposals so far).
            self.progress = gui.add_progress_bar(0.0, animated=False, visible=False)
            self.progress_md = gui.add_markdown("")
            self.stop = gui.add_button("Cancel propagation", visible=False,
                                       hint="Stop at the next frame and keep the proposals made so far.")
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

        @self.stop.on_click
        def _(_) -> None:
            self._keep.set()
            self._cancel.set()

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
        self._keep = keep = threading.Event()
        direction = 1 if self.direction.value == "forward" else -1
        tracker, start, n, box = str(self.tracker.value), v.index, int(self.count.value), ann.box
        frames = v.ctx.frames
        n_frames = v.ctx.n_frames
        what = f"Propagating `{tracker}` from frame {start}"
        total = max(len(prop.frame_indices(start, direction, n, n_frames)) - 1, 1)  # the sequence may end first
        self.progress.value = 0.0
        self.progress_md.content = progress_line(what, 0, total)
        self.progress.visible = self.stop.visible = True
        self.run.disabled = True

        def load(i: int):
            e = frames.get(i)
            return e.colour_bgr, e.depth_m

        def work() -> None:
            done = [0]

            def progress(p: prop.Proposal) -> None:
                done[0] += 1
                if done[0] == total or done[0] % max(total // 100, 1) == 0:  # at most ~100 updates
                    self.progress.value = 100.0 * done[0] / total
                    self.progress_md.content = progress_line(what, done[0], total) + f" (frame {p.index})"

            try:
                result = prop.propagate(
                    tracker, load, n_frames, start, box, direction=direction, n=n, cancel=cancel, on_proposal=progress
                )
                if cancel.is_set() and not keep.is_set():  # discarded, or superseded by a newer propagation
                    return
                self.result = result
                self.upto.value = self.result.last_index
                stopped = f"cancelled after {len(result.proposals)} of {total} frames; " if keep.is_set() else ""
                v.notify(f"{tracker}: {len(self.result.proposals)} proposals",
                         f"{stopped}step through them; Accept keeps frames up to the chosen one", seconds=8.0)
                self._show()
                v.request_redraw()
            except Exception as err:  # noqa: BLE001 - shown to the user
                v.notify_error("Propagation failed", err)
            finally:
                if self._cancel is cancel:  # a newer propagation owns the bar otherwise
                    self.progress.visible = self.stop.visible = False
                    self.progress_md.content = ""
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
