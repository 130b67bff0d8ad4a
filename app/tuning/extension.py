"""``ctrack serve`` part 2: live tuning, the feedback view, presenter mode and token access.

Plugs into part 1 through :mod:`app.web.context` only (listed in ``EXTENSION_MODULES``):

* ``add_arguments``: ``--token``, ``--viewer-token`` (both also from the environment).
* ``create_server``: the viser server behind :mod:`app.auth` (token checked at the handshake).
* ``on_server``: the shared :class:`~app.tuning.state.TuningState`, the run overlays, presenter
  mode (viewers' cursors follow the presenters'), and the viewer restriction of every panel.
* ``PANELS``: "Tune" (tracker, parameters, runs, compare, metrics, export) and "Feedback" (Table 1,
  actions, plots, transitions) and the timeline band under the image (click it to jump).

Presenter mode is on when a viewer token is configured. A viewer's tab is built without any of
part 1's editing panels (their factories are wrapped here), and the tuning panels are built
read-only with their callbacks refusing edits — so no server-side handler that edits exists for a
viewer's connection; hiding widgets would not be enough, since a client can send any message.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from viser import uplot

from app import auth
from app.tuning import feedback_view as fv
from app.tuning.params_panel import ParamsPanel
from app.tuning.state import TuningEvent, TuningState
from app.web.context import PANELS, AppContext, ClientView, Event, Panel, PanelSpec, Topic
from app.web import render
from app.web.render import BoxDraw
from tracker import registry
from tracker.feedback import Cell
from tracker.types import BoxXYWH

TUNING_KEY = "tuning"
ROLES_KEY = "roles"
VISER_KEY = "viser"
PRESENTER_KEY = "presenter_mode"

# The feedback constants are what this view is for: their folders start open, the CT/VR-V internals folded.
OPEN_GROUPS = {("feedback",), ("feedback", "bands"), ("feedback", "actions"), ("bands",), ("actions",)}

COLOUR_RUN_B = (40, 40, 240)  # BGR: red
COLOUR_RUN_A = (240, 200, 40)  # BGR: light blue


# ---------------------------------------------------------------------------------------------------
# Server hooks


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--token", default=None, metavar="T",
                        help=f"access token (default ${auth.TOKEN_ENV}); required unless --host is loopback. "
                        "Open the printed URL (?token=T) once; the browser keeps it in a cookie.")
    parser.add_argument("--viewer-token", default=None, metavar="V",
                        help=f"second token for watch-only viewers (default ${auth.VIEWER_TOKEN_ENV}); turns on "
                        "presenter mode: viewers follow the editors' frame and run and cannot edit")


def policy_from(config: Any, args: argparse.Namespace | None) -> auth.AccessPolicy:
    token = auth.resolve_token(config.host, getattr(args, "token", None))
    viewer = getattr(args, "viewer_token", None) or os.environ.get(auth.VIEWER_TOKEN_ENV) or None
    if viewer is not None and token is None:
        raise auth.AuthError("--viewer-token needs --token (the presenter's token)")
    return auth.AccessPolicy(token, viewer)


def create_server(config: Any, args: argparse.Namespace | None) -> Any:
    policy = policy_from(config, args)
    # viser prints its own banner on stdout; the serve command's URL line must be the only one there.
    with contextlib.redirect_stdout(sys.stderr):
        server = auth.create_server(config.host, config.port, policy, verbose=False)
    if args is not None:
        args.display_url = auth.url_with_token(config.host, server.get_port(), policy.token)
        if policy.viewer_token is not None:
            print(f"ctrack serve: viewers open {auth.url_with_token(config.host, server.get_port(), policy.viewer_token)}",
                  file=sys.stderr, flush=True)
    return server


def on_server(ctx: AppContext, server: Any) -> None:
    state = TuningState(ctx)
    ctx.on_close(state.close)
    ctx.extras[TUNING_KEY] = state
    ctx.extras[VISER_KEY] = server
    ctx.extras[ROLES_KEY] = {}
    policy = auth.policy_of(server)
    ctx.extras[PRESENTER_KEY] = policy is not None and policy.viewer_token is not None
    ctx.add_overlay(RunLayer(state, pinned=True))
    ctx.add_overlay(RunLayer(state, pinned=False))

    def on_session(_: Event) -> None:
        state.reset_for_session()

    def follow(ev: Event) -> None:
        # Presenter mode: an editor's cursor move moves every viewer's cursor.
        src = ev.view
        if src is None or not ctx.extras.get(PRESENTER_KEY) or role_of(src) is not auth.Role.EDITOR:
            return
        for v in list(ctx.views.values()):
            if v is not src and role_of(v) is auth.Role.VIEWER and v.index != src.index:
                v.goto(src.index)

    ctx.bus.subscribe(Topic.SESSION_CHANGED, on_session)
    ctx.bus.subscribe(Topic.FRAME_CHANGED, follow)

    def redraw(kind: TuningEvent) -> None:
        # PROGRESS too: the output box appears on the frames as they are computed.
        if kind in (TuningEvent.PROGRESS, TuningEvent.RUN, TuningEvent.PIN, TuningEvent.SESSION):
            ctx.redraw_all()
            ctx.bus.publish(Event(Topic.RUN_UPDATED, data=kind))

    state.listen(redraw)
    _restrict_panels_for_viewers()


def role_of(view: ClientView) -> auth.Role:
    """The tab's role (cached: it is fixed at the handshake)."""
    roles: dict[int, auth.Role] = view.ctx.extras.setdefault(ROLES_KEY, {})
    cid = view.client.client_id
    if cid not in roles:
        server = view.ctx.extras.get(VISER_KEY)
        roles[cid] = auth.role_of_client(server, view.client) if server is not None else auth.Role.EDITOR
    return roles[cid]


def is_viewer(view: ClientView) -> bool:
    return role_of(view) is auth.Role.VIEWER


class ViewerNotice(Panel):
    """What a viewer gets instead of an editing panel."""

    def __init__(self, view: ClientView, what: str) -> None:
        super().__init__(view)
        view.client.gui.add_markdown(f"*View only ({what}): this tab follows the presenter.*")


def _restrict_panels_for_viewers() -> None:
    """Wrap every part-1 panel factory: viewers get a notice, never the editing widgets."""
    for i, spec in enumerate(PANELS):
        if getattr(spec.factory, "_ctrack_viewer_safe", False):
            continue
        inner = spec.factory

        def factory(view: ClientView, _inner: Any = inner, _name: str = spec.name) -> Panel:
            if is_viewer(view):
                return ViewerNotice(view, _name)
            return _inner(view)

        factory._ctrack_viewer_safe = True  # type: ignore[attr-defined]
        PANELS[i] = PanelSpec(spec.name, spec.tab, spec.order, factory)


def _viewer_safe(factory: Any) -> Any:
    factory._ctrack_viewer_safe = True
    return factory


# ---------------------------------------------------------------------------------------------------
# Overlays


class RunLayer:
    """Boxes of the current run (B) or the pinned run (A) on every tab."""

    def __init__(self, state: TuningState, *, pinned: bool) -> None:
        self.state = state
        self.pinned = pinned
        self.name = "run-A" if pinned else "run-B"

    def boxes(self, view: ClientView, index: int) -> list[BoxDraw]:
        rv = self.state.pinned if self.pinned else self.state.current
        if rv is None or not rv.records:
            return []
        k = index - rv.records[0].index
        if not 0 <= k < len(rv.records):
            return []
        box = rv.records[k].box_xywh
        if box is None:
            return []
        tag = "A" if self.pinned else ("B" if self.state.pinned is not None else "")
        label = f"{tag} {rv.run.request.tracker}".strip()
        return [BoxDraw(BoxXYWH(*box), COLOUR_RUN_A if self.pinned else COLOUR_RUN_B, label, dashed=self.pinned)]


# ---------------------------------------------------------------------------------------------------
# Panels


def _inset(html: str) -> str:
    """viser draws HTML flush with the panel's edges (markdown gets an inset): indent it the same,
    so the legend and Table 1 line up with the rest and the table's last column is not cut off."""
    return f'<div style="padding:0 12px;box-sizing:border-box;max-width:100%;overflow-x:auto">{html}</div>'


def _state(view: ClientView) -> TuningState:
    return view.ctx.extras[TUNING_KEY]


class TunePanel(Panel):
    """Tracker, presets, saved sets, the generated parameter panel, runs, compare and metrics."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        self.state = _state(view)
        self.editable = not is_viewer(view)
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

    def _guard_edit(self) -> bool:
        """Server-side check on every editing callback (a viewer's message is refused here)."""
        if not self.editable:
            self.view.notify_error("View only", "viewers cannot change parameters or run trackers")
            return False
        return True

    def _bind(self) -> None:
        v, st = self.view, self.state

        @self.tracker.on_update
        @v.guarded("Cannot switch tracker")
        def _(_: Any) -> None:
            if not self._guard_edit() or self.tracker.value == st.tracker:
                return
            st.set_tracker(self.tracker.value)

        @self.preset.on_update
        @v.guarded("Cannot apply preset")
        def _(_: Any) -> None:
            if self._guard_edit():
                st.apply_preset(self.preset.value)

        @self.reset.on_click
        @v.guarded("Cannot reset")
        def _(_: Any) -> None:
            if self._guard_edit():
                st.apply_preset("default")

        @self.use_here.on_click
        @v.guarded("Cannot set start")
        def _(_: Any) -> None:
            if self._guard_edit():
                self.start.value = v.index

        @self.start.on_update
        def _(_: Any) -> None:
            if self.editable:
                st.start_frame = int(self.start.value)

        @self.run_btn.on_click
        @v.guarded("Cannot run")
        def _(_: Any) -> None:
            if not self._guard_edit():
                return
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
        def _(_: Any) -> None:
            if self.editable:
                st.auto_rerun = bool(self.auto.value)

        @self.pin_btn.on_click
        @v.guarded("Cannot pin")
        def _(_: Any) -> None:
            if self._guard_edit():
                st.pin()

        @self.unpin_btn.on_click
        @v.guarded("Cannot clear")
        def _(_: Any) -> None:
            if self._guard_edit():
                st.unpin()

        @self.goto_div.on_click
        def _(_: Any) -> None:
            c = st.comparison
            if c is not None and c.first_divergence is not None:
                v.goto(c.first_divergence)

        @self.save_btn.on_click
        @v.guarded("Cannot save parameters")
        def _(_: Any) -> None:
            if not self._guard_edit():
                return
            name = self.set_name.value.strip()
            st.save_params(name)
            names = st.saved_param_names()
            self.saved.options = names
            self.saved.value = name
            v.notify("Saved", f"parameter set {name!r} ({st.tracker})")

        @self.load_btn.on_click
        @v.guarded("Cannot load parameters")
        def _(_: Any) -> None:
            if self._guard_edit() and self.saved.value != "(none)":
                st.load_params(self.saved.value)

        @self.export_btn.on_click
        @v.guarded("Cannot export")
        def _(_: Any) -> None:
            if self._guard_edit():
                path = export_current(st, v.ctx)
                self.export_md.content = f"Wrote `{path}` — open with `rerun {path}`"

    # -- reacting -----------------------------------------------------------------------------------
    def _param_changed(self, field: Any, params: Any) -> None:
        if not self.editable:
            return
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

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        self.state = _state(view)
        self.viewer = is_viewer(view)
        gui = view.client.gui
        n = max(self.state.n_frames, 1)
        self.metrics = gui.add_markdown(self.state.metrics_markdown())
        self.jump = gui.add_slider("Jump to frame", min=0, max=n - 1, step=1, initial_value=0, disabled=self.viewer,
                                   hint="The timeline is the strip under the image: click it to jump to a frame.")
        self.legend = gui.add_html(_inset(fv.legend_html()))
        self.table = gui.add_html(_inset(fv.table1_html(None)))
        self.actions = gui.add_html(_inset(fv.actions_html(0, None)))
        self.transitions = gui.add_dropdown("Transitions", options=["(none)"], initial_value="(none)",
                                            disabled=self.viewer, hint="Frames where the fired row or the mode changed.")
        self.trans_md = gui.add_markdown("")
        self.plots = []
        for title, colour, n_thr, unit in (("d_CD", "#1f5fbf", 2, "px"), ("d_D", "#7a3fbf", 1, "px"),
                                           ("s_hist", "#bf6a1f", 2, "")):
            series = [uplot.Series(label="frame"), uplot.Series(label=title, stroke=colour, width=1.5)]
            for k in range(n_thr):
                series.append(uplot.Series(label=f"thr{k}", stroke=("#20a040", "#d02020")[k], width=1.2, dash=[6, 4]))
            plot = gui.add_uplot(data=tuple(np.zeros(2) for _ in series), series=tuple(series), aspect=3.2,
                                 title=f"{title}{' [' + unit + ']' if unit else ''}")
            self.plots.append(plot)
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
        def _(ev: Any) -> None:
            if self.viewer:
                return  # viewers follow the presenter; their slider is display-only
            # _frame_widgets sets this slider to the cursor and viser echoes that assignment here with
            # no client; the cursor may have moved on by then, and going to the stale value steps back.
            if ev.client is None:
                return
            if int(self.jump.value) != view.index:
                view.goto(int(self.jump.value), t0=time.perf_counter())

        @self.transitions.on_update
        def _(_: Any) -> None:
            if self.viewer:
                return
            frame = self._trans_frames.get(self.transitions.value)
            if frame is not None and frame != view.index:
                view.goto(frame, t0=time.perf_counter())

        @view.client.scene.on_click()  # plain click only: shift-click is the Annotate corner move
        def _(ev: Any) -> None:
            t0 = time.perf_counter()
            frame = self.frame_at_click(tuple(ev.screen_pos))
            if frame is not None and not self.viewer:
                view.goto(frame, t0=t0)

        view.band = self.band
        self._unlisten = self.state.listen(self._on_state)
        self.refresh_all()

    # -- the band -------------------------------------------------------------------------------------
    def frame_at_click(self, uv: tuple[float, float]) -> int | None:
        """The frame under a canvas click on the band (None off the band or with no band shown)."""
        v = self.view
        n = self.state.n_frames
        if not v.band_shown or v.view is None or v.letterbox is None or n == 0:
            return None
        f = render.canvas_to_band(uv[0], uv[1], v.view, v.letterbox)
        return None if f is None else fv.frame_at(f, n)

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
        for plot, spec in zip(self.plots, fv.threshold_lines(series, fb)):
            arrays = fv.plot_arrays(spec)
            # Explicit ranges: uPlot's autoscale over a Float64Array with NaN gaps (frames outside
            # the run) fails, and the threshold lines must stay in view even above all the data.
            plot.scales = {"x": uplot.Scale(time=False, range=(0.0, float(max(n - 1, 1)))),
                           "y": uplot.Scale(range=fv.plot_range(spec))}
            plot.data = arrays
            labels = ["frame", spec.title] + [f"{name} = {value:g}" for name, value in spec.thresholds]
            plot.series = tuple({**s, "label": lab} for s, lab in zip(plot.series, labels))
            plot.visible = True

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


def _tune_factory(view: ClientView) -> Panel:
    return TunePanel(view)


def _feedback_factory(view: ClientView) -> Panel:
    return FeedbackPanel(view)


PANELS.append(PanelSpec("tune", "Tune", 50, _viewer_safe(_tune_factory)))
PANELS.append(PanelSpec("feedback", "Feedback", 60, _viewer_safe(_feedback_factory)))
