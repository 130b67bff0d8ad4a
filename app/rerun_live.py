"""``ctrack serve --rerun``: rerun's bundled web viewer beside the viser UI, fed every completed run.

Two parts:

* :class:`ViewerProcess` — the ``rerun`` CLI from the rerun-sdk wheel, run as a child process with
  ``--serve-web``: it serves the web viewer (HTML + the 43 MB wasm, embedded in the binary, works
  offline) on one port and a gRPC proxy on another. The SDK's in-process ``rr.serve_grpc`` /
  ``rr.serve_web_viewer`` were not used because in 0.41 both bind **0.0.0.0** with no way to
  choose the interface (measured with ``ss -ltn``), and the web viewer's actual port is not
  reported when asked for port 0; the CLI takes ``--bind``. rerun has no access control at all,
  so its servers only ever bind a loopback address (:func:`rerun_host`); a remote audience reaches
  them through an SSH tunnel (docs/remote-demo.md).
* :class:`RunStreamer` — listens for ``RUN_UPDATED`` on the app's event bus (published by the
  tuning extension) and, for every run that completed, logs it as its own recording (id
  ``<session>-run<N>``) to the viewer's gRPC proxy with :func:`app.rerun_export.log_run` — the
  same content as an exported .rrd. The proxy buffers what it receives, so a viewer opened later
  still gets every run (rerun drops the oldest data past its 1 GiB server memory limit).

Nothing here imports rerun at module level: ``ctrack serve`` without ``--rerun`` never loads it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import quote

from app.auth import AuthError, is_loopback

if TYPE_CHECKING:
    from app.tuning.state import RunView
    from app.web.context import AppContext, Event

DEFAULT_WEB_PORT = 9090  # rerun's own defaults, so `rerun --connect` finds the proxy unprompted
DEFAULT_GRPC_PORT = 9876

# The two lines of the CLI's log that say its servers accept connections (rerun 0.41 wording).
_GRPC_LINE = re.compile(r"Listening for gRPC connections on (\S+):(\d+)")
_WEB_LINE = re.compile(r"Hosting a web-viewer at http://(\S+):(\d+)")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_LOG_PREFIX = re.compile(r"^\d{4}-\d\d-\d\dT\S+Z\s+")  # the timestamp: the server log has its own context
# Only the two readiness lines at info level; warnings and errors from every crate.
_RUST_LOG = "warn,re_grpc_server=info,re_sdk::web_viewer=info"


class RerunViewerError(ValueError):
    """The rerun viewer could not be started (port taken, binary missing, ...): the user can fix it."""


def rerun_host(host: str, override: str | None) -> str:
    """The interface rerun's servers bind: ``--rerun-host``, else ``--host``; refused unless loopback.

    Raises:
        AuthError: the chosen interface is reachable from other machines.
    """
    chosen = override or host
    if not is_loopback(chosen):
        if override:
            raise AuthError(f"--rerun-host {chosen}: rerun's web viewer and gRPC server have no access control, "
                            "so they only bind a loopback address; use --rerun-host 127.0.0.1 and an SSH tunnel "
                            "(docs/remote-demo.md)")
        raise AuthError(f"--rerun with --host {host}: rerun's web viewer and gRPC server have no access control "
                        "and would be reachable by anyone on that network; pass --rerun-host 127.0.0.1 and let "
                        "the audience use an SSH tunnel (docs/remote-demo.md)")
    # The CLI's --bind takes an IP address, not a name.
    return "127.0.0.1" if chosen == "localhost" else chosen


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


@dataclass(frozen=True)
class Endpoints:
    """Where a running viewer listens."""

    host: str
    web_port: int
    grpc_port: int

    @property
    def grpc_url(self) -> str:
        """What an SDK (this process, ``rerun --connect``) connects to."""
        return f"rerun+http://{_url_host(self.host)}:{self.grpc_port}/proxy"

    @property
    def viewer_url(self) -> str:
        """The web viewer, told (``?url=``) to open the gRPC proxy: the browser connects to both ports."""
        return f"http://{_url_host(self.host)}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"


def cli_binary() -> Path:
    """The ``rerun`` executable shipped in the rerun-sdk wheel (package ``rerun_cli``)."""
    import rerun_cli

    path = Path(rerun_cli.__file__).parent / "rerun"
    if not path.is_file():
        raise RerunViewerError(f"{path}: rerun CLI binary not found (is rerun-sdk installed completely?)")
    return path


def _die_with_parent() -> None:
    # Runs in the child between fork and exec: if ctrack is killed (SIGKILL, crash), the kernel
    # sends the viewer SIGTERM instead of leaving it holding the ports. Linux-only (prctl), and
    # tied to the thread that started the child — Server is built on the main thread.
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class ViewerProcess:
    """The rerun CLI serving its web viewer and a gRPC proxy on ``host`` (0 = any free port).

    The process starts in the constructor; :meth:`wait_ready` blocks until both servers accept
    connections, so the caller can do other start-up work in between.
    """

    def __init__(self, host: str, web_port: int, grpc_port: int) -> None:
        if web_port and web_port == grpc_port:
            raise RerunViewerError(f"--rerun-port and --rerun-grpc-port are both {web_port}: they need two ports")
        self.host = host
        self.asked = f"--rerun-port {web_port}, --rerun-grpc-port {grpc_port}"
        cmd = [str(cli_binary()), "--serve-web", "--bind", host, "--port", str(grpc_port),
               "--web-viewer-port", str(web_port)]
        env = dict(os.environ, RUST_LOG=_RUST_LOG)
        # stdout is folded into the reader pipe: nothing of the child's may reach ctrack's stdout,
        # whose URL line scripts parse.
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, env=env, preexec_fn=_die_with_parent if sys.platform == "linux" else None)
        self._grpc: int | None = None
        self._web: int | None = None
        self._tail: list[str] = []
        self._ready = threading.Event()
        self._eof = False
        self._reader = threading.Thread(target=self._read, name="rerun-viewer-log", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = _LOG_PREFIX.sub("", _ANSI.sub("", raw).rstrip())
            if not line:
                continue
            if (m := _GRPC_LINE.search(line)) is not None:
                self._grpc = int(m.group(2))
            elif (m := _WEB_LINE.search(line)) is not None:
                self._web = int(m.group(2))
            else:
                # Warnings, errors and rerun's first-run analytics notice go to the server log.
                self._tail = (self._tail + [line])[-20:]
                print(f"rerun: {line}", file=sys.stderr, flush=True)
            if self._grpc is not None and self._web is not None:
                self._ready.set()
        self._eof = True
        self._ready.set()  # EOF: the process is ending; wait_ready reports why

    def wait_ready(self, timeout_s: float = 20.0) -> Endpoints:
        self._ready.wait(timeout_s)
        if self._grpc is None or self._web is None:
            code = self.proc.poll()
            if code is None and self._eof:  # its output ended: it is exiting, get its exit code
                with contextlib.suppress(subprocess.TimeoutExpired):
                    code = self.proc.wait(5.0)
            self.stop()
            why = f"exited with code {code}" if code is not None else f"not ready after {timeout_s:.0f} s"
            detail = "; ".join(self._tail[-3:]) or "no output"
            raise RerunViewerError(f"rerun viewer on {self.host} ({self.asked}) {why}: {detail}")
        ends = Endpoints(self.host, self._web, self._grpc)
        for port in (ends.web_port, ends.grpc_port):
            # The log line is written once the socket is bound; confirm it accepts before the URL is printed.
            with socket.create_connection((self.host, port), timeout=5.0):
                pass
        return ends

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=1.0)


@dataclass(frozen=True)
class StreamedRun:
    """One run delivered to the viewer's proxy."""

    recording_id: str
    frames: int
    feedback_frames: int
    seconds: float  # logging and flushing it (JPEG compression included the first time per frame)


class RunStreamer:
    """Sends every completed tuning run to the viewer, one recording per run, from its own thread.

    A run arrives on the bus while the UI is being updated, so the bus callback only queues it.
    Sending 600 frames takes ~0.1 s (~0.6 s the first time, which JPEG-compresses the frames), and
    the sender pauses whenever the tracker has work. If runs complete faster than they are sent,
    the queue keeps the newest: the runs overtaken meanwhile are skipped, each recording in the
    viewer is a whole run, and the last one is the current run.
    """

    def __init__(self, ctx: AppContext, grpc_url: str, *, jpeg_quality: int = 80) -> None:
        import rerun  # noqa: F401 - imported here, on the caller's thread, not first inside the worker

        from app.web.context import Topic

        self.ctx = ctx
        self.grpc_url = grpc_url
        self.jpeg_quality = jpeg_quality
        self.streamed: list[StreamedRun] = []
        self.errors: list[str] = []
        self._lock = threading.Lock()
        self._wake = threading.Event()  # something queued, or closing
        self._idle = threading.Event()  # nothing queued and nothing being sent
        self._idle.set()
        self._pending: tuple[RunView, Any, Any] | None = None  # (run, its manager, its session's tuning state)
        self._closed = False
        self._last_run: Any = None  # the Run object last queued: the bus reports a finished run more than once
        self._images: tuple[Any, Any] | None = None  # (frame list it was built for, JpegFrames)
        self._unsubscribe = ctx.bus.subscribe(Topic.RUN_UPDATED, self._on_run_updated)
        self._thread = threading.Thread(target=self._work, name="rerun-stream", daemon=True)
        self._thread.start()

    def _on_run_updated(self, event: Event) -> None:
        # The tuning state whose run changed (each open session has its own); the server's current
        # one when a publisher did not say.
        state = event.data if hasattr(event.data, "manager") else self.ctx.tuning
        view = state.current if state is not None else None
        manager = state.manager if state is not None else None
        if view is None or manager is None or not view.done or not view.records:
            return
        with self._lock:
            if view.run is self._last_run:
                return
            self._last_run = view.run
            self._pending = (view, manager, state)
            self._idle.clear()
            self._wake.set()

    def _work(self) -> None:
        while True:
            self._wake.wait()
            with self._lock:
                self._wake.clear()
                item, self._pending = self._pending, None
            if self._closed:
                return
            if item is not None:
                try:
                    self.streamed.append(self._send(*item))
                except Exception as err:  # noqa: BLE001 - a failed send must not stop later runs
                    msg = f"ctrack serve: run not sent to the rerun viewer: {err}"
                    self.errors.append(msg)
                    print(msg, file=sys.stderr, flush=True)
            with self._lock:
                if self._pending is None:  # else a newer run came in meanwhile: the next loop takes it
                    self._idle.set()

    def _frames_for(self, manager: Any) -> Any:
        """The JPEG cache of the manager's sequence (rebuilt when the session, hence the frames, change)."""
        from app.rerun_export import JpegFrames

        frames = manager.cache.load()
        if self._images is None or self._images[0] is not frames:
            self._images = (frames, JpegFrames(lambda i: frames[i], self.jpeg_quality))
        return self._images[1]

    def recording_id(self, view: RunView, manager: Any, session: str | None = None) -> str:
        """``<session>-run<N>``, N the run's id in the session store (its generation if not stored)."""
        run = view.run
        number = run.store_id if run.store_id is not None else run.generation
        return f"{session or self.ctx.session_name or manager.seq.name}-run{number}"

    def _send(self, view: RunView, manager: Any, state: Any = None) -> StreamedRun:
        import rerun as rr

        from app.rerun_export import APP_ID, blueprint, log_run

        t0 = time.perf_counter()
        req = view.run.request
        session = getattr(getattr(state, "ctx", None), "session_name", None)
        rid = self.recording_id(view, manager, session)
        rec = rr.RecordingStream(APP_ID, recording_id=rid)
        rec.connect_grpc(self.grpc_url, default_blueprint=blueprint())
        try:
            rec.send_recording_name(f"{view.label} ({rid})")
            n_fb = log_run(rec, manager.seq, list(view.records), tracker=req.tracker, params=req.params,
                           metrics=view.score.score.summary() if view.score is not None else None,
                           iou=view.score.iou if view.score is not None else None,
                           images=self._frames_for(manager), where=f"rerun viewer {self.grpc_url}",
                           before_frame=lambda: self._yield_to_tracker(manager, state))
            rec.flush()
        finally:
            rec.disconnect()
        return StreamedRun(rid, len(view.records), n_fb, time.perf_counter() - t0)

    def _yield_to_tracker(self, manager: Any, state: Any = None) -> None:
        """Pause while a run is queued or tracking: the person at the sliders waits for that run,
        the audience can wait for this one (both compete for the same two cores and the GIL)."""
        state = state if state is not None else self.ctx.tuning
        # A manager replaced by a session change may report busy forever (a request queued when it
        # closed): only the live one is waited for.
        while not self._closed and manager.busy and state is not None and state.manager is manager:
            time.sleep(0.02)

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until nothing is queued or being sent (tests). True if idle in time."""
        return self._idle.wait(timeout_s)

    def close(self) -> None:
        self._unsubscribe()
        self._closed = True
        self._wake.set()
        self._thread.join(timeout=10.0)


class LiveViewer:
    """``--rerun`` as a whole: the viewer process, then (once the app exists) the run streamer."""

    def __init__(self, host: str, web_port: int, grpc_port: int) -> None:
        self.process = ViewerProcess(host, web_port, grpc_port)
        self.endpoints: Endpoints | None = None
        self.streamer: RunStreamer | None = None

    @classmethod
    def from_args(cls, host: str, args: Any) -> LiveViewer:
        """From ``serve``'s ``--rerun-host/--rerun-port/--rerun-grpc-port`` (None = default); the host
        is checked (:func:`rerun_host`) before anything binds."""
        bind = rerun_host(host, getattr(args, "rerun_host", None))
        web = getattr(args, "rerun_port", None)
        grpc = getattr(args, "rerun_grpc_port", None)
        return cls(bind, DEFAULT_WEB_PORT if web is None else web, DEFAULT_GRPC_PORT if grpc is None else grpc)

    def attach(self, ctx: AppContext, timeout_s: float = 20.0) -> Endpoints:
        """Wait for the viewer, then stream the app's completed runs to it."""
        self.endpoints = self.process.wait_ready(timeout_s)
        self.streamer = RunStreamer(ctx, self.endpoints.grpc_url)
        return self.endpoints

    def stop(self) -> None:
        if self.streamer is not None:
            self.streamer.close()
        self.process.stop()
