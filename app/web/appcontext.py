"""The server's and a tab's state behind the web tool (:mod:`app.web.context` is the extension point):
:class:`ServeConfig`, one :class:`SessionState` per open session, the server's :class:`AppContext` and a tab's
:class:`TabContext` (``view.ctx``)."""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.running import FrameCache
from app.web.events import Event, EventBus, LatencyStats, Topic
from app.web.framecache import DisplayCache, enhance_function
from app.web.zipimport import DEFAULT_MAX_UPLOAD_MB
from sessions.annotator import Annotator
from sessions.frames import Sequence

if TYPE_CHECKING:
    import viser

    from app.tuning.state import TuningState
    from app.web.view import ClientView, OverlayLayer
    from sessions.store import Store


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
        from app.tuning.tab_tuning import TabTuning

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
