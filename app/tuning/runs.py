"""Background tracker runs for live tuning: debounced, cancellable, newest-wins.

The UI thread only ever calls :meth:`RunManager.submit`; one worker thread does the tracking. Every
submission bumps a generation counter; the worker checks it between frames, so a run whose
parameters were superseded stops within one frame and its partial result is dropped (never shown as
if it were the current run). A lone change starts at once; the rest of a burst of slider events
inside ``debounce_s`` becomes one run after the values rest.

Frames come from :class:`app.running.FrameCache` (decoded once per sequence, shared by every run),
so a re-run costs tracking time only: at ≥ 300 fps a 600-frame sequence re-runs in ~2 s.
"""

from __future__ import annotations

import copy
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from app.running import FrameCache, LoadCancelled
from app.tuning import resume
from sessions.frames import Sequence
from tracker import registry
from tracker.types import BoxXYWH, FrameRecord, RunStats, run_sequence


@dataclass(frozen=True)
class RunRequest:
    """What to run: tracker, its parameters, where to start and from which box."""

    tracker: str
    params: Any
    start: int
    init_box: BoxXYWH
    seed: int = 0
    label: str = ""
    # A finished run of the same tracker/start/box/seed to continue from where only the band
    # thresholds changed (see app.tuning.resume); the manager falls back to a full run otherwise.
    base: Run | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        BoxXYWH(*self.init_box).validate(f"run start box (frame {self.start})")
        if self.start < 0:
            raise ValueError(f"run start frame: expected >= 0, got {self.start}")


@dataclass
class Run:
    """A run as it progresses. ``records`` grows while ``done`` is False; never mutated after that."""

    generation: int
    request: RunRequest
    n_frames: int  # frames this run will cover: start..end of the sequence
    submitted_at: float  # perf_counter when the request came in (slider release)
    started_at: float | None = None
    finished_at: float | None = None
    records: list[FrameRecord] = field(default_factory=list)
    stats: RunStats = field(default_factory=RunStats)
    done: bool = False
    cancelled: bool = False
    error: str = ""
    store_id: int | None = None
    # Tracker state after frame i (deep copies), every ``checkpoint_every`` frames: where a later
    # run with moved thresholds can continue from.
    checkpoints: dict[int, Any] = field(default_factory=dict, repr=False)
    resumed_at: int | None = None  # first re-tracked frame when continued from a base run

    @property
    def latency_s(self) -> float | None:
        """Request to complete result, debounce wait included: what the user waits for."""
        return None if self.finished_at is None else self.finished_at - self.submitted_at

    @property
    def fps(self) -> float:
        return self.stats.fps

    def boxes(self, n_total: int) -> list[BoxXYWH | None]:
        """One entry per sequence frame; None outside the run or where the tracker reported absent."""
        out: list[BoxXYWH | None] = [None] * n_total
        for r in self.records:
            out[r.index] = r.box_xywh
        return out

    @property
    def covered(self) -> range:
        """Sequence frames this run has results for so far."""
        return range(self.request.start, self.request.start + len(self.records))


class RunSink(Protocol):
    """Where finished runs are kept (the session store in the app; a list in tests)."""

    def run_started(self, run: Run) -> int | None: ...

    def run_frames(self, run: Run, records: list[FrameRecord]) -> None: ...

    def run_finished(self, run: Run) -> None:
        """Called once per stored run; ``run.error`` is non-empty if the tracker failed."""


Listener = Callable[[Run], None]


class RunManager:
    """One worker thread running the newest request for one sequence.

    Args:
        seq: the sequence; its frames are decoded once into a :class:`FrameCache`.
        debounce_s: a request waits this long for a newer one before it starts.
        progress_every_s: minimum time between ``on_progress`` calls (the UI redraws on each).
        sink: optional store for runs that complete (cancelled runs are not stored).
        store_every_s: minimum time between writes of new records to ``sink`` while a run goes on.
            Each write is one SQLite transaction whose commit (an fsync, ~20 ms on this machine's
            disk) stalls the tracking loop, so records are written in about one batch per second
            (and the rest at the end), not at the UI's progress rate.
    """

    def __init__(
        self,
        seq: Sequence,
        *,
        debounce_s: float = 0.25,
        progress_every_s: float = 0.1,
        sink: RunSink | None = None,
        store_every_s: float = 1.0,
        cache: FrameCache | None = None,
        checkpoint_every: int = 25,
    ) -> None:
        self.seq = seq
        self.debounce_s = debounce_s
        self.progress_every_s = progress_every_s
        self.store_every_s = store_every_s
        self.sink = sink
        self.checkpoint_every = checkpoint_every
        self.cache = cache if cache is not None else FrameCache(seq)
        self._cond = threading.Condition()
        self._generation = 0
        self._pending: Run | None = None
        self._last_submit = 0.0  # when the pending request's debounce window started
        self._current: Run | None = None  # the newest run that started
        self._latest_complete: Run | None = None
        self._closed = False
        self._running = False
        self._progress: list[Listener] = []
        self._finished: list[Listener] = []
        self._thread = threading.Thread(target=self._worker, name=f"runs-{seq.name}", daemon=True)
        self._thread.start()

    # ---- subscription -------------------------------------------------------------------------

    def on_progress(self, cb: Listener) -> Listener:
        """``cb(run)`` from the worker thread as records arrive (rate-limited) — boxes as computed."""
        self._progress.append(cb)
        return cb

    def on_finished(self, cb: Listener) -> Listener:
        """``cb(run)`` once a run completes or fails (``run.error``); never for a cancelled run."""
        self._finished.append(cb)
        return cb

    # ---- control --------------------------------------------------------------------------------

    def submit(self, request: RunRequest, *, debounce: bool = True) -> Run:
        """Queue ``request``; it supersedes (cancels) anything queued or running."""
        if request.start >= len(self.seq):
            raise ValueError(f"{self.seq.path}: run start frame {request.start} out of range 0..{len(self.seq) - 1}")
        # Build the tracker now so bad parameters fail in the caller, with the field named.
        registry.create(request.tracker, request.params, seed=request.seed)
        with self._cond:
            self._generation += 1
            run = Run(self._generation, request, len(self.seq) - request.start, time.perf_counter())
            self._pending = run
            # Debounce on the trailing edge: a debounced request (a slider, a typed number) starts once
            # no newer one came for ``debounce_s``, so typing "60" runs γ = 60 only, not 6 and then 60,
            # and a drag runs its resting value only. The new generation cancels a run in progress
            # at its next frame. Run buttons pass ``debounce=False`` and start at once.
            self._last_submit = run.submitted_at if debounce else run.submitted_at - self.debounce_s
            self._cond.notify_all()
        return run

    def cancel(self) -> None:
        """Stop whatever is queued or running; the last complete run stays."""
        with self._cond:
            self._generation += 1
            self._pending = None
            self._cond.notify_all()

    @property
    def generation(self) -> int:
        """The newest request's number; a run with another number has been superseded."""
        return self._generation

    @property
    def current(self) -> Run | None:
        """The newest run that started (possibly still running)."""
        return self._current

    @property
    def latest_complete(self) -> Run | None:
        return self._latest_complete

    @property
    def busy(self) -> bool:
        with self._cond:
            return self._pending is not None or self._running

    def wait_idle(self, timeout: float) -> bool:
        """Block until no run is queued or running (tests, CLI). True if idle in time."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._pending is not None or self._running:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._generation += 1
            self._cond.notify_all()
        self._thread.join(timeout=5.0)

    # ---- worker ---------------------------------------------------------------------------------

    def _take(self) -> Run | None:
        """The next run to execute, after its debounce window; None when closing."""
        with self._cond:
            while True:
                if self._closed:
                    return None
                if self._pending is None:
                    self._cond.wait()
                    continue
                wait = self._last_submit + self.debounce_s - time.perf_counter()
                if wait > 0:
                    self._cond.wait(wait)
                    continue
                run, self._pending = self._pending, None
                self._current = run
                self._running = True
                return run

    def _worker(self) -> None:
        try:
            # Decode the sequence once, before the first run asks for it; stop if the server does (a
            # thread still decoding in native code when the interpreter exits aborts the process).
            self.cache.load(should_stop=lambda: self._closed)
        except LoadCancelled:
            return
        except Exception:  # noqa: BLE001 - the first run reports the decoding error to the user
            pass
        while (run := self._take()) is not None:
            try:
                self._execute(run)
            finally:
                with self._cond:
                    self._running = False  # after the listeners ran: wait_idle callers see their effects
                    self._cond.notify_all()

    def _plan(self, run: Run) -> tuple[Any, int]:
        """(tracker to continue with, first frame to track); a fresh tracker and the start frame
        unless the request can continue its base run (module doc of app.tuning.resume)."""
        req = run.request
        base = req.base
        fresh = (None, req.start)
        if base is None or not base.done or base.cancelled or base.error or self.checkpoint_every <= 0:
            return fresh
        b = base.request
        if (b.tracker, b.start, tuple(b.init_box), b.seed) != (req.tracker, req.start, tuple(req.init_box), req.seed):
            return fresh
        if not resume.resumable_change(b.params, req.params):
            return fresh
        try:
            first = resume.first_affected_frame(base.records, b.params.feedback, req.params.feedback)
        except ValueError:
            return fresh
        end = req.start + len(base.records)
        first = end if first is None else first
        usable = [c for c in base.checkpoints if c < first]
        if not usable:
            return fresh
        c = max(usable)
        tracker = copy.deepcopy(base.checkpoints[c])
        if not isinstance(getattr(tracker, "params", None), type(req.params)):
            return fresh
        tracker.params = req.params
        run.records.extend(base.records[: c - req.start + 1])
        run.checkpoints.update({k: v for k, v in base.checkpoints.items() if k <= c})
        return tracker, c + 1

    def _execute(self, run: Run) -> None:
        req = run.request
        run.started_at = time.perf_counter()
        pushed = 0
        try:
            frames = self.cache.load()
            if self.sink is not None:
                run.store_id = self.sink.run_started(run)
            tracker, first = self._plan(run)
            if tracker is None:
                tracker = registry.create(req.tracker, req.params, seed=req.seed)
                records = run_sequence(tracker, frames[req.start :], req.init_box, start_index=req.start,
                                       stats=run.stats)
            else:
                run.resumed_at = first
                records = run_sequence(tracker, frames[first:], None, start_index=first, stats=run.stats)
            last_push = last_store = time.perf_counter()
            for record in records:
                if self._generation != run.generation:
                    run.cancelled = True  # superseded: stop now, the newer run is already queued
                    break
                run.records.append(record)
                if self.checkpoint_every > 0 and (record.index - req.start) % self.checkpoint_every == 0:
                    run.checkpoints[record.index] = copy.deepcopy(tracker)
                now = time.perf_counter()
                if now - last_store >= self.store_every_s:
                    last_store = now
                    pushed = self._push(run, pushed)
                if now - last_push >= self.progress_every_s:
                    last_push = now
                    for cb in self._progress:
                        cb(run)
            if not run.cancelled:
                pushed = self._push(run, pushed)
        except Exception as err:  # noqa: BLE001 - a failing tracker must not kill the worker; the UI shows it
            run.error = f"{req.tracker} from frame {req.start + len(run.records)}: {err}"
        run.finished_at = time.perf_counter()
        if self.sink is not None and run.store_id is not None:
            self.sink.run_finished(run)
        # Only now: whoever sees ``done`` may rely on the run being stored and final.
        run.done = True
        if run.cancelled:
            run.checkpoints.clear()
            return
        if not run.error:
            self._latest_complete = run
        for cb in self._progress:
            cb(run)
        for cb in self._finished:
            cb(run)

    def _push(self, run: Run, pushed: int) -> int:
        """Store the records not stored yet; returns how many are stored now."""
        if self.sink is not None and pushed < len(run.records):
            self.sink.run_frames(run, run.records[pushed:])
        return len(run.records)
