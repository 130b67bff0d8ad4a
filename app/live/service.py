"""The live stream behind ``ctrack serve --live SOURCE``: the :class:`~app.live.run.LiveTracker` loop run
on a thread, started and stopped on request, with recordings that become store sessions.

Nothing here knows viser: the web tool's Live tab (:mod:`app.web.live_panel`) gets each frame through
``on_frame`` (called on the loop's thread, so it must only hand the frame over) and reads
:meth:`LiveService.status` for its status lines. A recording goes to ``RECORDINGS/<name>/`` in the
Princeton layout ``ctrack record`` writes, and when it ends — stopped, or the source ended or failed
while recording — it is registered as session ``<name>`` (:func:`register_recording`), so the other tabs
can annotate it. What was recorded is kept whatever ended it.

**Floor calibration** (:meth:`LiveService.set_floor`, e.g. four floor points clicked in the Live tab with
their floor coordinates typed in): the homography applies to the running loop at once (each tracked
frame's ``floor_m``, in the status and the guide messages), is saved to ``floor_file`` (``serve
--live-floor`` loads such a file), and each recording saved while one is set gets it as its session's
calibration (:func:`sessions.floor.session_calibration_path`).
"""

from __future__ import annotations

import re
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.live.guide import GuideMessage, GuideSink
from app.live.recorder import RecordingProgress
from app.live.run import WAITING, LiveStatus, LiveTracker, row_of, state_of
from sessions.errors import DatasetError
from sessions.floor import FloorCalibration, save_calibration, session_calibration_path
from sessions.sources import CapturedFrame, RecordingSummary, Source, SourceError
from sessions.sources.base import CameraIntrinsics
from tracker.types import BoxXYWH, StepResult

if TYPE_CHECKING:
    from sessions.store import Store


@dataclass(frozen=True)
class LiveFrame:
    """One frame the loop took, with what the tracker made of it (box None, state WAITING before a box)."""

    frame: CapturedFrame
    box: BoxXYWH | None
    state: str
    row: int | None
    floor_m: tuple[float, float] | None = None
    """The box centre on the floor calibration's coordinates (m), None without a box or calibration."""
    xyz_m: tuple[float, float, float] | None = None
    """The target's camera-frame XYZ (m) from depth and intrinsics, or None."""


@dataclass(frozen=True)
class SavedRecording:
    session: str
    path: Path
    frames: int
    summary: RecordingSummary

    def line(self) -> str:
        return f"session {self.session!r}: {self.frames} frame(s) in {self.path}"


@dataclass(frozen=True)
class ServiceStatus:
    uri: str
    phase: str
    """"starting", "streaming", "ended" (a replay reached its end), "stopped" (Stop), or "failed"."""
    live: LiveStatus | None
    recording: RecordingProgress | None
    saved: SavedRecording | None
    """The recording saved last."""
    error: str | None
    """One line: why the stream or the last recording ended early (no device, unplugged, disk full)."""
    floor: FloorCalibration | None = None
    """The floor calibration in use (None: floor positions are not known)."""


def recording_name(store: Store, stamp: float | None = None, folder: Path | None = None) -> str:
    """``live-YYYYmmdd-HHMMSS`` (local time), with ``-2``, ``-3`` ... if a session, or a folder in ``folder``,
    has it already."""
    base = time.strftime("live-%Y%m%d-%H%M%S", time.localtime(stamp))
    taken = {s.name for s in store.list_sessions()}
    name, k = base, 1
    while name in taken or (folder is not None and (folder / name).exists()):
        k += 1
        name = f"{base}-{k}"
    return name


def register_recording(store: Store, path: Path, name: str) -> str:
    """Make the recording in ``path`` (PTB layout) session ``name``, read in place as any sequence folder."""
    store.create_session(name, path, author="ctrack serve --live")
    return name


_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


class LiveService:
    """One source, streamed through one tracker; see the module docstring.

    Args:
        open_source: makes the (unopened) source of ``uri``; called at each start, so Start after the end of
            a replay plays it again and Start after an unplugged device tries the device again.
        recordings: folder the recordings go in (one sub-folder each).
        on_frame: gets every frame the loop takes, on the loop's thread.
        on_change: called (from any thread) when the phase, the recording or an error changes.
        guides: sinks every tracked frame's guide message goes to (``ctrack live --guide``); the caller
            opens and closes them, and they outlive each Start/Stop.
        floor: floor calibration for the messages' ``floor_m``.
        floor_file: where :meth:`set_floor` saves the calibration (None: not saved, only used and given
            to the recordings).
    """

    def __init__(self, uri: str, open_source: Callable[[str], Source], tracker_name: str, params: Any, *,
                 store: Store, recordings: Path, seed: int = 0,
                 on_frame: Callable[[LiveFrame], None] | None = None,
                 on_change: Callable[[], None] | None = None, guides: list[GuideSink] | None = None,
                 floor: FloorCalibration | None = None, floor_file: Path | None = None) -> None:
        self.uri = uri
        self._open_source = open_source
        self.tracker_name = tracker_name
        self.params = params
        self.seed = seed
        self.store = store
        self.recordings = recordings
        self.on_frame = on_frame
        self.on_change = on_change
        self.guides = list(guides or [])
        self.floor = floor
        self.floor_file = floor_file
        self._lock = threading.RLock()
        self._live: LiveTracker | None = None
        self._thread: threading.Thread | None = None
        self._phase = "stopped"
        self._error: str | None = None
        self._saved: SavedRecording | None = None
        self._last_status: LiveStatus | None = None  # the stream's last state, shown once it has ended
        self._names: dict[Path, str] = {}  # recording folder -> the session it becomes
        self._registered: set[Path] = set()
        self._warm = True  # the first run pays the tracker's one-off costs before the camera starts

    # -- the stream -----------------------------------------------------------------------------------
    def start(self) -> None:
        """Start streaming (a no-op while it streams). A source that cannot start sets ``error``."""
        with self._lock:
            if self._thread is not None and self._thread.is_alive():
                return
            self._phase, self._error = "starting", None
            self._thread = threading.Thread(target=self._run, name=f"live {self.uri}", daemon=True)
            self._thread.start()
        self._changed()

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop streaming; a recording under way is finished and saved first."""
        with self._lock:
            live, thread = self._live, self._thread
            if thread is not None and thread.is_alive():
                self._phase = "stopped"
        if live is not None:
            live.stop()
        if thread is not None:
            thread.join(timeout_s)

    @property
    def running(self) -> bool:
        with self._lock:
            return self._thread is not None and self._thread.is_alive()

    def init_box(self, box: BoxXYWH, on: CapturedFrame | None = None) -> None:
        """Start, or restart, tracking ``box``, drawn on frame ``on`` (see :meth:`LiveTracker.reinit`)."""
        with self._lock:
            live = self._live
        if live is None:
            raise ValueError("the stream is not running: press Start first")
        live.reinit(box, on)

    def _run(self) -> None:
        try:
            source = self._open_source(self.uri)
            live = LiveTracker(source, self.tracker_name, self.params, None, seed=self.seed, recordable=True,
                               on_result=self._on_result, keep_history=False, warm=self._warm,
                               guides=self.guides, floor=self.floor)
            self._warm = False
            with self._lock:
                if self._phase == "stopped":  # Stop came while the tracker warmed up
                    assert live.recorder is not None
                    live.recorder.sub.close()  # its writer thread ends
                    return
                self._live = live
                self._phase = "streaming"
            self._changed()
            summary = live.run()
            with self._lock:
                if self._phase != "stopped":
                    self._phase = "failed" if summary.error else "ended"
                self._error = summary.error
        except (SourceError, DatasetError, OSError, ValueError) as err:
            with self._lock:
                self._phase, self._error = "failed", f"{self.uri}: {err}" if self.uri not in str(err) else str(err)
        except Exception as err:  # noqa: BLE001 - shown in the tab as one line; the trace on the console
            traceback.print_exc()
            with self._lock:
                self._phase, self._error = "failed", f"{self.uri}: {type(err).__name__}: {err}"
        finally:
            with self._lock:
                live, self._live = self._live, None
                if live is not None:
                    self._last_status = live.status()
            if live is not None and live.recorder is not None and live.recorder.last is not None:
                self._save(live.recorder.last)  # a recording the end of the stream finished
            self._changed()

    def _on_result(self, frame: CapturedFrame, result: StepResult | None, msg: GuideMessage | None) -> None:
        if self.on_frame is None:
            return
        if result is None:
            self.on_frame(LiveFrame(frame, None, WAITING, None))
        else:
            floor_m, xyz_m = (msg.floor_m, msg.xyz_m) if msg is not None else (None, None)
            self.on_frame(LiveFrame(frame, result.box_xywh, state_of(result), row_of(result), floor_m, xyz_m))

    # -- floor calibration ----------------------------------------------------------------------------
    def intrinsics(self) -> CameraIntrinsics | None:
        """The running source's colour intrinsics (None: not streaming, or the source has none)."""
        with self._lock:
            live = self._live
        return live.source.intrinsics if live is not None else None

    def set_floor(self, floor: FloorCalibration | None) -> Path | None:
        """Use ``floor`` from the next frame on (None: no floor positions); saved to ``floor_file``
        (returned), and given to every recording saved from now on."""
        with self._lock:
            self.floor = floor
            live = self._live
        if live is not None:
            live.floor = floor  # read once per tracked frame by the loop's thread
        saved = None
        if floor is not None and self.floor_file is not None:
            saved = save_calibration(floor, self.floor_file)
        self._changed()
        return saved

    # -- recording ------------------------------------------------------------------------------------
    def start_recording(self, name: str | None = None) -> Path:
        """Record from now on into ``RECORDINGS/<name>/`` (default name: :func:`recording_name`)."""
        with self._lock:
            live = self._live
            if live is None:
                raise ValueError("the stream is not running: press Start first")
            if live.recorder is not None and live.recorder.recording:
                raise ValueError("already recording (Stop recording first)")
            name = (name or "").strip() or recording_name(self.store, folder=self.recordings)
            if not _NAME.match(name):
                raise ValueError(f"recording name {name!r}: letters, digits, '.', '_' and '-' only, at most 64")
            if name in {s.name for s in self.store.list_sessions()}:
                raise ValueError(f"recording name {name!r}: a session of that name exists")
            out = self.recordings / name
            if out.exists():
                raise ValueError(f"{out}: exists already (choose another name)")
            live.start_recording(out)
            self._names[out] = name
        self._changed()
        return out

    def stop_recording(self) -> SavedRecording | None:
        """End the recording and register it as a session; None if nothing was being recorded."""
        with self._lock:
            live = self._live
        summary = live.stop_recording() if live is not None else None
        saved = self._save(summary) if summary is not None else None
        self._changed()
        return saved

    def _save(self, summary: RecordingSummary) -> SavedRecording | None:
        with self._lock:
            if summary.path in self._registered:
                return self._saved if self._saved is not None and self._saved.path == summary.path else None
            self._registered.add(summary.path)
            name = self._names.get(summary.path, summary.path.name)
        if summary.written == 0:
            with self._lock:
                self._error = f"{summary.path}: no frame was recorded (nothing to save)"
            return None
        try:
            register_recording(self.store, summary.path, name)
            with self._lock:
                floor = self.floor
            if floor is not None:  # the recording's own calibration, as `ctrack floor --session` keeps one
                save_calibration(floor, session_calibration_path(self.store.home, name))
        except Exception as err:  # noqa: BLE001 - the folder stays; the tab says why it is not a session
            with self._lock:
                self._error = f"{summary.path}: recorded, but not registered as a session ({err})"
            return None
        saved = SavedRecording(name, summary.path, summary.written, summary)
        with self._lock:
            self._saved = saved
            if summary.error:
                self._error = summary.error
        return saved

    # -- status ---------------------------------------------------------------------------------------
    def status(self) -> ServiceStatus:
        with self._lock:
            live, phase, saved, error = self._live, self._phase, self._saved, self._error
        rec = live.recorder.progress() if live is not None and live.recorder is not None else None
        return ServiceStatus(self.uri, phase, live.status() if live is not None else self._last_status, rec, saved,
                             error, self.floor)

    def _changed(self) -> None:
        if self.on_change is not None:
            try:
                self.on_change()
            except Exception:  # noqa: BLE001 - a failing listener must not end the stream
                traceback.print_exc()

    def close(self) -> None:
        self.stop()
