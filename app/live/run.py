"""Live tracking: a source's frames through a registered tracker as they arrive, each result streamed out.

The tracker never falls behind the camera: it reads a mailbox subscription of the capture (only the
newest frame is kept), so after a slow step it takes the newest frame and the frames it never saw are
counted as skipped. A recording (``record_dir``) is a separate FIFO subscription with its own writer
thread, so it keeps every frame the disk can take whatever the tracker does. Per frame: the tracker's
result, the target's camera XYZ and floor position (:func:`sessions.floor.locate`), and a
:class:`~app.live.guide.GuideMessage` to each sink. Once a second ``on_status`` gets a
:class:`LiveStatus` (the CLI prints it as one line).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.live.guide import GuideMessage, GuideSink
from app.live.recorder import LiveRecorder
from sessions.floor import FloorCalibration, locate
from sessions.sources import Capture, CapturedFrame, RecordingSummary, Source, SourceError
from sessions.sources.record import PTBWriter
from tracker import registry
from tracker.types import BoxXYWH, FrameRecord, StepResult


def warm_up(tracker_name: str, params: Any, seed: int) -> None:
    """Run a throwaway tracker over two small random frames, so that the one-off costs of a first run
    (loading numba's compiled kernels, first allocations: 1.4 s for rgbd here against 30 ms afterwards)
    are paid before the camera starts, not on its first frame."""
    rng = np.random.default_rng(0)
    colour = rng.integers(0, 256, (96, 128, 3), dtype=np.uint8)
    depth = np.full((96, 128), 1.5, np.float32)
    tracker = registry.create(tracker_name, params, seed=seed)
    tracker.init(colour, depth, BoxXYWH(48.0, 32.0, 24.0, 24.0))
    tracker.step(colour, depth)


def state_of(result: StepResult) -> str:
    """The guide state of a result: rgbd's feedback mode where the tracker has one, else tracking/absent."""
    mode = getattr(result.detail, "mode", None)
    value = getattr(mode, "value", None)
    if isinstance(value, str):
        return value
    return "tracking" if result.box_xywh is not None else "absent"


def row_of(result: StepResult) -> int | None:
    """Table 1's row that fired on this frame (rgbd), else None."""
    row = getattr(result.detail, "row_id", None)
    return row if isinstance(row, int) else None


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


@dataclass(frozen=True)
class LiveStatus:
    frame: int
    tracked: int
    fps: float
    """Frames tracked per second over the last interval."""
    state: str
    row: int | None
    latency_ms: float
    """Median frame-to-message latency over the last interval."""
    latency_max_ms: float
    skipped: int
    """Frames the tracker never saw (it was busy when they came), since the start."""
    source_dropped: int
    recorded: int | None
    record_dropped: int | None

    def line(self) -> str:
        state = self.state if self.row is None else f"{self.state} (row {self.row})"
        rec = "" if self.recorded is None else f" | recorded {self.recorded} (dropped {self.record_dropped})"
        return (f"live: frame {self.frame} | {self.fps:5.1f} fps | {state} | latency {self.latency_ms:.1f} ms "
                f"(max {self.latency_max_ms:.1f}) | skipped {self.skipped} | source dropped {self.source_dropped}{rec}")


@dataclass
class LiveSummary:
    records: list[FrameRecord] = field(default_factory=list)
    """One per tracked frame; ``index`` is the source's frame id."""
    messages: list[GuideMessage] = field(default_factory=list)
    latencies_ms: list[float] = field(default_factory=list)
    frames_from_source: int = 0
    skipped: int = 0
    source_dropped: int = 0
    error: str | None = None
    recording: RecordingSummary | None = None
    wall_s: float = 0.0
    tracked: int = 0
    """Frames tracked (``records`` holds them, unless the run kept no history)."""

    @property
    def fps(self) -> float:
        return self.tracked / self.wall_s if self.wall_s > 0 else 0.0

    def line(self) -> str:
        lat = (f"latency p50 {percentile(self.latencies_ms, 50):.1f} ms, p99 {percentile(self.latencies_ms, 99):.1f} ms"
               if self.latencies_ms else "no frame tracked")
        return (f"live: tracked {self.tracked} of {self.frames_from_source} frame(s) at {self.fps:.1f} fps "
                f"({self.skipped} skipped while the tracker was busy, {self.source_dropped} dropped by the source); "
                f"{lat}")


#: The state shown before the tracker has a target (no ``--init`` box and none drawn yet).
WAITING = "waiting for a box"


class LiveTracker:
    """One live session: ``run()`` tracks until the source ends or fails, ``frames`` is reached or ``stop()``.

    The one live loop: ``ctrack live`` runs it with a box from ``--init``; ``ctrack serve --live`` runs it
    without one (frames pass through untracked until a box is drawn), calls :meth:`reinit` when a box is
    drawn and :meth:`start_recording` / :meth:`stop_recording` from the browser, and reads :meth:`status`.

    Args:
        init_box: the target in the first frame; None: untracked until :meth:`reinit`.
        guides: sinks every message goes to (UDP, WebSocket, or anything with ``send``/``close``).
        floor: calibration mapping boxes to floor coordinates (None: ``floor_m`` is null).
        record_dir: also record every frame there (PTB layout), dropping only what the disk cannot take.
        recordable: keep a recording subscription so that :meth:`start_recording` can be called while it runs.
        on_result: called on the loop's thread with every frame it takes, its result and message (both None
            while there is no target); keep it short, the next step waits for it.
        keep_history: keep every record and message in ``summary`` (off for a stream that runs for hours).
        warm: run :func:`warm_up` first (off only where a process has run this tracker already).
        lockstep: read the source on the tracking thread, one frame per step, none skipped (for a replay
            that is not paced: an offline run of the live pipeline; a camera needs the capture thread).
    """

    def __init__(self, source: Source, tracker_name: str, params: Any, init_box: BoxXYWH | None, *, seed: int = 0,
                 frames: int | None = None, guides: list[GuideSink] | None = None,
                 floor: FloorCalibration | None = None, record_dir: Path | None = None, record_overwrite: bool = False,
                 recordable: bool = False,
                 on_status: Callable[[LiveStatus], None] | None = None, status_interval_s: float = 1.0,
                 on_result: Callable[[CapturedFrame, StepResult | None, GuideMessage | None], None] | None = None,
                 keep_history: bool = True, lockstep: bool = False, warm: bool = True) -> None:
        self.source = source
        if warm:
            warm_up(tracker_name, params, seed)
        self._make_tracker = lambda: registry.create(tracker_name, params, seed=seed)
        self.tracker = self._make_tracker()
        self.init_box = None if init_box is None else BoxXYWH(*init_box).validate("--init")
        self.guides = list(guides or [])
        self.floor = floor
        self.on_status = on_status
        self.on_result = on_result
        self.status_interval_s = status_interval_s
        self.keep_history = keep_history
        if lockstep and (record_dir is not None or recordable):
            raise ValueError("a lockstep run cannot record (record the replayed sequence itself)")
        self.lockstep = lockstep
        self.max_frames = frames
        self.capture = Capture(source, max_frames=frames)
        self._mailbox = self.capture.subscribe(latest_only=True)
        self._record_dir = record_dir
        self._record_overwrite = record_overwrite
        self.recorder: LiveRecorder | None = None
        if record_dir is not None:
            # --record DIR: a write error ends the run, as in ctrack record; the first frames wait for the writer.
            self.recorder = LiveRecorder(self.capture, on_write_error=lambda _err: self.capture.stop(), drain=False)
        elif recordable:
            self.recorder = LiveRecorder(self.capture)
        self.summary = LiveSummary()
        self._lock = threading.Lock()
        self._pending_box: BoxXYWH | None = self.init_box
        self._pending_on: CapturedFrame | None = None
        self._tracking = False
        self._last: tuple[int, str, int | None] = (-1, WAITING, None)  # frame id, state, row of the last step
        self._window: tuple[float, float, float, float] = (float("nan"),) * 4  # fps, p50, max latency, at

    def stop(self) -> None:
        self.capture.stop()

    def reinit(self, box: BoxXYWH, on: CapturedFrame | None = None) -> None:
        """(Re)start tracking ``box``; callable from any thread.

        ``on``: the frame the box was drawn on (the one on screen, a little older than the newest): the
        tracker is initialised there and steps straight on to the next frame the loop takes, so the box
        fits the target however far it moved meanwhile. None: initialised on the next frame itself.
        """
        box = BoxXYWH(*box).validate("box")
        with self._lock:
            self._pending_box, self._pending_on = box, on

    # -- recording while running ------------------------------------------------------------------------
    def _writer(self, out: Path, overwrite: bool) -> PTBWriter:
        return PTBWriter(out, self.source.intrinsics, source_uri=self.source.uri, source_info=self.source.info,
                         fmt=self.source.scheme, overwrite=overwrite)

    def start_recording(self, out: Path, *, overwrite: bool = False) -> None:
        """Record every frame from now on into ``out`` (a new PTB folder); needs ``recordable``."""
        if self.recorder is None:
            raise ValueError("this live run was started without recording (recordable=False)")
        if self.recorder.recording:
            raise ValueError("already recording")
        self.recorder.start(self._writer(out, overwrite))

    def stop_recording(self) -> RecordingSummary | None:
        """End the recording under way (frames.json final); None if none was."""
        return None if self.recorder is None else self.recorder.stop()

    def status(self) -> LiveStatus:
        """The state now: the last frame's, the last status interval's rates, the counts since the start."""
        with self._lock:
            (frame_id, state, row), (fps, p50, lat_max, _) = self._last, self._window
        rec = self.recorder.progress() if self.recorder is not None else None
        return LiveStatus(frame_id, self.summary.tracked, fps, state, row, p50, lat_max, self._mailbox.dropped,
                          self.capture.stats.source_gaps, None if rec is None else rec.written,
                          None if rec is None else rec.dropped)

    # -- the loop ---------------------------------------------------------------------------------------
    def _message(self, frame: Any, result: StepResult) -> GuideMessage:
        xyz, floor = locate(result.box_xywh, frame.depth_m, self.source.intrinsics, self.floor)
        latency_ms = (time.perf_counter() - frame.received_s) * 1e3
        return GuideMessage(frame.timestamp_s, frame.frame_id, state_of(result), result.box_xywh, xyz, floor,
                            latency_ms)

    def _lockstep_frames(self) -> Iterator[CapturedFrame]:
        try:
            while self.max_frames is None or self.summary.frames_from_source < self.max_frames:
                frame = self.source.read(self.capture.read_timeout_s)
                if frame is None:
                    return
                self.summary.frames_from_source += 1
                yield frame
        finally:
            self.source.close()

    def _captured_frames(self) -> Iterator[CapturedFrame]:
        while (frame := self._mailbox.get(self.capture.read_timeout_s + 5.0)) is not None:
            yield frame

    def run(self) -> LiveSummary:
        """Raises SourceError if the source cannot start; a source that fails later ends the run with
        ``summary.error`` set (what was tracked and recorded is kept)."""
        s = self.summary
        if self.lockstep:
            self.source.open()
            try:
                self._track(self._lockstep_frames())
            except SourceError as err:
                s.error = str(err)
            return s
        self.capture.start()  # source errors raise here, before any folder is made
        if self.recorder is not None and self._record_dir is not None:
            try:
                writer = self._writer(self._record_dir, self._record_overwrite)
            except BaseException:
                self.capture.stop()
                self.capture.join()
                raise
            self.recorder.start(writer, from_first_frame=True)
        try:
            self._track(self._captured_frames())
        except KeyboardInterrupt:
            self.capture.stop()
        except TimeoutError:
            self.capture.stop()
            s.error = f"{self.source.uri}: no frame reached the tracker for {self.capture.read_timeout_s + 5.0:g} s"
        finally:
            self.capture.join()
            st = self.capture.stats
            s.frames_from_source, s.source_dropped = st.frames, st.source_gaps
            s.skipped = self._mailbox.dropped
            if self.recorder is not None:
                self.recorder.join()  # the capture has closed its subscriptions: any recording is finished
                s.recording = self.recorder.last
                rec_error = s.recording.write_error if s.recording is not None else None
            else:
                rec_error = None
            s.error = s.error or st.error or rec_error
        return s

    def _step(self, frame: CapturedFrame) -> StepResult | None:
        with self._lock:
            box, on, self._pending_box, self._pending_on = self._pending_box, self._pending_on, None, None
        if box is not None:
            if self.summary.tracked:  # a re-initialisation: a fresh tracker, nothing carried over
                self.tracker = self._make_tracker()
            self._tracking = True
            if on is None or on.frame_id >= frame.frame_id:
                return self.tracker.init(frame.colour_bgr, frame.depth_m, box)
            self.tracker.init(on.colour_bgr, on.depth_m, box)
        if not self._tracking:
            return None
        return self.tracker.step(frame.colour_bgr, frame.depth_m)

    def _track(self, frames: Iterator[CapturedFrame]) -> None:
        s = self.summary
        t_start = time.perf_counter()
        last_status, window_lat, window_n = t_start, [], 0
        try:
            for frame in frames:
                t0 = time.perf_counter()
                result = self._step(frame)
                step_ms = (time.perf_counter() - t0) * 1e3
                msg = None
                if result is not None:
                    msg = self._message(frame, result)
                    for sink in self.guides:
                        sink.send(msg)
                    s.tracked += 1
                    if self.keep_history:
                        s.latencies_ms.append(msg.latency_ms)
                        s.records.append(FrameRecord(frame.frame_id, result.box_xywh, result.score, step_ms,
                                                     result.detail))
                        s.messages.append(msg)
                    window_lat.append(msg.latency_ms)
                with self._lock:
                    self._last = (frame.frame_id, WAITING if result is None else state_of(result),
                                  None if result is None else row_of(result))
                if self.on_result is not None:
                    self.on_result(frame, result, msg)
                window_n += 1
                now = time.perf_counter()
                if now - last_status >= self.status_interval_s:
                    with self._lock:
                        self._window = (window_n / (now - last_status), percentile(window_lat, 50),
                                        max(window_lat) if window_lat else float("nan"), now)
                    if self.on_status is not None:
                        self.on_status(self.status())
                    last_status, window_lat, window_n = now, [], 0
        finally:
            s.wall_s = time.perf_counter() - t_start
