"""Running a registered tracker over a sequence: the one code path behind ``track``, ``table`` and ``bench``.

A sequence argument is either a dataset folder (any format ``sessions.readers`` knows) or a
synthetic scenario written as ``synth:NAME`` or ``synth:NAME:SEED`` (rendered in memory).
"""

from __future__ import annotations

import atexit
import json
import os
import queue
import sys
import threading
import weakref
from collections import abc
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sessions.errors import DatasetError
from sessions.frames import Sequence
from sessions.readers._decoded import env_bytes
from tracker import registry
from tracker.types import BoxXYWH, FrameRecord, RunStats, run_sequence

SYNTH_PREFIX = "synth:"


def open_sequence_arg(spec: str, *, format: str | None = None, frames: int | None = None) -> Sequence:  # noqa: A002
    """A sequence from a CLI argument: a folder, or ``synth:NAME[:SEED]``."""
    if spec.startswith(SYNTH_PREFIX):
        from sessions.synthetic import make_scenario

        parts = spec[len(SYNTH_PREFIX) :].split(":")
        if len(parts) > 2 or not parts[0]:
            raise ValueError(f"bad scenario {spec!r}: expected synth:NAME or synth:NAME:SEED")
        seed = int(parts[1]) if len(parts) == 2 else 0
        return make_scenario(parts[0], seed=seed, frames=frames)
    from sessions.readers import open_sequence

    return open_sequence(Path(spec), format=format)


def load_params(tracker_name: str, params_file: Path | None = None, preset: str = "default") -> Any:
    """The tracker's parameters: a preset, overridden field by field by a JSON file if given."""
    spec = registry.get(tracker_name)
    if preset != "default" and preset not in spec.presets:  # a set saved by `ctrack tune --save NAME`
        from app.jobs.inputs import with_tuned_preset

        spec = with_tuned_preset(spec, preset)
    data = None
    if params_file is not None:
        try:
            data = json.loads(Path(params_file).read_text())
        except FileNotFoundError:
            raise DatasetError(params_file, "parameter file not found") from None
        except json.JSONDecodeError as err:
            raise DatasetError(params_file, f"not valid JSON: {err.msg}", line=err.lineno) from None
        # A stored run's params file may wrap the params with the tracker name.
        if isinstance(data, dict) and set(data) >= {"tracker", "params"}:
            data = data["params"]
    return spec.params_from_dict(data, preset=preset)


def parse_box(text: str, what: str = "--init") -> BoxXYWH:
    """A box written ``x,y,w,h`` (what a flag named ``what`` was given)."""
    try:
        values = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        raise ValueError(f"{what}: expected x,y,w,h numbers, got {text!r}") from None
    if len(values) != 4:
        raise ValueError(f"{what}: expected 4 values x,y,w,h, got {len(values)}")
    return BoxXYWH(*values).validate(what)


Frame = tuple[np.ndarray, np.ndarray | None]


def default_cache_bytes() -> int:
    """What a FrameCache keeps decoded unless told otherwise: ``CTRACK_FRAME_CACHE_MB`` (default 2048).

    A 640×480 RGB-D frame is ~2.1 MB, so 300–600 frame sequences fit whole, while a long Kinect
    recording (1800 frames a minute) cannot take the server's memory."""
    return env_bytes("CTRACK_FRAME_CACHE_MB", 2048)


class DecodedFrames(abc.Sequence):
    """Frames ``start``..``stop`` of a sequence by position (0 = ``start``): the first ``len(kept)``
    held decoded, the rest decoded each time they are asked for. Slices are views, iterated lazily."""

    def __init__(self, seq: Sequence, start: int, kept: list[Frame], positions: range) -> None:
        self.seq, self.start, self.kept, self._positions = seq, start, kept, positions

    def __len__(self) -> int:
        return len(self._positions)

    def __getitem__(self, item: Any) -> Any:
        if isinstance(item, slice):
            return DecodedFrames(self.seq, self.start, self.kept, self._positions[item])
        pos = self._positions[item]  # IndexError and negative indices as for a list
        if pos < len(self.kept):
            return self.kept[pos]
        return self.seq.load_colour(self.start + pos), self.seq.load_depth(self.start + pos)


class FrameCache:
    """Decoded (colour, depth) pairs of a sequence, decoded once and reused by many runs.

    ``table`` runs several trackers × seeds over the same frames; decoding each time would dominate.
    At most ``max_bytes`` of frames are kept (None: all of them); frames past the budget are decoded
    again whenever a run reaches them, so a long recording costs decoding time, not memory.
    ``ctrack serve`` keeps one per session (``AppContext.decoded``): the tuning runs load it, and the
    web tool's display cache takes the frames it already holds (:meth:`decoded`) instead of
    decoding them again.

    :meth:`stream` lets the first run start before the frames are all decoded: a thread decodes
    ahead of it (OpenCV's decoders release the GIL, so on two cores decoding and tracking overlap).
    """

    def __init__(self, seq: Sequence, start: int = 0, stop: int | None = None,
                 max_bytes: int | None | Literal["default"] = "default") -> None:
        if max_bytes == "default":
            max_bytes = default_cache_bytes()
        elif max_bytes is not None and max_bytes < 0:
            raise ValueError(f"frame cache budget: expected >= 0 bytes, got {max_bytes}")
        self.seq = seq
        self.start = start
        self.stop = len(seq) if stop is None else stop
        self.max_bytes = max_bytes
        self._frames: DecodedFrames | None = None
        self._kept: list[Frame] = []  # filled as load() decodes, so decoded() sees frames before it ends
        self._load_lock = threading.Lock()  # one decoding pass at a time
        self._more = threading.Condition()  # notified after each decoded frame and at the end
        self._loader: threading.Thread | None = None
        self._error: BaseException | None = None

    def decoded(self, index: int) -> Frame | None:
        """Sequence frame ``index`` if it is already held decoded (never decodes), else None."""
        pos = index - self.start
        kept = self._kept
        return kept[pos] if 0 <= pos < len(kept) else None

    @property
    def nbytes(self) -> int:
        """Bytes of the frames held decoded so far."""
        return sum(c.nbytes + (d.nbytes if d is not None else 0) for c, d in list(self._kept))

    def load(self, progress: bool = False, should_stop: Callable[[], bool] | None = None) -> DecodedFrames:
        """The frames (decoded up to the budget on the first call). ``should_stop`` is asked between
        frames; when it says so, :class:`LoadCancelled` is raised and nothing is cached."""
        if self._frames is None:
            with self._load_lock:
                if self._frames is None:
                    self._decode_all(progress, should_stop)
        assert self._frames is not None
        return self._frames

    def _decode_all(self, progress: bool, should_stop: Callable[[], bool] | None) -> None:
        indices = range(self.start, self.stop)
        # Decoded by Prefetch's threads (two where the readers allow): a few frames past a budget or a
        # stop are decoded for nothing, against decoding at up to twice the rate.
        source = Prefetch(self.seq, self.start, self.stop)
        it: Any = zip(indices, source)
        if progress:
            it = _progress(it, total=len(indices), desc=f"decode {self.seq.name}")
        kept: list[Frame] = []
        self._kept = kept
        used = 0
        try:
            for i, frame in it:
                if should_stop is not None and should_stop():
                    self._kept = []
                    raise LoadCancelled(f"decoding {self.seq.name} stopped at frame {i}")
                used += frame[0].nbytes + (frame[1].nbytes if frame[1] is not None else 0)
                if self.max_bytes is not None and used > self.max_bytes:
                    print(f"{self.seq.name}: keeping frames {self.start}–{i - 1} decoded (the {self.max_bytes >> 20} MB "
                          f"budget, CTRACK_FRAME_CACHE_MB); later frames are decoded when a run reaches them",
                          file=sys.stderr)
                    break
                kept.append(frame)
                with self._more:
                    self._more.notify_all()
            self._frames = DecodedFrames(self.seq, self.start, kept, range(self.stop - self.start))
        finally:
            source.close()
            with self._more:
                self._more.notify_all()

    def start_loading(self) -> None:
        """Decode the frames on a background thread (once); :meth:`stream` and :meth:`load` wait for it."""
        with self._more:
            if self._frames is not None or self._loader is not None:
                return
            self._loader = threading.Thread(target=self._load_in_background, name=f"decode {self.seq.name}",
                                            daemon=True)
            self._loader.start()

    def _load_in_background(self) -> None:
        try:
            self.load()
        except BaseException as err:  # handed to the runs waiting in stream()
            self._error = err
            with self._more:
                self._more.notify_all()

    def stream(self, first: int = 0) -> Iterator[Frame]:
        """Frames from position ``first`` on (0 = ``start``), in order, as soon as each is decoded.

        When the cache is not loaded yet a thread decodes ahead (:meth:`start_loading`) and this
        yields each frame as it arrives, so the caller's tracking overlaps the decoding; the frames are
        kept for later runs as :meth:`load` keeps them. Past the budget they are decoded here, as
        :class:`DecodedFrames` does."""
        if self._frames is None:
            self.start_loading()
        pos = first
        while self._frames is None:
            with self._more:
                while self._frames is None and self._error is None and pos >= len(self._kept):
                    self._more.wait(0.5)
            if self._error is not None:
                raise self._error
            if self._frames is None:
                yield self._kept[pos]
                pos += 1
        yield from self._frames[pos:]


class LoadCancelled(Exception):
    """:meth:`FrameCache.load` was told to stop (e.g. the server is shutting down)."""


def decode_workers(seq: Sequence) -> int:
    """Threads to decode ``seq`` with: two where the sequence's loads run in parallel (file decoders that
    release the GIL, :attr:`sessions.frames.Sequence.parallel_loads`) and this process may use two cores,
    else one. Two, not more: on two cores they share the second core's time with the tracker's first."""
    return 2 if getattr(seq, "parallel_loads", False) and len(os.sched_getaffinity(0)) > 1 else 1


class Prefetch:
    """Frames ``start``..``stop`` of a sequence, decoded by ``workers`` threads (default
    :func:`decode_workers`) ahead of the caller, at most ``ahead`` frames, and not kept: a whole run's
    decoding overlaps its tracking (OpenCV's decoders release the GIL) in memory flat in the sequence
    length. Worker k decodes frames start+k, start+k+workers, …, so an RGB-D frame's depth PNG decodes
    while the next frame's colour JPEG does (the readers let one colour decode borrow stderr at a
    time, sessions.readers._common, but depth decodes beside it).

    Iterate it once; frames come in order. A decoding error is raised in the caller at the frame it
    happened on; stopping early (or :meth:`close`) ends the threads."""

    def __init__(self, seq: Sequence, start: int = 0, stop: int | None = None, ahead: int = 8,
                 workers: int | None = None) -> None:
        self.seq, self.start, self.stop = seq, start, len(seq) if stop is None else stop
        n = decode_workers(seq) if workers is None else workers
        if n < 1:
            raise ValueError(f"decoder threads: expected >= 1, got {n}")
        self._queues: list[queue.Queue[Any]] = [queue.Queue(maxsize=max(1, ahead // n)) for _ in range(n)]
        self._closed = threading.Event()
        self._threads = [threading.Thread(target=self._decode, args=(k,), name=f"prefetch {seq.name} {k}", daemon=True)
                         for k in range(n)]
        for t in self._threads:
            t.start()
        _LIVE.add(self)

    def __len__(self) -> int:
        return max(self.stop - self.start, 0)

    def _put(self, q: queue.Queue[Any], item: Any) -> bool:
        while not self._closed.is_set():
            try:
                q.put(item, timeout=0.2)
                return True
            except queue.Full:
                continue
        return False

    def _decode(self, k: int) -> None:
        q = self._queues[k]
        try:
            for i in range(self.start + k, self.stop, len(self._queues)):
                if self._closed.is_set() or not self._put(q, (self.seq.load_colour(i), self.seq.load_depth(i))):
                    return
        except BaseException as err:  # raised in the caller, at this frame
            self._put(q, _Failed(err))

    def __iter__(self) -> Iterator[Frame]:
        n = len(self._queues)
        try:
            for pos in range(len(self)):
                item = self._queues[pos % n].get()
                if isinstance(item, _Failed):
                    raise item.error
                yield item
        finally:
            self.close()

    def close(self) -> None:
        """Stop decoding and wait for the threads to finish the frame each is on: a thread still inside a
        decoder when the interpreter exits can abort the process."""
        self._closed.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=30)


@dataclass(frozen=True)
class _Failed:
    error: BaseException


# Prefetches not iterated to the end (a run stopped by an error or Ctrl+C): stopped before the
# interpreter finalises, since a daemon thread still inside a decoder then aborts the process.
_LIVE: weakref.WeakSet[Prefetch] = weakref.WeakSet()


@atexit.register
def _close_prefetches() -> None:
    for prefetch in list(_LIVE):
        prefetch.close()


def _progress(iterable: Any, **kwargs: Any) -> Any:
    """tqdm on an interactive terminal, the plain iterable otherwise (CI logs, pipes)."""
    if not sys.stderr.isatty():
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, leave=False, file=sys.stderr, **kwargs)


@dataclass
class TrackOutcome:
    """A whole run over a sequence: one box per sequence frame (None before the start frame or when
    the tracker reports absent), the per-frame records and the tracker-only timing."""

    boxes: list[BoxXYWH | None]
    records: list[FrameRecord]
    stats: RunStats
    start: int
    init_box: BoxXYWH


def track(
    seq: Sequence,
    tracker_name: str,
    params: Any = None,
    *,
    seed: int = 0,
    init_box: BoxXYWH | None = None,
    start: int | None = None,
    frames: abc.Sequence[Frame] | FrameCache | None = None,
    progress: bool = False,
) -> TrackOutcome:
    """Run ``tracker_name`` over ``seq`` from its first GT box (or ``init_box`` at ``start``, default 0).

    ``frames`` may supply already-decoded frames (a :class:`FrameCache` covering ``start``..end);
    without them the frames are decoded on a thread ahead of the tracker (:class:`Prefetch`).
    """
    if init_box is None:
        first, gt_box = seq.first_box()
        start = first if start is None else start
        init_box = gt_box if start == first else _gt_box_at(seq, start)
    start = 0 if start is None else start
    tracker = registry.create(tracker_name, params, seed=seed)
    stats = RunStats()
    if isinstance(frames, FrameCache):
        if frames.start != start:
            raise ValueError(f"frame cache starts at {frames.start}, run starts at {start}")
        source: Any = frames.stream()  # a cache still decoding is tracked while it decodes
    elif frames is not None:
        source = frames
    else:
        source = Prefetch(seq, start, len(seq))  # decoded on a thread ahead of the tracker
    if progress:
        source = _progress(source, total=len(seq) - start, desc=f"{tracker_name} {seq.name}")
    records = list(run_sequence(tracker, source, init_box, start_index=start, stats=stats))
    boxes: list[BoxXYWH | None] = [None] * len(seq)
    for r in records:
        boxes[r.index] = r.box_xywh
    return TrackOutcome(boxes, records, stats, start, init_box)


def _gt_box_at(seq: Sequence, index: int) -> BoxXYWH:
    gt = seq.ground_truth[index]
    if gt.box_xywh is None:
        raise ValueError(f"{seq.path}: frame {index} has no ground-truth box to start from (use --init)")
    return gt.box_xywh


def iter_records_json(outcome: TrackOutcome) -> Iterator[dict[str, Any]]:
    from sessions.jsonable import to_jsonable

    for r in outcome.records:
        yield {
            "frame": r.index,
            "box": None if r.box_xywh is None else [float(v) for v in r.box_xywh],
            "score": to_jsonable(r.score),
            "time_ms": round(r.time_ms, 4),
            "detail": to_jsonable(r.detail),
        }
