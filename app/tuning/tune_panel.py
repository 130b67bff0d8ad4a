"""The Tune tab: tracker, presets, saved parameter sets, the generated parameter panel, runs, A/B
compare, metrics and the .rrd export; and the run boxes (B current, A pinned) drawn on every tab.

Viewers get the widgets read-only, and every editing callback is wrapped in
:func:`app.tuning.access.for_editors` (a viewer's message is refused on the server)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from viser import uplot

from app.tuning.access import for_editors
from app.tuning.params_panel import ParamsPanel
from app.tuning.state import TuningEvent, TuningState
from app.web.context import AppContext, ClientView, Panel
from app.web.render import BoxDraw
from tracker import registry
from tracker.types import BoxXYWH

# The feedback constants are what this view is for: their folders start open, the CT/VR-V internals folded.
OPEN_GROUPS = {("feedback",), ("feedback", "bands"), ("feedback", "actions"), ("bands",), ("actions",)}

COLOUR_RUN_B = (40, 40, 240)  # BGR: red
COLOUR_RUN_A = (240, 200, 40)  # BGR: light blue

class RunLayer:
    """Boxes of the current run (B) or the pinned run (A) on every tab."""

    def __init__(self, state: TuningState | None, *, pinned: bool) -> None:
        self.state = state  # None: the state of the tab's own session
        self.pinned = pinned
        self.name = "run-A" if pinned else "run-B"

    def boxes(self, view: ClientView, index: int) -> list[BoxDraw]:
        st = self.state if self.state is not None else view.ctx.tuning
        if st is None:
            return []
        rv = st.pinned if self.pinned else st.current
        if rv is None or not rv.records:
            return []
        k = index - rv.records[0].index
        if not 0 <= k < len(rv.records):
            return []
        box = rv.records[k].box_xywh
        if box is None:
            return []
        tag = "A" if self.pinned else ("B" if st.pinned is not None else "")
        label = f"{tag} {rv.run.request.tracker}".strip()
        return [BoxDraw(BoxXYWH(*box), COLOUR_RUN_A if self.pinned else COLOUR_RUN_B, label, dashed=self.pinned)]


class TunePanel(Panel):
    """Tracker, presets, saved sets, the generated parameter panel, runs, compare and metrics."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        self.state = TuningState.of(view.ctx)
        self.editable = not view.is_viewer
        gui = view.client.gui
        st = self.state
        dis = not self.editable
        self.role_md = gui.add_markdown(
            "**Viewer** — following the presenter; parameters are read-only." if dis else "")
        self.tracker = gui.add_dropdown("Tracker", options=registry.names(), initial_value=st.tracker, disabled=dis)
        self.preset = gui.add_dropdown("Preset", options=st.preset_names(), initial_value="default", disabled=dis)
        self.reset = gui.add_button("Reset to default", disabled=dis)
        with gui.add_folder("Run", expand_by_default=True):
            self.start = gui.add_number("Start frame", initial_value=st.start_frame, min=0,
                                        max=max(st.n_frames - 1, 0), step=1, disabled=dis)
            self.use_here = gui.add_button("Start at current frame", disabled=dis)
            self.box_text = gui.add_text("Start box x,y,w,h", initial_value="", disabled=dis,
                                         hint="Empty: the start frame's ground truth (draw it in the Annotate tab).")
            self.run_btn = gui.add_button("Run from start frame", color="green", disabled=dis)
            self.auto = gui.add_checkbox("Re-run on every change", initial_value=st.auto_rerun, disabled=dis)
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.metrics = gui.add_markdown(st.metrics_markdown())
        with gui.add_folder("Compare A/B", expand_by_default=True):
            self.pin_btn = gui.add_button("Pin current run as A", disabled=dis)
            self.unpin_btn = gui.add_button("Clear A", disabled=dis)
            self.compare_md = gui.add_markdown("*Pin a run, change parameters, and compare.*")
            self.goto_div = gui.add_button("Go to first divergence", disabled=True)
            self.iou_plot = gui.add_uplot(
                data=(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)),
                series=(uplot.Series(label="frame"), uplot.Series(label="IoU A", stroke="#2a7fff", width=1.5),
                        uplot.Series(label="IoU B", stroke="#e02020", width=1.5),
                        uplot.Series(label="IoU(A,B)", stroke="#888888", width=1, dash=[4, 3])),
                scales={"x": uplot.Scale(time=False), "y": uplot.Scale(range=(0.0, 1.0))}, aspect=3.0, title="per-frame IoU", visible=False)
        with gui.add_folder("Saved parameter sets", expand_by_default=False):
            self.set_name = gui.add_text("Name", initial_value="", disabled=dis)
            self.save_btn = gui.add_button("Save current parameters", disabled=dis)
            names = st.saved_param_names() or ["(none)"]
            self.saved = gui.add_dropdown("Saved sets", options=names, initial_value=names[0], disabled=dis)
            self.load_btn = gui.add_button("Load set", disabled=dis)
        with gui.add_folder("Export", expand_by_default=False):
            self.export_btn = gui.add_button("Export run as .rrd (rerun)", disabled=dis)
            self.export_md = gui.add_markdown("")
        self._params_box = gui.add_folder("Tracker parameters", expand_by_default=True)
        self.params_panel: ParamsPanel | None = None
        self._build_params()
        self._bind()
        self._unlisten = st.listen(self._on_state)
        self._last_progress = 0.0

    # -- building ---------------------------------------------------------------------------------
    def _build_params(self) -> None:
        if self.params_panel is not None:
            self.params_panel.remove()
        with self._params_box:
            self.params_panel = ParamsPanel(
                self.view.client.gui, self.state.params, on_change=self._param_changed,
                on_error=lambda msg: self.view.notify_error("Parameter rejected", msg),
                editable=self.editable, title=f"{self.state.tracker}", open_groups=OPEN_GROUPS,
            )

    def _bind(self) -> None:
        v, st = self.view, self.state

        @self.tracker.on_update
        @for_editors(v, "Cannot switch tracker")
        def _(_: Any) -> None:
            if self.tracker.value != st.tracker:
                st.set_tracker(self.tracker.value)

        @self.preset.on_update
        @for_editors(v, "Cannot apply preset")
        def _(_: Any) -> None:
            st.apply_preset(self.preset.value)

        @self.reset.on_click
        @for_editors(v, "Cannot reset")
        def _(_: Any) -> None:
            st.apply_preset("default")

        @self.use_here.on_click
        @for_editors(v, "Cannot set start")
        def _(_: Any) -> None:
            self.start.value = v.index

        @self.start.on_update
        @for_editors(v)
        def _(_: Any) -> None:
            st.start_frame = int(self.start.value)

        @self.run_btn.on_click
        @for_editors(v, "Cannot run")
        def _(_: Any) -> None:
            text = self.box_text.value.strip()
            st.init_box = None
            box = None
            if text:
                parts = [float(p) for p in text.replace(" ", "").split(",")]
                if len(parts) != 4:
                    raise ValueError(f"start box: expected x,y,w,h, got {text!r}")
                box = BoxXYWH(*parts)
            st.run(int(self.start.value), init_box=box)

        @self.auto.on_update
        @for_editors(v)
        def _(_: Any) -> None:
            st.auto_rerun = bool(self.auto.value)

        @self.pin_btn.on_click
        @for_editors(v, "Cannot pin")
        def _(_: Any) -> None:
            st.pin()

        @self.unpin_btn.on_click
        @for_editors(v, "Cannot clear")
        def _(_: Any) -> None:
            st.unpin()

        @self.goto_div.on_click
        def _(_: Any) -> None:
            c = st.comparison
            if c is not None and c.first_divergence is not None:
                v.goto(c.first_divergence)

        @self.save_btn.on_click
        @for_editors(v, "Cannot save parameters")
        def _(_: Any) -> None:
            name = self.set_name.value.strip()
            st.save_params(name)
            names = st.saved_param_names()
            self.saved.options = names
            self.saved.value = name
            v.notify("Saved", f"parameter set {name!r} ({st.tracker})")

        @self.load_btn.on_click
        @for_editors(v, "Cannot load parameters")
        def _(_: Any) -> None:
            if self.saved.value != "(none)":
                st.load_params(self.saved.value)

        @self.export_btn.on_click
        @for_editors(v, "Cannot export")
        def _(_: Any) -> None:
            path = export_current(st, v.ctx)
            self.export_md.content = f"Wrote `{path}` — open with `rerun {path}`"

    # -- reacting -----------------------------------------------------------------------------------
    def _param_changed(self, field: Any, params: Any) -> None:
        # ParamsPanel refuses a viewer's edit itself (it puts the presenter's value back).
        try:
            self.state.set_params(params)
        except ValueError as err:
            self.view.notify_error("Cannot re-run", err)

    def _on_state(self, kind: TuningEvent) -> None:
        try:
            if kind is TuningEvent.PARAMS:
                self._sync_params()
            elif kind is TuningEvent.PROGRESS:
                self._show_progress()
            elif kind is TuningEvent.RUN:
                self._show_run()
            elif kind is TuningEvent.PIN:
                self._show_run(force=True)
            elif kind is TuningEvent.SESSION:
                self.start.max = max(self.state.n_frames - 1, 0)
                self.start.value = self.state.start_frame
                self._show_run(force=True)
        except Exception as err:  # noqa: BLE001 - shown in the tab
            self.view.notify_error("Tuning view", err)

    def _sync_params(self) -> None:
        st = self.state
        if self.tracker.value != st.tracker:
            self.tracker.value = st.tracker
        self.preset.options = st.preset_names()
        if self.params_panel is None or type(self.params_panel.params) is not type(st.params):
            self._build_params()
        elif self.params_panel.params != st.params:
            self.params_panel.set_params(st.params, notify=False)

    def _show_progress(self) -> None:
        """A partial result: the progress bar and the metrics line only (the compare plot and text
        follow with the complete result)."""
        cur = self.state.current
        if cur is not None:
            self.progress.value = 100.0 * len(cur.records) / max(cur.run.n_frames, 1)
        self.metrics.content = self.state.metrics_markdown()

    def _show_run(self, force: bool = False) -> None:
        st = self.state
        cur = st.current
        if cur is not None:
            self.progress.value = 100.0 * len(cur.records) / max(cur.run.n_frames, 1)
        self.metrics.content = st.metrics_markdown()
        c = st.comparison
        if c is None:
            self.compare_md.content = ("*Pin a run, change parameters, and compare.*" if st.pinned is None
                                       else f"**A pinned:** {st.pinned.label}. Waiting for run B.")
            self.goto_div.disabled = True
            self.iou_plot.visible = False
            return
        diffs = st.param_differences()
        diff_txt = ", ".join(f"`{p}` {a}→{b}" for p, a, b in diffs[:6]) or "same parameters"
        div = "never" if c.first_divergence is None else f"frame **{c.first_divergence}**"
        self.compare_md.content = (
            f"A: {st.pinned.label if st.pinned else ''} · B: {cur.label if cur else ''}<br>"
            f"changed: {diff_txt}<br>ΔSR (B−A): **{c.delta_sr:+.1f}** points · first divergence "
            f"(IoU(A,B) < 0.5 or absent vs box): {div}"
        )
        self.goto_div.disabled = c.first_divergence is None
        x = np.arange(st.n_frames, dtype=np.float64)
        self.iou_plot.data = (x, c.a.iou, c.b.iou, c.iou_ab)
        self.iou_plot.visible = True

    def close(self) -> None:
        self._unlisten()


def export_current(state: TuningState, ctx: AppContext) -> Path:
    """The current run as ``<home>/exports/<session>-run<N>.rrd``."""
    from app.rerun_export import export_run

    cur = state.current
    if cur is None or not cur.records:
        raise ValueError("no run to export: run the tracker first")
    run_no = cur.run.store_id if cur.run.store_id is not None else cur.run.generation
    path = Path(ctx.config.home) / "exports" / f"{ctx.session_name}-run{run_no}.rrd"
    frames = state.manager.cache.load() if state.manager is not None else None
    loader = (lambda i: frames[i]) if frames is not None else None
    metrics = cur.score.score.summary() if cur.score is not None else None
    iou = cur.score.iou if cur.score is not None else None
    export_run(path, ctx.sequence, list(cur.records), tracker=cur.run.request.tracker, params=cur.run.request.params,
               metrics=metrics, iou=iou, frames=loader)
    return path
