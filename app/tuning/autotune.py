"""The web tool's Auto-tune: ``ctrack tune`` over annotated sessions, run in the background.

One tune at a time per server, shared by every tab (they all see its progress; editors start and
cancel it). It runs as a ``ctrack tune`` child process on the server's session store, so the search,
its folds, its Dask workers and its study are exactly the CLI's (and a killed server leaves a study the
same command resumes). Progress is read from the study in the store while it runs; the result (best
set, cross-validated score, saved parameter set) from the child's ``--json`` line.
"""

from __future__ import annotations

import enum
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from sessions.store import Store
from sessions.store.studies import TrialState

POLL_S = 1.0
CANCEL_GRACE_S = 20.0  # a cancelled tune stops between jobs; then it is killed
STUDY_LINE = re.compile(r"^ctrack tune: study (\S+):")


class TuneStatus(enum.Enum):
    IDLE = "idle"
    RUNNING = "running"
    FINISHED = "finished"
    FAILED = "failed"
    CANCELLED = "cancelled"


@dataclass(frozen=True)
class AutoTuneRequest:
    """What the panel asks for: a ``ctrack tune`` over store sessions."""

    sessions: tuple[str, ...]
    tracker: str
    params: tuple[str, ...]
    trials: int
    folds: int
    seeds: int
    save_as: str
    workers: int
    objective: str = "sr"

    def validate(self) -> AutoTuneRequest:
        if not self.sessions:
            raise ValueError("pick at least one annotated session to tune on")
        if not self.params:
            raise ValueError("pick at least one parameter to search")
        if self.trials < 1 or self.seeds < 1 or self.workers < 1:
            raise ValueError("trials, seeds and workers must be at least 1")
        if not 1 <= self.folds <= len(self.sessions):
            raise ValueError(f"folds must be between 1 and the number of sessions ({len(self.sessions)})")
        if not self.save_as.strip():
            raise ValueError("give the parameter set a name to save the best set as")
        return self

    def argv(self, home: Path) -> list[str]:
        """The ``ctrack`` command line (without the program)."""
        return ["tune", *(f"session:{s}" for s in self.sessions), "--tracker", self.tracker,
                "--params", ",".join(self.params), "--trials", str(self.trials), "--folds", str(self.folds),
                "--seeds", str(self.seeds), "--objective", self.objective, "--save", self.save_as.strip(),
                "--workers", str(self.workers), "--home", str(home), "--json"]


@dataclass(frozen=True)
class TrialPoint:
    number: int
    value: float
    point: dict[str, Any]


@dataclass(frozen=True)
class AutoTuneProgress:
    """What the panels show: state, trials so far (complete ones, in order) and the outcome."""

    status: TuneStatus = TuneStatus.IDLE
    request: AutoTuneRequest | None = None
    study: str | None = None
    trials: tuple[TrialPoint, ...] = ()
    message: str = ""
    result: dict[str, Any] | None = None  # the tune's --json object
    saved: str | None = None  # the parameter set the best was saved as

    @property
    def done(self) -> int:
        return len(self.trials)

    @property
    def best(self) -> TrialPoint | None:
        return max(self.trials, key=lambda t: t.value, default=None)

    def best_so_far(self) -> list[float]:
        out: list[float] = []
        for t in self.trials:
            out.append(t.value if not out else max(out[-1], t.value))
        return out


Listener = Callable[[AutoTuneProgress], None]


def ctrack_command() -> list[str]:
    """How to start ``ctrack`` with this interpreter (the same install as the server)."""
    return [sys.executable, "-m", "app.cli"]


class AutoTune:
    """The server's one background tune."""

    def __init__(self, store: Store) -> None:
        self.store = store  # the server's own (a second Store per poll only reopened the same file)
        self._progress = AutoTuneProgress()
        self._lock = threading.Lock()
        self._listeners: list[Listener] = []
        self._proc: subprocess.Popen[str] | None = None
        self._cancelled = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def progress(self) -> AutoTuneProgress:
        return self._progress

    def listen(self, cb: Listener) -> Callable[[], None]:
        self._listeners.append(cb)
        return lambda: self._listeners.remove(cb) if cb in self._listeners else None

    def _set(self, **changes: Any) -> None:
        with self._lock:
            self._progress = replace(self._progress, **changes)
            progress = self._progress
        for cb in list(self._listeners):
            try:
                cb(progress)
            except Exception:  # noqa: BLE001 - a closed tab must not stop the tune's bookkeeping
                pass

    def start(self, request: AutoTuneRequest) -> None:
        request.validate()
        with self._lock:
            if self._progress.status is TuneStatus.RUNNING:
                raise ValueError("a tune is already running on this server; cancel it first")
            self._cancelled.clear()
            self._progress = AutoTuneProgress(TuneStatus.RUNNING, request, message="starting ctrack tune …")
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        # Its own process group: cancelling signals the tune and its Dask workers, never the server.
        self._proc = subprocess.Popen(
            [*ctrack_command(), *request.argv(self.store.home)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL, text=True, env=env, start_new_session=True)
        self._thread = threading.Thread(target=self._watch, args=(self._proc,), name="autotune", daemon=True)
        self._thread.start()
        self._set()

    def cancel(self) -> None:
        proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        self._cancelled.set()
        self._set(message="cancelling: the finished trials stay in the study …")
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            return

        def escalate() -> None:
            try:
                proc.wait(timeout=CANCEL_GRACE_S)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass

        threading.Thread(target=escalate, name="autotune-cancel", daemon=True).start()

    def close(self) -> None:
        """Server shutdown: stop a running tune (its study keeps what finished)."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float | None = None) -> bool:
        """Until the watcher has recorded the tune's end (True), or ``timeout``."""
        t = self._thread
        if t is None:
            return True
        t.join(timeout)
        return not t.is_alive()

    # ---- the watcher thread ---------------------------------------------------------------------

    def _watch(self, proc: subprocess.Popen[str]) -> None:
        err_lines: list[str] = []

        def read_stderr() -> None:
            assert proc.stderr is not None
            for line in proc.stderr:
                line = line.rstrip("\n")
                err_lines.append(line)
                m = STUDY_LINE.match(line)
                if m and self._progress.study is None:
                    self._set(study=m.group(1), message=line.removeprefix("ctrack tune: "))

        reader = threading.Thread(target=read_stderr, name="autotune-stderr", daemon=True)
        reader.start()
        out_chunks: list[str] = []
        out_reader = threading.Thread(target=lambda: out_chunks.append(proc.stdout.read() if proc.stdout else ""),
                                      name="autotune-stdout", daemon=True)
        out_reader.start()
        while True:
            try:
                proc.wait(timeout=POLL_S)
                break
            except subprocess.TimeoutExpired:
                self._poll_study()
        reader.join(timeout=10)
        out_reader.join(timeout=10)
        self._poll_study()
        self._finish(proc.returncode, "".join(out_chunks), err_lines)

    def _poll_study(self) -> None:
        name = self._progress.study
        if name is None:
            return
        try:
            trials = self.store.studies.trials(name)
        except Exception:  # noqa: BLE001 - the study may not be written yet; the next poll reads it
            return
        done = tuple(TrialPoint(t.number, float(t.value), dict(t.point)) for t in trials
                     if t.state is TrialState.COMPLETE and t.value is not None and math.isfinite(t.value))
        if done != self._progress.trials:
            self._set(trials=done)

    def _finish(self, rc: int | None, out: str, err_lines: Sequence[str]) -> None:
        result = None
        for line in reversed(out.splitlines()):
            try:
                result = json.loads(line)
                break
            except json.JSONDecodeError:
                continue
        if rc == 0 and isinstance(result, dict):
            saved = (result.get("saved") or {}).get("name")
            best = result.get("best") or {}
            cv = best.get("cv")
            self._set(status=TuneStatus.FINISHED, result=result, saved=saved,
                      message=f"best trial {best.get('trial')}: train {best.get('train', {}).get('mean', math.nan):.1f}"
                      + (f", cross-validated {cv:.1f}" if isinstance(cv, (int, float)) else "")
                      + (f"; saved as parameter set {saved!r}" if saved else ""))
        elif self._cancelled.is_set():
            self._set(status=TuneStatus.CANCELLED,
                      message=f"cancelled after {self._progress.done} complete trials; Start again continues the study")
        else:
            last = next((ln for ln in reversed(err_lines) if ln.strip()), f"exit code {rc}")
            self._set(status=TuneStatus.FAILED, message=last.removeprefix("ctrack tune: "))


@dataclass(frozen=True)
class SessionChoice:
    """An annotated session the tune can use, as the panel lists it."""

    name: str
    labelled: int

    @property
    def label(self) -> str:
        return f"{self.name} ({self.labelled} labelled)"


def annotated_sessions(store: Store) -> list[SessionChoice]:
    """Sessions with at least one label (the tune's ground truth), by name."""
    out = []
    for s in store.list_sessions():
        if s.info is not None and s.n_labelled > 0:
            out.append(SessionChoice(s.name, s.n_labelled))
    return out
