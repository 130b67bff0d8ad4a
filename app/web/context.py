"""The web tool's extension point: one :class:`AppContext` per server, one :class:`ClientView` per tab.

Layout of ``ctrack serve``::

    AppContext (per server)            ClientView (per browser tab)
      store, session name, sequence      client (viser ClientHandle), author id, is_viewer
      frames: DisplayCache, decoded      index (its own frame cursor), zoom, enhanced-depth toggle
      gt: Annotator (annotations)        letterbox/view of its canvas, redraw()
      bus: EventBus                      overlays: per-tab OverlayLayers (e.g. propagation proposals)
      overlays: shared OverlayLayers     panels: the Panel objects built for this tab
      tuning: TuningState (the Tune and Feedback tabs), client_is_viewer / presenter_mode (access)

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

import functools
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from app.running import FrameCache
from app.web import render
from app.web.events import Event, EventBus, LatencyStats, Topic
from app.web.framecache import DisplayCache, enhance_function
from app.web.zipimport import DEFAULT_MAX_UPLOAD_MB
from sessions.annotator import Annotator
from sessions.frames import Sequence
from sessions.store.types import Origin

if TYPE_CHECKING:
    import numpy as np
    import viser

    from app.tuning.state import TuningState
    from sessions.store import Store


# Modules imported by the server for their PANELS entries and hooks; each extension adds its line.
EXTENSION_MODULES: list[str] = [
    "app.web.panels",
    "app.tuning.extension",
    "app.web.help",
    "app.web.live_panel",
]


class OverlayLayer(Protocol):
    name: str

    def boxes(self, view: ClientView, index: int) -> list[render.BoxDraw]: ...


# A strip drawn under the colour|depth halves (``ClientView.band``): ``(view, index, width)`` ->
# RGB ``render.BAND_H`` × ``width`` uint8, or None for no band. Return the same array object while
# nothing changed: the tab then skips re-sending an unchanged image.
BandSource = Callable[["ClientView", int, int], "np.ndarray | None"]


@dataclass(frozen=True)
class ServeConfig:
    home: Path
    host: str = "127.0.0.1"
    port: int = 8080
    data_roots: tuple[Path, ...] = ()
    session: str | None = None
    sequence: Path | None = None
    max_upload_mb: float = DEFAULT_MAX_UPLOAD_MB


class SessionState:
    """One open session: its sequence (read in place), frames, GT editor and tuning state.

    Shared by the tabs that have the session open (and kept by the server while any does); every
    cache of a session hangs off this object, so nothing one session holds can be read as
    another's. It has the session attributes of a context (``session_name``, ``sequence``, ``frames``,
    ``decoded``, ``gt``, ``n_frames``, ``store``), which is what :class:`~app.tuning.state.TuningState` reads.
    """

    def __init__(self, store: Store, name: str) -> None:
        report = store.verify_sequence(name)  # decodes a few frames
        self.store = store
        self.session_name = name
        self.sequence: Sequence = store.open_sequence(name)  # refuses a changed frame count or size
        self.decoded = FrameCache(self.sequence)  # the session's frames as the tuning runs decode them
        self.frames = DisplayCache(self.sequence, enhance=enhance_function(), decoded=self.decoded.decoded)
        self.gt: Annotator = store.annotator(name)
        self.gt.refresh()
        # What differs between the session's sequence folder and its stored fingerprint (pixels changed
        # at the same size: the store refuses a changed frame count or size outright), one line each.
        self.sequence_problems: tuple[str, ...] = () if report.ok else report.problems
        self.tuning: TuningState | None = None  # made on first use (AppContext.tuning_factory)

    @property
    def n_frames(self) -> int:
        return len(self.sequence)

    @property
    def fps(self) -> float:
        return float(self.sequence.fps)

    def close(self) -> None:
        if self.tuning is not None:
            self.tuning.close()
        self.frames.close()


# What a context says about its session, read from its SessionState (None/0/() with no session).
_SESSION_ATTRS = {"session_name": None, "sequence": None, "frames": None, "decoded": None, "gt": None,
                  "sequence_problems": ()}


class AppContext:
    """Everything shared by the tabs of one server: the store, the event bus, the open sessions.

    Each tab has its own open session (``view.ctx`` is the tab's :class:`TabContext`, whose
    ``gt``/``frames``/``sequence``/``open_session`` are that tab's); the server's own ``session_name``
    & co. are the session a new tab opens (the one opened last), which is also what start-up opens.
    """

    def __init__(self, config: ServeConfig, store: Store) -> None:
        self.config = config
        self.store = store
        self.bus = EventBus()
        self.latency = LatencyStats()
        self.overlays: list[OverlayLayer] = []
        self.views: dict[int, ClientView] = {}
        # Set by the extensions' on_server hooks: access (app/tuning/access.py) and tuning
        # (app/tuning/extension.py). Without them every tab is an editor and there is no Tune tab state.
        self.client_is_viewer: Callable[[viser.ClientHandle], bool] = lambda _client: False
        # The browser a tab is in (its id cookie, app/auth.py), so a reloaded tab keeps authoring as itself.
        self.client_browser: Callable[[viser.ClientHandle], str | None] = lambda _client: None
        self.presenter_mode = False  # viewers' cursors (and sessions) follow the editors'
        # Builds a session's tuning state on first use (app/tuning/extension.py).
        self.tuning_factory: Callable[[SessionState], TuningState] | None = None
        self._tuning: TuningState | None = None  # set directly (tests): the state every session uses
        self.sessions: dict[str, SessionState] = {}
        self.current: SessionState | None = None  # what a new tab opens
        self._lock = threading.RLock()
        self._poll_stop = threading.Event()
        self._poller: threading.Thread | None = None
        self._closers: list[Callable[[], None]] = []

    def __getattr__(self, name: str) -> Any:
        # Only reached for attributes not set in __init__: the session ones, read from ``current``.
        if name in _SESSION_ATTRS:
            cur = self.__dict__.get("current")
            return getattr(cur, name) if cur is not None else _SESSION_ATTRS[name]
        raise AttributeError(name)

    # -- sessions -----------------------------------------------------------------------------
    def session(self, name: str, *, recheck: bool = False) -> SessionState:
        """The open session ``name`` (opened now if no tab has it), shared by every tab on it;
        ``recheck``: if it was open, compare its folder with the stored fingerprint again."""
        with self._lock:
            st = self.sessions.get(name)
        if st is not None:
            if recheck:
                report = self.store.verify_sequence(name)
                st.sequence_problems = () if report.ok else report.problems
            return st
        fresh = SessionState(self.store, name)  # reads frames: outside the lock tabs draw under
        with self._lock:
            st = self.sessions.setdefault(name, fresh)
        if st is not fresh:
            fresh.close()
        return st

    def open_session(self, name: str) -> None:
        """Make ``name`` the session new tabs open (start-up, tests); open tabs keep theirs."""
        st = self.session(name, recheck=True)
        with self._lock:
            self.current = st
        self.release_unused()
        self.bus.publish(Event(Topic.SESSION_CHANGED, data=name))

    def release_unused(self) -> None:
        """Close the sessions no tab has open (and that new tabs would not open)."""
        with self._lock:
            used = {v.ctx.session_name for v in self.views.values()} | {self.session_name}
            gone = [self.sessions.pop(n) for n in list(self.sessions) if n not in used]
        for st in gone:
            st.close()

    def tuning_of(self, st: SessionState | None) -> TuningState | None:
        if self._tuning is not None or st is None or self.tuning_factory is None:
            return self._tuning
        with self._lock:
            if st.tuning is None:
                st.tuning = self.tuning_factory(st)
            return st.tuning

    @property
    def tuning(self) -> TuningState | None:
        """The tuning state of the session new tabs open (a tab's own is ``view.ctx.tuning``)."""
        return self.tuning_of(self.current)

    @tuning.setter
    def tuning(self, state: TuningState | None) -> None:
        self._tuning = state

    @property
    def n_frames(self) -> int:
        return len(self.sequence) if self.sequence is not None else 0

    @property
    def fps(self) -> float:
        return float(self.sequence.fps) if self.sequence is not None else 30.0

    # -- overlays and redraw --------------------------------------------------------------------
    def add_overlay(self, layer: OverlayLayer) -> None:
        with self._lock:
            self.overlays = [o for o in self.overlays if o.name != layer.name] + [layer]
        self.redraw_all()

    def remove_overlay(self, name: str) -> None:
        with self._lock:
            self.overlays = [o for o in self.overlays if o.name != name]
        self.redraw_all()

    def redraw_all(self) -> None:
        for view in list(self.views.values()):
            view.request_redraw()

    # -- cross-tab / cross-process sync ---------------------------------------------------------
    def start_polling(self, period_s: float = 0.3) -> None:
        """Watch the store revision (edits from other processes) and publish ANNOTATION_CHANGED."""

        def loop() -> None:
            while not self._poll_stop.wait(period_s):
                try:
                    self.check_revision()
                except Exception:  # noqa: BLE001 - a transient store error must not kill the poller
                    traceback.print_exc()

        self._poller = threading.Thread(target=loop, name="revision-poll", daemon=True)
        self._poller.start()

    def check_revision(self, origin: ClientView | None = None) -> bool:
        """Reload every open session whose store revision moved; ANNOTATION_CHANGED for each
        (``data``: the session's name and revision)."""
        moved = False
        for st in list(self.sessions.values()):
            if st.gt.refresh():
                self.bus.publish(Event(Topic.ANNOTATION_CHANGED, view=origin, data=(st.session_name, st.gt.revision)))
                moved = True
        return moved

    def annotations_written(self, origin: ClientView | None, session: str | None = None) -> None:
        """Called after this process wrote to ``session`` (default: the tab's, else the server's):
        every tab on it updates now, not at the next poll."""
        name = session or (origin.ctx.session_name if origin is not None else self.session_name)
        st = self.sessions.get(name) if name is not None else None
        if st is not None:
            self.bus.publish(Event(Topic.ANNOTATION_CHANGED, view=origin, data=(name, st.gt.revision)))

    def on_close(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` when the server stops (extensions stop their threads; newest first)."""
        self._closers.append(fn)

    def close(self) -> None:
        for fn in reversed(self._closers):
            try:
                fn()
            except Exception:  # noqa: BLE001 - one failing closer must not keep the others from running
                traceback.print_exc()
        self._poll_stop.set()
        with self._lock:
            gone, self.sessions = list(self.sessions.values()), {}
        for st in gone:
            st.close()


class TabContext:
    """``view.ctx`` of one tab: the server's :class:`AppContext`, but with the tab's own open session.

    ``session_name``, ``sequence``, ``frames``, ``decoded``, ``gt``, ``sequence_problems``, ``n_frames``,
    ``fps`` and ``tuning`` are this tab's session's; :meth:`open_session` switches this tab only.
    Everything else (store, bus, views, overlays, config, ...) is the server's, reads and writes alike.
    """

    _OWN = ("_server", "_view", "_session")

    def __init__(self, server: AppContext, view: ClientView) -> None:
        object.__setattr__(self, "_server", server)
        object.__setattr__(self, "_view", view)
        object.__setattr__(self, "_session", server.current)

    @property
    def server(self) -> AppContext:
        return self._server

    @property
    def state(self) -> SessionState | None:
        return self._session

    def __getattr__(self, name: str) -> Any:
        if name in _SESSION_ATTRS:
            st = self._session
            return getattr(st, name) if st is not None else _SESSION_ATTRS[name]
        return getattr(self._server, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _SESSION_ATTRS:
            raise AttributeError(f"{name} is the tab's session's; open another session instead")
        setattr(self._server, name, value)

    @property
    def n_frames(self) -> int:
        return self._session.n_frames if self._session is not None else 0

    @property
    def fps(self) -> float:
        return self._session.fps if self._session is not None else 30.0

    @property
    def tuning(self) -> Any:
        from app.tuning.state import TabTuning

        return TabTuning.of(self)

    def tuning_state(self) -> TuningState | None:
        """The tuning state of this tab's session (what :attr:`tuning` forwards to)."""
        return self._server.tuning_of(self._session)

    def open_session(self, name: str) -> None:
        """Open ``name`` in this tab only (other tabs keep theirs); it becomes the one new tabs open."""
        st = self._server.session(name, recheck=True)
        object.__setattr__(self, "_session", st)
        with self._server._lock:
            self._server.current = st
        self._server.release_unused()
        handle = self._view.__dict__.get("_tab_tuning")
        if handle is not None:
            handle.switched()
        self._server.bus.publish(Event(Topic.SESSION_CHANGED, view=self._view, data=name))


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
        self.where.content = (f"**{v.ctx.session_name}** — frame **{v.index}** / {n - 1}" if n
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


class GTLayer:
    """The session's ground truth: keyframes solid, interpolated dashed, the initial box marked."""

    name = "gt"

    def boxes(self, view: ClientView, index: int) -> list[render.BoxDraw]:
        gt = view.ctx.gt
        if gt is None:
            return []
        ann = gt.get(index)
        if ann is None or ann.box is None:
            return []
        if index == gt.first_box_frame():
            return [render.BoxDraw(ann.box, render.COLOUR_INITIAL, "init", thickness=2)]
        if ann.origin is Origin.INTERPOLATED:
            return [render.BoxDraw(ann.box, render.COLOUR_INTERPOLATED, "interp", dashed=True, thickness=2)]
        label = {Origin.PROPOSED_ACCEPTED: "GT (tracker)", Origin.IMPORTED: "GT"}.get(ann.origin, "GT")
        if ann.occluded:
            label += " occl"
        return [render.BoxDraw(ann.box, render.COLOUR_KEYFRAME, label)]


class ClientView:
    """One tab: its own frame cursor, view options and canvas mapping; composes and sends frames."""

    def __init__(self, ctx: AppContext | TabContext, client: viser.ClientHandle) -> None:
        server = ctx.server if isinstance(ctx, TabContext) else ctx
        self.ctx = TabContext(server, self)  # the tab's own session; the rest is the server's
        self.client = client
        browser = server.client_browser(client)
        self.author = f"browser-{browser}" if browser else f"tab-{client.client_id}"
        self.is_viewer = ctx.client_is_viewer(client)  # watch-only: fixed at the handshake
        self.index = 0
        self.zoom = False
        self.free_view: render.View | None = None  # wheel zoom / drag pan (app.web.pointer); over M zoom
        self.enhanced = False
        self.panels: list[Panel] = []
        self.overlays: list[OverlayLayer] = [GTLayer()]
        self.canvas_wh: tuple[float, float] = (0.0, 0.0)
        self.view: render.View | None = None
        self.letterbox: render.Letterbox | None = None
        self.band: BandSource | None = None  # e.g. the tuning timeline; clicked via render.canvas_to_band
        self.band_shown = False  # whether the image last sent has the band
        self.last_latency_ms: float | None = None
        # Set by a panel that draws the canvas itself (the Live tab's stream): the tab's frame redraws are
        # skipped and the Annotate tab ignores box gestures until release_canvas().
        self.canvas_owner: str | None = None
        self._zoom_box = None
        self._sent_key: tuple[Any, ...] | None = None  # what the last image sent showed
        self._warned: set[str] = set()  # damaged-image warnings already shown in this tab
        self._sent_entry: Any = None
        self._sent_band: Any = None
        self._draw_lock = threading.Lock()
        self._cursor_lock = threading.Lock()
        self._dirty = threading.Event()
        self._pending_t0: float | None = None
        self._pending_playback = False  # whether _pending_t0 is a playback tick, not an input
        self._unsubs: list[Callable[[], None]] = []
        self._notify_cv = threading.Condition()
        self._notify_pending = False
        self._notifier: threading.Thread | None = None
        self._closed = False

    # -- cursor ---------------------------------------------------------------------------------
    def goto(self, index: int, *, t0: float | None = None, playback: bool = False) -> None:
        """Move this tab's cursor (clamped) and redraw; ``t0`` is when the input (or, with
        ``playback``, the playback tick) arrived."""
        self._move(lambda _cur: index, t0, playback)

    def step(self, delta: int, *, t0: float | None = None) -> None:
        """Move the cursor by ``delta`` frames from where it is when the move is made: viser runs
        hotkey callbacks on a thread pool, so two quick presses may run at once, and reading the
        cursor outside the lock would turn them into one step."""
        self._move(lambda cur: cur + delta, t0, False)

    def _move(self, target: Callable[[int], int], t0: float | None, playback: bool) -> None:
        n = self.ctx.n_frames
        if n == 0:
            return
        with self._cursor_lock:
            old = self.index
            new = int(min(max(target(old), 0), n - 1))
            self.index = new
        direction = 1 if new >= old else -1
        if self.ctx.frames is not None:
            self.ctx.frames.prefetch(new, direction)
        self.request_redraw(t0=t0 if t0 is not None else time.perf_counter(), playback=playback)
        self._announce_frame()

    def _announce_frame(self) -> None:
        """Publish FRAME_CHANGED from this tab's notifier thread, coalesced (latest cursor wins).

        The image is sent first, on the caller's thread; panels (frame number, plots, timeline)
        update just after, so a slow panel can neither delay the image nor slow playback down.
        """
        with self._notify_cv:
            self._notify_pending = True
            if self._notifier is None:
                self._notifier = threading.Thread(target=self._notify_loop, name=f"frame-events-{self.author}", daemon=True)
                self._notifier.start()
            self._notify_cv.notify()

    def _notify_loop(self) -> None:
        while True:
            with self._notify_cv:
                while not self._notify_pending and not self._closed:
                    self._notify_cv.wait()
                if self._closed:
                    return
                self._notify_pending = False
            self.ctx.bus.publish(Event(Topic.FRAME_CHANGED, view=self, data=self.index))

    def add_overlay(self, layer: OverlayLayer) -> None:
        self.overlays = [o for o in self.overlays if o.name != layer.name] + [layer]
        self.request_redraw()

    def remove_overlay(self, name: str) -> None:
        self.overlays = [o for o in self.overlays if o.name != name]
        self.request_redraw()

    def release_canvas(self) -> None:
        """Give the canvas back to the tab's frames (after ``canvas_owner`` was set): redrawn now."""
        self.canvas_owner = None
        self._sent_key = None  # the image on screen is the other panel's
        self.request_redraw()

    def set_canvas(self, width: float, height: float) -> None:
        if (width, height) != self.canvas_wh and width > 0 and height > 0:
            self.canvas_wh = (width, height)
            self.request_redraw()

    # -- drawing --------------------------------------------------------------------------------
    def request_redraw(self, *, t0: float | None = None, playback: bool = False) -> None:
        """Redraw now on this thread, or leave it to the redraw already running (latest state wins)."""
        if t0 is not None and self._pending_t0 is None:
            self._pending_t0, self._pending_playback = t0, playback
        self._dirty.set()
        while self._dirty.is_set():
            if not self._draw_lock.acquire(blocking=False):
                return  # the thread holding the lock sees _dirty and draws again
            try:
                if not self._dirty.is_set():
                    return
                self._dirty.clear()
                t0, playback, self._pending_t0 = self._pending_t0, self._pending_playback, None
                self._redraw()
                if t0 is not None:
                    ms = (time.perf_counter() - t0) * 1e3
                    self.last_latency_ms = ms
                    self.ctx.latency.add(ms, playback=playback)
            except Exception as err:  # noqa: BLE001 - a bad frame shows as a notification
                self.notify_error("Cannot show frame", err)
            finally:
                self._draw_lock.release()

    def overlay_boxes(self, index: int) -> list[render.BoxDraw]:
        out: list[render.BoxDraw] = []
        for layer in [*self.ctx.overlays, *self.overlays]:
            out.extend(layer.boxes(self, index))
        return out

    def current_view(self, width: int, height: int) -> render.View:
        fv = self.free_view
        if fv is not None and (fv.frame_w, fv.frame_h) == (width, height):
            return fv
        if self.zoom:
            box = self.zoom_target()
            if box is not None:
                return render.View.zoom_on(box, width, height)
        return render.View.full(width, height)

    def zoom_target(self):
        """The box the zoom view centres on: this frame's GT, else the nearest labelled frame's box
        (so zooming works on a frame still to be drawn), else the last zoom target."""
        gt = self.ctx.gt
        if gt is not None:
            ann = gt.get(self.index)
            box = ann.box if ann is not None and ann.box is not None else gt.nearest_box(self.index)
            if box is not None:
                self._zoom_box = box
        return self._zoom_box

    def state_banner(self, index: int) -> tuple[str, tuple[int, int, int]] | None:
        """A label on the image for frames without a box, so "absent" is seen, not only read."""
        gt = self.ctx.gt
        ann = gt.get(index) if gt is not None else None
        if ann is None:
            return ("unlabelled", (200, 200, 200))
        if ann.box is None:
            return ("OUT OF VIEW" if ann.out_of_view else "ABSENT", (255, 90, 90))
        return None

    def _redraw(self) -> None:
        frames = self.ctx.frames
        if frames is None or self.canvas_owner is not None:
            return
        index = self.index
        entry = frames.get(index)
        if entry.warning is not None and entry.warning not in self._warned:
            self._warned.add(entry.warning)  # the frame is shown as decoded; said once per tab
            self.notify("Damaged image", entry.warning, colour="yellow", seconds=12.0)
        h, w = entry.colour_bgr.shape[:2]
        view = self.current_view(w, h)
        depth_vis = frames.depth_vis(entry, self.enhanced)
        cw, ch = self.canvas_wh
        content_w, content_h = view.composite_size
        band = self.band(self, index, content_w) if self.band is not None else None
        box = render.fit_with_band(content_w, content_h, band is not None, cw, ch)
        # No more pixels than the canvas shows (encoding dominates the cost of a step).
        out_scale = min(1.0, cw / box.padded_w) if cw > 0 else 1.0
        boxes = self.overlay_boxes(index)
        banner = self.state_banner(index)
        # Redraws are requested for every tab on every run update, edit or poll; when nothing that
        # is drawn changed (same frame, view, boxes, banner, canvas), the image sent last still holds.
        # ``entry`` is compared by identity and kept referenced, so a reloaded frame or another session's
        # frame (a new entry) is always drawn.
        key = (index, self.enhanced, id(depth_vis), view, box, out_scale, tuple(boxes), banner)
        if entry is self._sent_entry and band is self._sent_band and key == self._sent_key:
            self.view, self.letterbox = view, box
            return
        image = render.compose(entry.colour_bgr, depth_vis, view, boxes, box, out_scale, band)
        if banner is not None:
            render.draw_banner(image, banner[0], int(box.pad_x * out_scale) + 8, int(box.pad_y * out_scale) + 8, banner[1])
        self.client.scene.set_background_image(image, format="jpeg", jpeg_quality=85)
        self.view, self.letterbox, self.band_shown = view, box, band is not None
        self._sent_key, self._sent_entry, self._sent_band = key, entry, band

    # -- panels and errors ------------------------------------------------------------------------
    # Colours of notifications that stay until the user closes them: an error or a warning missed
    # because it vanished after a few seconds is worse than one more click.
    STICKY_COLOURS = ("red", "yellow", "orange")

    def notify(self, title: str, body: str = "", *, colour: str | None = None, seconds: float = 3.0) -> None:
        """A toast; a red/yellow one (error, warning) stays until closed, any other closes after ``seconds``."""
        sticky = colour in self.STICKY_COLOURS
        self.client.add_notification(title, body, auto_close_seconds=None if sticky else seconds,
                                     color=colour, with_close_button=True)  # type: ignore[arg-type]

    def notify_error(self, title: str, err: BaseException | str) -> None:
        """A red notification that stays until the user closes it."""
        msg = str(err) if str(err) else type(err).__name__
        if isinstance(err, BaseException) and not isinstance(err, (ValueError, KeyError, FileNotFoundError, IndexError)):
            traceback.print_exception(err)  # unexpected: full trace on the server console only
        try:
            self.notify(title, msg, colour="red")
        except Exception:  # noqa: BLE001 - the tab may be gone
            pass

    def guarded(
        self, title: str, *, on_error: Callable[[Exception], None] | None = None
    ) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        """Decorator for UI callbacks: exceptions become a red notification titled ``title``
        (``on_error`` sees the exception first, e.g. to mark an edit as not saved)."""

        def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
            @functools.wraps(fn)
            def wrapper(*args: Any, **kwargs: Any) -> Any:
                try:
                    return fn(*args, **kwargs)
                except Exception as err:  # noqa: BLE001 - shown to the user, never as a traceback
                    if on_error is not None:
                        try:
                            on_error(err)
                        except Exception:  # noqa: BLE001 - the notification below must still be shown
                            traceback.print_exc()
                    self.notify_error(title, err)
                    return None

            return wrapper

        return deco

    def subscribe(self, topic: Topic, callback: Callable[[Event], None]) -> None:
        """Subscribe for the lifetime of this tab (unsubscribed on disconnect)."""
        self._unsubs.append(self.ctx.bus.subscribe(topic, callback))

    def close(self) -> None:
        with self._notify_cv:
            self._closed = True
            self._notify_cv.notify()
        for unsub in self._unsubs:
            unsub()
        handle = self.__dict__.get("_tab_tuning")
        if handle is not None:
            handle.close()
        try:
            self.ctx.release_unused()  # the session this tab had open, if no other tab has
        except Exception:  # noqa: BLE001
            traceback.print_exc()
        for p in self.panels:
            try:
                p.close()
            except Exception:  # noqa: BLE001
                traceback.print_exc()
