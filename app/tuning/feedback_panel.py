"""The Feedback tab: the three measure plots, each with the sliders of its band boundaries above it
(λ0/λ1 over d_CD, ε0 over d_D, δ0/δ1 over s_hist) and a marker at the frame shown, γ's parameters in
one fold, Table 1 with the fired cell, this frame's actions, the transitions list, and the timeline
band under the image (click it to jump). So a tuner moves a threshold and watches its plot, Table 1
and the band's rows change in one tab. Which sliders go with which plot comes from
``tracker.feedback.MEASURES`` and the ``param()`` declarations (symbols, ranges), nothing here."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from viser import uplot

from app.tuning import feedback_view as fv
from app.tuning import params_model as pm
from app.tuning.access import for_editors
from app.tuning.params_panel import ParamsPanel, full_ranges_hint
from app.tuning.state import TuningEvent, TuningState
from app.web import render
from app.web.context import ClientView, Panel
from app.web.timeline_panel import TimelinePanel
from tracker import feedback as fbk
from tracker.feedback import Cell, FeedbackParams

PLOT_COLOURS = ("#1f5fbf", "#7a3fbf", "#bf6a1f")  # one per measure, in MEASURES order
THRESHOLD_COLOURS = ("#20a040", "#d02020")  # the lower boundary green, the upper red
MARKER_COLOUR = "rgba(0, 80, 255, 0.6)"  # the frame shown: the band cursor's blue
GAMMA = "γ"  # the paper's symbol of CT's sampling radius: its parameters get one fold

def _inset(html: str) -> str:
    """viser draws HTML flush with the panel's edges (markdown gets an inset): indent it the same,
    so the legend and Table 1 line up with the rest and the table's last column is not cut off."""
    return f'<div style="padding:0 12px;box-sizing:border-box;max-width:100%;overflow-x:auto">{html}</div>'


class FeedbackPanel(Panel):
    """Table 1 with the current cell, this frame's actions, the timeline, the three plots, transitions.

    The timeline strip is drawn into the tab's canvas image as a band under the colour|depth halves
    (``ClientView.band``), because viser's side-panel images receive no pointer events: a plain click
    on the band jumps to the frame under it (shift-click and drag stay the Annotate gestures; both
    ignore the band, which lies outside the halves). The band is there once a run with feedback
    records exists; before that the canvas keeps part 1's layout.
    """

    # While a run is in progress the heavy widgets (plots, transitions, Table 1 counts, the band)
    # keep showing the last result until the run has gone on this long, then refresh this often;
    # the complete result is shown at once. So a re-run of a few seconds sends them once, at the
    # end. Measured with the browser on the same two cores as the tracker: each band change re-sends
    # the canvas image (~0.4 s of browser CPU, software WebGL), each plots/table refresh ~0.15 s;
    # refreshed live they took ~1 s of CPU from a 3 s re-run. The frame image itself (output box
    # of the frame shown) and the run's progress line stay live.
    HEAVY_PERIOD_S = 5.0
    # The plots' frame marker re-sends each plot's data, so it moves at most this often (the last
    # position always lands): 4 updates a second while playing, at once on a lone step.
    MARKER_PERIOD_S = 0.25

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        self.state = TuningState.of(view.ctx)
        self.viewer = view.is_viewer
        gui = view.client.gui
        n = max(self.state.n_frames, 1)
        self.metrics = gui.add_markdown(self.state.metrics_markdown())
        self.jump = gui.add_slider("Jump to frame", min=0, max=n - 1, step=1, initial_value=0, disabled=self.viewer,
                                   hint="The timeline is the strip under the image: click it to jump to a frame.")
        self.run_btn = gui.add_button("Run (the Tune tab's start frame)", color="green", disabled=self.viewer,
                                      hint="The start frame and box are the Tune tab's. Once a run exists, a "
                                           "slider change re-runs by itself (Tune: Re-run on every change).")
        # One "Full slider ranges" toggle for every fold's sliders (shown where a slider starts on a fine range).
        self.full_ranges = gui.add_checkbox("Full slider ranges", initial_value=False, visible=False)
        self.full_ranges.on_update(lambda _: [p.set_full_ranges(bool(self.full_ranges.value)) for p in self.sliders])
        # The measure folders (sliders + plot) and the γ fold, rebuilt when the tracker's params type
        # changes; they keep their place in the tab through their viser order.
        self.plots: list[Any] = []
        self.sliders: list[ParamsPanel] = []
        self._tune_folders: list[Any] = []
        self._tune_orders: list[float] | None = None
        self._params_type: type | None = None
        self._marker_frame: int | None = None
        self._plot_base: list[tuple[tuple[np.ndarray, ...], float]] = []  # per plot: (data, y top)
        self._build_tuning()
        self.legend = gui.add_html(_inset(fv.legend_html()))
        self.table = gui.add_html(_inset(fv.table1_html(None)))
        self.actions = gui.add_html(_inset(fv.actions_html(0, None)))
        self.transitions = gui.add_dropdown("Transitions", options=["(none)"], initial_value="(none)",
                                            disabled=self.viewer, hint="Frames where the fired row or the mode changed.")
        self.trans_md = gui.add_markdown("")
        self._trans_frames: dict[str, int] = {}
        self._lock = threading.Lock()
        # (run, perf_counter) of the last heavy refresh, or of the first partial result of a new run
        self._heavy: tuple[Any, float] = (None, 0.0)
        self._band_at: tuple[Any, float] = (None, 0.0)  # the same for the band's strip
        # The band: the strip (RGB) without its cursor, for what it was drawn from, and the last band
        # handed to the canvas (strip + cursor) with its cursor columns.
        self._strip_lock = threading.Lock()
        self._strip: np.ndarray | None = None
        self._strip_key: tuple[Any, ...] | None = None
        self._band: np.ndarray | None = None
        self._band_cursor: tuple[int, int] | None = None
        self._counts: tuple[Any, dict[int, int] | None] = (None, None)  # (run, Table 1 row counts)
        self._cell_key: tuple[Any, ...] | None = None

        @self.jump.on_update
        @for_editors(view)  # viewers follow the presenter; their slider is display-only
        def _(ev: Any) -> None:
            # _frame_widgets sets this slider to the cursor and viser echoes that assignment here with
            # no client; the cursor may have moved on by then, and going to the stale value steps back.
            if ev.client is None:
                return
            if int(self.jump.value) != view.index:
                view.goto(int(self.jump.value), t0=time.perf_counter())

        @self.transitions.on_update
        @for_editors(view)
        def _(_: Any) -> None:
            frame = self._trans_frames.get(self.transitions.value)
            if frame is not None and frame != view.index:
                view.goto(frame, t0=time.perf_counter())

        view.client.scene.on_click()(for_editors(view)(view.band_click(self.frame_at_click)))

        # The labelling timeline (Annotate tab), when there, keeps the band and shows this one under its own.
        timeline = next((p for p in view.panels if isinstance(p, TimelinePanel)), None)
        if timeline is not None:
            timeline.other_band = self.band
        else:
            view.band = self.band
        @self.run_btn.on_click
        @for_editors(view, "Cannot run")
        def _(_: Any) -> None:
            self.state.run(int(self.state.start_frame), init_box=self.state.init_box)

        # The frame marker follows the cursor from its own thread: at most every MARKER_PERIOD_S and
        # once more when the cursor rests, and never on the key-to-image path.
        self._marker_wake = threading.Event()
        self._closed = False
        self._marker_thread = threading.Thread(target=self._marker_loop, name="feedback-marker", daemon=True)
        self._marker_thread.start()
        self._unlisten = self.state.listen(self._on_state)
        self.refresh_all()

    # -- the sliders beside the plots -----------------------------------------------------------------
    def _build_tuning(self) -> None:
        """One folder per measure (its boundaries' sliders, then its plot) and the γ fold."""
        gui = self.view.client.gui
        orders = [f.order for f in self._tune_folders] if self._tune_folders else None
        for folder in self._tune_folders:
            folder.remove()
        self._tune_folders, self.sliders, self.plots, self._plot_base = [], [], [], []
        params = self.state.params
        self._params_type = type(params)
        prefix = pm.inside(type(params), FeedbackParams)
        kw: dict[str, Any] = {"on_change": self._param_changed, "editable": not self.viewer,
                              "on_error": lambda msg: self.view.notify_error("Parameter rejected", msg),
                              "range_toggle": False, "full_ranges": bool(self.full_ranges.value)}
        for k, m in enumerate(fbk.MEASURES):
            unit = f" [{m.unit}]" if m.unit else ""
            folder = gui.add_folder(f"{m.name}{unit} — {', '.join(m.symbols())}", expand_by_default=True,
                                    **({"order": orders[k]} if orders else {}))
            with folder:
                if prefix is not None:
                    self.sliders.append(ParamsPanel(gui, params, only=[prefix + b for b in m.bounds], title=None, **kw))
                series = [uplot.Series(label="frame"), uplot.Series(label=m.name, stroke=PLOT_COLOURS[k], width=1.5)]
                for j in range(len(m.bounds)):
                    series.append(uplot.Series(label=f"thr{j}", stroke=THRESHOLD_COLOURS[j], width=1.2, dash=[6, 4]))
                # Filled, no line: the marker's zeros would draw a line over the measure's own zeros.
                series.append(uplot.Series(label="this frame", stroke="rgba(0, 0, 0, 0)", fill=MARKER_COLOUR,
                                           width=0))
                self.plots.append(gui.add_uplot(data=tuple(np.zeros(2) for _ in series), series=tuple(series),
                                                aspect=3.2, title=f"{m.name}{unit}"))
            self._tune_folders.append(folder)
        gamma = pm.with_symbol(pm.fields_of(type(params)), GAMMA)
        if gamma:
            folder = gui.add_folder(f"{GAMMA} — CT's sampling radius", expand_by_default=True,
                                    **({"order": orders[-1]} if orders and len(orders) > len(fbk.MEASURES) else {}))
            with folder:
                self.sliders.append(ParamsPanel(gui, params, only=[f.path for f in gamma], title=None, **kw))
            self._tune_folders.append(folder)
        fine = [r for panel in self.sliders for r in panel.fine_ranges()]
        if fine:
            self.full_ranges.hint = full_ranges_hint(fine)
        self.full_ranges.visible = bool(fine)

    def _param_changed(self, field: Any, params: Any) -> None:
        # ParamsPanel refuses a viewer's edit itself (it puts the presenter's value back).
        try:
            self.state.set_params(params)
        except ValueError as err:
            self.view.notify_error("Cannot re-run", err)

    def _sync_params(self) -> None:
        params = self.state.params
        if type(params) is not self._params_type:
            self._build_tuning()
            return
        for panel in self.sliders:
            if panel.params != params:
                panel.set_params(params, notify=False)

    def slider(self, path: str) -> Any:
        """The widget of one parameter in this tab (dotted path, e.g. ``feedback.lambda0_px``)."""
        for panel in self.sliders:
            if any(f.path == path for f in panel.fields):
                return panel.handle(path)
        raise KeyError(f"no slider for {path} in the Feedback tab")

    # -- the band -------------------------------------------------------------------------------------
    def frame_at_click(self, uv: tuple[float, float]) -> int | None:
        """The frame under a canvas click on the band (None off the band or with no band shown)."""
        return self.view.frame_on_band(uv, self.state.n_frames)

    def band(self, view: ClientView, index: int, width: int) -> np.ndarray | None:
        """The timeline band for the canvas (``ClientView.band``), or None before any feedback run.

        The strip is drawn once per complete run, GT revision and width (a run in progress keeps the
        last strip, see ``HEAVY_PERIOD_S``); a cursor move copies it and draws the cursor, and while
        the cursor stays on the same columns the same array is returned, so an unchanged image is
        not re-sent.
        """
        st = self.state
        n = st.n_frames
        cur = st.current
        if n == 0 or cur is None or not cur.series.covered.any():
            return None
        gt_rev = st.ctx.gt.revision if st.ctx.gt is not None else -1
        key = (cur, gt_rev, n, width)
        with self._strip_lock:
            stale = self._strip is None or self._strip_key != key
            if stale and self._strip is not None and self._strip_key[1:] == key[1:] and not cur.done:
                stale = self._due(self._band_at, cur.run)
                if self._band_at[0] is not cur.run:
                    self._band_at = (cur.run, time.perf_counter())
            if stale:
                self._band_at = (cur.run, time.perf_counter())
                iou = cur.score.iou if cur.score is not None else None
                strip = fv.timeline_image(cur.series, iou, st.gt_absent(), width=width, height=render.BAND_H)
                self._strip = np.ascontiguousarray(strip[:, :, ::-1])  # BGR -> RGB like the composite
                self._strip_key = key
                self._band = None
            span = fv.cursor_columns(index, n, width)
            if self._band is None or span != self._band_cursor:
                band = self._strip.copy()
                fv.draw_cursor(band, index, n, colour=(0, 80, 255))  # RGB: the same blue as before
                self._band, self._band_cursor = band, span
            return self._band

    # -- updates ------------------------------------------------------------------------------------
    def _on_state(self, kind: TuningEvent) -> None:
        try:
            if kind is TuningEvent.PARAMS:
                self._sync_params()
                self._plots()  # threshold lines move before the re-run finishes
            elif kind is TuningEvent.PROGRESS:
                self.metrics.content = self.state.metrics_markdown()
                cur = self.state.current
                run = cur.run if cur is not None else None
                if self._due(self._heavy, run):
                    self.refresh_all()
                elif self._heavy[0] is not run:
                    self._heavy = (run, time.perf_counter())
            else:
                self.refresh_all()
        except Exception as err:  # noqa: BLE001
            self.view.notify_error("Feedback view", err)

    def refresh_all(self) -> None:
        with self._lock:
            cur = self.state.current
            self._heavy = (cur.run if cur is not None else None, time.perf_counter())
            self.metrics.content = self.state.metrics_markdown()
            self._plots()
            self._transitions()
            self._frame_widgets()

    def _due(self, last: tuple[Any, float], run: Any) -> bool:
        """Whether a heavy widget showing ``last`` (run, when) should refresh for a partial ``run``:
        not before the run has gone on for ``HEAVY_PERIOD_S``, then every ``HEAVY_PERIOD_S``."""
        return last[0] is run and time.perf_counter() - last[1] >= self.HEAVY_PERIOD_S

    def on_frame(self) -> None:
        with self._lock:
            self._frame_widgets()
        self._marker_wake.set()

    def on_session(self) -> None:
        self.jump.max = max(self.state.n_frames - 1, 0)
        self.refresh_all()

    def _series(self) -> fv.FeedbackSeries | None:
        cur = self.state.current
        return cur.series if cur is not None else None

    def _plots(self) -> None:
        st = self.state
        fb = st.feedback_params
        n = st.n_frames
        if n == 0:
            return
        series = self._series() or fv.FeedbackSeries.from_records([], n)
        if fb is None:
            for p in self.plots:
                p.visible = False
            return
        base = []
        for plot, spec in zip(self.plots, fv.threshold_lines(series, fb)):
            arrays = fv.plot_arrays(spec)
            y_range = fv.plot_range(spec)
            base.append((arrays, y_range[1]))
            # Explicit ranges: uPlot's autoscale over a Float64Array with NaN gaps (frames outside
            # the run) fails, and the threshold lines must stay in view even above all the data.
            plot.scales = {"x": uplot.Scale(time=False, range=(0.0, float(max(n - 1, 1)))),
                           "y": uplot.Scale(range=y_range)}
            plot.data = arrays + (fv.frame_marker(self.view.index, n, y_range[1]),)
            labels = ["frame", spec.title] + [f"{name} = {value:g}" for name, value in spec.thresholds] + ["this frame"]
            plot.series = tuple({**s, "label": lab} for s, lab in zip(plot.series, labels))
            plot.visible = True
        self._plot_base = base
        self._marker_frame = self.view.index

    def _marker_loop(self) -> None:
        while not self._closed:
            self._marker_wake.wait()
            self._marker_wake.clear()
            if self._closed:
                return
            try:
                self._move_marker()
            except Exception as err:  # noqa: BLE001 - shown in the tab, the loop goes on
                self.view.notify_error("Feedback plots", err)
            time.sleep(self.MARKER_PERIOD_S)

    def _move_marker(self) -> None:
        """Re-send the plots' data with the marker at the frame shown (uPlot has no server-side
        cursor, so the marker is a series: the whole data goes again, hence the throttle)."""
        with self._lock:
            index, n = self.view.index, self.state.n_frames
            if index == self._marker_frame or not self._plot_base:
                return
            for plot, (arrays, top) in zip(self.plots, self._plot_base):
                plot.data = arrays + (fv.frame_marker(index, n, top),)
            self._marker_frame = index

    def _transitions(self) -> None:
        cur = self.state.current
        trans = cur.transitions if cur is not None else ()
        if not trans:
            self._trans_frames = {}
            self.transitions.options = ["(none)"]
            self.trans_md.content = "*No transitions yet.*" if cur is None or not cur.series.covered.any() else \
                "*The fired row never changed.*"
            return
        # Dropdown entries are the labels; keep the list readable by capping it.
        shown = trans[:200]
        labels = [t.label for t in shown]
        self._trans_frames = {t.label: t.frame for t in shown}
        self.transitions.options = ["(pick a transition)"] + labels
        more = f" (first {len(shown)} listed)" if len(trans) > len(shown) else ""
        self.trans_md.content = f"{len(trans)} transitions{more}. Pick one to jump there."

    def _frame_widgets(self) -> None:
        v, st = self.view, self.state
        if int(self.jump.value) != v.index:
            self.jump.value = v.index
        cur = st.current
        rec = cur.series.records[v.index] if cur is not None and 0 <= v.index < cur.series.n else None
        if self._counts[0] is not cur:  # counts over the whole run: once per run, not per frame
            self._counts = (cur, cur.series.row_counts() if cur is not None else None)
        counts = self._counts[1]
        cell = Cell(*rec.cell) if rec is not None else None
        mode = rec.mode if rec is not None else None
        # The table changes only when the highlighted cell (or the run) does; runs compare by identity.
        if self._cell_key is None or self._cell_key[0] is not cur or self._cell_key[1:] != (cell, mode):
            self.table.content = _inset(fv.table1_html(cell, counts, mode))
            self._cell_key = (cur, cell, mode)
        self.actions.content = _inset(fv.actions_html(v.index, rec))

    def close(self) -> None:
        self._closed = True
        self._marker_wake.set()
        self._unlisten()
