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

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.live.guide import GuideMessage, GuideSink
from sessions.floor import FloorCalibration, locate
from sessions.sources import Capture, CapturedFrame, RecordingSummary, Source, SourceError
from sessions.sources.record import PTBWriter, finish_recording, run_writer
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

    @property
    def fps(self) -> float:
        return len(self.records) / self.wall_s if self.wall_s > 0 else 0.0

    def line(self) -> str:
        lat = (f"latency p50 {percentile(self.latencies_ms, 50):.1f} ms, p99 {percentile(self.latencies_ms, 99):.1f} ms"
               if self.latencies_ms else "no frame tracked")
        return (f"live: tracked {len(self.records)} of {self.frames_from_source} frame(s) at {self.fps:.1f} fps "
                f"({self.skipped} skipped while the tracker was busy, {self.source_dropped} dropped by the source); "
                f"{lat}")


class LiveTracker:
    """One live session: ``run()`` tracks until the source ends or fails, ``frames`` is reached or ``stop()``.

    Args:
        init_box: the target in the first frame.
        guides: sinks every message goes to (UDP, WebSocket, or anything with ``send``/``close``).
        floor: calibration mapping boxes to floor coordinates (None: ``floor_m`` is null).
        record_dir: also record every frame there (PTB layout), dropping only what the disk cannot take.
        warm: run :func:`warm_up` first (off only where a process has run this tracker already).
        lockstep: read the source on the tracking thread, one frame per step, none skipped (for a replay
            that is not paced: an offline run of the live pipeline; a camera needs the capture thread).
    """

    def __init__(self, source: Source, tracker_name: str, params: Any, init_box: BoxXYWH, *, seed: int = 0,
                 frames: int | None = None, guides: list[GuideSink] | None = None,
                 floor: FloorCalibration | None = None, record_dir: Path | None = None, record_overwrite: bool = False,
                 on_status: Callable[[LiveStatus], None] | None = None, status_interval_s: float = 1.0,
                 on_result: Callable[[Any, StepResult, GuideMessage], None] | None = None,
                 lockstep: bool = False, warm: bool = True) -> None:
        self.source = source
        if warm:
            warm_up(tracker_name, params, seed)
        self.tracker = registry.create(tracker_name, params, seed=seed)
        self.init_box = BoxXYWH(*init_box).validate("--init")
        self.guides = list(guides or [])
        self.floor = floor
        self.on_status = on_status
        self.on_result = on_result
        self.status_interval_s = status_interval_s
        if lockstep and record_dir is not None:
            raise ValueError("a lockstep run cannot record (record the replayed sequence itself)")
        self.lockstep = lockstep
        self.max_frames = frames
        self.capture = Capture(source, max_frames=frames)
        self._mailbox = self.capture.subscribe(latest_only=True)
        self._rec_sub = self.capture.subscribe(90) if record_dir is not None else None
        self._record_dir = record_dir
        self._record_overwrite = record_overwrite
        self.summary = LiveSummary()

    def stop(self) -> None:
        self.capture.stop()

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
                self._track(self._lockstep_frames(), None)
            except SourceError as err:
                s.error = str(err)
            return s
        self.capture.start()
        writer_thread = writer = None
        errors: list[str] = []
        if self._rec_sub is not None and self._record_dir is not None:
            try:
                writer = PTBWriter(self._record_dir, self.source.intrinsics, source_uri=self.source.uri,
                                   source_info=self.source.info, fmt=self.source.scheme,
                                   overwrite=self._record_overwrite)
            except BaseException:
                self.capture.stop()
                self.capture.join()
                raise
            writer_thread, errors = run_writer(self._rec_sub, writer, self.capture.stop)
        try:
            self._track(self._captured_frames(), writer)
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
            s.error = s.error or st.error
            if writer_thread is not None and writer is not None and self._rec_sub is not None:
                writer_thread.join()
                s.recording = finish_recording(writer, self._rec_sub, self.capture, errors[0] if errors else None)
        return s

    def _track(self, frames: Iterator[CapturedFrame], writer: PTBWriter | None) -> None:
        s = self.summary
        t_start = time.perf_counter()
        last_status, window_lat, window_n = t_start, [], 0
        first = True
        try:
            for frame in frames:
                t0 = time.perf_counter()
                if first:
                    result = self.tracker.init(frame.colour_bgr, frame.depth_m, self.init_box)
                    first = False
                else:
                    result = self.tracker.step(frame.colour_bgr, frame.depth_m)
                step_ms = (time.perf_counter() - t0) * 1e3
                msg = self._message(frame, result)
                for sink in self.guides:
                    sink.send(msg)
                s.records.append(FrameRecord(frame.frame_id, result.box_xywh, result.score, step_ms, result.detail))
                s.messages.append(msg)
                s.latencies_ms.append(msg.latency_ms)
                if self.on_result is not None:
                    self.on_result(frame, result, msg)
                window_lat.append(msg.latency_ms)
                window_n += 1
                now = time.perf_counter()
                if self.on_status is not None and now - last_status >= self.status_interval_s:
                    self.on_status(self._status(frame.frame_id, window_n / (now - last_status), msg.state,
                                                row_of(result), window_lat, writer))
                    last_status, window_lat, window_n = now, [], 0
        finally:
            s.wall_s = time.perf_counter() - t_start

    def _status(self, frame_id: int, fps: float, state: str, row: int | None, lat: list[float],
                writer: PTBWriter | None) -> LiveStatus:
        rec = self._rec_sub
        return LiveStatus(frame_id, len(self.summary.records), fps, state, row, percentile(lat, 50), max(lat),
                          self._mailbox.dropped, self.capture.stats.source_gaps,
                          None if writer is None else len(writer), None if rec is None else rec.dropped)
