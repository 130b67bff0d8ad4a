"""One tab's handle on the tuning state of the session it has open (``view.ctx.tuning``): it follows the tab
from session to session, so a panel built once keeps listening to the right :class:`~app.tuning.state.TuningState`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from app.tuning.state import Listener, TuningEvent, TuningState, notify_all


class TabTuning:
    """One tab's handle on the tuning state of the session the tab has open (``view.ctx.tuning``).

    Attribute reads, writes and calls go to that session's :class:`TuningState`. Listeners registered
    here move with the tab: when it opens another session (:meth:`switched`), they are moved to the new
    session's state and get a ``SESSION`` event, so a panel built once keeps working on every session.
    """

    _OWN = ("_tab", "_listeners", "_bound", "_unbind")

    def __init__(self, tab: Any) -> None:
        object.__setattr__(self, "_tab", tab)
        object.__setattr__(self, "_listeners", [])
        object.__setattr__(self, "_bound", None)
        object.__setattr__(self, "_unbind", None)

    @staticmethod
    def of(tab: Any) -> TabTuning | None:
        """The handle of ``tab`` (a :class:`~app.web.context.TabContext`); None without tuning."""
        if tab.tuning_state() is None:
            return None
        view = tab._view
        handle = view.__dict__.get("_tab_tuning")
        if handle is None:
            handle = TabTuning(tab)
            view.__dict__["_tab_tuning"] = handle
        return handle

    @property
    def target(self) -> TuningState:
        st = self._tab.tuning_state()
        if st is None:
            raise RuntimeError("no tuning state for this tab's session")
        return st

    def __getattr__(self, name: str) -> Any:
        return getattr(self.target, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.target, name, value)

    def _forward(self, kind: TuningEvent) -> None:
        notify_all(self._listeners, kind)

    def _bind(self) -> bool:
        """Listen to the tab's session's state (once); True if that changed the state listened to."""
        target = self.target
        if self._bound is target:
            return False
        if self._unbind is not None:
            self._unbind()
        object.__setattr__(self, "_bound", target)
        object.__setattr__(self, "_unbind", target.listen(self._forward))
        return True

    def listen(self, cb: Listener) -> Callable[[], None]:
        self._listeners.append(cb)
        self._bind()

        def unlisten() -> None:
            if cb in self._listeners:
                self._listeners.remove(cb)
            if not self._listeners and self._unbind is not None:
                self._unbind()
                object.__setattr__(self, "_bound", None)
                object.__setattr__(self, "_unbind", None)

        return unlisten

    def switched(self) -> None:
        """The tab opened another session: listen to its state, and tell the panels."""
        if self._listeners and self._bind():
            self._forward(TuningEvent.SESSION)

    def close(self) -> None:
        """The tab is gone: stop listening."""
        self._listeners.clear()
        if self._unbind is not None:
            self._unbind()
