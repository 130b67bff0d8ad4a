"""The web tool's frame cache: LRU bound, prefetch ahead of the cursor, one decode per frame."""

from __future__ import annotations

import threading
import time
from collections import Counter

import numpy as np

from app.web.framecache import DisplayCache
from sessions.frames import GroundTruth, Sequence, UNLABELLED


class CountingSequence(Sequence):
    """An in-memory sequence that counts (slow) decodes per frame."""

    def __init__(self, n: int, delay_s: float = 0.0) -> None:
        super().__init__("/mem/seq", "mem")
        self.n, self.delay_s = n, delay_s
        self.colour_loads: Counter[int] = Counter()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return self.n

    @property
    def ground_truth(self) -> list[GroundTruth]:
        return [UNLABELLED] * self.n

    def load_colour(self, index: int) -> np.ndarray:
        with self._lock:
            self.colour_loads[index] += 1
        time.sleep(self.delay_s)
        return np.full((8, 10, 3), index, np.uint8)

    def load_depth(self, index: int) -> np.ndarray | None:
        return np.full((8, 10), 1.0 + index, np.float32)

    @property
    def has_depth(self) -> bool:
        return True


def test_get_caches_and_evicts_least_recent():
    seq = CountingSequence(20)
    fc = DisplayCache(seq, capacity=3, prefetch=0)
    try:
        for i in (0, 1, 2, 0, 3):  # 1 is now the least recently used
            assert fc.get(i).colour_bgr[0, 0, 0] == i
        fc.get(0)
        fc.get(1)
        assert seq.colour_loads[0] == 1 and seq.colour_loads[1] == 2
        vis = fc.depth_vis(fc.get(3), False)
        assert vis.shape == (8, 10, 3) and fc.depth_vis(fc.get(3), False) is vis  # colourised once
    finally:
        fc.close()


def test_prefetch_decodes_ahead_and_concurrent_gets_decode_once():
    seq = CountingSequence(50, delay_s=0.01)
    fc = DisplayCache(seq, capacity=40, prefetch=5)
    try:
        fc.prefetch(10, direction=-1)
        t_end = time.monotonic() + 5
        while sum(seq.colour_loads[i] for i in range(5, 10)) < 5 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert all(seq.colour_loads[i] == 1 for i in range(5, 10))
        threads = [threading.Thread(target=fc.get, args=(30,)) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert seq.colour_loads[30] == 1
    finally:
        fc.close()


def test_frames_the_tuning_runs_decoded_are_not_decoded_again():
    from app.running import FrameCache

    seq = CountingSequence(12)
    runs = FrameCache(seq)  # what ctrack serve's tuning runs load (AppContext.decoded)
    fc = DisplayCache(seq, capacity=20, prefetch=0, decoded=runs.decoded)
    try:
        fc.get(3)  # not decoded by the runs yet: the display decodes it
        frames = runs.load()
        assert seq.colour_loads[3] == 2 and all(seq.colour_loads[i] == 1 for i in range(12) if i != 3)
        entry = fc.get(7)
        assert entry.colour_bgr is frames[7][0] and seq.colour_loads[7] == 1  # the runs' array, decoded once
    finally:
        fc.close()
