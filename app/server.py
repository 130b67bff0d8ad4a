"""The ``ctrack serve`` web server: a viser app in which each browser tab steps and annotates a session.

This module only wires things together: it opens the store and the start-up session, builds the
viser server, and for every tab a :class:`~app.web.context.ClientView` with the panels listed in
:data:`app.web.context.PANELS` (see that module for the extension point). It prints exactly one
line containing the URL once the server accepts connections — with ``--rerun``, a second one after
it, ``ctrack serve: rerun viewer at http://…``, for rerun's web viewer (:mod:`app.rerun_live`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import time
from types import ModuleType
from typing import TYPE_CHECKING

import viser

from app.web import sessions_ui, wsguard
from app.web.context import EXTENSION_MODULES, PANELS, AppContext, ClientView, ServeConfig
from sessions.store import Store

if TYPE_CHECKING:
    from app.rerun_live import LiveViewer


def extension_modules() -> list[ModuleType]:
    return [importlib.import_module(m) for m in EXTENSION_MODULES]


def add_extension_arguments(parser: argparse.ArgumentParser) -> None:
    for m in extension_modules():
        hook = getattr(m, "add_arguments", None)
        if hook is not None:
            hook(parser)


def startup_session(store: Store, config: ServeConfig) -> str:
    """``--sequence`` (a session on that folder), ``--session NAME``, or the bundled demo."""
    if config.sequence is not None:
        return sessions_ui.ensure_sequence_session(store, config.sequence, config.session)
    if config.session is not None:
        store.get_session(config.session)  # raises a clear StoreError if it does not exist
        return config.session
    return sessions_ui.ensure_demo(store)


def _build_tab(ctx: AppContext, client: viser.ClientHandle) -> ClientView:
    from app.web.panels import panel_events

    view = ClientView(ctx, client)
    gui = client.gui
    client.gui.configure_theme(dark_mode=False, show_logo=False, control_width="large")
    # Docked, so the canvas (and so the letterboxed frame) never sits under the panel.
    client.gui.main_panel.dock_right()
    specs = sorted(PANELS, key=lambda s: s.order)
    tab_order: list[str] = []
    for s in specs:
        if s.tab not in tab_order:
            tab_order.append(s.tab)
    with client.atomic():
        tabs = gui.add_tab_group()
        tab_handles = {name: tabs.add_tab(name) for name in tab_order}
        for spec in specs:
            with tab_handles[spec.tab]:
                try:
                    view.panels.append(spec.build(view))  # a notice instead, on a viewer's tab, unless viewer_safe
                except Exception as err:  # noqa: BLE001 - one broken panel must not take the tab down
                    view.notify_error(f"Panel {spec.name} failed", err)
    panel_events(view)

    @client.camera.on_update
    def _(cam: viser.CameraHandle) -> None:
        view.set_canvas(float(cam.image_width), float(cam.image_height))

    return view


class Server:
    """A running ``ctrack serve``: the viser server, the shared context, the tabs."""

    def __init__(self, config: ServeConfig, args: argparse.Namespace | None = None) -> None:
        self.config = config
        self.rerun: LiveViewer | None = None
        if getattr(args, "rerun", False):
            # Started first so the viewer comes up while the store and session open; imported only
            # here, so the default mode never loads rerun.
            from app.rerun_live import LiveViewer

            self.rerun = LiveViewer.from_args(config.host, args)
        try:
            self._start(args)
        except BaseException:
            self.stop()  # whatever had started: the rerun child, viser, the store
            raise

    def _start(self, args: argparse.Namespace | None) -> None:
        config = self.config
        wsguard.install()  # a malformed client message is one console line, not a traceback
        self.store = Store(config.home)
        # Runs left RUNNING by a killed server or CLI would otherwise show as in progress forever.
        self.orphaned_runs = self.store.fail_orphaned_runs()
        for run in self.orphaned_runs:
            print(f"ctrack serve: run {run.id} of session {run.session!r} was left running by a process "
                  "that ended; marked failed", file=sys.stderr, flush=True)
        self.ctx = AppContext(config, self.store)
        self.ctx.open_session(startup_session(self.store, config))
        modules = extension_modules()
        self.viser = self._create_viser(modules, args)
        for m in modules:
            hook = getattr(m, "on_server", None)
            if hook is not None:
                hook(self.ctx, self.viser)
        for m in modules:
            hook = getattr(m, "on_serve", None)  # the same, with serve's arguments (e.g. --live)
            if hook is not None:
                hook(self.ctx, self.viser, args)
        self.ctx.start_polling()
        if self.rerun is not None:
            self.rerun.attach(self.ctx)

        @self.viser.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            view = _build_tab(self.ctx, client)
            self.ctx.views[client.client_id] = view
            view.goto(0)

        @self.viser.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            view = self.ctx.views.pop(client.client_id, None)
            if view is not None:
                view.close()

    def _create_viser(self, modules: list[ModuleType], args: argparse.Namespace | None) -> viser.ViserServer:
        """An extension may build the server itself (e.g. with an access-token check at the handshake)."""
        for m in modules:
            hook = getattr(m, "create_server", None)
            if hook is not None:
                server = hook(self.config, args)
                if server is not None:
                    return server
        # viser prints its own URL banner on stdout; ours must be the only line with the URL.
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
            return viser.ViserServer(host=self.config.host, port=self.config.port, verbose=False)

    @property
    def url(self) -> str:
        host = self.config.host
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{shown}:{self.viser.get_port()}/"

    @property
    def rerun_url(self) -> str | None:
        """rerun's web viewer, opening the gRPC proxy the runs stream to (None without ``--rerun``)."""
        ends = self.rerun.endpoints if self.rerun is not None else None
        return ends.viewer_url if ends is not None else None

    def stop(self) -> None:
        if self.rerun is not None:
            self.rerun.stop()
        for part, close in (("ctx", "close"), ("viser", "stop"), ("store", "close")):
            if hasattr(self, part):
                # viser's thread prints "(viser) Server stopped" as it ends: not ours, after our exit line.
                with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
                    getattr(getattr(self, part), close)()


# After the first Ctrl+C or SIGTERM the server closes its threads, the store and viser; if that has not
# finished after this long (a thread stuck in a decoder, a hung socket), the process exits anyway.
SHUTDOWN_GRACE_S = 30.0


def _port_notice(config: ServeConfig, server: Server) -> str | None:
    """viser moves to the next free port when the one asked for is taken: say so, or a script waits on the
    wrong port."""
    got = server.viser.get_port()
    if config.port and got != config.port:
        return f"ctrack serve: port {config.port} is in use; serving on port {got} instead"
    return None


def _exit_line(server: Server) -> str:
    lat = server.ctx.latency
    if lat.samples or lat.play_s > 0:
        return f"ctrack serve: stopped; {lat.report()}"
    return "ctrack serve: stopped (no browser stepped or played a sequence, so no latency to report)"


def _on_stop_signals(stop: threading.Event) -> None:
    """The first Ctrl+C or SIGTERM asks for a clean stop; a second one exits at once. A SIGINT ignored by
    whoever started the process (a background job of a script) stays ignored, as for any program; SIGTERM
    always stops it."""
    received: list[int] = []

    def handler(signum: int, _frame: object) -> None:
        received.append(signum)
        if len(received) > 1:
            os.write(2, b"ctrack serve: second signal, exiting now\n")
            os._exit(128 + signum)
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, handler)


def _exit_after(seconds: float) -> None:
    """A daemon timer that ends the process if the clean stop takes longer than ``seconds``."""
    def watchdog() -> None:
        time.sleep(seconds)
        os.write(2, f"ctrack serve: the clean stop took over {seconds:g} s, exiting anyway\n".encode())
        os._exit(1)

    threading.Thread(target=watchdog, name="serve-shutdown-watchdog", daemon=True).start()


def serve(config: ServeConfig, args: argparse.Namespace | None = None, *, block: bool = True) -> Server:
    server = Server(config, args)
    stop = threading.Event()
    if block and threading.current_thread() is threading.main_thread():
        _on_stop_signals(stop)  # before the URL line: a script may signal as soon as it reads it
    url = getattr(args, "display_url", None) or server.url
    moved = _port_notice(config, server)
    if moved:
        print(moved, file=sys.stderr, flush=True)
    print(f"ctrack serve: session {server.ctx.session_name!r} at {url}  (data: {config.home})", flush=True)
    for problem in server.ctx.sequence_problems:
        print(f"ctrack serve: warning: sequence changed since session {server.ctx.session_name!r} was made: {problem}",
              file=sys.stderr, flush=True)
    if server.rerun_url is not None:
        # After the viser line, which scripts take as "the" URL; worded so it cannot be mistaken for it.
        print(f"ctrack serve: rerun viewer at {server.rerun_url}  (each completed run streams to it)", flush=True)
    if not block:
        return server
    try:
        # Short waits: a signal taken by another thread (the kernel may hand it to any) only sets a flag, which
        # the main thread acts on when it next runs; blocked in one long wait it would not, for up to the wait.
        while not stop.wait(0.25):
            pass
    except KeyboardInterrupt:  # no handler of ours (serve() called off the main thread)
        pass
    finally:
        _exit_after(SHUTDOWN_GRACE_S)
        print(_exit_line(server), file=sys.stderr, flush=True)
        server.stop()
        time.sleep(0.1)
    return server
