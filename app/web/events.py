"""In-process events of ``ctrack serve`` (what a panel subscribes to) and the key-to-image latency record."""

from __future__ import annotations

import enum
import threading
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from app.web.context import ClientView


class Topic(enum.Enum):
    FRAME_CHANGED = "frame-changed"
    ANNOTATION_CHANGED = "annotation-changed"
    RUN_UPDATED = "run-updated"
    SESSION_CHANGED = "session-changed"
    # A tab's view of the frame changed (wheel zoom, pan, the M zoom, back to the whole frame);
    # ``event.view`` is the tab. Presenter mode makes the viewers show the same region.
    VIEW_CHANGED = "view-changed"


@dataclass(frozen=True)
class Event:
    topic: Topic
    view: ClientView | None = None
    data: Any = None


class EventBus:
    """In-process publish/subscribe. Callbacks run on the publisher's thread; a failing callback is
    logged and does not stop the others."""

    def __init__(self) -> None:
        self._subs: dict[Topic, list[Callable[[Event], None]]] = {t: [] for t in Topic}
        self._lock = threading.Lock()

    def subscribe(self, topic: Topic, callback: Callable[[Event], None]) -> Callable[[], None]:
        with self._lock:
            self._subs[topic].append(callback)

        def unsubscribe() -> None:
            with self._lock:
                if callback in self._subs[topic]:
                    self._subs[topic].remove(callback)

        return unsubscribe

    def publish(self, event: Event) -> None:
        with self._lock:
            subs = list(self._subs[event.topic])
        for cb in subs:
            try:
                cb(event)
            except Exception:  # noqa: BLE001 - one broken listener must not break the others
                traceback.print_exc()


@dataclass
class LatencyStats:
    """Server-side time from an input (key, slider, button) to the image handed to viser, ms; and,
    apart from it, the frames playback sent (each timed from its tick), so the input figure is the
    stepping latency alone."""

    samples: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    play_samples: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    play_frames: int = 0
    play_s: float = 0.0

    def add(self, ms: float, *, playback: bool = False) -> None:
        (self.play_samples if playback else self.samples).append(ms)

    def add_playback(self, frames: int, seconds: float) -> None:
        self.play_frames += frames
        self.play_s += seconds

    def report(self) -> str:
        """One line for the server log: key-to-image percentiles and the playback rate achieved."""
        s = self.summary()
        if not s.get("n") and self.play_s <= 0:
            return "no frames sent"
        line = (f"key-to-image {s['median_ms']:.1f} ms median, {s['p95_ms']:.1f} ms p95, {s['max_ms']:.1f} ms max "
                f"over {int(s['n'])} inputs" if s.get("n") else "no inputs")
        if self.play_s > 0:
            line += f"; playback {self.play_frames / self.play_s:.1f} frames/s over {self.play_s:.1f} s"
            p = self.summary(playback=True)
            if p.get("n"):
                line += f" (tick-to-image {p['median_ms']:.1f} ms median, {p['p95_ms']:.1f} ms p95)"
        return line

    def summary(self, *, playback: bool = False) -> dict[str, float]:
        samples = self.play_samples if playback else self.samples
        if not samples:
            return {"n": 0}
        a = np.asarray(samples)
        return {"n": float(a.size), "median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)), "max_ms": float(a.max())}
