"""Recording a live stream while it runs: start and stop at any time, each recording a new PTB folder.

:class:`LiveRecorder` drains one FIFO subscription of the capture for the capture's whole life, so it
must be made before the capture starts (as every subscription), and writes frames to a
:class:`~sessions.sources.record.PTBWriter` only between :meth:`LiveRecorder.start` and
:meth:`LiveRecorder.stop`; the frames in between are only taken off the queue. The cut is made on each
frame's host arrival time (``received_s``), so a recording holds exactly the frames that arrived while it
was on, whenever the writer thread gets to them. As in ``ctrack record``, the disk never holds up the
capture: a frame the writer's queue has no room for is dropped and counted for the recording it
belonged to.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sessions.sources import Capture, CaptureStats, RecordingSummary, Subscription
from sessions.sources.record import PTBWriter

#: How often the writer thread wakes without a frame, to close a recording that was stopped.
_POLL_S = 0.1


@dataclass(frozen=True)
class RecordingProgress:
    """A recording under way, as the status line shows it."""

    path: Path
    written: int
    seconds: float
    """Camera time from its first written frame to its last."""
    dropped: int
    """Frames that arrived while recording but that the writer had no room for."""


class _Recording:
    def __init__(self, writer: PTBWriter, start_s: float, dropped0: int) -> None:
        self.writer = writer
        self.start_s = start_s
        self.stop_s: float | None = None
        self.dropped0 = dropped0
        self.first_ts: float | None = None
        self.last_ts: float | None = None
        self.first_rx: float | None = None
        self.last_rx: float | None = None
        self.error: str | None = None
        self.done = threading.Event()
        self.summary: RecordingSummary | None = None


class LiveRecorder:
    """Owns the capture's recording subscription; see the module docstring.

    Args:
        on_write_error: called once when writing a frame fails (disk full ...), after that recording ended
            (``ctrack live --record`` stops the whole run then; the web tool keeps streaming).
        drain: take frames off the queue from now on, recording or not (a stream recordings start and stop
            on); False: frames wait in the queue (up to ``queue_size``) until the first :meth:`start`, so a
            recording started just after the capture still gets the first frames.
    """

    def __init__(self, capture: Capture, queue_size: int = 90,
                 on_write_error: Callable[[str], None] | None = None, *, drain: bool = True) -> None:
        self.capture = capture
        self.sub: Subscription = capture.subscribe(queue_size)
        self.on_write_error = on_write_error
        self.last: RecordingSummary | None = None
        """The summary of the recording that ended last."""
        self._lock = threading.Lock()
        self._rec: _Recording | None = None
        self._thread = threading.Thread(target=self._body, name="live-recorder", daemon=True)
        if drain:
            self._thread.start()

    @property
    def recording(self) -> bool:
        with self._lock:
            return self._rec is not None and self._rec.stop_s is None

    def progress(self) -> RecordingProgress | None:
        with self._lock:
            rec = self._rec
        if rec is None:
            return None
        seconds = 0.0 if rec.first_ts is None or rec.last_ts is None else rec.last_ts - rec.first_ts
        return RecordingProgress(rec.writer.out, len(rec.writer), seconds, self.sub.dropped - rec.dropped0)

    def start(self, writer: PTBWriter, *, from_first_frame: bool = False) -> None:
        """Record every frame arriving from now on (``from_first_frame``: every frame, including any that
        arrived before; for a recording asked for before the capture started) into ``writer``."""
        with self._lock:
            if self._rec is not None:
                raise ValueError(f"already recording to {self._rec.writer.out}")
            self._rec = _Recording(writer, float("-inf") if from_first_frame else time.perf_counter(),
                                   self.sub.dropped)
            if not self._thread.is_alive() and self._thread.ident is None:
                self._thread.start()

    def stop(self, timeout_s: float = 60.0) -> RecordingSummary | None:
        """End the recording: the frames that arrived before this call are written, frames.json is final.
        None if nothing was being recorded."""
        with self._lock:
            rec = self._rec
            if rec is None:
                return None
            if rec.stop_s is None:
                rec.stop_s = time.perf_counter()
        if not rec.done.wait(timeout_s):
            raise TimeoutError(f"{rec.writer.out}: the recording did not finish within {timeout_s:g} s")
        return rec.summary

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for the writer thread, which ends (finishing any recording) once the capture has ended."""
        if self._thread.ident is not None:
            self._thread.join(timeout_s)

    # -- the writer thread ----------------------------------------------------------------------------
    def _body(self) -> None:
        while True:
            try:
                frame = self.sub.get(_POLL_S)
            except TimeoutError:
                self._maybe_finish(None)
                continue
            with self._lock:
                rec = self._rec
            if frame is None:  # the capture ended: so does the recording
                if rec is not None:
                    self._finish(rec)
                return
            if rec is None or frame.received_s < rec.start_s:
                continue
            if rec.stop_s is not None and frame.received_s > rec.stop_s:
                self._finish(rec)
                continue
            if rec.first_ts is None:
                rec.first_ts, rec.first_rx = frame.timestamp_s, frame.received_s
            try:
                # PTBWriter names files by camera time from the recording's first frame (PTB's t = 0 there).
                rec.writer.write(dataclasses.replace(frame, timestamp_s=frame.timestamp_s - rec.first_ts))
            except (OSError, ValueError) as err:
                rec.error = f"{rec.writer.out}: writing frame {frame.frame_id} failed ({err})"
                self._finish(rec)
                if self.on_write_error is not None:
                    self.on_write_error(rec.error)
                continue
            rec.last_ts, rec.last_rx = frame.timestamp_s, frame.received_s

    def _maybe_finish(self, _frame: object) -> None:
        # No frame for a while: a stopped recording has had every frame that arrived before its stop.
        with self._lock:
            rec = self._rec
        if rec is not None and rec.stop_s is not None:
            self._finish(rec)

    def _finish(self, rec: _Recording) -> None:
        st = self.capture.stats
        dropped = self.sub.dropped - rec.dropped0
        ids = rec.writer.frame_ids
        # The frame ids the recording lacks between its first and last frame: those the writer had no room
        # for, the rest the source dropped (the capture's own count also covers frames outside the recording).
        gaps = max(0, ids[-1] - ids[0] + 1 - len(ids) - dropped) if ids else 0
        # A recording the capture's end finished (not a stop) ends with the capture's error, if any.
        source_error = st.error if rec.stop_s is None else None
        w = rec.writer
        w.capture = {"frames_from_source": len(w) + dropped, "dropped_by_source": gaps,
                     "dropped_by_writer": dropped, "error": rec.error or source_error}
        try:
            w.flush()
        except OSError as err:
            rec.error = rec.error or f"{w.out}: writing frames.json failed ({err})"
        stats = CaptureStats(frames=len(w) + dropped, source_gaps=gaps, error=source_error,
                             started_s=rec.first_rx, ended_s=rec.last_rx)
        rec.summary = RecordingSummary(w.out, len(w), dropped, stats, rec.error)
        with self._lock:
            if self._rec is rec:
                self._rec = None
            self.last = rec.summary
        rec.done.set()
