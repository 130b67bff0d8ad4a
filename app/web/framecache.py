"""Decoded frames kept in memory around the cursor, with background prefetch in the play direction.

Decoding a 640×480 PNG colour + 16-bit depth pair costs ~10 ms; with the cache a step only composes
and encodes (~5 ms), which keeps key-to-image well under the 50 ms budget. Each entry also keeps
the colourised depth (and the enhanced depth once asked for) so a redraw of the same frame is cheap.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from app.web.render import colourise_depth
from sessions.errors import CorruptImageError
from sessions.frames import Sequence


def enhance_function() -> Callable[[np.ndarray], np.ndarray]:
    """Depth (m) -> BGR picture of the paper's enhanced depth (Figure 7c) over the default working range."""
    from tracker.depth import DepthEnhanceParams, enhance_depth

    p = DepthEnhanceParams()

    def enhance(depth_m: np.ndarray) -> np.ndarray:
        grey, _ = enhance_depth(depth_m, p.near_m, p.far_m)
        return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)

    return enhance


@dataclass
class CachedFrame:
    index: int
    colour_bgr: np.ndarray
    depth_m: np.ndarray | None
    timestamp_s: float
    depth_vis: dict[bool, np.ndarray] = field(default_factory=dict)
    # Set when the decoder reported damage in the colour image (shown anyway, with this as a warning).
    warning: str | None = None


class DisplayCache:
    """LRU of the frames a tab shows, ready to draw (colourised depth kept); safe from several threads.

    Args:
        enhance: depth (m) -> BGR picture of the paper's enhanced depth, for the "enhanced depth"
            view; None hides that option.
        decoded: where frames already decoded elsewhere are taken from instead of decoding them
            again (``app.running.FrameCache.decoded``: the frames the tuning runs load); returns
            None for a frame it does not hold.
    """

    def __init__(
        self,
        sequence: Sequence,
        *,
        capacity: int = 48,
        prefetch: int = 10,
        workers: int = 2,
        enhance: Callable[[np.ndarray], np.ndarray] | None = None,
        decoded: Callable[[int], tuple[np.ndarray, np.ndarray | None] | None] | None = None,
    ) -> None:
        self.sequence = sequence
        self._decoded = decoded
        self.n_frames = len(sequence)
        self.capacity = capacity
        self.prefetch_n = prefetch
        self.enhance = enhance
        self._lock = threading.Lock()
        self._entries: OrderedDict[int, CachedFrame] = OrderedDict()
        self._loading: dict[int, threading.Event] = {}
        self._want: list[int] = []
        self._wake = threading.Condition()
        self._closed = False
        # Two decoders: cv2 releases the GIL while decoding, and a 16-bit depth PNG alone costs
        # about as much as a 30 fps frame period leaves.
        self._workers = [
            threading.Thread(target=self._prefetch_loop, name=f"frame-prefetch-{k}", daemon=True) for k in range(workers)
        ]
        for w in self._workers:
            w.start()

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify_all()
        # Joined, not left as daemons: a decoder still in cv2 when the interpreter exits aborts it.
        for w in self._workers:
            if w is not threading.current_thread():
                w.join(timeout=5.0)

    def _load(self, index: int) -> CachedFrame:
        held = self._decoded(index) if self._decoded is not None else None
        warning = None
        if held is not None:
            colour, depth = held
        else:
            try:
                colour = self.sequence.load_colour(index)
            except CorruptImageError as err:  # an annotator sees the damage and is told; never hidden
                colour, warning = err.image, str(err)
            depth = self.sequence.load_depth(index)
        return CachedFrame(index, colour, depth, self.sequence.timestamp(index), warning=warning)

    def get(self, index: int) -> CachedFrame:
        if not 0 <= index < self.n_frames:
            raise IndexError(f"frame {index} outside 0..{self.n_frames - 1}")
        while True:
            with self._lock:
                entry = self._entries.get(index)
                if entry is not None:
                    self._entries.move_to_end(index)
                    return entry
                pending = self._loading.get(index)
                if pending is None:
                    pending = self._loading[index] = threading.Event()
                    mine = True
                else:
                    mine = False
            if not mine:
                pending.wait()
                continue
            try:
                entry = self._load(index)
            finally:
                with self._lock:
                    self._loading.pop(index, None)
                pending.set()
            with self._lock:
                self._entries[index] = entry
                while len(self._entries) > self.capacity:
                    self._entries.popitem(last=False)
            return entry

    def depth_vis(self, entry: CachedFrame, enhanced: bool) -> np.ndarray:
        """Colourised depth (or the paper's enhanced grey depth) of a cached frame, computed once."""
        enhanced = enhanced and self.enhance is not None and entry.depth_m is not None
        vis = entry.depth_vis.get(enhanced)
        if vis is None:
            if enhanced:
                assert self.enhance is not None and entry.depth_m is not None
                vis = self.enhance(entry.depth_m)
            else:
                vis = colourise_depth(entry.depth_m, entry.colour_bgr.shape[:2])
            entry.depth_vis[enhanced] = vis
        return vis

    def prefetch(self, index: int, direction: int = 1) -> None:
        """Ask the background thread to decode the frames after (or before) ``index``."""
        want = [index + direction * k for k in range(1, self.prefetch_n + 1)]
        with self._wake:
            self._want = [i for i in want if 0 <= i < self.n_frames]
            self._wake.notify()

    def _prefetch_loop(self) -> None:
        while True:
            with self._wake:
                while not self._want and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                index = self._want.pop(0)
            with self._lock:
                have = index in self._entries or index in self._loading
            if not have:
                try:
                    entry = self.get(index)
                    self.depth_vis(entry, False)
                except Exception:  # noqa: BLE001 - a bad frame is reported when the user steps onto it
                    continue
