"""The Tune tab's "Auto-tune" folder: search parameters over annotated sessions (``ctrack tune`` in the
background, :mod:`app.tuning.autotune`), watch it, and apply the best set to the open session.

Every tab shows the server's one tune (progress, best-so-far curve, a slice plot of the trials);
viewers get it read-only and their clicks are refused (:func:`app.tuning.access.for_editors`).
"""

from __future__ import annotations

import os
import weakref
from typing import Any

import numpy as np
from viser import uplot

from app.commands.tune import RGBD_DEFAULT_PARAMS
from app.jobs.space import Dimension, format_value, leaves
from app.tuning.access import for_editors
from app.tuning.autotune import AutoTune, AutoTuneProgress, AutoTuneRequest, TuneStatus, annotated_sessions
from app.tuning.state import TuningEvent, TuningState
from app.web.context import AppContext, ClientView, Panel
from tracker import registry
from tracker.params import from_dict

_BY_CONTEXT: weakref.WeakKeyDictionary[AppContext, AutoTune] = weakref.WeakKeyDictionary()
DEFAULT_TRIALS = 30


def install(ctx: AppContext) -> AutoTune:
    """The server's Auto-tune (one per server, every tab's), stopped with it."""
    tune = AutoTune(ctx.store)
    _BY_CONTEXT[ctx] = tune
    ctx.on_close(tune.close)
    return tune


def autotune_of(ctx: Any) -> AutoTune:
    """The Auto-tune of the server a tab's context (or the server's own) belongs to."""
    tune = _BY_CONTEXT.get(getattr(ctx, "server", ctx))
    if tune is None:
        raise RuntimeError("no Auto-tune: app.tuning.extension.on_server has not run for this server")
    return tune


def searchable(tracker: str) -> list[Dimension]:
    """The parameters of ``tracker`` a tune can search: declared with a range or a set of choices."""
    out = []
    for path, info in leaves(registry.get(tracker).params_type).items():
        dim = Dimension(path, info)
        try:
            dim.distribution()
        except ValueError:
            continue
        out.append(dim)
    return out


def default_selection(tracker: str, dims: list[Dimension]) -> set[str]:
    paths = {d.path for d in dims}
    if tracker == "rgbd":
        return set(RGBD_DEFAULT_PARAMS) & paths
    return {d.path for d in dims[:2]}


class AutoTunePanel(Panel):
    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        self.state = TuningState.of(view.ctx)
        self.tune = autotune_of(view.ctx)
        self.editable = not view.is_viewer
        gui = view.client.gui
        dis = not self.editable
        self._tracker = self.state.tracker
        self._session_boxes: dict[str, Any] = {}
        self._param_boxes: dict[str, Any] = {}
        with gui.add_folder("Auto-tune", expand_by_default=False) as self.folder:
            gui.add_markdown("Search parameters over annotated sessions with k-fold cross-validation "
                             "(`ctrack tune` on Dask, in the background); the best set is saved under its name.")
            self.sessions_folder = gui.add_folder("Sessions", expand_by_default=True)
            self.refresh_btn = gui.add_button("Refresh session list", disabled=dis)
            self.params_folder = gui.add_folder("Parameters to search", expand_by_default=False)
            self.trials = gui.add_number("Trials", initial_value=DEFAULT_TRIALS, min=1, max=10000, step=1, disabled=dis)
            self.folds = gui.add_number("Folds", initial_value=2, min=1, max=20, step=1, disabled=dis,
                                        hint="cross-validation folds over the chosen sessions (at most one per session)")
            self.seeds = gui.add_number("Seeds", initial_value=2, min=1, max=20, step=1, disabled=dis,
                                        hint="CT seeds per session and trial")
            self.workers = gui.add_number("Workers", initial_value=max(1, (os.cpu_count() or 2) - 1), min=1,
                                          max=256, step=1, disabled=dis,
                                          hint="Dask worker processes (leave a core for the web tool)")
            self.save_as = gui.add_text("Save best as", initial_value="autotune", disabled=dis)
            self.start_btn = gui.add_button("Start auto-tune", color="green", disabled=dis)
            self.cancel_btn = gui.add_button("Cancel", disabled=True)
            self.progress_bar = gui.add_progress_bar(0.0, animated=False)
            self.status_md = gui.add_markdown("")
            self.curve = gui.add_uplot(
                data=(np.zeros(2), np.zeros(2), np.zeros(2)),
                series=(uplot.Series(label="trial"),
                        uplot.Series(label="objective", stroke="#9a9a9a", width=0,
                                     points=uplot.Series_Points(show=True, size=5)),
                        uplot.Series(label="best so far", stroke="#1f9d55", width=2)),
                scales={"x": uplot.Scale(time=False)}, aspect=2.5, title="best so far", visible=False)
            self.slice_param = gui.add_dropdown("Slice plot of", options=["(none)"], initial_value="(none)")
            self.slice = gui.add_uplot(
                data=(np.zeros(2), np.zeros(2)),
                series=(uplot.Series(label="value"),
                        uplot.Series(label="objective", stroke="#2a7fff", width=0,
                                     points=uplot.Series_Points(show=True, size=6))),
                scales={"x": uplot.Scale(time=False)}, aspect=2.5, title="objective over one parameter",
                visible=False)
            self.apply_btn = gui.add_button("Apply best and run", disabled=True)
        self._build_sessions()
        self._build_params()
        self._bind()
        self._unlisten = self.tune.listen(lambda p: self._show(p))
        self._unlisten_state = self.state.listen(self._on_state)
        self._show(self.tune.progress)

    # ---- building -------------------------------------------------------------------------------

    def _build_sessions(self) -> None:
        for box in self._session_boxes.values():
            box.remove()
        self._session_boxes = {}
        current = self.view.ctx.session_name
        with self.sessions_folder:
            choices = annotated_sessions(self.view.ctx.store)
            for c in choices:
                self._session_boxes[c.name] = self.view.client.gui.add_checkbox(
                    c.label, initial_value=c.name == current, disabled=not self.editable)
        if not choices:
            with self.sessions_folder:
                self._session_boxes["(none)"] = self.view.client.gui.add_markdown(
                    "*No annotated session yet: label a few frames first.*")

    def _build_params(self) -> None:
        for box in self._param_boxes.values():
            box.remove()
        dims = searchable(self._tracker)
        chosen = default_selection(self._tracker, dims)
        with self.params_folder:
            self._param_boxes = {d.path: self.view.client.gui.add_checkbox(
                d.path, initial_value=d.path in chosen, disabled=not self.editable, hint=d.describe())
                for d in dims}

    def request(self) -> AutoTuneRequest:
        """What the widgets ask for."""
        sessions = tuple(n for n, b in self._session_boxes.items() if n != "(none)" and b.value)
        params = tuple(p for p, b in self._param_boxes.items() if b.value)
        return AutoTuneRequest(sessions, self._tracker, params, int(self.trials.value), int(self.folds.value),
                               int(self.seeds.value), str(self.save_as.value), int(self.workers.value))

    def _bind(self) -> None:
        v = self.view

        @self.refresh_btn.on_click
        @for_editors(v, "Cannot refresh")
        def _(_: Any) -> None:
            self._build_sessions()

        @self.start_btn.on_click
        @for_editors(v, "Cannot start auto-tune")
        def _(_: Any) -> None:
            self.tune.start(self.request())

        @self.cancel_btn.on_click
        @for_editors(v, "Cannot cancel")
        def _(_: Any) -> None:
            self.tune.cancel()

        @self.apply_btn.on_click
        @for_editors(v, "Cannot apply the tuned set")
        def _(_: Any) -> None:
            self.apply_best()

        @self.slice_param.on_update
        def _(_: Any) -> None:
            self._show_slice(self.tune.progress)

    def apply_best(self) -> None:
        """The saved best set becomes the open session's parameter set of that name, and runs."""
        p = self.tune.progress
        if p.status is not TuneStatus.FINISHED or not p.saved:
            raise ValueError("no finished auto-tune to apply")
        tuned = self.view.ctx.store.studies.get_params(p.saved)
        spec = registry.get(tuned.tracker)
        if self.state.tracker != tuned.tracker:
            self.state.set_tracker(tuned.tracker)
        self.state.set_params(from_dict(spec.params_type, tuned.params, where=f"parameter set {p.saved}"), rerun=False)
        if self.view.ctx.session_name:
            self.state.save_params(p.saved, note=f"auto-tune study {p.study}")
        self.state.run()

    # ---- showing ----------------------------------------------------------------------------------

    def _on_state(self, kind: TuningEvent) -> None:
        if kind is TuningEvent.PARAMS and self.state.tracker != self._tracker:
            self._tracker = self.state.tracker
            self._build_params()
        elif kind is TuningEvent.SESSION:
            self._build_sessions()

    def _show(self, p: AutoTuneProgress) -> None:
        running = p.status is TuneStatus.RUNNING
        self.start_btn.disabled = running or not self.editable
        self.cancel_btn.disabled = not running or not self.editable
        self.apply_btn.disabled = p.status is not TuneStatus.FINISHED or not p.saved or not self.editable
        total = p.request.trials if p.request is not None else 0
        self.progress_bar.value = 100.0 * min(1.0, p.done / total) if total else 0.0
        lines = []
        if p.status is not TuneStatus.IDLE:
            lines.append(f"**{p.status.value}** — {p.done} of {total} trials complete"
                         + (f" (study `{p.study}`)" if p.study else ""))
        best = p.best
        if best is not None:
            lines.append("best so far: trial %d, %.1f — %s" % (best.number, best.value, ", ".join(
                f"{k.rsplit('.', 1)[-1]}={format_value(v)}" for k, v in best.point.items())))
        if p.message:
            lines.append(p.message)
        self.status_md.content = "  \n".join(lines)
        if p.trials:
            x = np.arange(1, len(p.trials) + 1, dtype=float)
            self.curve.data = (x, np.array([t.value for t in p.trials]), np.array(p.best_so_far()))
            self.curve.visible = True
        names = list(p.request.params) if p.request is not None else []
        options = names or ["(none)"]
        if list(self.slice_param.options) != options:
            self.slice_param.options = options
            self.slice_param.value = options[0]
        self._show_slice(p)

    def _show_slice(self, p: AutoTuneProgress) -> None:
        path = self.slice_param.value
        pts = sorted((float(t.point[path]), t.value) for t in p.trials
                     if path in t.point and isinstance(t.point[path], (int, float)))
        if len(pts) < 2:
            self.slice.visible = False
            return
        self.slice.data = (np.array([x for x, _ in pts]), np.array([y for _, y in pts]))
        self.slice.visible = True

    def close(self) -> None:
        self._unlisten()
        self._unlisten_state()
