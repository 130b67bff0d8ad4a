"""The tuning state of a session: selected tracker and parameters, the current run (B), the pinned run (A).

One :class:`TuningState` per open session (made by :mod:`app.tuning.extension` on first use). It is
shared by all tabs on that session on purpose: in presenter mode the viewers see the presenter's run
because there is only one; each tab keeps its own frame cursor (part 1's ``ClientView.index``). A
tab's panels reach it through :class:`~app.tuning.tab_tuning.TabTuning` (``view.ctx.tuning``), which
follows the tab to the state of the next session it opens. Panels subscribe with
:meth:`listen`; every notification carries a :class:`TuningEvent` kind so a panel redraws only what changed — in
particular ``PARAMS`` fires on every slider move, *before* any re-run, so threshold lines move at once.

Derived views of a run (``FeedbackSeries``, scores against the GT, transitions) are computed once
per run update here, not per tab.
"""

from __future__ import annotations

import enum
import math
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.tuning.compare import Comparison, RunScore, compare, score_run
from app.tuning.feedback_view import FeedbackSeries, Transition, transitions
from app.tuning.runs import Run, RunManager, RunRequest
from sessions.frames import GroundTruth, GTState
from sessions.store.types import RunStatus, gt_of
from tracker import registry
from tracker import params as tparams
from tracker.feedback import FeedbackParams
from tracker.types import BoxXYWH, FrameRecord


class TuningEvent(enum.Enum):
    PARAMS = "params"  # tracker or parameter values changed (the run may not have caught up yet)
    PROGRESS = "progress"  # the current run got new frames (partial result; a few times a second)
    RUN = "run"  # the current run finished: the complete result (or its error)
    PIN = "pin"  # run A pinned or cleared
    SESSION = "session"  # new sequence: everything reset


@dataclass(frozen=True)
class RunView:
    """A run plus everything the panels show about it, computed once."""

    run: Run
    records: tuple[FrameRecord, ...]
    series: FeedbackSeries
    score: RunScore | None
    transitions: tuple[Transition, ...]
    done: bool

    @property
    def label(self) -> str:
        r = self.run.request
        # The store's run number when stored: it goes on counting when the session is opened again
        # (the generation restarts at 1 with every run manager).
        number = self.run.store_id if self.run.store_id is not None else self.run.generation
        return r.label or f"{r.tracker} #{number} from {r.start}"


class StoreSink:
    """Keeps runs in the session store: start_run, append_frames as frames arrive, finish_run."""

    def __init__(self, store: Any, session: str) -> None:
        self.store = store
        self.session = session

    def run_started(self, run: Run) -> int | None:
        req = run.request
        info = self.store.start_run(self.session, req.tracker, req.params, start_frame=req.start,
                                    init_box=req.init_box, seed=req.seed)
        return int(info.id)

    def run_frames(self, run: Run, records: list[FrameRecord]) -> None:
        if run.store_id is not None and records:
            self.store.append_frames(run.store_id, records)

    def run_finished(self, run: Run) -> None:
        if run.store_id is None:
            return
        status = RunStatus.FAILED if run.error else RunStatus.CANCELLED if run.cancelled else RunStatus.FINISHED
        self.store.finish_run(run.store_id, status, error=run.error)


Listener = Callable[[TuningEvent], None]


def notify_all(listeners: list[Listener], kind: TuningEvent) -> None:
    """Call each of ``listeners`` (a copy of the list: one may unsubscribe) with ``kind``."""
    for cb in list(listeners):
        try:
            cb(kind)
        except Exception:  # noqa: BLE001 - a broken panel or tab must not stop the others
            traceback.print_exc()


class TuningState:
    """Controller of the tuning view for one server (see the module docstring).

    Args:
        ctx: part 1's AppContext (store, current session, sequence, GT).
        debounce_s: re-run delay after the last parameter change.
    """

    @staticmethod
    def of(ctx: Any) -> TuningState:
        """The server's tuning state (the Tune and Feedback panels are built only once it exists)."""
        state = ctx.tuning
        if state is None:
            raise RuntimeError("no tuning state: app.tuning.extension.on_server has not run for this server")
        return state

    def __init__(self, ctx: Any, *, debounce_s: float = 0.3, tracker: str | None = None) -> None:
        self.ctx = ctx
        self.debounce_s = debounce_s
        self.auto_rerun = True
        self.start_frame = 0
        self.init_box: BoxXYWH | None = None  # None: the start frame's GT
        self.seed = 0
        names = registry.names()
        # The paper's tracker when registered; else the strongest baseline present.
        preferred = [t for t in ("rgbd", "ct-kalman", "ct") if t in names] or names
        self.tracker = tracker if tracker is not None else preferred[0]
        self.params: Any = registry.get(self.tracker).default_params()
        self.manager: RunManager | None = None
        self.current: RunView | None = None
        self.pinned: RunView | None = None
        self.comparison: Comparison | None = None
        self.last_latency_s: float | None = None
        self.latencies_s: list[float] = []
        self._listeners: list[Listener] = []
        self._lock = threading.RLock()
        # Keyed by the session's Annotator (its identity) and revision: two sessions can be at the same
        # revision, and a list cached for one must never be read as the other's GT.
        self._gt_cache: tuple[Any, int, list[GroundTruth]] | None = None
        self.last_tracker_s: float | None = None
        self._pending_run: tuple[Run, RunManager] | None = None  # with the manager (session) it ran in
        self._timed_generation = -1
        self._wake = threading.Event()
        self._closing = False
        self._publisher = threading.Thread(target=self._publish_loop, name="tuning-publish", daemon=True)
        self._publisher.start()
        self.reset_for_session()

    # ---- listeners ------------------------------------------------------------------------------

    def listen(self, cb: Listener) -> Callable[[], None]:
        self._listeners.append(cb)
        return lambda: self._listeners.remove(cb) if cb in self._listeners else None

    def _notify(self, kind: TuningEvent) -> None:
        notify_all(self._listeners, kind)

    # ---- session ----------------------------------------------------------------------------------

    def reset_for_session(self) -> None:
        """A new sequence: new run manager (frames decoded in the background), no runs."""
        with self._lock:
            if self.manager is not None:
                self.manager.close()
                self.manager = None
            self.current = self.pinned = None
            self.comparison = None
            seq = self.ctx.sequence
            if seq is not None:
                sink = StoreSink(self.ctx.store, self.ctx.session_name) if self.ctx.session_name else None
                # The session's decoded frames, shared with the web tool's display cache.
                manager = RunManager(seq, debounce_s=self.debounce_s, sink=sink, cache=self.ctx.decoded)
                manager.on_progress(lambda run, m=manager: self._on_progress(run, m))
                manager.on_finished(lambda run, m=manager: self._on_progress(run, m))
                self.manager = manager
            self._pending_run = None  # a run of the previous session is never shown on this one
            self.start_frame = self._first_gt_frame()
        self._notify(TuningEvent.SESSION)

    def close(self) -> None:
        self._closing = True
        self._wake.set()
        if self.manager is not None:
            self.manager.close()

    @property
    def n_frames(self) -> int:
        return self.ctx.n_frames

    def gt(self) -> list[GroundTruth]:
        """The session's GT per frame, as scoring sees it (cached per store revision)."""
        gt = self.ctx.gt
        if gt is None:
            return []
        rev = gt.revision
        cached = self._gt_cache
        if cached is None or cached[0] is not gt or cached[1] != rev:
            ann = gt.all()
            cached = (gt, rev, [gt_of(ann.get(i)) for i in range(gt.n_frames)])
            self._gt_cache = cached
        return cached[2]

    def _first_gt_frame(self) -> int:
        for i, g in enumerate(self.gt()):
            if g.state is GTState.BOX:
                return i
        return 0

    def gt_absent(self) -> np.ndarray:
        return np.array([g.state is GTState.ABSENT for g in self.gt()], dtype=bool)

    # ---- parameters -----------------------------------------------------------------------------

    @property
    def feedback_params(self) -> FeedbackParams | None:
        """The feedback constants of the current parameters (rgbd), for the threshold lines."""
        fb = getattr(self.params, "feedback", None)
        return fb if isinstance(fb, FeedbackParams) else (self.params if isinstance(self.params, FeedbackParams) else None)

    def set_tracker(self, name: str) -> None:
        spec = registry.get(name)
        with self._lock:
            self.tracker = name
            self.params = spec.default_params()
        self._notify(TuningEvent.PARAMS)

    def set_params(self, params: Any, *, rerun: bool | None = None) -> None:
        """New parameter values (slider, preset, saved set). Threshold lines move now; the re-run is debounced."""
        spec = registry.get(self.tracker)
        if not isinstance(params, spec.params_type):
            raise ValueError(f"{self.tracker} expects {spec.params_type.__name__}, got {type(params).__name__}")
        with self._lock:
            self.params = params
        self._notify(TuningEvent.PARAMS)
        if (self.auto_rerun if rerun is None else rerun) and self.current is not None:
            self.run(debounce=True)

    def preset_names(self) -> list[str]:
        spec = registry.get(self.tracker)
        return sorted(set(spec.presets) | {"default"})

    def apply_preset(self, name: str) -> None:
        self.set_params(registry.get(self.tracker).preset(name))

    def save_params(self, set_name: str, note: str = "") -> None:
        if not self.ctx.session_name:
            raise ValueError("no session open: parameter sets are saved with the session")
        self.ctx.store.save_params(self.ctx.session_name, set_name, self.tracker, self.params, note=note)

    def saved_param_names(self) -> list[str]:
        if not self.ctx.session_name:
            return []
        return [p.name for p in self.ctx.store.list_params(self.ctx.session_name, latest_only=True)
                if p.tracker == self.tracker]

    def load_params(self, set_name: str) -> None:
        ps = self.ctx.store.get_params(self.ctx.session_name, set_name)
        if ps.tracker != self.tracker:
            self.set_tracker(ps.tracker)
        self.set_params(tparams.from_dict(registry.get(ps.tracker).params_type, ps.params, where=set_name))

    # ---- runs -----------------------------------------------------------------------------------

    def start_box(self, start: int) -> BoxXYWH:
        if self.init_box is not None:
            return self.init_box
        gt = self.gt()
        if not 0 <= start < len(gt) or gt[start].box_xywh is None:
            raise ValueError(f"frame {start} has no ground-truth box to start the tracker from: draw one "
                             "(Annotate tab) or enter a start box")
        return gt[start].box_xywh  # type: ignore[return-value]

    def run(self, start: int | None = None, *, debounce: bool = False, init_box: BoxXYWH | None = None) -> Run:
        """Run the selected tracker from ``start`` (default: the chosen start frame)."""
        if self.manager is None:
            raise ValueError("no sequence open")
        with self._lock:
            if start is not None:
                self.start_frame = int(start)
            if init_box is not None:
                self.init_box = BoxXYWH(*init_box).validate("start box")
            # The last complete run is the base a threshold-only change continues from.
            base = self.manager.latest_complete
            req = RunRequest(self.tracker, self.params, self.start_frame, self.start_box(self.start_frame), self.seed,
                             base=base)
        return self.manager.submit(req, debounce=debounce)

    def _view_of(self, run: Run) -> RunView:
        records = tuple(run.records)
        n = self.n_frames
        series = FeedbackSeries.from_records(records, n)
        gt = self.gt()
        score = score_run(gt, records, run.fps) if records and len(gt) == n else None
        fb = self.feedback_params_of(run.request.params)
        trans = tuple(transitions(series, fb)) if fb is not None else ()
        return RunView(run, records, series, score, trans, run.done and not run.cancelled and not run.error)

    @staticmethod
    def feedback_params_of(params: Any) -> FeedbackParams | None:
        fb = getattr(params, "feedback", None)
        return fb if isinstance(fb, FeedbackParams) else None

    # Partial results are published at most this often; the final one at once.
    UI_PERIOD_S = 0.25

    def _on_progress(self, run: Run, manager: RunManager) -> None:
        """From the run worker: hand the run to the publisher thread and return at once.

        Building the views and redrawing every tab happens on the publisher thread, so the tracker
        loop never waits for the UI (the UI work runs at most every ``UI_PERIOD_S``). A run of a
        manager that is no longer the current one (the session was switched) is dropped.
        """
        if run.cancelled:
            return
        with self._lock:
            if manager is not self.manager:
                return
            self._pending_run = (run, manager)
        self._wake.set()

    def _publish_loop(self) -> None:
        while not self._closing:
            self._wake.wait()
            self._wake.clear()
            with self._lock:
                pending, self._pending_run = self._pending_run, None
            if pending is None:
                continue
            run, manager = pending
            if run.generation != manager.generation and not run.done:
                continue  # superseded while queued
            try:
                self._publish(run, manager)
            except Exception:  # noqa: BLE001 - keep publishing later runs
                traceback.print_exc()
            if not run.done:
                # Throttle partial updates, but let a finished run through immediately.
                deadline = time.perf_counter() + self.UI_PERIOD_S
                while time.perf_counter() < deadline and not self._closing:
                    nxt = self._pending_run
                    if nxt is not None and nxt[0].done:
                        break
                    time.sleep(0.01)

    def _publish(self, run: Run, manager: RunManager) -> None:
        view = self._view_of(run)
        with self._lock:
            if manager is not self.manager:
                return  # the session was switched while this view was built
            self.current = view
            self._recompare()
        # Partial results go out as PROGRESS so panels can keep their per-update cost low while the
        # tracker runs (it shares two cores with the browser); the complete result as RUN.
        self._notify(TuningEvent.RUN if run.done else TuningEvent.PROGRESS)
        if run.done and not run.error and not run.cancelled and run.generation != self._timed_generation:
            # Request (slider release) → every tab has been sent the complete result; once per run
            # (the worker reports a finished run as progress and as finished).
            self._timed_generation = run.generation
            latency = time.perf_counter() - run.submitted_at
            self.last_latency_s = latency
            self.latencies_s.append(latency)
            self.last_tracker_s = run.stats.tracker_s

    # ---- compare ----------------------------------------------------------------------------------

    def pin(self) -> None:
        """Pin the current run as A; later runs (B) are compared against it."""
        with self._lock:
            if self.current is None or not self.current.records:
                raise ValueError("nothing to pin: run the tracker first")
            self.pinned = self.current
            self._recompare()
        self._notify(TuningEvent.PIN)

    def unpin(self) -> None:
        with self._lock:
            self.pinned = None
            self.comparison = None
        self._notify(TuningEvent.PIN)

    def _recompare(self) -> None:
        a, b = self.pinned, self.current
        if a is None or b is None or not a.records or not b.records or a.run is b.run:
            self.comparison = None
            return
        gt = self.gt()
        if len(gt) != self.n_frames:
            self.comparison = None
            return
        self.comparison = compare(gt, a.records, b.records, fps_a=a.run.fps, fps_b=b.run.fps)

    def param_differences(self) -> list[tuple[str, Any, Any]]:
        """(field, A's value, B's value) for the compare view."""
        from app.tuning.params_model import differences, fields_of

        if self.pinned is None or self.current is None:
            return []
        pa, pb = self.pinned.run.request.params, self.current.run.request.params
        if type(pa) is not type(pb):
            return [("tracker", self.pinned.run.request.tracker, self.current.run.request.tracker)]
        return differences(pa, pb, fields_of(type(pa)))

    # ---- metrics text ---------------------------------------------------------------------------

    def metrics_markdown(self) -> str:
        cur = self.current
        if cur is None:
            return "*No run yet.* Press **Run from start frame** (or change a parameter after the first run)."
        status = "done" if cur.done else ("failed: " + cur.run.error if cur.run.error else "running…")
        lines = [f"**{cur.label}** — {len(cur.records)}/{cur.run.n_frames} frames, {status}"]
        if cur.run.resumed_at is not None and cur.run.resumed_at > cur.run.request.start + 1:
            # Only the band thresholds moved: frames before the first changed decision were reused.
            lines[0] += f" (re-tracked from frame {cur.run.resumed_at})"
        if cur.score is not None:
            s = cur.score.score
            lines.append(_metrics_table([("B (current)", s, cur.run.fps)]
                                        if self.pinned is None else
                                        [("A (pinned)", self.pinned.score.score if self.pinned.score else None,
                                          self.pinned.run.fps), ("B (current)", s, cur.run.fps)]))
        if self.last_latency_s is not None:
            track = f" (tracker {self.last_tracker_s:.2f} s)" if self.last_tracker_s is not None else ""
            lines.append(f"last run: request → result shown **{self.last_latency_s:.2f} s**{track}")
        return "\n\n".join(lines)


def _fmt(v: float, spec: str) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _metrics_table(rows: list[tuple[str, Any, float]]) -> str:
    out = ["| run | SR % | CLE px | AUC | P@20 % | fps |", "|---|---|---|---|---|---|"]
    for name, s, fps in rows:
        if s is None:
            out.append(f"| {name} | – | – | – | – | – |")
            continue
        out.append(f"| {name} | {_fmt(s.sr, '.1f')} | {_fmt(s.cle, '.1f')} | {_fmt(s.auc, '.3f')} | "
                   f"{_fmt(s.p20, '.1f')} | {_fmt(fps, '.0f')} |")
    return "\n".join(out)
