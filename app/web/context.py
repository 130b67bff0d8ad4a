"""The web tool's extension point: one :class:`AppContext` per server, one :class:`ClientView` per tab.

Layout of ``ctrack serve``::

    AppContext (per server)            ClientView (per browser tab)
      store, session name, sequence      client (viser ClientHandle), author id, is_viewer
      frames: DisplayCache, decoded      index (its own frame cursor), zoom, enhanced-depth toggle
      gt: Annotator (annotations)        letterbox/view of its canvas, redraw()
      bus: EventBus                      overlays: per-tab OverlayLayers (e.g. propagation proposals)
      overlays: shared OverlayLayers     panels: the Panel objects built for this tab
      tuning: TuningState (the Tune and Feedback tabs), client_is_viewer / presenter_mode (access)

The classes live in :mod:`app.web.appcontext` (``ServeConfig``, ``SessionState``, ``AppContext``, ``TabContext``)
and :mod:`app.web.view` (``ClientView``, ``OverlayLayer``, ``GTLayer``); this module names them all, with the
panel registry (``Panel``, ``PanelSpec``, ``register_panel``), so an extension imports from here only.

Extending (tuning panels, runs, presenter mode plug in here, nothing else changes):

* **Panels.** A panel is a :class:`Panel` subclass (``on_frame`` / ``on_annotations`` /
  ``on_session`` / ``close`` hooks) whose ``__init__(view)`` builds its widgets with
  ``view.client.gui``. Register it at import time with ``register_panel(PanelSpec(name, tab, order,
  factory))`` and add the module's name to :data:`EXTENSION_MODULES` (one line). The server imports
  those modules, then, for every new tab, builds each spec's panel inside the tab named ``spec.tab``
  (tabs appear in order of the smallest ``order`` among their panels). A panel that edits nothing,
  or refuses viewers' edits itself (``app.tuning.access.for_editors``), says ``viewer_safe=True``;
  every other panel is replaced by a notice on a watch-only viewer's tab. ``app/web/help.py`` is
  the smallest example, ``app/tuning/feedback_panel.py`` one that follows runs.
* **Edits** go to ``ctx.gt`` (:class:`sessions.annotator.Annotator`: one undo step per action, keyframe
  interpolation included); then call ``app.web.panels.saved(view)`` so every tab updates at once.
* **Box overlays.** Anything that draws boxes on the frames implements :class:`OverlayLayer`
  (``name`` + ``boxes(view, index) -> list[BoxDraw]``) and registers with ``ctx.add_overlay`` (all
  tabs, e.g. "run A"/"run B") or ``view.add_overlay`` (one tab); call ``ctx.redraw_all()`` or
  ``view.request_redraw()`` when its content changes.
* **Events** (:mod:`app.web.events`). ``ctx.bus.subscribe(Topic.X, callback)``; callbacks get an :class:`Event`. Topics:
  ``FRAME_CHANGED`` (a tab moved its cursor; ``event.view`` is that tab; published from the
  tab's own notifier thread just after its image was sent, coalesced to the latest cursor), ``ANNOTATION_CHANGED``
  (the store revision moved — this tab, another tab or another process), ``RUN_UPDATED``
  (extensions publish it), ``SESSION_CHANGED`` (the server switched session).
* **Server hooks.** An extension module may define ``add_arguments(parser)`` (extra ``serve``
  flags), ``create_server(config, args) -> viser.ViserServer | None`` (build the viser server
  itself, e.g. behind an access-token check; None = the default) and ``on_server(ctx, server)``
  (called once the context and the server exist, before any tab is built); ``on_serve(ctx, server, args)``
  is called after every ``on_server``, with serve's parsed arguments (e.g. ``--live``; None in tests).
* **Errors.** Wrap UI callbacks with :func:`ClientView.guarded`: a failure becomes a notification,
  never a traceback in the browser.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from app.web.appcontext import AppContext, ServeConfig, SessionState, TabContext
from app.web.events import Event, EventBus, LatencyStats, Topic
from app.web.view import BandSource, ClientView, GTLayer, OverlayLayer

__all__ = [
    "EXTENSION_MODULES", "PANELS", "AppContext", "BandSource", "ClientView", "Event", "EventBus", "GTLayer",
    "LatencyStats", "OverlayLayer", "Panel", "PanelSpec", "ServeConfig", "SessionState", "TabContext", "Topic",
    "ViewerNotice", "register_panel",
]


# Modules imported by the server for their PANELS entries and hooks; each extension adds its line.
EXTENSION_MODULES: list[str] = [
    "app.web.panels",
    "app.tuning.extension",
    "app.web.help",
    "app.web.live_panel",
]


class Panel:
    """Base class for panels: override the hooks you need. ``self.view`` is the owning tab."""

    def __init__(self, view: ClientView) -> None:
        self.view = view

    def on_frame(self) -> None: ...

    def on_annotations(self) -> None: ...

    def on_session(self) -> None: ...

    def status_note(self, index: int) -> str | None:
        """A line about frame ``index`` for the Annotate tab's status (e.g. the Review tab's flags), or None."""
        return None

    def close(self) -> None: ...


class ViewerNotice(Panel):
    """What a watch-only viewer's tab gets instead of a panel that edits."""

    def __init__(self, view: ClientView, what: str) -> None:
        super().__init__(view)
        # In place of the player: where the presenter is (a viewer's Annotate tab had no frame number).
        self.where = view.client.gui.add_markdown("") if what == "player" else None
        view.client.gui.add_markdown(f"*View only ({what}): this tab follows the presenter.*")
        self.on_frame()

    def on_frame(self) -> None:
        if self.where is None:
            return
        v = self.view
        n = v.ctx.n_frames
        self.where.content = (f"**{v.ctx.session_name}** — frame **{v.index}** / {n - 1}{v.zoom_text()}" if n
                              else "**No session open.**")

    def on_session(self) -> None:
        self.on_frame()


@dataclass(frozen=True)
class PanelSpec:
    """A panel of every tab: ``factory(view)`` builds it inside the tab named ``tab``, ordered by ``order``.

    ``viewer_safe``: built for watch-only viewers too (it edits nothing, or refuses their edits
    itself); otherwise a viewer's tab gets a :class:`ViewerNotice` in its place.
    """

    name: str
    tab: str
    order: float
    factory: Callable[[ClientView], Panel]
    viewer_safe: bool = False

    def build(self, view: ClientView) -> Panel:
        if view.is_viewer and not self.viewer_safe:
            return ViewerNotice(view, self.name)
        return self.factory(view)


PANELS: list[PanelSpec] = []


def register_panel(spec: PanelSpec) -> None:
    """Add ``spec`` to :data:`PANELS` (once: importing a module again does not add it twice)."""
    if all(p.name != spec.name for p in PANELS):
        PANELS.append(spec)
