"""``ctrack serve`` part 2: live tuning, the feedback view, presenter mode and token access.

Plugs into part 1 through :mod:`app.web.context` only (listed in ``EXTENSION_MODULES``):

* ``add_arguments`` / ``create_server``: the access tokens (:mod:`app.tuning.access`).
* ``on_server``: the shared :class:`~app.tuning.state.TuningState` (``ctx.tuning``), the run
  overlays, presenter mode, and which tabs are viewers'.
* panels: "Tune" (:mod:`app.tuning.tune_panel`; its success/precision plots,
  :mod:`app.tuning.curves_panel`; its "Auto-tune" folder, :mod:`app.tuning.autotune_panel`, one
  background tune per server) and "Feedback" (:mod:`app.tuning.feedback_panel`), all ``viewer_safe``
  (they refuse a viewer's edits themselves).
"""

from __future__ import annotations

from typing import Any

from app.tuning import access
from app.tuning.access import add_arguments, create_server
from app.tuning.autotune_panel import AutoTunePanel
from app.tuning.autotune_panel import install as install_autotune
from app.tuning.curves_panel import CurvesPanel
from app.tuning.feedback_panel import FeedbackPanel
from app.tuning.state import TuningEvent, TuningState
from app.tuning.tune_panel import RunLayer, TunePanel
from app.web.context import AppContext, Event, PanelSpec, SessionState, Topic, register_panel

__all__ = ["AutoTunePanel", "CurvesPanel", "FeedbackPanel", "TunePanel", "add_arguments", "create_server", "on_server"]


def on_server(ctx: AppContext, server: Any) -> None:
    access.install(ctx, server)
    install_autotune(ctx)

    def make(session: SessionState) -> TuningState:
        """The tuning state of one open session (closed with it), shared by the tabs on it."""
        state = TuningState(session)

        def redraw(kind: TuningEvent) -> None:
            # PROGRESS too: the output box appears on the frames as they are computed.
            if kind in (TuningEvent.PROGRESS, TuningEvent.RUN, TuningEvent.PIN, TuningEvent.SESSION):
                for view in list(ctx.views.values()):
                    if view.ctx.state is session:
                        view.request_redraw()
                ctx.bus.publish(Event(Topic.RUN_UPDATED, data=state))  # which session's state

        state.listen(redraw)
        return state

    ctx.tuning_factory = make
    # The run layers find the state of each tab's own session.
    ctx.add_overlay(RunLayer(None, pinned=True))
    ctx.add_overlay(RunLayer(None, pinned=False))


register_panel(PanelSpec("tune", "Tune", 50, TunePanel, viewer_safe=True))
register_panel(PanelSpec("curves", "Tune", 52, CurvesPanel, viewer_safe=True))
register_panel(PanelSpec("autotune", "Tune", 55, AutoTunePanel, viewer_safe=True))
register_panel(PanelSpec("feedback", "Feedback", 60, FeedbackPanel, viewer_safe=True))
