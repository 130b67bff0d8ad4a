"""The part-1 panels and how a tab's panels hear about events.

Each panel owns its widgets (built with ``view.client.gui`` inside the tab the server opened) and
talks to the rest only through its :class:`~app.web.context.ClientView` and the shared
:class:`~app.web.context.AppContext`. Hotkeys are viser commands (``gui.add_command``), so they
also appear in the command palette (Ctrl+K).

=========================  ====================  =========================================
panel                      tab                   module
=========================  ====================  =========================================
player, saved indicator    Annotate              :mod:`app.web.player_panel`
box editing, undo/redo     Annotate              :mod:`app.web.annotate_panel`
propagation                Annotate              :mod:`app.web.propagate_panel`
depth review               Review                :mod:`app.web.review_panel`
sessions, GT export        Session               :mod:`app.web.session_panel`
=========================  ====================  =========================================
"""

from __future__ import annotations

from app.web.annotate_panel import AnnotatePanel, undo_text
from app.web.context import ClientView, Event, PanelSpec, Topic, register_panel
from app.web.player_panel import PlayerPanel, player_of, saved, writes
from app.web.propagate_panel import PropagatePanel, ProposalLayer, default_propagator, proposals_text
from app.web.review_panel import ReviewPanel
from app.web.session_panel import SessionPanel, short_path
from app.web.timeline_panel import TimelinePanel

__all__ = ["AnnotatePanel", "PlayerPanel", "PropagatePanel", "ProposalLayer", "ReviewPanel", "SessionPanel",
           "TimelinePanel",
           "default_propagator", "panel_events", "player_of", "proposals_text", "saved", "short_path",
           "undo_text", "writes"]

register_panel(PanelSpec("player", "Annotate", 0, PlayerPanel))
register_panel(PanelSpec("timeline", "Annotate", 5, TimelinePanel, viewer_safe=True))
register_panel(PanelSpec("annotate", "Annotate", 10, AnnotatePanel))
register_panel(PanelSpec("propagate", "Annotate", 20, PropagatePanel))
register_panel(PanelSpec("review", "Review", 30, ReviewPanel))
register_panel(PanelSpec("session", "Session", 40, SessionPanel))


def panel_events(view: ClientView) -> None:
    """Route bus events to this tab's panels (and redraw)."""

    def frame(ev: Event) -> None:
        if ev.view is view:
            for p in view.panels:
                p.on_frame()

    def annotations(ev: Event) -> None:
        # Edits of another session (another tab's) are not this tab's business.
        name = ev.data[0] if isinstance(ev.data, tuple) else None
        if name is not None and name != view.ctx.session_name:
            return
        for p in view.panels:
            p.on_annotations()
        view.request_redraw()

    def session(ev: Event) -> None:
        # Only this tab's own switch moves it (issue #19 bug 2: one tab's Open moved every tab).
        if ev.view is not view:
            return
        view.index = 0
        for p in view.panels:
            p.on_session()
        view.goto(0)

    view.subscribe(Topic.FRAME_CHANGED, frame)
    view.subscribe(Topic.ANNOTATION_CHANGED, annotations)
    view.subscribe(Topic.SESSION_CHANGED, session)
