"""Who may do what in ``ctrack serve``: access tokens, the viewer role, presenter mode.

* ``--token`` / ``--viewer-token`` (both also from the environment): the viser server is built behind
  :mod:`app.auth`, which checks the token at the handshake and records each connection's role.
* A viewer's tab gets no editing panel at all: :meth:`PanelSpec.build <app.web.context.PanelSpec.build>`
  puts a notice in place of every panel not marked ``viewer_safe``; the viewer-safe panels (Tune,
  Feedback) build their widgets read-only and wrap each editing callback in :func:`for_editors`. So
  no server-side handler that edits runs for a viewer's connection; hiding widgets would not be
  enough, since a client can send any message.
* Presenter mode (on when a viewer token is configured): an editor's cursor move moves every
  viewer's cursor, an editor's zoom and pan show the same region in every viewer's tab, and the
  session an editor opens opens in every viewer's tab.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

from app import auth
from app.web.context import AppContext, ClientView, Event, Topic, ViewerNotice

F = TypeVar("F", bound=Callable[..., Any])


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
    # viser prints its own URL banner; the serve command's URL line must be the only one on the console.
    with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
        server = auth.create_server(config.host, config.port, policy, verbose=False)
    if args is not None:
        args.display_url = auth.url_with_token(config.host, server.get_port(), policy.token)
        # A wildcard bind: the other addresses of this machine too (the URL line names the first).
        for other in auth.reachable_addresses(config.host)[1:]:
            print(f"ctrack serve: also reachable at {auth.url_with_token(other, server.get_port(), policy.token)}",
                  file=sys.stderr, flush=True)
        if policy.viewer_token is not None:
            print(f"ctrack serve: viewers open {auth.url_with_token(config.host, server.get_port(), policy.viewer_token)}",
                  file=sys.stderr, flush=True)
    return server


def install(ctx: AppContext, server: Any) -> None:
    """Tell the context how to recognise a viewer's tab, and make viewers follow the presenters."""
    ctx.client_is_viewer = lambda client: auth.role_of_client(server, client) is auth.Role.VIEWER
    ctx.client_browser = lambda client: auth.browser_of_client(server, client)
    policy = auth.policy_of(server)
    ctx.presenter_mode = policy is not None and policy.viewer_token is not None

    follow_presenters(ctx)


def follow_presenters(ctx: AppContext) -> None:
    """Presenter mode: every viewer's tab shows what an editor's tab shows — its frame, its view of
    the frame (wheel zoom, pan, the M zoom) and its session. Does nothing while ``ctx.presenter_mode``
    is off."""

    def viewers_of(ev: Event) -> list[ClientView]:
        src = ev.view
        if src is None or not ctx.presenter_mode or src.is_viewer:
            return []
        return [v for v in list(ctx.views.values()) if v is not src and v.is_viewer]

    def same_view(src: ClientView, v: ClientView) -> bool:
        """Give ``v`` the region ``src`` shows, if both show one session (a region is in its frames' px);
        whether it changed."""
        if v.ctx.session_name != src.ctx.session_name or (v.free_view, v.zoom) == (src.free_view, src.zoom):
            return False
        v.free_view, v.zoom = src.free_view, src.zoom
        return True

    def follow(ev: Event) -> None:
        src = ev.view
        for v in viewers_of(ev):
            moved = same_view(src, v)  # a viewer that joined since the last zoom gets it with the next step
            if v.index != src.index:
                v.goto(src.index)
            elif moved:
                v.request_redraw()

    ctx.bus.subscribe(Topic.FRAME_CHANGED, follow)

    def follow_view(ev: Event) -> None:
        for v in viewers_of(ev):
            if same_view(ev.view, v):
                v.request_redraw()
                for p in v.panels:
                    if isinstance(p, ViewerNotice):  # names the region shown, as the presenter's status does
                        p.on_frame()

    ctx.bus.subscribe(Topic.VIEW_CHANGED, follow_view)

    def follow_session(ev: Event) -> None:
        # Presenter mode is the one place where one tab's session moves other tabs: the viewers'.
        for v in viewers_of(ev):
            if v.ctx.session_name != ev.data:
                v.ctx.open_session(ev.data)

    ctx.bus.subscribe(Topic.SESSION_CHANGED, follow_session)


def for_editors(view: ClientView, title: str | None = None) -> Callable[[F], F]:
    """Decorator for a UI callback that edits (runs a tracker, changes a parameter, moves the cursor):
    on a viewer's tab it does nothing.

    With ``title`` the callback is also :meth:`ClientView.guarded` under that title, and a viewer's
    attempt is answered with a "View only" notification; without, it is refused silently (for
    widgets whose value the server also sets, which viser echoes back as an update).
    """

    def deco(fn: F) -> F:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if view.is_viewer:
                if title is not None:
                    view.notify_error("View only", "viewers cannot change parameters or run trackers")
                return None
            return fn(*args, **kwargs)

        return view.guarded(title)(wrapper) if title is not None else wrapper  # type: ignore[return-value]

    return deco
