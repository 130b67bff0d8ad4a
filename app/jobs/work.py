"""One job — a tracker over one sequence with one seed and one parameter set — as a worker runs it.

Jobs travel to Dask workers as small picklable :class:`Job` values: the sequence is named by its path
(or ``synth:`` spec), so a worker on another machine reads it from the same path (a cluster needs the
sequences on a shared path); a store session's ground truth travels with the job, since workers do
not open the store. The answer is a :class:`sessions.records.RunRecord`.

Each worker process keeps the sequences it decoded (least recently used first out, within the
``CTRACK_FRAME_CACHE_MB`` budget), so the seeds and parameter sets of one sequence decode it once.
"""

from __future__ import annotations

import ctypes
import os
import socket
import threading
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from app.running import FrameCache, default_cache_bytes, open_sequence_arg, track
from sessions.evaluate import evaluate
from sessions.frames import GroundTruth, Sequence
from sessions.records import RunFrames, RunRecord, run_key
from tracker import registry

SESSION_PREFIX = "session:"


@dataclass(frozen=True)
class SequenceRef:
    """How a worker opens a sequence: ``path`` is a folder or ``synth:NAME[:SEED]``.

    For a store session, ``session`` names it and ``gt`` carries its annotations (the store's GT
    replaces the folder's own); ``frames`` is the frame count of a synthetic scenario. ``length`` is the
    frame count the client saw when it opened the sequence: what the engine weighs a job's work by."""

    name: str
    path: str
    format: str | None = None
    frames: int | None = None
    session: str | None = None
    gt: tuple[GroundTruth, ...] | None = None
    gt_revision: int | None = None
    length: int | None = None

    @property
    def source(self) -> str:
        return SESSION_PREFIX + self.session if self.session else self.path

    @property
    def decoded_key(self) -> tuple[str, str | None, int | None]:
        """What a worker's decoded frames are kept under: references with the same key share them (a
        session's GT is applied on top, so sessions on one folder share its frames)."""
        return (self.path, self.format, self.frames)

    def open(self) -> Sequence:
        return self.with_gt(open_sequence_arg(self.path, format=self.format, frames=self.frames))

    def with_gt(self, seq: Sequence) -> Sequence:
        """``seq`` (opened from :attr:`path`) with this reference's ground truth, if it carries one."""
        if self.gt is None:
            return seq
        if len(self.gt) != len(seq):
            raise ValueError(f"session {self.session!r}: {self.path} has {len(seq)} frames, its GT {len(self.gt)}")
        return WithGroundTruth(seq, list(self.gt))


class WithGroundTruth(Sequence):
    """A sequence read in place with another ground truth (a store session's annotations)."""

    def __init__(self, inner: Sequence, gt: list[GroundTruth]) -> None:
        super().__init__(inner.path, inner.name)
        self.inner, self._gt = inner, gt
        self.format, self.gt_origin = inner.format, inner.gt_origin

    def __len__(self) -> int:
        return len(self.inner)

    @property
    def ground_truth(self) -> list[GroundTruth]:
        return self._gt

    def load_colour(self, index: int) -> Any:
        return self.inner.load_colour(index)

    def load_depth(self, index: int) -> Any:
        return self.inner.load_depth(index)

    @property
    def has_depth(self) -> bool:
        return self.inner.has_depth

    @property
    def fps(self) -> float:
        return self.inner.fps


@dataclass(frozen=True)
class Job:
    """One run: ``params`` is the complete parameter dict, ``point`` the overrides it came from."""

    sequence: SequenceRef
    tracker: str
    params: Mapping[str, Any]
    seed: int
    point: Mapping[str, Any] = field(default_factory=dict)
    keep_frames: bool = True

    @property
    def key(self) -> str:
        """Same as the key of the record it produces (:attr:`RunRecord.key`)."""
        return run_key(self.sequence.source, self.tracker, self.point, self.seed)

    def describe(self) -> str:
        point = ", ".join(f"{k}={v}" for k, v in self.point.items())
        return f"{self.tracker} on {self.sequence.name} seed {self.seed}" + (f" ({point})" if point else "")


class _DecodedSequences:
    """This process's decoded sequences, least recently used evicted first beyond the byte budget."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._entries: OrderedDict[tuple, tuple[Sequence, FrameCache]] = OrderedDict()

    def get(self, ref: SequenceRef) -> tuple[Sequence, FrameCache]:
        key = ref.decoded_key
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                seq, cache = self._entries[key]
                return seq, cache
        seq = open_sequence_arg(ref.path, format=ref.format, frames=ref.frames)
        budget = default_cache_bytes()
        cache = FrameCache(seq, start=0, max_bytes=budget)
        # Decoded on a thread while the first job tracks it (FrameCache.stream), not before.
        cache.start_loading()
        with self._lock:
            self._entries[key] = (seq, cache)
            while len(self._entries) > 1 and sum(c.nbytes for _, c in self._entries.values()) > budget:
                self._entries.popitem(last=False)
        return seq, cache

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()


DECODED = _DecodedSequences()
_WORKER_PREPARED = False
# glibc's mallopt parameters (malloc.h) and its dynamic mmap threshold's ceiling on 64-bit (32 MiB; the trim
# threshold follows it at twice that).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_MAX = 32 << 20


def prepare_worker() -> None:
    """Once per worker process, before its first job:

    * one OpenCV thread: a worker is one process per core, OpenCV's own threads would only fight the others;
    * undo Dask's ``MALLOC_TRIM_THRESHOLD_`` (its nanny sets 65536 for every worker): with that variable set
      glibc stops raising its mmap threshold, so every array over 128 KiB the tracker makes per frame is a
      fresh mmap that page-faults in — the trackers ran 2-3x slower in a worker than in ``ctrack track``.
      The thresholds are set to where glibc's own adaptation ends (docs/experiments.md, issue #17)."""
    global _WORKER_PREPARED
    if _WORKER_PREPARED:
        return
    import cv2

    cv2.setNumThreads(1)
    if "MALLOC_TRIM_THRESHOLD_" in os.environ:
        try:
            libc = ctypes.CDLL(None)
            libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)
            libc.mallopt(_M_TRIM_THRESHOLD, 2 * _MMAP_THRESHOLD_MAX)
        except (OSError, AttributeError):  # not glibc (macOS, musl): the variable means nothing there either
            pass
    _WORKER_PREPARED = True


def run_job(job: Job) -> RunRecord:
    """Run ``job`` here and score it (the function Dask workers call)."""
    from sessions.store import software_version

    t0 = time.perf_counter()
    prepare_worker()
    base, cache = DECODED.get(job.sequence)
    seq = job.sequence.with_gt(base)
    first, _ = seq.first_box()
    spec = registry.get(job.tracker)
    params = spec.params_from_dict(dict(job.params))
    outcome = track(seq, job.tracker, params, seed=job.seed, frames=cache.stream(first), start=first)
    gt = seq.ground_truth
    score = evaluate(gt, outcome.boxes)
    return RunRecord(
        sequence=seq.name, source=job.sequence.source, tracker=job.tracker, seed=job.seed,
        params=dict(job.params), start_frame=first, n_frames=len(seq), metrics=RunRecord.metrics_of(score),
        fps=outcome.stats.fps, tracker_s=outcome.stats.tracker_s, job_s=time.perf_counter() - t0,
        worker=f"{socket.gethostname()}:{os.getpid()}", software_version=software_version(),
        point=dict(job.point), session=job.sequence.session, gt_revision=job.sequence.gt_revision,
        frames=RunFrames.of(gt, outcome.boxes, score.frames, outcome.records) if job.keep_frames else None,
    )
