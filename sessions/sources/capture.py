"""The capture thread: reads a source as fast as it delivers and hands each frame to its subscribers.

A camera does not wait, so nothing downstream may hold the capture thread up: each subscriber has its
own bounded queue, and a frame that finds it full is **dropped for that subscriber and counted**
(``Subscription.dropped``), never waited for. Two kinds of subscriber:

* a FIFO (``latest_only=False``): every frame in order while the consumer keeps up — a recorder;
* a mailbox (``latest_only=True``): only the newest frame is kept — a tracker that must never fall
  behind the camera takes the newest frame after a slow step, and the frames it never saw are counted.

Frames the source itself dropped (gaps in the device's ``frame_id``) are counted in
:attr:`CaptureStats.source_gaps`. A source error (device unplugged) ends the capture with
:attr:`CaptureStats.error` set; subscribers still get every frame queued before it.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass

from sessions.sources.base import CapturedFrame, Source, SourceError


class Subscription:
    """One consumer's view of the capture: a bounded queue that the capture thread never blocks on."""

    def __init__(self, maxsize: int, latest_only: bool) -> None:
        if maxsize < 1:
            raise ValueError(f"subscription queue size must be >= 1, got {maxsize}")
        self.maxsize = 1 if latest_only else maxsize
        self.latest_only = latest_only
        #: Frames this subscriber never got: its queue was full (FIFO) or a newer frame replaced them (mailbox).
        self.dropped = 0
        self.delivered = 0
        self._items: collections.deque[CapturedFrame] = collections.deque()
        self._cond = threading.Condition()
        self._closed = False

    def offer(self, frame: CapturedFrame) -> None:
        """Called by the capture thread; O(1), never waits for the consumer."""
        with self._cond:
            if self.latest_only and self._items:
                self.dropped += len(self._items)
                self._items.clear()
            elif len(self._items) >= self.maxsize:
                self.dropped += 1
                return
            self._items.append(frame)
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def get(self, timeout_s: float | None = None) -> CapturedFrame | None:
        """The next frame (the newest one, for a mailbox); None once the capture has ended and nothing is
        left. Raises TimeoutError if no frame came within ``timeout_s``."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._items or self._closed, timeout_s):
                raise TimeoutError(f"no frame within {timeout_s} s")
            if not self._items:
                return None
            self.delivered += 1
            return self._items.popleft()

    @property
    def pending(self) -> int:
        with self._cond:
            return len(self._items)


@dataclass
class CaptureStats:
    frames: int = 0
    """Frames the source delivered."""
    source_gaps: int = 0
    """Frames the source dropped: gaps in its frame ids (device, driver, or a replay read late)."""
    error: str | None = None
    """Why the capture stopped early (device unplugged ...), one line; None for a normal end."""
    started_s: float | None = None
    ended_s: float | None = None

    @property
    def fps(self) -> float:
        if self.started_s is None or self.ended_s is None or self.ended_s <= self.started_s or self.frames < 2:
            return 0.0
        return (self.frames - 1) / (self.ended_s - self.started_s)


class Capture:
    """Reads ``source`` on its own thread until it ends, fails, ``stop()`` is called, or a limit is reached.

    Args:
        max_frames: stop after this many frames from the source.
        max_seconds: stop at the first frame this long after the first one, in camera time (``timestamp_s``).
        read_timeout_s: how long a device may go without a frame before it counts as unplugged.
    """

    def __init__(self, source: Source, *, max_frames: int | None = None, max_seconds: float | None = None,
                 read_timeout_s: float = 5.0) -> None:
        if max_frames is not None and max_frames < 1:
            raise ValueError(f"--frames must be >= 1, got {max_frames}")
        if max_seconds is not None and not max_seconds > 0:
            raise ValueError(f"--seconds must be > 0, got {max_seconds}")
        self.source = source
        self.max_frames = max_frames
        self.max_seconds = max_seconds
        self.read_timeout_s = read_timeout_s
        self.stats = CaptureStats()
        self._subs: list[Subscription] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def subscribe(self, maxsize: int = 64, *, latest_only: bool = False) -> Subscription:
        if self._thread is not None:
            raise RuntimeError("subscribe before start()")
        sub = Subscription(maxsize, latest_only)
        self._subs.append(sub)
        return sub

    def start(self) -> None:
        """Open the source (its errors — no package, no device — raise here, in the caller) and start reading."""
        try:
            self.source.open()
        except BaseException:
            self.source.close()  # release whatever the failed open had taken (an SDK context, a started pipeline)
            raise
        self._thread = threading.Thread(target=self._run, name=f"capture {self.source.uri}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last_id: int | None = None
        first_s: float | None = None
        try:
            while not self._stop.is_set():
                frame = self.source.read(self.read_timeout_s)
                if frame is None:
                    break
                st = self.stats
                if st.started_s is None:
                    st.started_s = frame.received_s
                st.ended_s = frame.received_s
                st.frames += 1
                if last_id is not None and frame.frame_id > last_id + 1:
                    st.source_gaps += frame.frame_id - last_id - 1
                last_id = frame.frame_id
                for sub in self._subs:
                    sub.offer(frame)
                if self.max_frames is not None and st.frames >= self.max_frames:
                    break
                if first_s is None:
                    first_s = frame.timestamp_s
                # Camera time, not host time: a recording of S seconds holds S seconds of the scene, however
                # late a loaded host got (or decoded) its frames.
                if self.max_seconds is not None and frame.timestamp_s - first_s >= self.max_seconds:
                    break
        except SourceError as err:
            self.stats.error = str(err)
        except Exception as err:  # noqa: BLE001 - a decoding or SDK failure ends the capture, said in one line
            self.stats.error = f"{self.source.uri}: {type(err).__name__}: {err}"
        finally:
            try:
                self.source.close()
            finally:
                for sub in self._subs:
                    sub.close()

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the capture thread to finish; True if it has."""
        if self._thread is None:
            return True
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()
